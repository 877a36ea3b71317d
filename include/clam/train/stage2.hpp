#pragma once
// Stage 2 (Algorithm 1, bottom): annotate D_unlabeled_expert with the IDM's latent actions, then
// train the latent policy pi(z_t | o_t) by imitation (MSE). The FDM is not used.
#include <string>

#include "../data/window_sampler.hpp"
#include "../models/observation_kind.hpp"
#include "supervised.hpp"

namespace clam {

template <class T>
struct Annotation {
  Mat<T> observations;  // o_t of every transition, (obs_dim, n), in window order (empty unless asked for)
  Mat<T> latents;       // z_t = q(IDM(o_{t-H..t+1})), (latent_dim, n)
  std::vector<WindowRef> windows;
};

// Runs the IDM (evaluation mode) over every window of `data` (already normalised). Without
// `with_observations` the o_t are not copied out (an image policy gathers its frames from `data`
// per batch instead: the corpus as floats would not fit).
template <class Lam>
Annotation<typename Lam::Scalar> annotate(const Lam& lam, const TrajectoryDataset<typename Lam::Scalar>& data, Index batch = 512,
                                          bool with_observations = true) {
  using T = typename Lam::Scalar;
  require_observations_fit(lam, data, "annotate: the data set");
  WindowSampler<T> sampler(data, lam.context());
  Annotation<T> out;
  out.windows = sampler.windows();
  const Index n = sampler.size();
  if (with_observations) out.observations.resize(lam.obs_dim(), n);
  out.latents.resize(lam.latent_dim(), n);
  typename Lam::Cache cache;
  Mat<T> w;
  std::vector<Index> ids;
  for (Index s = 0; s < n; s += batch) {
    const Index b = std::min(batch, n - s);
    ids.resize(static_cast<std::size_t>(b));
    for (Index j = 0; j < b; ++j) ids[static_cast<std::size_t>(j)] = s + j;
    sampler.gather(ids, w);
    lam.encode(w, cache, Context::eval());
    out.latents.middleCols(s, b) = cache.z;
    if (with_observations) out.observations.middleCols(s, b) = w.middleRows(lam.context() * lam.obs_dim(), lam.obs_dim());
  }
  return out;
}

// Targets for a policy that predicts `chunk` consecutive steps: column j holds y_t .. y_{t+chunk-1}
// of its episode (repeating the episode's last transition at the end).
template <class T>
Mat<T> chunk_targets(const Mat<T>& per_step, const std::vector<WindowRef>& windows, Index chunk) {
  require(chunk >= 1, "chunk_targets: chunk must be >= 1");
  if (static_cast<Index>(windows.size()) != per_step.cols()) throw ShapeError("chunk_targets: one target per window expected");
  const Index d = per_step.rows(), n = per_step.cols();
  Mat<T> out(d * chunk, n);
  for (Index j = 0; j < n; ++j) {
    // Windows are listed episode by episode in time order, so the episode's last window is the
    // furthest index with the same episode id.
    for (Index k = 0; k < chunk; ++k) {
      Index idx = j;
      for (Index s = 0; s < k && idx + 1 < n && windows[static_cast<std::size_t>(idx + 1)].episode == windows[static_cast<std::size_t>(j)].episode; ++s) ++idx;
      out.block(k * d, j, d, 1) = per_step.col(idx);
    }
  }
  return out;
}

}  // namespace clam
