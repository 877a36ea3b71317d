#pragma once
// Tokens -> image, the inverse layout of PatchEmbedding: each token is projected by a Linear
// layer to one P x P x C patch, and the patches are put back in raster order (PatchGrid).
//   input  (dim, B * num_patches): column b * num_patches + p is the token of patch p of image b
//   output (H*W*C, B): pixels in (row, col, channel) order, channel fastest (NHWC)
// Used to reconstruct frames from a transformer's patch tokens (e.g. an FDM predicting o_{t+1}'s
// pixels). Parameter names: proj.weight (P*P*C, dim), proj.bias.
#include <string>

#include "../core/error.hpp"
#include "linear.hpp"
#include "patch_grid.hpp"

namespace clam {

template <class T = float>
class PatchUnembedding {
 public:
  using Scalar = T;
  struct Config {
    Index height = 64, width = 64, channels = 3, patch = 16, dim = 128;
  };
  struct Cache {
    Mat<T> patches, dpatches;
  };

  explicit PatchUnembedding(const Config& c)
      : cfg_(c), grid_{c.height, c.width, c.channels, c.patch}, proj_(typename Linear<T>::Config{c.dim, grid_.patch_size()}) {
    grid_.validate("PatchUnembedding");
  }
  Index in_features() const { return cfg_.dim; }
  Index out_features() const { return grid_.image_size(); }
  Index num_patches() const { return grid_.num_patches(); }
  const PatchGrid& grid() const { return grid_; }

  template <class V>
  void visit_params(V&& v) {
    visit_scoped(proj_, "proj", v);
  }
  void init(Rng& rng) { proj_.init(rng); }

  void forward(const Mat<T>& x, Mat<T>& y, Cache& c, const Context& ctx) const {
    if (x.rows() != cfg_.dim || x.cols() % num_patches() != 0)
      throw ShapeError("PatchUnembedding: input is " + detail::shape_str(x.rows(), x.cols()) + ", expected " + std::to_string(cfg_.dim) +
                       " rows and a multiple of " + std::to_string(num_patches()) + " patch tokens");
    typename Linear<T>::Cache lc;
    proj_.forward(x, c.patches, lc, ctx);
    const Index B = x.cols() / num_patches();
    ensure_shape(y, out_features(), B);
    grid_.unpatchify(c.patches.data(), B, y.data());
  }
  void backward(const Mat<T>& x, const Mat<T>&, const Mat<T>& dy, Mat<T>* dx, Cache& c, const Context& ctx) {
    ensure_shape(c.dpatches, grid_.patch_size(), dy.cols() * num_patches());
    grid_.patchify(dy.data(), dy.cols(), c.dpatches.data());
    typename Linear<T>::Cache lc;
    proj_.backward(x, c.patches, c.dpatches, dx, lc, ctx);
  }

 private:
  Config cfg_;
  PatchGrid grid_;
  Linear<T> proj_;
};

}  // namespace clam
