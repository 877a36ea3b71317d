// A decoder passed to a run-time policy declared without one (DecoderNet = void) must not be
// silently dropped: it is a compile error that says how to declare the policy.
#include <clam/control/runtime_policy.hpp>
#include <clam/models/mlp_variant.hpp>

#include <utility>

using Net = clam::MlpNet<float>;

clam::RuntimePolicy<Net> direct(clam::Network<Net> policy, clam::Network<Net> decoder) {
  return clam::RuntimePolicy<Net>({.obs_dim = 4, .act_dim = 2, .latent_dim = 2}, clam::Normalizer<float>(4), clam::Normalizer<float>(2),
                                  std::move(policy), std::move(decoder));
}
