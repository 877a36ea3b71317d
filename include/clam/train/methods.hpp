#pragma once
// Every method of the paper's comparison, reachable by name, built from the same MLP components
// (IDM, FDM, action decoder, policy; clam-transformer swaps in Transformer IDM and FDM) so that
// differences come from the method, not the parts:
//   clam-mlp        continuous latent + joint decoder training (the paper's method)
//   clam-transformer  the same with Transformer IDM and FDM over the window's frames
//   clam-mlp-nojt   continuous latent, decoder trained afterwards on the frozen IDM (ablation)
//   vq-jt           vector-quantised latent + joint training (ablation)
//   lapo            vector-quantised latent, decoder trained afterwards (LAPO-style)
//   lapa            VQ LAM pretraining; a policy pretrained on its latents of all action-free data
//                   gets a fresh action head and is fine-tuned on D_labeled (BC, better initialised)
//   vpt             supervised IDM on D_labeled labels D_expert with actions; BC on them
//   dynamo          encoder pretrained on D_unlabeled by next-embedding prediction; BC head on
//                   frozen embeddings of D_labeled
//   bc              BC on D_labeled only (BC-AL)
//   bc-expert       privileged BC on D_expert WITH its true actions (a reference, not a competitor)
// Observations are z-scored with statistics of the data each method trains on; actions are
// z-scored with D_labeled statistics (D_expert for bc-expert) unless bounded (tanh) actions.
#include <chrono>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "../control/runtime_policy.hpp"
#include "../data/normalizer.hpp"
#include "../data/trajectory_dataset.hpp"
#include "../models/mlp_variant.hpp"
#include "../models/transformer_variant.hpp"
#include "../nn/sequential.hpp"
#include "../quant/continuous.hpp"
#include "../quant/vector_quantizer.hpp"
#include "dynamo.hpp"
#include "metrics.hpp"
#include "stage1_trainer.hpp"
#include "stage2.hpp"
#include "supervised.hpp"

namespace clam {

struct MethodInfo {
  std::string name, description;
  bool latent;  // its result includes a latent action model (TrainedPolicy::save_model)
};
inline const std::vector<MethodInfo>& method_list() {
  static const std::vector<MethodInfo> m = {
      {"bc", "BC on the labelled (non-expert) set only (BC-AL)", false},
      {"vpt", "supervised IDM on D_labeled labels the expert set; BC", false},
      {"lapo", "VQ latent actions, decoder trained afterwards (no joint training)", true},
      {"lapa", "VQ LAM pretraining, latent policy pretraining, action head fine-tuned on D_labeled", false},
      {"dynamo", "encoder pretrained by next-embedding prediction; BC on frozen embeddings of D_labeled", false},
      {"clam-mlp", "continuous latent actions + joint action-decoder training (CLAM)", true},
      {"clam-transformer", "CLAM with Transformer IDM and FDM (frames as tokens); MLP decoder and policy", false},
      {"clam-mlp-nojt", "continuous latent actions, decoder trained afterwards", true},
      {"vq-jt", "VQ latent actions + joint action-decoder training", true},
      {"bc-expert", "privileged BC on the expert set with its true actions", false},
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

struct MethodConfig {
  std::string method = "clam-mlp";
  MlpSizes sizes;                      // obs_dim / act_dim are taken from the data
  // clam-transformer: model dim, heads, feed-forward, layers, dropout (paper defaults). Its
  // obs / act / context / latent sizes, action decoder and latent policy come from `sizes`.
  TransformerSizes transformer;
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
  std::function<void(const std::string&)> save_model;  // the latent action model (latent methods only)
  MethodReport report;
};


namespace detail {
using F = float;
using Net = MlpNet<F>;

inline TrajectoryDataset<F> normalized(const TrajectoryDataset<F>& d, const Normalizer<F>& on, const Normalizer<F>* an) {
  TrajectoryDataset<F> out = d;
  on.normalize(out.observations());
  if (an && out.has_actions()) an->normalize(out.actions());
  return out;
}
inline Normalizer<F> fit_obs(const TrajectoryDataset<F>& d) {
  Normalizer<F> n;
  n.fit(d.observations());
  return n;
}
inline Normalizer<F> fit_actions(const TrajectoryDataset<F>& d, bool bounded) {
  if (bounded) return Normalizer<F>(d.act_dim());  // identity: tanh outputs are already in range
  Normalizer<F> n;
  n.fit(d.actions());
  return n;
}
inline void require_data(const MethodData& d, bool need_unlabeled, bool need_labeled, bool need_expert, bool need_expert_actions,
                         const std::string& m) {
  if (need_unlabeled && !d.unlabeled) throw ConfigError(m + ": needs the unlabelled data set");
  if (need_labeled && (!d.labeled || !d.labeled->has_actions())) throw ConfigError(m + ": needs the labelled data set with actions");
  if (need_expert && !d.expert) throw ConfigError(m + ": needs the expert data set");
  if (need_expert_actions && !d.expert->has_actions())
    throw ConfigError(m + ": needs the expert data set WITH actions (bc-expert is the privileged reference)");
}
inline typename AdamW<F>::Config adamw(double lr, double wd) {
  typename AdamW<F>::Config c;
  c.lr = lr;
  c.weight_decay = wd;
  return c;
}
// "runs/x/loss.csv" + "lapa/finetune" -> "runs/x/loss-lapa-finetune.csv" ("" stays "").
inline std::string derived_csv(const std::string& base, std::string name) {
  if (base.empty()) return "";
  std::replace(name.begin(), name.end(), '/', '-');
  const std::string stem = base.size() > 4 && base.compare(base.size() - 4, 4, ".csv") == 0 ? base.substr(0, base.size() - 4) : base;
  return stem + "-" + name + ".csv";
}
inline SupervisedTrainer<Net>::Config supervised_cfg(const MethodConfig& m, std::int64_t steps, const std::string& name,
                                                     std::uint64_t salt) {
  SupervisedTrainer<Net>::Config c;
  c.steps = steps;
  c.batch_size = m.batch_size;
  c.optim = adamw(m.policy_lr, m.policy_weight_decay);
  c.seed = m.seed * 1000 + salt;
  c.name = name;
  c.log = m.log;
  c.log.csv = derived_csv(m.log.csv, name);
  return c;
}
// Observations o_t and window matrices of every transition of a (normalised) data set.
inline void transitions(const TrajectoryDataset<F>& d, Index context, Mat<F>& windows, Mat<F>* obs_t, Mat<F>* actions) {
  WindowSampler<F> s(d, context);
  std::vector<Index> ids(static_cast<std::size_t>(s.size()));
  std::iota(ids.begin(), ids.end(), Index(0));
  s.gather(ids, windows, actions);
  if (obs_t) *obs_t = windows.middleRows(context * d.obs_dim(), d.obs_dim());
}

template <class Policy>
TrainedPolicy wrap(std::unique_ptr<Policy> p, MethodReport r) {
  TrainedPolicy t;
  Policy* raw = p.get();
  t.save = [raw](const std::string& path) { raw->save(path); };
  t.policy = std::move(p);
  t.report = std::move(r);
  return t;
}

// Fit o_t -> a_t (normalised) on `obs`, `acts` and wrap it as a direct run-time policy.
inline TrainedPolicy bc_policy(const MethodConfig& m, const MlpSizes& s, const Mat<F>& obs, const Mat<F>& acts, const Normalizer<F>& on,
                               const Normalizer<F>& an, const std::string& name, MethodReport r) {
  MlpSizes s1 = s;
  s1.chunk = 1;  // a direct action policy predicts a_t only (chunks are a latent-policy option)
  Network<Net> pol(mlp_policy_config<F>(s1, s.act_dim), m.seed * 1000 + 7);
  SupervisedTrainer<Net> tr(pol, supervised_cfg(m, m.policy_steps, name + "/bc", 7));
  tr.fit(obs, acts);
  typename RuntimePolicy<Net>::Spec spec{s.obs_dim, s.act_dim, s.act_dim, 1, false, !s.tanh_actions};
  return wrap(std::make_unique<RuntimePolicy<Net>>(spec, on, an, std::move(pol)), std::move(r));
}

// Decoded-action score in raw units for windows of a raw data set.
template <class Fn>
std::optional<RegressionScore> score_actions(const TrajectoryDataset<F>* raw, const Normalizer<F>& on, const Normalizer<F>& an, Index context,
                                             Fn&& predict_normalised) {
  if (!raw || !raw->has_actions() || raw->num_transitions() == 0) return std::nullopt;
  const auto d = normalized(*raw, on, nullptr);
  Mat<F> w, a;
  transitions(d, context, w, nullptr, &a);
  Mat<F> pred = predict_normalised(w);
  an.denormalize(pred);
  return regression_score(pred, a);
}
}  // namespace detail

// Annotates raw trajectories with a trained latent action model (what clam-annotate runs).
class LatentAnnotator {
 public:
  virtual ~LatentAnnotator() = default;
  virtual Index obs_dim() const = 0;
  virtual Index latent_dim() const = 0;
  virtual Index act_dim() const = 0;
  // For every transition of `raw` (window order): latents (latent, n) and decoded actions (act, n).
  virtual void annotate(const TrajectoryDataset<float>& raw, Mat<float>& latents, Mat<float>& actions) const = 0;
};

namespace detail {
inline void save_sizes(Checkpoint& ck, const MlpSizes& s) {
  ck.set_meta("sizes.obs_dim", std::to_string(s.obs_dim));
  ck.set_meta("sizes.act_dim", std::to_string(s.act_dim));
  ck.set_meta("sizes.context", std::to_string(s.context));
  ck.set_meta("sizes.latent_dim", std::to_string(s.latent_dim));
  ck.set_meta("sizes.idm_hidden", join_ints(s.idm_hidden));
  ck.set_meta("sizes.fdm_hidden", join_ints(s.fdm_hidden));
  ck.set_meta("sizes.decoder_embedding", std::to_string(s.decoder_embedding));
  ck.set_meta("sizes.decoder_hidden", join_ints(s.decoder_hidden));
  ck.set_meta("sizes.negative_slope", std::to_string(s.negative_slope));
  ck.set_meta("sizes.tanh_actions", s.tanh_actions ? "1" : "0");
}
inline MlpSizes load_sizes(const Checkpoint& ck) {
  MlpSizes s;
  const std::string w = ck.source() + ": metadata ";
  s.obs_dim = meta_index(ck, "sizes.obs_dim");
  s.act_dim = meta_index(ck, "sizes.act_dim");
  s.context = meta_size(ck, "sizes.context", 0, kMaxFileDim);
  s.latent_dim = meta_index(ck, "sizes.latent_dim");
  s.idm_hidden = split_ints(ck.meta("sizes.idm_hidden"), w + "sizes.idm_hidden");
  s.fdm_hidden = split_ints(ck.meta("sizes.fdm_hidden"), w + "sizes.fdm_hidden");
  s.decoder_embedding = meta_index(ck, "sizes.decoder_embedding");
  s.decoder_hidden = split_ints(ck.meta("sizes.decoder_hidden"), w + "sizes.decoder_hidden");
  s.negative_slope = meta_double(ck, "sizes.negative_slope");
  s.tanh_actions = ck.meta("sizes.tanh_actions") == "1";
  return s;
}

template <template <class> class Q>
class MlpLatentAnnotator final : public LatentAnnotator {
 public:
  using Lam = MlpLatentActionModel<float, Q>;
  MlpLatentAnnotator(std::shared_ptr<Lam> lam, Normalizer<float> on, Normalizer<float> an, bool denorm)
      : lam_(std::move(lam)), on_(std::move(on)), an_(std::move(an)), denorm_(denorm) {}
  Index obs_dim() const override { return lam_->obs_dim(); }
  Index latent_dim() const override { return lam_->latent_dim(); }
  Index act_dim() const override { return lam_->act_dim(); }
  void annotate(const TrajectoryDataset<float>& raw, Mat<float>& latents, Mat<float>& actions) const override {
    if (raw.obs_dim() != obs_dim())
      throw DataError("annotate: data has " + std::to_string(raw.obs_dim()) + " observation features, the model " + std::to_string(obs_dim()));
    const auto d = normalized(raw.without_actions(), on_, nullptr);
    const auto ann = clam::annotate(*lam_, d);
    latents = ann.latents;
    typename Lam::Cache c;
    actions.resize(act_dim(), latents.cols());
    Mat<float> zb, a;
    for (Index s = 0; s < latents.cols(); s += 1024) {
      const Index n = std::min<Index>(1024, latents.cols() - s);
      zb = latents.middleCols(s, n);
      lam_->decode(zb, a, c, Context::eval());
      actions.middleCols(s, n) = a;
    }
    if (denorm_) an_.denormalize(actions);
  }
  void save(const std::string& path, const std::string& method, const MlpSizes& s, const typename Q<float>::Config& qc) const {
    Checkpoint ck;
    ck.set_meta("kind", "clam-latent-action-model");
    ck.set_meta("method", method);
    save_sizes(ck, s);
    if constexpr (std::is_same_v<Q<float>, Continuous<float>>) {
      ck.set_meta("quantizer", "continuous");
    } else {
      ck.set_meta("quantizer", "vq");
      ck.set_meta("vq.codebook_size", std::to_string(qc.codebook_size));
      ck.set_meta("vq.commitment", std::to_string(qc.commitment));
    }
    ck.set_meta("denormalize_actions", denorm_ ? "1" : "0");
    lam_->save(ck, "lam.");
    on_.save(ck, "obs_norm.");
    an_.save(ck, "act_norm.");
    ck.write(path);
  }

 private:
  std::shared_ptr<Lam> lam_;
  Normalizer<float> on_, an_;
  bool denorm_;
};
}  // namespace detail

// Loads a model written by TrainedPolicy::save_model (clam-train's lam.ckpt).
inline std::unique_ptr<LatentAnnotator> load_latent_annotator(const std::string& path) {
  using namespace detail;
  const Checkpoint ck = Checkpoint::read(path);
  if (!ck.has_meta("kind") || ck.meta("kind") != "clam-latent-action-model")
    throw CheckpointError(path + ": not a clam latent action model checkpoint (write one with clam-train)");
  try {
    const MlpSizes s = load_sizes(ck);
    Normalizer<float> on, an;
    on.load(ck, "obs_norm.", s.obs_dim);
    an.load(ck, "act_norm.", s.act_dim);
    const bool denorm = meta_bool(ck, "denormalize_actions");
    // The stored tensors are checked against the sizes before the model is built (io/checkpoint.hpp).
    auto build = [&]<template <class> class Q>(const typename MlpLatentActionModel<float, Q>::Config& c) -> std::unique_ptr<LatentAnnotator> {
      check_network<Net>(ck, "lam.idm.", c.idm);
      check_network<Net>(ck, "lam.fdm.", c.fdm);
      check_network<Q<float>>(ck, "lam.quantizer.", c.quant);
      check_network<Net>(ck, "lam.decoder.", c.decoder);
      auto lam = std::make_shared<MlpLatentActionModel<float, Q>>(c);
      lam->load(ck, "lam.");
      return std::make_unique<MlpLatentAnnotator<Q>>(lam, on, an, denorm);
    };
    const std::string q = ck.meta("quantizer");
    if (q == "continuous") return build.template operator()<Continuous>(mlp_clam_config<float>(s));
    if (q == "vq") {
      typename VectorQuantizer<float>::Config qc;
      qc.latent_dim = s.latent_dim;
      qc.codebook_size = meta_index(ck, "vq.codebook_size");
      qc.commitment = meta_double(ck, "vq.commitment");
      return build.template operator()<VectorQuantizer>(mlp_lam_config<float, VectorQuantizer>(s, qc));
    }
    throw CheckpointError(path + ": unknown quantizer '" + q + "'");
  } catch (const CheckpointError&) {
    throw;
  } catch (const Error& e) {
    throw CheckpointError(path + ": inconsistent latent action model (" + e.what() + ")");
  }
}

// Trains `cfg.method` on the data and returns its run-time policy and a report.
inline TrainedPolicy train_method(const MethodConfig& cfg, const MethodData& data) {
  using namespace detail;
  const MethodInfo& info = method_info(cfg.method);
  const auto t0 = std::chrono::steady_clock::now();
  const std::string& m = info.name;
  MlpSizes s = cfg.sizes;
  const TrajectoryDataset<F>* any = data.labeled ? data.labeled : data.expert;
  if (!any) throw ConfigError(m + ": no data");
  s.obs_dim = any->obs_dim();
  s.act_dim = data.labeled && data.labeled->has_actions() ? data.labeled->act_dim() : any->act_dim();
  MethodReport report;
  report.method = m;
  auto finish = [&](TrainedPolicy t) {
    t.report.train_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    return t;
  };

  if (m == "bc" || m == "bc-expert") {
    const bool expert = m == "bc-expert";
    require_data(data, false, !expert, expert, expert, m);
    const auto& src = expert ? *data.expert : *data.labeled;
    const auto on = fit_obs(src);
    const auto an = fit_actions(src, s.tanh_actions);
    const auto d = normalized(src, on, &an);
    Mat<F> w, o, a;
    transitions(d, 0, w, &o, &a);
    return finish(bc_policy(cfg, s, o, a, on, an, m, report));
  }

  if (m == "dynamo") {
    require_data(data, true, true, false, false, m);
    const auto on = fit_obs(*data.unlabeled);
    const auto an = fit_actions(*data.labeled, s.tanh_actions);
    const auto unl = normalized(*data.unlabeled, on, nullptr);
    const auto lab = normalized(*data.labeled, on, &an);
    const Index E = cfg.dynamo_embedding, L = s.latent_dim;
    Network<Net> enc(mlp_config<F>(s.obs_dim, s.idm_hidden, E, s.negative_slope), cfg.seed * 1000 + 21);
    Network<Net> idm(mlp_config<F>(2 * E, s.idm_hidden, L, s.negative_slope), cfg.seed * 1000 + 22);
    Network<Net> fdm(mlp_config<F>(E + L, s.fdm_hidden, E, s.negative_slope), cfg.seed * 1000 + 23);
    typename DynamoPretrainer<Net, Net, Net>::Config dc;
    dc.steps = cfg.lam_steps;
    dc.batch_size = cfg.batch_size;
    dc.cov_weight = cfg.dynamo_cov_weight;
    dc.optim = adamw(cfg.lam_lr, cfg.lam_weight_decay);
    dc.seed = cfg.seed;
    dc.log = cfg.log;
    DynamoPretrainer<Net, Net, Net>(enc, idm, fdm, unl, dc).run();
    // BC head on frozen embeddings of the labelled set.
    Mat<F> w, o, a;
    transitions(lab, 0, w, &o, &a);
    const Mat<F> e = predict(enc, o);
    Network<Net> head(mlp_config<F>(E, s.policy_hidden, s.act_dim, s.negative_slope,
                                    s.tanh_actions ? OutputActivation::tanh : OutputActivation::none),
                      cfg.seed * 1000 + 24);
    SupervisedTrainer<Net>(head, supervised_cfg(cfg, cfg.policy_steps, m + "/bc-head", 24)).fit(e, a);
    using Seq = Sequential<Net, Net>;
    Network<Seq> full(typename Seq::Config(enc.net().config(), head.net().config()));
    // Copy encoder into "0.*" and head into "1.*" (same layouts, names prefixed).
    for (const auto& ent : full.params().entries()) {
      const bool first = ent.name.rfind("0.", 0) == 0;
      const auto& src = first ? enc.params() : head.params();
      const auto* se = src.find(ent.name.substr(2));
      std::copy(src.values() + se->offset, src.values() + se->offset + se->size(), full.params().values() + ent.offset);
    }
    typename RuntimePolicy<Seq>::Spec spec{s.obs_dim, s.act_dim, s.act_dim, 1, false, !s.tanh_actions};
    return finish(wrap(std::make_unique<RuntimePolicy<Seq>>(spec, on, an, std::move(full)), report));
  }

  if (m == "vpt") {
    require_data(data, false, true, true, false, m);
    // Statistics of what the IDM sees: labelled + expert observations.
    const auto on = fit_obs(*data.labeled);
    const auto an = fit_actions(*data.labeled, s.tanh_actions);
    const auto lab = normalized(*data.labeled, on, &an);
    const auto exp = normalized(data.expert->without_actions(), on, nullptr);
    Mat<F> w, a;
    transitions(lab, s.context, w, nullptr, &a);
    Network<Net> idm(mlp_config<F>((s.context + 2) * s.obs_dim, s.idm_hidden, s.act_dim, s.negative_slope,
                                   s.tanh_actions ? OutputActivation::tanh : OutputActivation::none),
                     cfg.seed * 1000 + 31);
    SupervisedTrainer<Net>(idm, supervised_cfg(cfg, cfg.idm_steps, m + "/idm", 31)).fit(w, a);
    auto idm_predict = [&](const Mat<F>& win) { return predict(idm, win); };
    report.holdout_actions = score_actions(data.labeled_holdout, on, an, s.context, idm_predict);
    report.expert_actions = score_actions(data.expert, on, an, s.context, idm_predict);
    Mat<F> ew, eo;
    transitions(exp, s.context, ew, &eo, nullptr);
    const Mat<F> pseudo = predict(idm, ew);
    return finish(bc_policy(cfg, s, eo, pseudo, on, an, m, report));
  }

  // ---- latent action model methods (and LAPA, which starts from one) ----
  require_data(data, true, true, true, false, m);
  const auto on = fit_obs(*data.unlabeled);
  const auto an = fit_actions(*data.labeled, s.tanh_actions);
  const auto unl = normalized(data.unlabeled->without_actions(), on, nullptr);
  const auto lab = normalized(*data.labeled, on, &an);
  const auto exp = normalized(data.expert->without_actions(), on, nullptr);
  const bool vq = m == "lapo" || m == "vq-jt" || m == "lapa";
  const bool joint = m == "clam-mlp" || m == "vq-jt" || m == "clam-transformer";

  auto stage1_cfg = [&]<class Trainer>(Trainer*) {
    typename Trainer::Config c;
    c.steps = cfg.lam_steps;
    c.batch_size = c.decoder_batch_size = cfg.batch_size;
    c.decoder_every = cfg.decoder_every;
    c.beta = cfg.beta;
    c.joint = joint;
    c.lam_optim = adamw(cfg.lam_lr, cfg.lam_weight_decay);
    c.decoder_optim = adamw(cfg.decoder_lr, cfg.decoder_weight_decay);
    c.warmup_steps = cfg.warmup_steps;
    c.seed = cfg.seed;
    c.log = cfg.log;
    return c;
  };
  auto run_latent = [&]<template <class> class Q, class Lam>(const typename Q<F>::Config& qc,
                                                             const typename Lam::Config& lam_cfg) -> TrainedPolicy {
    auto lam_ptr = std::make_shared<Lam>(lam_cfg, cfg.seed);
    Lam& lam = *lam_ptr;
    using Trainer = Stage1Trainer<Lam>;
    Trainer tr(lam, unl, lab, stage1_cfg((Trainer*)nullptr));
    tr.run();
    if (!joint && m != "lapa") tr.train_decoder_frozen();
    auto decode_predict = [&](const Mat<F>& win) {
      typename Lam::Cache c;
      Mat<F> out(s.act_dim, win.cols()), a;
      for (Index st = 0; st < win.cols(); st += 1024) {
        const Index n = std::min<Index>(1024, win.cols() - st);
        const Mat<F> wb = win.middleCols(st, n);
        lam.encode(wb, c, Context::eval());
        lam.decode(c.z, a, c, Context::eval());
        out.middleCols(st, n) = a;
      }
      return out;
    };
    if (m == "lapa") {
      // LAPA as the paper runs it (and as Ye et al. 2024 define it): latent pretraining of a policy
      // o_t -> z_t on the LAM's latents of all action-free data, then its last layer is replaced by
      // an action head and the whole policy is fine-tuned on D_labeled. It never labels the expert
      // set with actions: "similar to BC with a better initialisation" (paper, Finding 3).
      MlpSizes s1 = s;
      s1.chunk = 1;
      const auto au = annotate(lam, unl), ae = annotate(lam, exp);
      Mat<F> obs(s.obs_dim, au.observations.cols() + ae.observations.cols());
      Mat<F> lat(lam.latent_dim(), obs.cols());
      obs << au.observations, ae.observations;
      lat << au.latents, ae.latents;
      Network<Net> latent_pol(mlp_policy_config<F>(s1, lam.latent_dim()), cfg.seed * 1000 + 41);
      SupervisedTrainer<Net>(latent_pol, supervised_cfg(cfg, cfg.policy_steps, m + "/latent-pretrain", 41)).fit(obs, lat);
      Network<Net> pol(mlp_policy_config<F>(s1, s.act_dim), cfg.seed * 1000 + 42);
      const std::string last = std::to_string(2 * (latent_pol.net().depth() - 1)) + ".";
      for (const auto& ent : pol.params().entries()) {
        if (ent.name.rfind(last, 0) == 0) continue;  // the new action head keeps its fresh initialisation
        const auto* se = latent_pol.params().find(ent.name);
        std::copy(latent_pol.params().values() + se->offset, latent_pol.params().values() + se->offset + se->size(),
                  pol.params().values() + ent.offset);
      }
      Mat<F> w, o, a;
      transitions(lab, 0, w, &o, &a);
      SupervisedTrainer<Net>(pol, supervised_cfg(cfg, cfg.policy_steps, m + "/finetune", 42)).fit(o, a);
      typename RuntimePolicy<Net>::Spec spec{s.obs_dim, s.act_dim, s.act_dim, 1, false, !s.tanh_actions};
      return wrap(std::make_unique<RuntimePolicy<Net>>(spec, on, an, std::move(pol)), report);
    }
    report.holdout_actions = score_actions(data.labeled_holdout, on, an, s.context, decode_predict);
    report.expert_actions = score_actions(data.expert, on, an, s.context, decode_predict);
    // Stage 2: annotate the expert set, train the latent policy.
    const auto ann = annotate(lam, exp);
    Network<Net> pol(mlp_policy_config<F>(s, lam.latent_dim()), cfg.seed * 1000 + 51);
    SupervisedTrainer<Net>(pol, supervised_cfg(cfg, cfg.policy_steps, m + "/latent-policy", 51))
        .fit(ann.observations, chunk_targets(ann.latents, ann.windows, s.chunk));
    typename RuntimePolicy<Net, Net>::Spec spec{s.obs_dim, s.act_dim, lam.latent_dim(), s.chunk, false, !s.tanh_actions};
    auto t = wrap(std::make_unique<RuntimePolicy<Net, Net>>(spec, on, an, std::move(pol), Network<Net>(lam.decoder())), report);
    if constexpr (std::is_same_v<Lam, MlpLatentActionModel<F, Q>>) {  // clam-annotate reads MLP models
      auto annot = std::make_shared<MlpLatentAnnotator<Q>>(lam_ptr, on, an, !s.tanh_actions);
      t.save_model = [annot, m, s, qc](const std::string& path) { annot->save(path, m, s, qc); };
    }
    return t;
  };
  if (vq) {
    typename VectorQuantizer<F>::Config qc;
    qc.latent_dim = s.latent_dim;
    qc.codebook_size = cfg.codebook_size;
    qc.commitment = cfg.commitment;
    qc.dead_code_threshold = cfg.dead_code_threshold;
    qc.seed = cfg.seed;
    return finish(run_latent.template operator()<VectorQuantizer, MlpLatentActionModel<F, VectorQuantizer>>(
        qc, mlp_lam_config<F, VectorQuantizer>(s, qc)));
  }
  const typename Continuous<F>::Config qc{s.latent_dim};
  if (m == "clam-transformer") {
    TransformerSizes ts = cfg.transformer;
    ts.take_shared(s);
    return finish(run_latent.template operator()<Continuous, TransformerLatentActionModel<F, Continuous>>(qc, transformer_clam_config<F>(ts)));
  }
  return finish(run_latent.template operator()<Continuous, MlpLatentActionModel<F, Continuous>>(qc, mlp_lam_config<F, Continuous>(s, qc)));
}

}  // namespace clam
