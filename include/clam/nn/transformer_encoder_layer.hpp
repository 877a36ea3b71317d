#pragma once
// Transformer encoder layer with PyTorch's structure and parameter names (self_attn, linear1,
// linear2, norm1, norm2). Post-norm (norm_first = false, PyTorch's default and the paper's) or
// pre-norm.
#include "attention.hpp"
#include "dropout.hpp"
#include "feed_forward.hpp"
#include "layer_norm.hpp"
#include "transformer_layer_config.hpp"

namespace clam {

template <class T = float>
class TransformerEncoderLayer {
 public:
  using Scalar = T;
  using Config = TransformerLayerConfig<false>;  // dim, heads, ff_dim, dropout, activation, norm_first, causal, norm_eps
  struct Cache {
    typename MultiHeadAttention<T>::Cache attn;
    typename FeedForward<T>::Cache ff;
    typename LayerNorm<T>::Cache n1, n2;
    typename Dropout<T>::Cache d1, d2;
    Mat<T> n1_out, a, ad, h, n2_out, f, fd, s2;  // intermediates
    Mat<T> g1, g2, g3;                           // backward scratch
  };

  explicit TransformerEncoderLayer(const Config& c)
      : cfg_(c),
        attn_(typename MultiHeadAttention<T>::Config{c.dim, c.heads, c.causal, c.dropout}),
        ff_(typename FeedForward<T>::Config{c.dim, c.ff_dim, c.activation, c.dropout}),
        norm1_(typename LayerNorm<T>::Config{c.dim, c.norm_eps}),
        norm2_(typename LayerNorm<T>::Config{c.dim, c.norm_eps}),
        drop1_(typename Dropout<T>::Config{c.dropout, c.dim}),
        drop2_(typename Dropout<T>::Config{c.dropout, c.dim}) {}
  Index in_features() const { return cfg_.dim; }
  Index out_features() const { return cfg_.dim; }

  template <class V>
  void visit_params(V&& v) {
    visit_scoped(attn_, "self_attn", v);
    ff_.visit_params(v);  // linear1 / linear2 at this level, as in PyTorch
    visit_scoped(norm1_, "norm1", v);
    visit_scoped(norm2_, "norm2", v);
  }
  void init(Rng& rng) {
    attn_.init(rng);
    ff_.init(rng);
    norm1_.init(rng);
    norm2_.init(rng);
  }

  void forward(const Mat<T>& x, Mat<T>& y, Cache& c, const Context& ctx) const {
    if (cfg_.norm_first) {
      norm1_.forward(x, c.n1_out, c.n1, ctx);
      attn_.forward(c.n1_out, c.a, c.attn, ctx);
      drop1_.forward(c.a, c.ad, c.d1, ctx);
      c.h = x + c.ad;
      norm2_.forward(c.h, c.n2_out, c.n2, ctx);
      ff_.forward(c.n2_out, c.f, c.ff, ctx);
      drop2_.forward(c.f, c.fd, c.d2, ctx);
      ensure_shape(y, x.rows(), x.cols());
      y = c.h + c.fd;
    } else {
      attn_.forward(x, c.a, c.attn, ctx);
      drop1_.forward(c.a, c.ad, c.d1, ctx);
      c.s2 = x + c.ad;  // reused as the first residual sum
      norm1_.forward(c.s2, c.h, c.n1, ctx);
      ff_.forward(c.h, c.f, c.ff, ctx);
      drop2_.forward(c.f, c.fd, c.d2, ctx);
      c.n2_out = c.h + c.fd;  // second residual sum
      norm2_.forward(c.n2_out, y, c.n2, ctx);
    }
  }
  void backward(const Mat<T>& x, const Mat<T>& y, const Mat<T>& dy, Mat<T>* dx, Cache& c, const Context& ctx) {
    if (cfg_.norm_first) {
      // y = h + drop2(ff(norm2(h))); h = x + drop1(attn(norm1(x)))
      drop2_.backward(c.f, c.fd, dy, &c.g1, c.d2, ctx);
      ff_.backward(c.n2_out, c.f, c.g1, &c.g2, c.ff, ctx);
      norm2_.backward(c.h, c.n2_out, c.g2, &c.g1, c.n2, ctx);
      c.g1 += dy;  // dL/dh
      drop1_.backward(c.a, c.ad, c.g1, &c.g2, c.d1, ctx);
      attn_.backward(c.n1_out, c.a, c.g2, &c.g3, c.attn, ctx);
      norm1_.backward(x, c.n1_out, c.g3, &c.g2, c.n1, ctx);
      if (dx) *dx = c.g1 + c.g2;
    } else {
      // y = norm2(h + drop2(ff(h))); h = norm1(x + drop1(attn(x)))
      norm2_.backward(c.n2_out, y, dy, &c.g1, c.n2, ctx);  // dL/d(second sum)
      drop2_.backward(c.f, c.fd, c.g1, &c.g2, c.d2, ctx);
      ff_.backward(c.h, c.f, c.g2, &c.g3, c.ff, ctx);
      c.g3 += c.g1;  // dL/dh
      norm1_.backward(c.s2, c.h, c.g3, &c.g1, c.n1, ctx);  // dL/d(first sum)
      drop1_.backward(c.a, c.ad, c.g1, &c.g2, c.d1, ctx);
      attn_.backward(x, c.a, c.g2, &c.g3, c.attn, ctx);
      if (dx) *dx = c.g1 + c.g3;
    }
  }

 private:
  Config cfg_;
  MultiHeadAttention<T> attn_;
  FeedForward<T> ff_;
  LayerNorm<T> norm1_, norm2_;
  Dropout<T> drop1_, drop2_;
};

}  // namespace clam
