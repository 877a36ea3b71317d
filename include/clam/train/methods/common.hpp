#pragma once
// What the methods' trainers (latent.hpp, supervised.hpp, pretraining.hpp) share: normalisation
// statistics and normalised copies of the data, the optimizer and trainer configurations built
// from MethodConfig, the transitions of a data set as matrices, decoded-action scores, and the
// direct (o -> a) run-time policy every BC-style method ends with.
#include <algorithm>
#include <memory>
#include <numeric>
#include <optional>
#include <string>
#include <vector>

#include "../../control/runtime_policy.hpp"
#include "../../data/normalizer.hpp"
#include "../../data/trajectory_dataset.hpp"
#include "../../data/window_sampler.hpp"
#include "../../models/mlp_variant.hpp"
#include "../method_config.hpp"
#include "../metrics.hpp"
#include "../streams.hpp"
#include "../supervised.hpp"

namespace clam::detail {

using F = float;
using Net = MlpNet<F>;

// State vectors are z-scored with `on`; image frames stay the store's uint8 bytes, scaled to
// [0, 1] when a batch is gathered (FrameStore), so their `on` is the identity (fit_obs).
inline TrajectoryDataset<F> normalized(const TrajectoryDataset<F>& d, const Normalizer<F>& on, const Normalizer<F>* an) {
  TrajectoryDataset<F> out = d;
  if (!out.is_image()) on.normalize(out.observations());
  if (an && out.has_actions()) an->normalize(out.actions());
  return out;
}
inline Normalizer<F> fit_obs(const TrajectoryDataset<F>& d) {
  if (d.is_image()) return Normalizer<F>(d.obs_dim());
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
// A policy-sized supervised fit (policy learning rate and weight decay) named `name` in the log,
// seeded from `stream`.
inline SupervisedTrainer<Net>::Config supervised_cfg(const MethodConfig& m, std::int64_t steps, const std::string& name, Stream stream) {
  SupervisedTrainer<Net>::Config c;
  c.steps = steps;
  c.batch_size = m.batch_size;
  c.optim = adamw(m.policy_lr, m.policy_weight_decay);
  c.seed = derive_seed(m.seed, stream);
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

// The run-time spec of a direct policy o_t -> a_t (one step per call, no decoder).
template <class Policy>
typename Policy::Spec direct_spec(const MlpSizes& s) {
  return {.obs_dim = s.obs_dim, .act_dim = s.act_dim, .latent_dim = s.act_dim, .chunk = 1, .open_loop_chunk = false,
          .normalize_actions = !s.tanh_actions};
}

// Fit o_t -> a_t (normalised) on `obs`, `acts` and wrap it as a direct run-time policy.
inline TrainedPolicy bc_policy(const MethodConfig& m, const Mat<F>& obs, const Mat<F>& acts, const Normalizer<F>& on, const Normalizer<F>& an,
                               const std::string& name, MethodReport r) {
  const MlpSizes& s = m.sizes;
  MlpSizes s1 = s;
  s1.chunk = 1;  // a direct action policy predicts a_t only (chunks are a latent-policy option)
  Network<Net> pol(mlp_policy_config<F>(s1, s.act_dim), derive_seed(m.seed, Stream::bc_policy));
  SupervisedTrainer<Net> tr(pol, supervised_cfg(m, m.policy_steps, name + "/bc", Stream::bc_policy));
  tr.fit(obs, acts);
  return wrap(std::make_unique<RuntimePolicy<Net>>(direct_spec<RuntimePolicy<Net>>(s), on, an, std::move(pol)), std::move(r));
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

}  // namespace clam::detail
