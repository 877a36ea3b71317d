#pragma once
// clam-experiment --sweep: one small hyperparameter grid, the same for every swept method
// (learning rate x width), and the choice of a point per method and task on held-out labelled
// data: the lowest mean held-out action MSE over seeds (the IDM + decoder's decoded actions for a
// latent action model, the supervised IDM's actions for VPT). Evaluation returns never enter it.
#include <clam/train/method_config.hpp>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <map>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

namespace clam::experiment {

struct SweepPoint {
  double lr_scale = 1.0;  // multiplies every learning rate of the method (LAM, decoder, IDM, policy)
  Index width = 256;      // every hidden layer of every network (the --hidden rule, with_width)
  std::string label() const {
    char buf[64];
    std::snprintf(buf, sizeof buf, "lr x%.3g w%ld", lr_scale, static_cast<long>(width));  // no comma: it is a CSV field
    return buf;
  }
};

// 3 learning rates x 2 widths: the small scale's defaults (lr x1, width 256) are one point.
inline std::vector<SweepPoint> sweep_grid() {
  std::vector<SweepPoint> g;
  for (Index w : {128, 256})
    for (double s : {1.0 / 3.0, 1.0, 3.0}) g.push_back({s, w});
  return g;
}

// The index of the point at the small scale's own settings (lr x1, width 256), -1 if the grid lacks it.
inline int default_point(const std::vector<SweepPoint>& grid) {
  for (std::size_t p = 0; p < grid.size(); ++p)
    if (grid[p].lr_scale == 1.0 && grid[p].width == 256) return int(p);
  return -1;
}

// Every hidden layer `h` wide; embeddings (decoder, policy) h / 2, as the state scale has them.
inline void with_width(MethodConfig& c, Index h) {
  c.sizes.idm_hidden = c.sizes.fdm_hidden = c.sizes.policy_hidden = c.sizes.decoder_hidden = {h, h};
  c.sizes.decoder_embedding = c.sizes.policy_embedding = std::max<Index>(1, h / 2);
}

inline MethodConfig at_point(MethodConfig c, const SweepPoint& p) {
  c.lam_lr *= p.lr_scale;
  c.decoder_lr *= p.lr_scale;
  c.policy_lr *= p.lr_scale;
  with_width(c, p.width);
  return c;
}

struct SweepTrial {
  std::string method, task;
  int point = 0;  // index into the grid
  int seed = 0;
  double holdout_mse = NAN;
};

// For every (method, task): the grid point with the lowest mean held-out MSE over its seeds
// (ties: the lower index). A trial without a held-out score is an error: the choice would then
// rest on nothing.
inline std::map<std::pair<std::string, std::string>, int> select_by_holdout(const std::vector<SweepTrial>& trials) {
  std::map<std::pair<std::string, std::string>, std::map<int, std::pair<double, int>>> sums;
  for (const auto& t : trials) {
    if (!std::isfinite(t.holdout_mse))
      throw std::runtime_error("sweep: " + t.method + " on " + t.task + " (point " + std::to_string(t.point) + ", seed " +
                               std::to_string(t.seed) + ") has no held-out score");
    auto& s = sums[{t.method, t.task}][t.point];
    s.first += t.holdout_mse;
    s.second += 1;
  }
  std::map<std::pair<std::string, std::string>, int> chosen;
  for (const auto& [key, points] : sums) {
    double best = INFINITY;
    for (const auto& [p, s] : points)
      if (s.first / s.second < best) {
        best = s.first / s.second;
        chosen[key] = p;
      }
  }
  return chosen;
}

}  // namespace clam::experiment
