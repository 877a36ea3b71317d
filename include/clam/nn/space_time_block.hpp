#pragma once
// SpaceTimeBlock: one encoder block of a space-time transformer, as the paper describes it:
// spatial attention, then temporal attention, then a feed-forward layer, each with a skip
// connection, dropout and LayerNorm (post-norm by default, as the paper's transformers; pre-norm
// with norm_first). A Layer. Token layout, ctx.seq_len and the causal temporal mask: see
// space_time_attention.hpp. With a CLS token per frame (S = patches + 1) the CLS tokens attend
// within their frame spatially and to each other temporally, like every other position.
// Parameter names: spatial_attn.*, temporal_attn.*, norm1.*, norm2.* (SpaceTimeAttention),
// linear1.*, linear2.*, norm3.*.
#include "../core/layer.hpp"
#include "feed_forward.hpp"
#include "normed_residual.hpp"
#include "space_time_attention.hpp"

namespace clam {

template <class T = float>
class SpaceTimeBlock {
 public:
  using Scalar = T;
  struct Config {
    Index dim = 0, heads = 1, ff_dim = 0, tokens_per_frame = 0;
    double dropout = 0.1;
    FfnActivation activation = FfnActivation::gelu;
    bool norm_first = false;
    bool causal = false;  // temporal attention: frame t sees frames <= t only
    double norm_eps = 1e-5;
  };
  struct Cache {
    typename SpaceTimeAttention<T>::Cache st;
    typename FeedForward<T>::Cache ff;
    typename NormedResidual<T>::Cache r3;
    Mat<T> h, g;  // output of the attention half; dL/dh
  };

  explicit SpaceTimeBlock(const Config& c)
      : cfg_(c),
        st_(typename SpaceTimeAttention<T>::Config{c.dim, c.heads, c.tokens_per_frame, c.dropout, c.norm_first, c.causal, c.norm_eps}),
        ff_(typename FeedForward<T>::Config{c.dim, c.ff_dim, c.activation, c.dropout}),
        r3_(typename NormedResidual<T>::Config{c.dim, c.dropout, c.norm_first, c.norm_eps}) {}
  Index in_features() const { return cfg_.dim; }
  Index out_features() const { return cfg_.dim; }
  const Config& config() const { return cfg_; }

  template <class V>
  void visit_params(V&& v) {
    st_.visit_params(v);
    ff_.visit_params(v);  // linear1 / linear2 at this level, as in PyTorch's transformer layers
    visit_scoped(r3_.norm(), "norm3", v);
  }
  void init(Rng& rng) {
    st_.init(rng);
    ff_.init(rng);
    r3_.norm().init(rng);
  }

  void forward(const Mat<T>& x, Mat<T>& y, Cache& c, const Context& ctx) const {
    st_.forward(x, c.h, c.st, ctx);
    r3_.forward(c.h, y, c.r3, ctx, [&](const Mat<T>& in, Mat<T>& out) { ff_.forward(in, out, c.ff, ctx); });
  }
  void backward(const Mat<T>& x, const Mat<T>& y, const Mat<T>& dy, Mat<T>* dx, Cache& c, const Context& ctx) {
    r3_.backward(c.h, y, dy, c.g, c.r3, ctx, [&](const Mat<T>& in, const Mat<T>& out, const Mat<T>& dout, Mat<T>& din) {
      ff_.backward(in, out, dout, &din, c.ff, ctx);
    });
    st_.backward(x, c.h, c.g, dx, c.st, ctx);
  }

 private:
  Config cfg_;
  SpaceTimeAttention<T> st_;
  FeedForward<T> ff_;
  NormedResidual<T> r3_;
};

}  // namespace clam
