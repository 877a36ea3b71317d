#pragma once
// What train_method (train/method_registry.hpp) takes and returns: the configuration every method
// shares, the data sets, what a method is (MethodInfo: its properties and trainer), and the
// trained run-time policy with its report.
#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <string>

#include "../control/action_policy.hpp"
#include "../data/random_shift.hpp"
#include "../data/trajectory_dataset.hpp"
#include "../models/act_policy.hpp"
#include "../models/mlp_variant.hpp"
#include "../models/st_vivit_variant.hpp"
#include "../models/transformer_variant.hpp"
#include "metrics.hpp"
#include "progress.hpp"

namespace clam {

// The policy family every method of a run ends with (equal conditions across methods):
//   mlp  an MLP o_t -> a_t (or z_t .. z_{t+chunk-1}); the state experiment's policies;
//   act  an ACT-style chunked policy (models/act_policy.hpp): k learned queries cross-attending
//        to observation tokens (IMPALA feature-map tokens for frames, StateTokens for states),
//        trained on chunk targets a_t .. a_{t+k-1} (or z_t ..); image data needs it.
enum class PolicyKind { mlp, act };

inline const char* policy_kind_name(PolicyKind p) { return p == PolicyKind::act ? "act" : "mlp"; }
inline PolicyKind parse_policy_kind(const std::string& s) {
  if (s == "mlp") return PolicyKind::mlp;
  if (s == "act") return PolicyKind::act;
  throw ConfigError("unknown policy family '" + s + "' (known: mlp, act)");
}

struct MethodConfig {
  std::string method = "clam-mlp";
  MlpSizes sizes;                      // obs_dim / act_dim are taken from the data
  // Transformer variants (clam-transformer): model dim, heads, feed-forward, layers, dropout
  // (paper defaults). Their shared sizes (obs / act / context / latent, action decoder and latent
  // policy) come from `sizes`: transformer.shared is not read.
  TransformerSizes transformer;
  PolicyKind policy = PolicyKind::mlp;  // the policy family of every method (see PolicyKind)
  ActPolicySizes act_policy;            // its sizes and chunk when policy = act
  // DrQ random shift of the frames of every ACT policy fit of the run, whichever the method
  // (image data only). Off (pad 0) by default: neither the paper nor ACT uses it. The LAM's
  // stage-1 windows are not shifted by it (Stage1Trainer::Config::shift).
  RandomShift policy_shift{};
  // ST-ViViT variants (clam-vivit, lapo-vivit; image data): patch, model dim, heads, feed-forward,
  // blocks, dropout (paper defaults). The frame's height, width and channels are taken from the
  // data, the shared sizes from `sizes`: vivit.shared and the frame fields are not read. Images
  // take beta = kImageDecoderLossWeight (0.01) in the reference: set `beta` for them.
  StVivitSizes vivit;
  std::int64_t lam_steps = 5000;       // stage 1 (N_C); also DynaMo pretraining
  std::int64_t idm_steps = 3000;       // VPT's supervised IDM
  std::int64_t policy_steps = 3000;    // stage 2 latent policy, every BC policy, LAPA's two policy phases
  Index batch_size = 128;
  Index decoder_every = 2;             // K
  double beta = 1.0;
  double lam_lr = 3e-4, lam_weight_decay = 1e-3, decoder_lr = 1e-3, decoder_weight_decay = 0.01;
  double policy_lr = 3e-4, policy_weight_decay = 1e-3;
  std::int64_t warmup_steps = 0;
  Index codebook_size = 128;
  double commitment = 1.0;
  // Restart a code whose EMA usage per batch falls below this. The reference's 2 would restart
  // most of a 128-code book every step at batch 128 (mean usage 1 per code), so we use 0.1.
  double dead_code_threshold = 0.1;
  Index dynamo_embedding = 64;
  double dynamo_cov_weight = 0.04;
  std::uint64_t seed = 0;
  LogOptions log{};
};

struct MethodData {
  const TrajectoryDataset<float>* unlabeled = nullptr;
  const TrajectoryDataset<float>* labeled = nullptr;
  const TrajectoryDataset<float>* expert = nullptr;
  const TrajectoryDataset<float>* labeled_holdout = nullptr;  // optional, for decoded-action scores
};

struct MethodReport {
  std::string method;
  std::optional<RegressionScore> holdout_actions;  // decoded (or IDM) actions on held-out labelled data
  std::optional<RegressionScore> expert_actions;   // the same on the expert set, when its actions are known
  double train_seconds = 0;
};

struct TrainedPolicy {
  std::unique_ptr<ActionPolicy<float>> policy;
  std::function<void(const std::string&)> save;        // the run-time policy checkpoint
  std::function<void(const std::string&)> save_model;  // the latent action model (when MethodProperties::saves_lam)
  MethodReport report;
};

// The latent of a method's latent action model (LAM).
enum class LatentKind {
  none,              // the method trains no latent action model
  continuous,        // Continuous (CLAM)
  vector_quantized,  // VectorQuantizer (LAPO, LAPA)
};
// The IDM / FDM family of a latent action model; train/lam_variants.hpp maps each to its types
// and sizes. The action decoder and the latent policy are the MLP variant's in every family.
enum class Backbone { mlp, transformer, st_vivit };

struct MethodProperties {
  LatentKind latent = LatentKind::none;
  Backbone backbone = Backbone::mlp;  // with a LAM
  bool joint = false;                 // the action decoder is trained jointly with the IDM (Algorithm 1)
  bool needs_unlabeled = false, needs_labeled = false, needs_expert = false;
  bool needs_expert_actions = false;  // privileged: trains on the expert set's true actions
  bool saves_lam = false;             // the result includes its LAM (TrainedPolicy::save_model, for clam-annotate)

  bool uses_lam() const { return latent != LatentKind::none; }
  bool quantised() const { return latent == LatentKind::vector_quantized; }
};

// One method: its name, what it does, its properties, and the function that trains it. The
// trainer gets `cfg` with sizes.obs_dim / act_dim taken from the data, and data that satisfies
// the properties' needs_* (train_method checks them first).
struct MethodInfo {
  std::string name, description;
  MethodProperties props;
  TrainedPolicy (*train)(const MethodInfo& info, const MethodConfig& cfg, const MethodData& data) = nullptr;
};

}  // namespace clam
