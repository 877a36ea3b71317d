#pragma once
// Loads any run-time policy file the methods write (train_method's TrainedPolicy::save), whichever
// policy family and kind it holds, by the network types stored in it:
//   MLP latent policy + decoder, MLP direct policy, DynaMo's encoder + head (its MLP or IMPALA
//   encoder, then an MLP or a state ACT policy), and the ACT-style policies (state or image, with
//   or without the decoder).
// A file of another kind is a CheckpointError naming it.
#include <memory>
#include <string>

#include "../control/runtime_policy.hpp"
#include "../io/act_policy_config_io.hpp"
#include "../models/act_policy.hpp"
#include "../models/mlp_variant.hpp"

namespace clam {

inline std::unique_ptr<ActionPolicy<float>> load_method_policy(const std::string& path) {
  using Net = MlpNet<float>;
  const Checkpoint ck = Checkpoint::read(path);
  if (!ck.has_meta("kind") || ck.meta("kind") != RuntimePolicy<Net>::kKind) throw CheckpointError(path + ": not a clam run-time policy checkpoint");
  if (!ck.has_meta("has_decoder") || !ck.has_meta("policy.config.type")) throw CheckpointError(path + ": run-time policy without its stored networks");
  const bool decoder = ck.meta("has_decoder") == "1";
  auto load = [&]<class P>() -> std::unique_ptr<ActionPolicy<float>> {
    if (decoder) return std::make_unique<RuntimePolicy<P, Net>>(RuntimePolicy<P, Net>::load(ck));
    return std::make_unique<RuntimePolicy<P>>(RuntimePolicy<P>::load(ck));
  };
  const std::string& type = ck.meta("policy.config.type");
  if (type.rfind("mlp/", 0) == 0) return load.template operator()<Net>();
  if (type == "sequential/2" && ck.has_meta("policy.config.0.type") && ck.has_meta("policy.config.1.type")) {
    const std::string& first = ck.meta("policy.config.0.type");
    const std::string& second = ck.meta("policy.config.1.type");
    const bool mlp_first = first.rfind("mlp/", 0) == 0, image_first = first == "impala_encoder";
    if (second == "act_policy_head") {
      if (image_first) return load.template operator()<ImageActPolicy<float>>();
      if (first == "state_tokens") return load.template operator()<StateActPolicy<float>>();
    }
    // DynaMo: its encoder (MLP or IMPALA CNN) then an MLP head or a state ACT policy on the embedding.
    using Impala = ImpalaEncoder<float>;
    if (!decoder && second.rfind("mlp/", 0) == 0) {
      if (mlp_first) return load.template operator()<Sequential<Net, Net>>();
      if (image_first) return load.template operator()<Sequential<Impala, Net>>();
    }
    if (!decoder && second == "sequential/2" && ck.has_meta("policy.config.1.0.type") && ck.meta("policy.config.1.0.type") == "state_tokens") {
      if (mlp_first) return load.template operator()<Sequential<Net, StateActPolicy<float>>>();
      if (image_first) return load.template operator()<Sequential<Impala, StateActPolicy<float>>>();
    }
  }
  throw CheckpointError(path + ": policy network of type '" + type + "' is not one the methods write");
}

}  // namespace clam
