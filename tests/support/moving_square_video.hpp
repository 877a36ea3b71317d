#pragma once
// A tiny synthetic video for image latent action models: a bright square on a dark canvas moved
// by a 2-D action, and a dimmer distractor square circling on its own (its motion is predictable
// from the context frames and unrelated to the action). Edges are anti-aliased (pixel coverage),
// so sub-pixel moves change the pixels and a continuous action is recoverable from two frames.
//   p_{t+1} = p_t + speed * a_t, a_t ~ U[-1, 1]^2 per step; a component that would leave the
//   canvas is negated first, and the recorded a_t is the one applied (displacement = speed * a_t
//   exactly).
#include <clam/data/trajectory_dataset.hpp>

#include <algorithm>
#include <cmath>

namespace clam::test {

struct MovingSquareVideo {
  Index size = 32;        // canvas size x size x 3
  double square = 6;      // side of the moved square, pixels
  double speed = 2;       // pixels per unit action
  double distractor = 4;  // side of the distractor square (0: none)
  Index length = 20;      // frames per episode

  // Fraction of pixel [i, i + 1) covered by [lo, lo + w).
  static double cover(double i, double lo, double w) { return std::max(0.0, std::min(i + 1, lo + w) - std::max(i, lo)); }

  // Draws a square of side w at (y, x) with colour rgb (0..255) into the float canvas.
  void draw(std::vector<double>& img, double y, double x, double w, const double rgb[3]) const {
    for (Index r = std::max<Index>(0, Index(y)); r < std::min<Index>(size, Index(y + w) + 1); ++r) {
      const double cy = cover(double(r), y, w);
      for (Index c = std::max<Index>(0, Index(x)); c < std::min<Index>(size, Index(x + w) + 1); ++c) {
        const double a = cy * cover(double(c), x, w);
        for (Index k = 0; k < 3; ++k) {
          double& v = img[static_cast<std::size_t>((r * size + c) * 3 + k)];
          v = (1 - a) * v + a * rgb[k];
        }
      }
    }
  }

  // `episodes` episodes, labelled with their actions, drawn from `rng`.
  TrajectoryDataset<float> make(Index episodes, Rng& rng) const {
    static const double bright[3] = {255, 230, 80}, dim[3] = {40, 90, 200};
    TrajectoryDataset<float> d({size, size, 3}, 2);
    const double lo = 0, hi = double(size) - square;
    for (Index e = 0; e < episodes; ++e) {
      double y = rng.uniform(lo, hi), x = rng.uniform(lo, hi);
      const double phase = rng.uniform(0, 2 * M_PI), omega = rng.uniform(0.3, 0.6);
      FrameMat frames(size * size * 3, length);
      Mat<float> actions(2, length);
      for (Index t = 0; t < length; ++t) {
        std::vector<double> img(static_cast<std::size_t>(size * size * 3), 12.0);
        if (distractor > 0) {
          const double c = 0.5 * (double(size) - distractor), r = 0.3 * double(size);
          draw(img, c + r * std::sin(omega * double(t) + phase), c + r * std::cos(omega * double(t) + phase), distractor, dim);
        }
        draw(img, y, x, square, bright);
        for (std::size_t i = 0; i < img.size(); ++i) frames(static_cast<Index>(i), t) = static_cast<std::uint8_t>(std::lround(img[i]));
        double a[2] = {rng.uniform(-1, 1), rng.uniform(-1, 1)};
        double* p[2] = {&y, &x};
        for (int k = 0; k < 2; ++k) {
          if (*p[k] + speed * a[k] < lo || *p[k] + speed * a[k] > hi) a[k] = -a[k];
          *p[k] += speed * a[k];
          actions(k, t) = static_cast<float>(a[k]);
        }
      }
      d.add_episode_frames(frames, &actions);
    }
    return d;
  }
};

}  // namespace clam::test
