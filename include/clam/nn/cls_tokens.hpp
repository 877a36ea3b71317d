#pragma once
// ClsTokens: appends `count` learned tokens to every group of `group` tokens, a Layer; e.g. a CLS
// token per frame after its 16 patch tokens, as the paper's ST-ViViT has.
//   input  (dim, G * group): column g * group + j is token j of group g (frame-major patch tokens
//          of G = B * T frames, PatchEmbedding's output)
//   output (dim, G * (group + count)): group g's tokens, then its `count` learned tokens
//          cls_token[:, i] at column g * (group + count) + group + i
// The output is the frame-major layout of space-time_attention.hpp with tokens_per_frame =
// group + count; the CLS token of frame t of sample b is then column (b*T + t) * S + group.
// Parameter: cls_token (dim, count), initialised N(0, init_std^2) (ViT's 0.02).
#include <string>

#include "../core/error.hpp"
#include "../core/layer.hpp"

namespace clam {

template <class T = float>
class ClsTokens {
 public:
  using Scalar = T;
  struct Config {
    Index dim = 0, group = 0, count = 1;
    double init_std = 0.02;
  };
  struct Cache {};

  explicit ClsTokens(const Config& c) : cfg_(checked(c)), cls_(c.dim, c.count) {}
  Index in_features() const { return cfg_.dim; }
  Index out_features() const { return cfg_.dim; }
  Index tokens_per_group() const { return cfg_.group + cfg_.count; }

  template <class V>
  void visit_params(V&& v) {
    v("cls_token", cls_);
  }
  void init(Rng& rng) { fill_normal(cls_.value(), rng, 0.0, cfg_.init_std); }

  void forward(const Mat<T>& x, Mat<T>& y, Cache&, const Context&) const {
    const Index G = groups(x), n = cfg_.group, L = tokens_per_group();
    ensure_shape(y, cfg_.dim, G * L);
    for (Index g = 0; g < G; ++g) {
      y.middleCols(g * L, n) = x.middleCols(g * n, n);
      y.middleCols(g * L + n, cfg_.count) = cls_.value();
    }
  }
  void backward(const Mat<T>& x, const Mat<T>&, const Mat<T>& dy, Mat<T>* dx, Cache&, const Context&) {
    const Index G = groups(x), n = cfg_.group, L = tokens_per_group();
    for (Index g = 0; g < G; ++g) cls_.grad() += dy.middleCols(g * L + n, cfg_.count);
    if (!dx) return;
    ensure_shape(*dx, cfg_.dim, G * n);
    for (Index g = 0; g < G; ++g) dx->middleCols(g * n, n) = dy.middleCols(g * L, n);
  }

 private:
  static const Config& checked(const Config& c) {
    require(c.dim > 0 && c.group > 0 && c.count > 0, "ClsTokens: dim, group and count must be positive (got " + std::to_string(c.dim) + ", " +
                                                         std::to_string(c.group) + ", " + std::to_string(c.count) + ")");
    return c;
  }
  Index groups(const Mat<T>& x) const {
    if (x.rows() != cfg_.dim || x.cols() % cfg_.group != 0)
      throw ShapeError("ClsTokens: input is " + detail::shape_str(x.rows(), x.cols()) + ", expected " + std::to_string(cfg_.dim) +
                       " rows and a multiple of " + std::to_string(cfg_.group) + " tokens");
    return x.cols() / cfg_.group;
  }
  Config cfg_;
  Param<T> cls_;
};

}  // namespace clam
