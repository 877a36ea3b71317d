#pragma once
// Image -> tokens: split each (H, W, C) image into non-overlapping P x P patches (raster order),
// flatten each patch as (row, col, channel) and project it with a Linear layer (PatchGrid).
// Input: (H*W*C, B) with pixels in HWC order; output: (dim, B * num_patches), ctx.seq_len of the
// output is num_patches(). PatchUnembedding is the inverse layout.
#include <string>

#include "../core/error.hpp"
#include "linear.hpp"
#include "patch_grid.hpp"

namespace clam {

template <class T = float>
class PatchEmbedding {
 public:
  using Scalar = T;
  struct Config {
    Index height = 64, width = 64, channels = 3, patch = 16, dim = 128;
  };
  struct Cache {
    Mat<T> patches, dpatches;
  };

  explicit PatchEmbedding(const Config& c)
      : cfg_(c), grid_{c.height, c.width, c.channels, c.patch}, proj_(typename Linear<T>::Config{grid_.patch_size(), c.dim}) {
    grid_.validate("PatchEmbedding");
  }
  Index in_features() const { return grid_.image_size(); }
  Index out_features() const { return cfg_.dim; }
  Index num_patches() const { return grid_.num_patches(); }
  const PatchGrid& grid() const { return grid_; }

  template <class V>
  void visit_params(V&& v) {
    visit_scoped(proj_, "proj", v);
  }
  void init(Rng& rng) { proj_.init(rng); }

  void forward(const Mat<T>& x, Mat<T>& y, Cache& c, const Context& ctx) const {
    if (x.rows() != in_features())
      throw ShapeError("PatchEmbedding: expected " + std::to_string(in_features()) + " input rows, got " + std::to_string(x.rows()));
    ensure_shape(c.patches, grid_.patch_size(), x.cols() * num_patches());
    grid_.patchify(x.data(), x.cols(), c.patches.data());
    typename Linear<T>::Cache lc;
    proj_.forward(c.patches, y, lc, ctx);
  }
  void backward(const Mat<T>&, const Mat<T>& y, const Mat<T>& dy, Mat<T>* dx, Cache& c, const Context& ctx) {
    typename Linear<T>::Cache lc;
    proj_.backward(c.patches, y, dy, dx ? &c.dpatches : nullptr, lc, ctx);
    if (!dx) return;
    const Index B = c.dpatches.cols() / num_patches();
    ensure_shape(*dx, in_features(), B);
    grid_.unpatchify(c.dpatches.data(), B, dx->data());
  }

 private:
  Config cfg_;
  PatchGrid grid_;
  Linear<T> proj_;
};

}  // namespace clam
