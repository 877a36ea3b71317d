#pragma once
// What the methods' trainers (latent.hpp, supervised.hpp, pretraining.hpp) share: normalisation
// statistics and normalised copies of the data, the optimizer and trainer configurations built
// from MethodConfig, the transitions of a (state) data set as matrices, predictions over every
// window of a data set gathered batch by batch (predict_windows: image frames are never
// converted as a whole), decoded-action scores, and the direct (o -> a) run-time policy every
// BC-style method ends with.
#include <algorithm>
#include <memory>
#include <numeric>
#include <optional>
#include <span>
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

// Image frames are not normalised here: FrameStore converts them when a batch is gathered
// (u / 255, then its per-channel normalisation), and the run-time policy does the same inside.
inline TrajectoryDataset<F> normalized(const TrajectoryDataset<F>& d, const Normalizer<F>& on, const Normalizer<F>* an) {
  TrajectoryDataset<F> out = d;
  if (!out.is_image()) on.normalize(out.observations());
  if (an && out.has_actions()) an->normalize(out.actions());
  return out;
}
// State vectors: fitted mean and deviation per feature. Image frames: the FrameStore's
// per-channel normalisation (C entries; identity when frames are only scaled to [0, 1]), what
// RuntimePolicy applies to a uint8 frame.
inline Normalizer<F> fit_obs(const TrajectoryDataset<F>& d) {
  if (d.is_image()) {
    const FrameStore& fs = d.frames();
    const Index C = fs.shape().channels;
    if (!fs.channel_normalized()) return Normalizer<F>(C);
    Vec<F> mean(C), stddev(C);
    for (Index c = 0; c < C; ++c) {
      mean(c) = F(fs.channel_mean()[static_cast<std::size_t>(c)]);
      stddev(c) = F(fs.channel_stddev()[static_cast<std::size_t>(c)]);
    }
    return Normalizer<F>(std::move(mean), std::move(stddev));
  }
  Normalizer<F> n;
  n.fit(d.observations());
  return n;
}
// The observation statistics of every method: D_unlabeled's when the run has it (the largest set
// of observations, and no labels in it), otherwise those of `trained_on`. One source for all
// methods keeps the comparison equal (BC-AL and VPT used to fit theirs on D_labeled alone).
inline Normalizer<F> observation_stats(const MethodData& d, const TrajectoryDataset<F>& trained_on) {
  return fit_obs(d.unlabeled ? *d.unlabeled : trained_on);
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
template <class PolicyNet = Net>
typename SupervisedTrainer<PolicyNet>::Config supervised_cfg(const MethodConfig& m, std::int64_t steps, const std::string& name, Stream stream) {
  typename SupervisedTrainer<PolicyNet>::Config c;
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

// Copies the values of every tensor of `src` into the tensor of `dst` named `prefix + name`
// (same shapes), skipping those whose name starts with `skip` (when not empty).
template <class T>
void copy_params_into(ParameterSet<T>& dst, const std::string& prefix, const ParameterSet<T>& src, const std::string& skip = "") {
  for (const auto& ent : src.entries()) {
    if (!skip.empty() && ent.name.rfind(skip, 0) == 0) continue;
    const auto* de = dst.find(prefix + ent.name);
    std::copy(src.values() + ent.offset, src.values() + ent.offset + ent.size(), dst.values() + de->offset);
  }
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

// Samples per evaluation batch: a window of three 64x64x3 frames is 147 kB as floats, so image
// sets are gathered 128 windows at a time (19 MB), state sets 1024 (predict()'s batch, so state
// results are those of one predict() over every column, bitwise).
inline Index eval_batch(const TrajectoryDataset<F>& d) { return d.is_image() ? 128 : 1024; }

// predict(x) for the samples 0 .. n - 1, `batch` at a time: gather(ids, x) fills x with the
// inputs of samples `ids`; the outputs are the columns of the result. Nothing of the whole set
// but the outputs exists at once (image frames are converted batch by batch).
template <class Gather, class Predict>
Mat<F> predict_in_batches(Index n, Index batch, Gather&& gather, Predict&& predict) {
  Mat<F> out, x;
  std::vector<Index> ids;
  for (Index first = 0; first < n; first += batch) {
    const Index b = std::min(batch, n - first);
    ids.resize(static_cast<std::size_t>(b));
    std::iota(ids.begin(), ids.end(), first);
    gather(std::span<const Index>(ids), x);
    const Mat<F> y = predict(static_cast<const Mat<F>&>(x));
    if (first == 0) out.resize(y.rows(), n);
    out.middleCols(first, b) = y;
  }
  return out;
}
// predict(windows) for every window o_{t-H} .. o_{t+1} of d (WindowSampler order), with the
// windows' actions a_t in `actions` when given.
template <class Predict>
Mat<F> predict_windows(const TrajectoryDataset<F>& d, Index context, Predict&& predict, Mat<F>* actions = nullptr) {
  const WindowSampler<F> s(d, context);
  if (actions) actions->resize(d.act_dim(), s.size());
  Mat<F> a;
  return predict_in_batches(s.size(), eval_batch(d), [&](std::span<const Index> ids, Mat<F>& x) {
    s.gather(ids, x, actions ? &a : nullptr);
    if (actions) actions->middleCols(ids.front(), a.cols()) = a;
  }, predict);
}

// Decoded-action score in raw units for windows of a raw data set, gathered batch by batch.
template <class Fn>
std::optional<RegressionScore> score_actions(const TrajectoryDataset<F>* raw, const Normalizer<F>& on, const Normalizer<F>& an, Index context,
                                             Fn&& predict_normalised) {
  if (!raw || !raw->has_actions() || raw->num_transitions() == 0) return std::nullopt;
  const auto d = normalized(*raw, on, nullptr);
  Mat<F> a;
  Mat<F> pred = predict_windows(d, context, predict_normalised, &a);
  an.denormalize(pred);
  return regression_score(pred, a);
}

}  // namespace clam::detail
