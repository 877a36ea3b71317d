#pragma once
// Transformer decoder layer with PyTorch's structure and names (self_attn, multihead_attn,
// linear1, linear2, norm1..3): self-attention (causal by default), cross-attention to a memory
// sequence, feed-forward. Post-norm or pre-norm. Two inputs, so it is not a plain Layer:
// forward(x, memory, ...) and backward(..., dx, dmemory, ...) where dmemory is ADDED to.
#include "attention.hpp"
#include "dropout.hpp"
#include "feed_forward.hpp"
#include "layer_norm.hpp"
#include "transformer_layer_config.hpp"

namespace clam {

template <class T = float>
class TransformerDecoderLayer {
 public:
  using Scalar = T;
  using Config = TransformerLayerConfig<true>;  // dim, heads, ff_dim, dropout, activation, norm_first, causal, norm_eps
  struct Cache {
    typename MultiHeadAttention<T>::Cache sa, ca;
    typename FeedForward<T>::Cache ff;
    typename LayerNorm<T>::Cache n1, n2, n3;
    typename Dropout<T>::Cache d1, d2, d3;
    // Post-norm: s1 = x + d1(sa(x)), h1 = norm1(s1), s2 = h1 + d2(ca(h1)), h2 = norm2(s2), s3 = h2 + d3(ff(h2)).
    // Pre-norm:  u1 = norm1(x), h1 = x + d1(sa(u1)), u2 = norm2(h1), h2 = h1 + d2(ca(u2)), u3 = norm3(h2).
    Mat<T> a1, a1d, s1, h1, a2, a2d, s2, h2, f, fd, s3, u1, u2, u3;
    Mat<T> g1, g2, g3;
  };

  explicit TransformerDecoderLayer(const Config& c)
      : cfg_(c),
        sa_(typename MultiHeadAttention<T>::Config{c.dim, c.heads, c.causal, c.dropout}),
        ca_(typename MultiHeadAttention<T>::Config{c.dim, c.heads, false, c.dropout}),
        ff_(typename FeedForward<T>::Config{c.dim, c.ff_dim, c.activation, c.dropout}),
        n1_(typename LayerNorm<T>::Config{c.dim, c.norm_eps}),
        n2_(typename LayerNorm<T>::Config{c.dim, c.norm_eps}),
        n3_(typename LayerNorm<T>::Config{c.dim, c.norm_eps}),
        d1_(typename Dropout<T>::Config{c.dropout, c.dim}),
        d2_(typename Dropout<T>::Config{c.dropout, c.dim}),
        d3_(typename Dropout<T>::Config{c.dropout, c.dim}) {}
  Index in_features() const { return cfg_.dim; }
  Index out_features() const { return cfg_.dim; }

  template <class V>
  void visit_params(V&& v) {
    visit_scoped(sa_, "self_attn", v);
    visit_scoped(ca_, "multihead_attn", v);
    ff_.visit_params(v);
    visit_scoped(n1_, "norm1", v);
    visit_scoped(n2_, "norm2", v);
    visit_scoped(n3_, "norm3", v);
  }
  void init(Rng& rng) {
    sa_.init(rng);
    ca_.init(rng);
    ff_.init(rng);
    n1_.init(rng);
    n2_.init(rng);
    n3_.init(rng);
  }

  void forward(const Mat<T>& x, const Mat<T>& mem, Mat<T>& y, Cache& c, const Context& ctx) const {
    const Mat<T>& query_in = self_attention_half(x, c, ctx);
    ca_.forward_cross(query_in, mem, c.a2, c.ca, ctx);
    after_cross_attention(c.h1, y, c, ctx);
  }

  // The layer split at its cross-attention, for a deployed ActPolicyHead that folds its memory
  // into the keys and values and computes its first layer's constant half once.
  // self_attention_half: the residual stream after self-attention goes to c.h1; returns the
  // cross-attention's query input (h1 post-norm, norm2(h1) pre-norm).
  const Mat<T>& self_attention_half(const Mat<T>& x, Cache& c, const Context& ctx) const {
    if (!cfg_.norm_first) {
      sa_.forward(x, c.a1, c.sa, ctx);
      d1_.forward(c.a1, c.a1d, c.d1, ctx);
      c.s1 = x + c.a1d;
      n1_.forward(c.s1, c.h1, c.n1, ctx);
      return c.h1;
    }
    n1_.forward(x, c.u1, c.n1, ctx);
    sa_.forward(c.u1, c.a1, c.sa, ctx);
    d1_.forward(c.a1, c.a1d, c.d1, ctx);
    c.h1 = x + c.a1d;
    n2_.forward(c.h1, c.u2, c.n2, ctx);
    return c.u2;
  }
  // The rest of the layer from that residual stream h1, the projected cross-attention queries q
  // (cross_attention().project_queries) and the memory's projected keys and values kv (2 dim rows).
  template <class Q, class KV>
  void forward_projected(const Mat<T>& h1, const Q& q, const KV& kv, Mat<T>& y, Cache& c, const Context& ctx) const {
    ca_.forward_cross_projected(q, kv, c.a2, c.ca, ctx);
    after_cross_attention(h1, y, c, ctx);
  }
  const MultiHeadAttention<T>& cross_attention() const { return ca_; }

  void backward(const Mat<T>& x, const Mat<T>& mem, const Mat<T>& y, const Mat<T>& dy, Mat<T>* dx, Mat<T>* dmem, Cache& c,
                const Context& ctx) {
    if (!cfg_.norm_first) {
      n3_.backward(c.s3, y, dy, &c.g1, c.n3, ctx);           // dL/ds3
      d3_.backward(c.f, c.fd, c.g1, &c.g2, c.d3, ctx);
      ff_.backward(c.h2, c.f, c.g2, &c.g3, c.ff, ctx);
      c.g3 += c.g1;                                           // dL/dh2
      n2_.backward(c.s2, c.h2, c.g3, &c.g1, c.n2, ctx);      // dL/ds2
      d2_.backward(c.a2, c.a2d, c.g1, &c.g2, c.d2, ctx);
      ca_.backward_cross(c.h1, mem, c.g2, &c.g3, dmem, c.ca, ctx);
      c.g3 += c.g1;                                           // dL/dh1
      n1_.backward(c.s1, c.h1, c.g3, &c.g1, c.n1, ctx);      // dL/ds1
      d1_.backward(c.a1, c.a1d, c.g1, &c.g2, c.d1, ctx);
      sa_.backward(x, c.a1, c.g2, &c.g3, c.sa, ctx);
      if (dx) *dx = c.g1 + c.g3;
    } else {
      d3_.backward(c.f, c.fd, dy, &c.g1, c.d3, ctx);
      ff_.backward(c.u3, c.f, c.g1, &c.g2, c.ff, ctx);
      n3_.backward(c.h2, c.u3, c.g2, &c.g1, c.n3, ctx);
      c.g1 += dy;                                             // dL/dh2
      d2_.backward(c.a2, c.a2d, c.g1, &c.g2, c.d2, ctx);
      ca_.backward_cross(c.u2, mem, c.g2, &c.g3, dmem, c.ca, ctx);
      n2_.backward(c.h1, c.u2, c.g3, &c.g2, c.n2, ctx);
      c.g1 += c.g2;                                           // dL/dh1
      d1_.backward(c.a1, c.a1d, c.g1, &c.g2, c.d1, ctx);
      sa_.backward(c.u1, c.a1, c.g2, &c.g3, c.sa, ctx);
      n1_.backward(x, c.u1, c.g3, &c.g2, c.n1, ctx);
      if (dx) *dx = c.g1 + c.g2;
    }
  }

 private:
  // Cross-attention's output c.a2 -> y, given the residual stream h1 it adds to.
  void after_cross_attention(const Mat<T>& h1, Mat<T>& y, Cache& c, const Context& ctx) const {
    d2_.forward(c.a2, c.a2d, c.d2, ctx);
    if (!cfg_.norm_first) {
      c.s2 = h1 + c.a2d;
      n2_.forward(c.s2, c.h2, c.n2, ctx);
      ff_.forward(c.h2, c.f, c.ff, ctx);
      d3_.forward(c.f, c.fd, c.d3, ctx);
      c.s3 = c.h2 + c.fd;
      n3_.forward(c.s3, y, c.n3, ctx);
    } else {
      c.h2 = h1 + c.a2d;
      n3_.forward(c.h2, c.u3, c.n3, ctx);
      ff_.forward(c.u3, c.f, c.ff, ctx);
      d3_.forward(c.f, c.fd, c.d3, ctx);
      ensure_shape(y, h1.rows(), h1.cols());
      y = c.h2 + c.fd;
    }
  }

  Config cfg_;
  MultiHeadAttention<T> sa_, ca_;
  FeedForward<T> ff_;
  LayerNorm<T> n1_, n2_, n3_;
  Dropout<T> d1_, d2_, d3_;
};

}  // namespace clam
