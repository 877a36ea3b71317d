#pragma once
// The ACT-style policy family of the methods (MethodConfig::policy = act): every method that
// ends with a policy builds it here, so that all of them get the same network for the same data:
// ImageActPolicy for frames, StateActPolicy for state vectors (models/act_policy.hpp), trained by
// SupervisedTrainer on chunk targets y_t .. y_{t+k-1} of each window's episode (k =
// MethodConfig::act_policy.chunk; steps past the episode's end repeat the last target and are
// masked out of the loss, train/policy_batches.hpp). Observations are gathered per batch
// (frames converted from uint8), never the corpus as floats. The run-time policy executes the
// chunk's first step by default (re-planning every call, as the MLP policies do); open loop and
// temporal ensembling are chosen on the RuntimePolicy (stored in its checkpoint).
// MethodConfig::policy_shift, when set, shifts the frames of every fit (ChunkBatches::set_random_shift,
// seeded from the fit's stream).
#include <string>
#include <type_traits>
#include <vector>

#include "../../io/act_policy_config_io.hpp"
#include "../../models/act_policy.hpp"
#include "../policy_batches.hpp"
#include "common.hpp"

namespace clam::detail {

// f.template operator()<P>() with the ACT policy type that reads d's observations.
template <class Fn>
decltype(auto) visit_act_policy(const TrajectoryDataset<F>& d, Fn&& f) {
  if (d.is_image()) return f.template operator()<ImageActPolicy<F>>();
  return f.template operator()<StateActPolicy<F>>();
}

// An ACT policy for d's observations with `out` values per step.
template <class P>
typename P::Config act_policy_config(const MethodConfig& m, const TrajectoryDataset<F>& d, Index out) {
  if constexpr (std::is_same_v<P, ImageActPolicy<F>>)
    return image_act_policy_config<F>(d.frame_shape(), m.act_policy, out, m.act_policy.chunk);
  else
    return state_act_policy_config<F>(d.obs_dim(), m.act_policy, out, m.act_policy.chunk);
}

// The windows of every transition of d (o_t, t = 0 .. length - 2 of each episode) and their actions a_t.
inline std::vector<WindowRef> all_windows(const TrajectoryDataset<F>& d) { return WindowSampler<F>(d, 0).windows(); }
inline Mat<F> window_actions(const TrajectoryDataset<F>& d, const std::vector<WindowRef>& w) {
  Mat<F> a(d.act_dim(), static_cast<Index>(w.size()));
  for (std::size_t j = 0; j < w.size(); ++j) a.col(static_cast<Index>(j)) = d.actions().col(d.episode_start(w[j].episode) + w[j].t);
  return a;
}

// A policy network of configuration `c` (seeded from `stream`), fitted to `src` (its frames
// randomly shifted as MethodConfig::policy_shift says); with `init` its parameters start from
// those of `init` (same names and shapes) except the ones under `skip`.
template <class P>
Network<P> fit_act_policy(const MethodConfig& m, ChunkBatches<F>& src, const typename P::Config& c, std::int64_t steps,
                          const std::string& name, Stream stream, const Network<P>* init = nullptr, const std::string& skip = "") {
  Network<P> pol(c, derive_seed(m.seed, stream));
  if (init) copy_params_into(pol.params(), "", init->params(), skip);
  src.set_random_shift(m.policy_shift, derive_seed(m.seed, stream));
  SupervisedTrainer<P> tr(pol, supervised_cfg<P>(m, steps, name, stream));
  tr.fit(src);
  return pol;
}

// The run-time spec of an ACT policy for d's observations: `per_step` outputs per chunk step
// (latent_dim with a decoder, act_dim without).
template <class Policy>
typename Policy::Spec act_spec(const MethodConfig& m, const TrajectoryDataset<F>& d, Index per_step) {
  typename Policy::Spec s;
  s.obs_dim = d.obs_dim();
  s.act_dim = m.sizes.act_dim;
  s.latent_dim = per_step;
  s.chunk = m.act_policy.chunk;
  s.normalize_actions = !m.sizes.tanh_actions;
  s.frame = d.frame_shape();
  return s;
}

// BC with an ACT policy: chunks of the (normalised) actions `per_step` of the windows of each
// (normalised) data set, wrapped as a direct run-time policy.
struct ActTargets {
  const TrajectoryDataset<F>* data;
  std::vector<WindowRef> windows;
  Mat<F> per_step;
};
inline TrainedPolicy act_bc_policy(const MethodConfig& m, const std::vector<ActTargets>& sets, const Normalizer<F>& on,
                                   const Normalizer<F>& an, const std::string& name, MethodReport r) {
  ChunkBatches<F> src(m.sizes.act_dim, m.act_policy.chunk);
  for (const auto& s : sets) src.add(*s.data, s.windows, s.per_step);
  const TrajectoryDataset<F>& d = *sets.front().data;
  return visit_act_policy(d, [&]<class P>() {
    Network<P> pol = fit_act_policy<P>(m, src, act_policy_config<P>(m, d, m.sizes.act_dim), m.policy_steps, name + "/bc", Stream::bc_policy);
    using RP = RuntimePolicy<P>;
    return wrap(std::make_unique<RP>(act_spec<RP>(m, d, m.sizes.act_dim), on, an, std::move(pol)), std::move(r));
  });
}

}  // namespace clam::detail
