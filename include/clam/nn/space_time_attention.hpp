#pragma once
// SpaceTimeAttention: the attention half of a space-time (ST) transformer block (the paper's
// "CLAM Model Architectures": spatial attention, then temporal attention, each with a skip
// connection, dropout and LayerNorm; NormedResidual), a Layer.
//
// Tokens: a sample is T frames of S tokens each (S = patches + CLS, Config::tokens_per_frame);
// ctx.seq_len is the sample's T * S tokens and the input is (dim, B * T * S), frame-major:
// column (b * T + t) * S + s is token s of frame t of sample b.
//   spatial:  attention within each frame, B * T sequences of length S (the columns as they are);
//   temporal: attention across frames for each token position, B * S sequences of length T. The
//             tokens are transposed to position-major order (b, s, t) (transpose_tokens into cache
//             buffers), attended, and transposed back.
// causal = true hides later frames in the temporal attention (query frame t sees frames <= t):
// their scores are set to -inf before the softmax, so they get probability exactly 0 and nothing
// of frame t+1 reaches frames <= t (an additive 0/1 "mask" would not exclude them). Spatial
// attention is never causal. No key padding: every frame has all its tokens.
// Parameter names: spatial_attn.*, temporal_attn.* (nn.MultiheadAttention's), norm1.*, norm2.*.
#include <string>

#include "../core/error.hpp"
#include "../core/layer.hpp"
#include "attention.hpp"
#include "normed_residual.hpp"
#include "token_transpose.hpp"

namespace clam {

template <class T = float>
class SpaceTimeAttention {
 public:
  using Scalar = T;
  struct Config {
    Index dim = 0, heads = 1, tokens_per_frame = 0;
    double dropout = 0.1;
    bool norm_first = false;
    bool causal = false;  // temporal attention: frame t sees frames <= t only
    double norm_eps = 1e-5;
  };
  struct Cache {
    typename MultiHeadAttention<T>::Cache sa, ta;
    typename NormedResidual<T>::Cache r1, r2;
    Mat<T> h;                    // after the spatial sublayer
    Mat<T> tin, tout, tg, tdin;  // position-major input / output of the temporal attention and their gradients
    Mat<T> g, dx;                // backward scratch: dL/dh, and dL/dx when the caller wants none
  };

  explicit SpaceTimeAttention(const Config& c)
      : cfg_(checked(c)),
        spatial_(typename MultiHeadAttention<T>::Config{c.dim, c.heads, false, c.dropout}),
        temporal_(typename MultiHeadAttention<T>::Config{c.dim, c.heads, c.causal, c.dropout}),
        r1_(typename NormedResidual<T>::Config{c.dim, c.dropout, c.norm_first, c.norm_eps}),
        r2_(typename NormedResidual<T>::Config{c.dim, c.dropout, c.norm_first, c.norm_eps}) {}
  Index in_features() const { return cfg_.dim; }
  Index out_features() const { return cfg_.dim; }
  const Config& config() const { return cfg_; }

  // Frames per sample from ctx.seq_len (= frames * tokens_per_frame), checked against x.
  Index frames(const Mat<T>& x, const Context& ctx) const {
    const Index L = ctx.seq_len, S = cfg_.tokens_per_frame;
    if (x.rows() != cfg_.dim)
      throw ShapeError("SpaceTimeAttention: input has " + std::to_string(x.rows()) + " rows, expected dim " + std::to_string(cfg_.dim));
    if (L <= 0 || L % S != 0 || x.cols() % L != 0)
      throw ShapeError("SpaceTimeAttention: ctx.seq_len " + std::to_string(L) + " must be frames x tokens_per_frame (" + std::to_string(S) +
                       ") and divide the " + std::to_string(x.cols()) + " columns");
    return L / S;
  }

  template <class V>
  void visit_params(V&& v) {
    visit_scoped(spatial_, "spatial_attn", v);
    visit_scoped(temporal_, "temporal_attn", v);
    visit_scoped(r1_.norm(), "norm1", v);
    visit_scoped(r2_.norm(), "norm2", v);
  }
  void init(Rng& rng) {
    spatial_.init(rng);
    temporal_.init(rng);
    r1_.norm().init(rng);
    r2_.norm().init(rng);
  }

  void forward(const Mat<T>& x, Mat<T>& y, Cache& c, const Context& ctx) const {
    const Index S = cfg_.tokens_per_frame, Tf = frames(x, ctx);
    const Context sctx = ctx.with_layout(S), tctx = ctx.with_layout(Tf);
    r1_.forward(x, c.h, c.r1, ctx, [&](const Mat<T>& in, Mat<T>& out) { spatial_.forward(in, out, c.sa, sctx); });
    r2_.forward(c.h, y, c.r2, ctx, [&](const Mat<T>& in, Mat<T>& out) {
      transpose_tokens(in, c.tin, Tf, S);
      temporal_.forward(c.tin, c.tout, c.ta, tctx);
      transpose_tokens(c.tout, out, S, Tf);
    });
  }
  void backward(const Mat<T>& x, const Mat<T>& y, const Mat<T>& dy, Mat<T>* dx, Cache& c, const Context& ctx) {
    const Index S = cfg_.tokens_per_frame, Tf = frames(x, ctx);
    const Context sctx = ctx.with_layout(S), tctx = ctx.with_layout(Tf);
    r2_.backward(c.h, y, dy, c.g, c.r2, ctx, [&](const Mat<T>&, const Mat<T>&, const Mat<T>& dout, Mat<T>& din) {
      transpose_tokens(dout, c.tg, Tf, S);
      temporal_.backward(c.tin, c.tout, c.tg, &c.tdin, c.ta, tctx);
      transpose_tokens(c.tdin, din, S, Tf);
    });
    r1_.backward(x, c.h, c.g, dx ? *dx : c.dx, c.r1, ctx, [&](const Mat<T>& in, const Mat<T>& out, const Mat<T>& dout, Mat<T>& din) {
      spatial_.backward(in, out, dout, &din, c.sa, sctx);
    });
  }

 private:
  static const Config& checked(const Config& c) {
    require(c.tokens_per_frame > 0, "SpaceTimeAttention: tokens_per_frame must be positive (got " + std::to_string(c.tokens_per_frame) + ")");
    return c;  // dim, heads and dropout are checked by MultiHeadAttention
  }
  Config cfg_;
  MultiHeadAttention<T> spatial_, temporal_;
  NormedResidual<T> r1_, r2_;
};

}  // namespace clam
