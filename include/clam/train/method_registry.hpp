#pragma once
// Every method of the paper's comparison, reachable by name: a table of MethodInfo (name,
// description, properties, trainer). The methods share their parts (IDM, FDM, action decoder,
// policy; clam-transformer swaps in Transformer IDM and FDM), so that differences come from the
// method, not the parts. Adding a method is one entry here and, unless an existing trainer
// serves it with other properties, one trainer function in train/methods/ (see
// docs/architecture.md, "How to add a method").
#include <chrono>
#include <string>
#include <vector>

#include "method_config.hpp"
#include "methods/latent.hpp"
#include "methods/pretraining.hpp"
#include "methods/supervised.hpp"

namespace clam {

// The table, in the order clam-experiment lists them.
inline const std::vector<MethodInfo>& method_list() {
  // Data each kind needs: a LAM method all three sets; the rest as their entry says.
  constexpr MethodProperties lam{.needs_unlabeled = true, .needs_labeled = true, .needs_expert = true};
  auto with = [](MethodProperties p, LatentKind latent, bool joint, Backbone backbone = Backbone::mlp, bool saves_lam = true) {
    p.latent = latent;
    p.joint = joint;
    p.backbone = backbone;
    p.saves_lam = saves_lam;
    return p;
  };
  static const std::vector<MethodInfo> m = {
      {"bc", "BC on the labelled (non-expert) set only (BC-AL)", {.needs_labeled = true}, train_bc},
      {"vpt", "supervised IDM on D_labeled (MLP; on frames the ST-ViViT IDM) labels the expert set; BC", {.needs_labeled = true, .needs_expert = true}, train_vpt},
      {"lapo", "VQ latent actions, decoder trained afterwards (no joint training)", with(lam, LatentKind::vector_quantized, false),
       train_latent},
      {"lapa", "VQ LAM pretraining, latent policy pretraining, action head fine-tuned on D_labeled",
       with(lam, LatentKind::vector_quantized, false, Backbone::mlp, false), train_lapa},
      {"dynamo", "encoder (MLP; on frames the IMPALA CNN) pretrained by next-embedding prediction; BC on frozen embeddings of D_labeled",
       {.needs_unlabeled = true, .needs_labeled = true}, train_dynamo},
      {"clam-mlp", "continuous latent actions + joint action-decoder training (CLAM)", with(lam, LatentKind::continuous, true), train_latent},
      {"clam-transformer", "CLAM with Transformer IDM and FDM (frames as tokens); MLP decoder and policy",
       with(lam, LatentKind::continuous, true, Backbone::transformer), train_latent},
      {"clam-mlp-nojt", "continuous latent actions, decoder trained afterwards", with(lam, LatentKind::continuous, false), train_latent},
      {"vq-jt", "VQ latent actions + joint action-decoder training", with(lam, LatentKind::vector_quantized, true), train_latent},
      {"clam-vivit", "CLAM on image frames: ST-ViViT IDM and FDM, continuous latent + joint training; MLP decoder and policy",
       with(lam, LatentKind::continuous, true, Backbone::st_vivit), train_latent},
      {"lapo-vivit", "LAPO-style on image frames: ST-ViViT IDM and FDM, VQ latent, decoder trained afterwards",
       with(lam, LatentKind::vector_quantized, false, Backbone::st_vivit), train_latent},
      {"lapa-vivit", "LAPA on image frames: ST-ViViT VQ LAM pretraining, latent ACT policy pretraining, action head fine-tuned on D_labeled",
       with(lam, LatentKind::vector_quantized, false, Backbone::st_vivit, false), train_lapa},
      {"bc-expert", "privileged BC on the expert set with its true actions", {.needs_expert = true, .needs_expert_actions = true},
       train_bc},
  };
  return m;
}

inline const MethodInfo& method_info(const std::string& name) {
  for (const auto& m : method_list())
    if (m.name == name) return m;
  std::string all;
  for (const auto& m : method_list()) all += (all.empty() ? "" : ", ") + m.name;
  throw ConfigError("unknown method '" + name + "' (known: " + all + ")");
}

namespace detail {
inline void require_data(const MethodInfo& info, const MethodData& d) {
  const MethodProperties& p = info.props;
  const std::string& m = info.name;
  if (p.needs_unlabeled && !d.unlabeled) throw ConfigError(m + ": needs the unlabelled data set");
  if (p.needs_labeled && (!d.labeled || !d.labeled->has_actions())) throw ConfigError(m + ": needs the labelled data set with actions");
  if (p.needs_expert && !d.expert) throw ConfigError(m + ": needs the expert data set");
  if (p.needs_expert_actions && !d.expert->has_actions())
    throw ConfigError(m + ": needs the expert data set WITH actions (bc-expert is the privileged reference)");
}
}  // namespace detail

// Trains `cfg.method` on the data and returns its run-time policy and a report.
inline TrainedPolicy train_method(const MethodConfig& cfg, const MethodData& data) {
  const MethodInfo& info = method_info(cfg.method);
  const auto t0 = std::chrono::steady_clock::now();
  const TrajectoryDataset<float>* any = data.labeled ? data.labeled : data.expert;
  if (!any) throw ConfigError(info.name + ": no data");
  MethodConfig c = cfg;
  c.sizes.obs_dim = any->obs_dim();
  c.sizes.act_dim = data.labeled && data.labeled->has_actions() ? data.labeled->act_dim() : any->act_dim();
  if (info.props.uses_lam() && info.props.backbone == Backbone::st_vivit && !any->is_image())
    throw DataError(info.name + ": the ST-ViViT backbone needs image frames (the data holds " + any->describe_observations() + ")");
  if (any->is_image()) {  // the ST-ViViT variants' frame comes from the data, like obs_dim
    c.vivit.height = any->frame_shape().height;
    c.vivit.width = any->frame_shape().width;
    c.vivit.channels = any->frame_shape().channels;
  }
  detail::require_data(info, data);
  if (c.policy_shift.enabled()) {  // refused before any training, as ChunkBatches would refuse it later
    if (!any->is_image())
      throw ConfigError(info.name + ": random shift (pad " + std::to_string(c.policy_shift.pad) + ") augments image frames; the data holds " +
                        any->describe_observations());
    c.policy_shift.validate(any->frame_shape());
  }
  if (any->is_image() && c.policy == PolicyKind::mlp)
    throw ConfigError(info.name + ": the data holds " + any->describe_observations() +
                      "; an MLP policy reads state vectors (use policy = act, the ACT-style policy on CNN tokens)");
  TrainedPolicy t = info.train(info, c, data);
  t.report.method = info.name;
  t.report.train_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return t;
}

}  // namespace clam
