#pragma once
// SpaceTimeDecoderBlock: a space-time block that also cross-attends to the latent actions, the
// paper's decoder block: spatial attention, temporal attention, cross-attention to a memory
// sequence, feed-forward; each with a skip connection, dropout and LayerNorm (NormedResidual).
// Two inputs, so it is not a plain Layer (like TransformerDecoderLayer):
//   forward(x, memory, y, cache, ctx), backward(x, memory, y, dy, dx, dmemory, cache, ctx), where
//   dmemory is ADDED to (a memory usually feeds several blocks; an empty *dmemory is zero-sized
//   first).
// x: frame-major tokens (dim, B * T * S), ctx.seq_len = T * S (space_time_attention.hpp).
// memory: (dim, G * ctx.memory_seq_len) tokens in G groups, chosen by the group count:
//   G = B     (per sample): every token of sample b attends to sample b's memory tokens;
//   G = B * T (per frame):  the tokens of frame t of sample b attend to group b * T + t (e.g. the
//                           latent action of that time step).
// (With T = 1 the two coincide.) For an FDM over o_{t-H} .. o_t predicting o_{t+1}, set causal
// so frame t never sees later frames; the memory is the IDM's z.
// Parameter names: spatial_attn.*, temporal_attn.*, norm1.*, norm2.*, cross_attn.*, norm3.*,
// linear1.*, linear2.*, norm4.*.
#include <string>

#include "../core/error.hpp"
#include "../core/layer.hpp"
#include "attention.hpp"
#include "feed_forward.hpp"
#include "normed_residual.hpp"
#include "space_time_attention.hpp"

namespace clam {

template <class T = float>
class SpaceTimeDecoderBlock {
 public:
  using Scalar = T;
  struct Config {
    Index dim = 0, heads = 1, ff_dim = 0, tokens_per_frame = 0;
    double dropout = 0.1;
    FfnActivation activation = FfnActivation::gelu;
    bool norm_first = false;
    bool causal = true;  // temporal attention: frame t sees frames <= t only
    double norm_eps = 1e-5;
  };
  struct Cache {
    typename SpaceTimeAttention<T>::Cache st;
    typename MultiHeadAttention<T>::Cache ca;
    typename FeedForward<T>::Cache ff;
    typename NormedResidual<T>::Cache r3, r4;
    Mat<T> h1, h2, g1, g2;  // after the attention half, after cross-attention; their gradients
  };

  explicit SpaceTimeDecoderBlock(const Config& c)
      : cfg_(c),
        st_(typename SpaceTimeAttention<T>::Config{c.dim, c.heads, c.tokens_per_frame, c.dropout, c.norm_first, c.causal, c.norm_eps}),
        cross_(typename MultiHeadAttention<T>::Config{c.dim, c.heads, false, c.dropout}),
        ff_(typename FeedForward<T>::Config{c.dim, c.ff_dim, c.activation, c.dropout}),
        r3_(typename NormedResidual<T>::Config{c.dim, c.dropout, c.norm_first, c.norm_eps}),
        r4_(typename NormedResidual<T>::Config{c.dim, c.dropout, c.norm_first, c.norm_eps}) {}
  Index in_features() const { return cfg_.dim; }
  Index out_features() const { return cfg_.dim; }
  const Config& config() const { return cfg_; }

  template <class V>
  void visit_params(V&& v) {
    st_.visit_params(v);
    visit_scoped(cross_, "cross_attn", v);
    visit_scoped(r3_.norm(), "norm3", v);
    ff_.visit_params(v);
    visit_scoped(r4_.norm(), "norm4", v);
  }
  void init(Rng& rng) {
    st_.init(rng);
    cross_.init(rng);
    r3_.norm().init(rng);
    ff_.init(rng);
    r4_.norm().init(rng);
  }

  void forward(const Mat<T>& x, const Mat<T>& mem, Mat<T>& y, Cache& c, const Context& ctx) const {
    const Context cctx = cross_context(x, mem, ctx);  // validates x and the memory before any work
    st_.forward(x, c.h1, c.st, ctx);
    r3_.forward(c.h1, c.h2, c.r3, ctx, [&](const Mat<T>& in, Mat<T>& out) { cross_.forward_cross(in, mem, out, c.ca, cctx); });
    r4_.forward(c.h2, y, c.r4, ctx, [&](const Mat<T>& in, Mat<T>& out) { ff_.forward(in, out, c.ff, ctx); });
  }
  void backward(const Mat<T>& x, const Mat<T>& mem, const Mat<T>& y, const Mat<T>& dy, Mat<T>* dx, Mat<T>* dmem, Cache& c,
                const Context& ctx) {
    const Context cctx = cross_context(x, mem, ctx);
    r4_.backward(c.h2, y, dy, c.g2, c.r4, ctx, [&](const Mat<T>& in, const Mat<T>& out, const Mat<T>& dout, Mat<T>& din) {
      ff_.backward(in, out, dout, &din, c.ff, ctx);
    });
    r3_.backward(c.h1, c.h2, c.g2, c.g1, c.r3, ctx, [&](const Mat<T>& in, const Mat<T>&, const Mat<T>& dout, Mat<T>& din) {
      cross_.backward_cross(in, mem, dout, &din, dmem, c.ca, cctx);
    });
    st_.backward(x, c.h1, c.g1, dx, c.st, ctx);
  }

 private:
  // Queries per memory group: all T * S tokens of a sample, or the S tokens of one frame.
  Context cross_context(const Mat<T>& x, const Mat<T>& mem, const Context& ctx) const {
    const Index L = ctx.seq_len, S = cfg_.tokens_per_frame, M = ctx.memory_seq_len;
    const Index Tf = st_.frames(x, ctx), B = x.cols() / L;
    if (mem.rows() != cfg_.dim || M <= 0 || mem.cols() % M != 0)
      throw ShapeError("SpaceTimeDecoderBlock: memory is " + detail::shape_str(mem.rows(), mem.cols()) + ", expected dim " +
                       std::to_string(cfg_.dim) + " rows and a multiple of ctx.memory_seq_len " + std::to_string(M) + " columns");
    const Index groups = mem.cols() / M;
    if (groups == B) return ctx.with_layout(L, M);
    if (groups == B * Tf) return ctx.with_layout(S, M);
    throw ShapeError("SpaceTimeDecoderBlock: memory holds " + std::to_string(groups) + " groups of " + std::to_string(M) +
                     " tokens; expected one per sample (" + std::to_string(B) + ") or one per frame (" + std::to_string(B * Tf) + ")");
  }

  Config cfg_;
  SpaceTimeAttention<T> st_;
  MultiHeadAttention<T> cross_;
  FeedForward<T> ff_;
  NormedResidual<T> r3_, r4_;
};

}  // namespace clam
