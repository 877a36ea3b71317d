#pragma once
// Multi-head scaled dot-product attention (PyTorch nn.MultiheadAttention semantics and parameter
// names: in_proj_weight (3d, d) = [W_q; W_k; W_v], in_proj_bias, out_proj.weight, out_proj.bias).
// Self-attention is a Layer (forward/backward); cross-attention takes a memory sequence.
// Masks truly exclude keys: masked scores get probability exactly 0, and a query whose keys are
// all masked gets an all-zero attention row (PyTorch would produce NaN there).
#include <cmath>
#include <limits>
#include <string>

#include "../core/error.hpp"
#include "../core/gemm.hpp"
#include "../core/layer.hpp"
#include "../core/phase_timer.hpp"
#include "../core/row_sums.hpp"
#include "attention_core.hpp"
#include "dropout.hpp"
#include "linear.hpp"

namespace clam {

template <class T = float>
class MultiHeadAttention {
 public:
  using Scalar = T;
  struct Config {
    Index dim = 0, heads = 1;
    bool causal = false;   // query t sees keys <= t (self-attention only)
    double dropout = 0.0;  // on the attention probabilities, training only
  };
  struct Cache {
    // Projections, one buffer per input so that each is one product: self-attention keeps
    // [q; k; v] (3d, N) in x_proj; cross-attention q (d, Nq) in x_proj and [k; v] (2d, Nk) in
    // mem_proj. d_x_proj / d_mem_proj are their gradients.
    Mat<T> x_proj, mem_proj;
    Mat<T> probs;     // (Lk, Lq * heads * B), softmax output per (b, h) block
    Mat<T> drop;      // dropout mask on probs (empty if none)
    Mat<T> heads;     // concatenated head outputs (d, Nq), input of out_proj
    Mat<T> dheads, d_x_proj, d_mem_proj, scores, tmp;  // backward scratch
    Mat<T> packed;  // short sequences (attention_core.hpp): one block's keys or values across the lanes
  };

  explicit MultiHeadAttention(const Config& c)
      : cfg_(c), in_w_(3 * c.dim, c.dim), in_b_(3 * c.dim, 1), out_(typename Linear<T>::Config{c.dim, c.dim}) {
    require(c.dim > 0 && c.heads > 0 && c.dim % c.heads == 0,
            "MultiHeadAttention: dim " + std::to_string(c.dim) + " must be a positive multiple of heads " + std::to_string(c.heads));
    require(c.dropout >= 0 && c.dropout < 1, "MultiHeadAttention: dropout must be in [0, 1)");
  }
  Index in_features() const { return cfg_.dim; }
  Index out_features() const { return cfg_.dim; }
  const Config& config() const { return cfg_; }

  template <class V>
  void visit_params(V&& v) {
    v("in_proj_weight", in_w_);
    v("in_proj_bias", in_b_);
    visit_scoped(out_, "out_proj", v);
  }
  // PyTorch: xavier_uniform on in_proj_weight, zeros for biases; out_proj weight as Linear.
  void init(Rng& rng) {
    const double bound = std::sqrt(6.0 / static_cast<double>(cfg_.dim + 3 * cfg_.dim));
    fill_uniform(in_w_.value(), rng, -bound, bound);
    in_b_.value().setZero();
    out_.init(rng);
    out_.bias().value().setZero();
  }

  // Self-attention.
  void forward(const Mat<T>& x, Mat<T>& y, Cache& c, const Context& ctx) const {
    project(x, 0, 3, c.x_proj);
    const Index d = cfg_.dim;
    attend(c, c.x_proj.topRows(d), c.x_proj.middleRows(d, d), c.x_proj.bottomRows(d), y, ctx, ctx.seq_len, ctx.seq_len,
           ctx.key_padding, cfg_.causal);
  }
  void backward(const Mat<T>& x, const Mat<T>&, const Mat<T>& dy, Mat<T>* dx, Cache& c, const Context& ctx) {
    const Index d = cfg_.dim;
    ensure_shape(c.d_x_proj, 3 * d, x.cols());
    attend_backward(c, c.x_proj.topRows(d), c.x_proj.middleRows(d, d), c.x_proj.bottomRows(d), c.d_x_proj.topRows(d),
                    c.d_x_proj.middleRows(d, d), c.d_x_proj.bottomRows(d), dy, ctx, ctx.seq_len, ctx.seq_len);
    project_backward(x, 0, 3, c.d_x_proj, dx, false);
  }

  // Cross-attention: queries from x (ctx.seq_len per sequence), keys/values from memory
  // (ctx.memory_seq_len per sequence, same number of sequences).
  void forward_cross(const Mat<T>& x, const Mat<T>& memory, Mat<T>& y, Cache& c, const Context& ctx) const {
    project(x, 0, 1, c.x_proj);
    project(memory, 1, 2, c.mem_proj);
    const Index d = cfg_.dim;
    attend(c, c.x_proj.topRows(d), c.mem_proj.topRows(d), c.mem_proj.bottomRows(d), y, ctx, ctx.seq_len, ctx.memory_seq_len,
           ctx.memory_padding, false);
  }
  // Writes dL/dx into *dx and ADDS dL/dmemory into *dmemory (memory feeds several layers).
  void backward_cross(const Mat<T>& x, const Mat<T>& memory, const Mat<T>& dy, Mat<T>* dx, Mat<T>* dmemory, Cache& c,
                      const Context& ctx) {
    const Index d = cfg_.dim;
    ensure_shape(c.d_x_proj, d, x.cols());
    ensure_shape(c.d_mem_proj, 2 * d, memory.cols());
    attend_backward(c, c.x_proj.topRows(d), c.mem_proj.topRows(d), c.mem_proj.bottomRows(d), c.d_x_proj.topRows(d),
                    c.d_mem_proj.topRows(d), c.d_mem_proj.bottomRows(d), dy, ctx, ctx.seq_len, ctx.memory_seq_len);
    project_backward(x, 0, 1, c.d_x_proj, dx, false);
    if (dmemory && dmemory->size() == 0) *dmemory = Mat<T>::Zero(memory.rows(), memory.cols());
    project_backward(memory, 1, 2, c.d_mem_proj, dmemory, true);
  }

  // Cross-attention from parts computed elsewhere (a deployed ActPolicyHead, which folds its
  // memory into the keys and values): q the projected queries (d, Nq) (project_queries), kv the
  // projected [k; v] (2d, Nk); the layout and padding come from ctx as in forward_cross.
  template <class Q, class KV>
  void forward_cross_projected(const Q& q, const KV& kv, Mat<T>& y, Cache& c, const Context& ctx) const {
    const Index d = cfg_.dim;
    if (q.rows() != d || kv.rows() != 2 * d)
      throw ShapeError("MultiHeadAttention: projected queries / keys and values have " + std::to_string(q.rows()) + " / " +
                       std::to_string(kv.rows()) + " rows, expected " + std::to_string(d) + " / " + std::to_string(2 * d));
    attend(c, q, kv.topRows(d), kv.bottomRows(d), y, ctx, ctx.seq_len, ctx.memory_seq_len, ctx.memory_padding, false);
  }
  // Cross-attention's query projection q = W_q x + b_q, (d, x.cols()).
  void project_queries(const Mat<T>& x, Mat<T>& q) const { project(x, 0, 1, q); }
  // A memory that is an affine map of tokens f, memory = W f + C (C one column per memory
  // position, the same for every sequence), has keys and values affine in f too:
  // [k; v] = A f + E with A = W_kv W (2d, W.cols()) and E = W_kv C + b_kv (2d, C.cols()).
  // Written into A and E (blocks of the caller's stacked tables); allocates (called once).
  void fold_memory_map(const Mat<T>& W, const Mat<T>& C, Eigen::Ref<Mat<T>> A, Eigen::Ref<Mat<T>> E) const {
    const Index d = cfg_.dim;
    if (W.rows() != d || C.rows() != d || A.rows() != 2 * d || A.cols() != W.cols() || E.rows() != 2 * d || E.cols() != C.cols())
      throw ShapeError("MultiHeadAttention::fold_memory_map: shapes do not match dim " + std::to_string(d));
    const auto w_kv = in_w_.value().middleRows(d, 2 * d);
    A.noalias() = w_kv * W;
    E.noalias() = w_kv * C;
    E.colwise() += in_b_.value().col(0).segment(d, 2 * d);
  }

  // Attention probabilities of the last forward, block (b, h): (Lk, Lq).
  auto probabilities(const Cache& c, Index b, Index h, Index Lq) const {
    return c.probs.middleCols((b * cfg_.heads + h) * Lq, Lq);
  }

 private:
  // out = rows [first * d, (first + count) * d) of in_proj applied to x, plus their bias: one
  // product for q, k and v together (or k and v), bias first and the product added to it.
  void project(const Mat<T>& x, Index first, Index count, Mat<T>& out) const {
    if (x.rows() != cfg_.dim)
      throw ShapeError("MultiHeadAttention: input has " + std::to_string(x.rows()) + " features, expected " + std::to_string(cfg_.dim));
    const Index d = cfg_.dim;
    ensure_shape(out, count * d, x.cols());
    {
      CLAM_PHASE("bias fwd");
      out.colwise() = in_b_.value().col(0).segment(first * d, count * d);
    }
    CLAM_PHASE("gemm fwd");
    product_add(out, in_w_.value().middleRows(first * d, count * d), x);  // core/gemm.hpp: no allocation at any size
  }
  // dL/dW, dL/db for those rows from their output gradient dout; the input gradient is written
  // (accumulate = false) or added.
  void project_backward(const Mat<T>& x, Index first, Index count, const Mat<T>& dout, Mat<T>* dx, bool accumulate) {
    const Index d = cfg_.dim;
    const auto w = in_w_.value().middleRows(first * d, count * d);
    {
      CLAM_PHASE("gemm dW");
      product_add(in_w_.grad().middleRows(first * d, count * d), dout, x.transpose());
    }
    {
      CLAM_PHASE("bias grad");
      add_row_sums(in_b_.grad().col(0).segment(first * d, count * d), dout);
    }
    if (!dx) return;
    CLAM_PHASE("gemm dx");
    if (!accumulate) {
      ensure_shape(*dx, d, x.cols());
      product_into(*dx, w.transpose(), dout);
    } else {
      product_add(*dx, w.transpose(), dout);
    }
  }

  // Sequence b, head h of q, k, v for the short-sequence core: pointers to its first columns.
  template <class Q, class K, class V>
  static typename detail::AttentionCore<T>::Block block(const Q& q, const K& k, const V& v, Index h, Index b, Index dh, Index Lq,
                                                        Index Lk) {
    static_assert(Q::InnerStrideAtCompileTime == 1 && K::InnerStrideAtCompileTime == 1 && V::InnerStrideAtCompileTime == 1,
                  "the attention core reads head columns as contiguous values");
    return {q.data() + h * dh + b * Lq * q.outerStride(), q.outerStride(), k.data() + h * dh + b * Lk * k.outerStride(), k.outerStride(),
            v.data() + h * dh + b * Lk * v.outerStride(), v.outerStride(), dh, Lq, Lk};
  }

  static void check_layout(Index n, Index L, const char* what) {
    if (L <= 0 || n % L != 0)
      throw ShapeError(std::string("MultiHeadAttention: ") + what + " sequence length " + std::to_string(L) +
                       " does not divide " + std::to_string(n) + " columns");
  }

  // q, k, v: (d, columns) row blocks of the projection buffers.
  template <class Q, class K, class V>
  void attend(Cache& c, const Q& q, const K& k, const V& v, Mat<T>& y, const Context& ctx, Index Lq, Index Lk, const PaddingMask* pad,
              bool causal) const {
    check_layout(q.cols(), Lq, "query");
    check_layout(k.cols(), Lk, "key");
    const Index B = q.cols() / Lq, H = cfg_.heads, dh = cfg_.dim / H;
    if (k.cols() / Lk != B) throw ShapeError("MultiHeadAttention: query and memory hold different numbers of sequences");
    if (pad && (pad->rows() != Lk || pad->cols() != B))
      throw ShapeError("MultiHeadAttention: padding mask is " + detail::shape_str(pad->rows(), pad->cols()) + ", expected " +
                       detail::shape_str(Lk, B));
    const T scale = T(1) / std::sqrt(T(dh));
    ensure_shape(c.probs, Lk, Lq * H * B);
    ensure_shape(c.heads, cfg_.dim, q.cols());
    const bool use_drop = ctx.training && cfg_.dropout > 0;
    if (use_drop) {
      if (!ctx.rng) throw ConfigError("MultiHeadAttention: dropout in training needs Context::rng");
      ensure_shape(c.drop, Lk, Lq * H * B);
      // the whole mask at once: the stream of one draw per block in (b, h) order, as its blocks are contiguous
      detail::fill_dropout_mask(*ctx.rng, c.drop.data(), c.drop.size(), cfg_.dropout, T(1.0 / (1.0 - cfg_.dropout)));
    } else {
      c.drop.resize(0, 0);
    }
    CLAM_PHASE("attention core fwd");
    using Core = detail::AttentionCore<T>;
    if (Core::applies(dh, Lk)) {
      ensure_shape(c.packed, Core::packed_size(dh, Lk), 1);
      for (Index b = 0; b < B; ++b)
        for (Index h = 0; h < H; ++h) {
          const Index off = (b * H + h) * Lq * Lk;
          Core::forward(block(q, k, v, h, b, dh, Lq, Lk), scale, causal, pad ? pad->data() + b * Lk : nullptr, c.probs.data() + off,
                        use_drop ? c.drop.data() + off : nullptr, &c.heads(h * dh, b * Lq), c.heads.outerStride(), c.packed.data());
        }
    } else {
      const T ninf = -std::numeric_limits<T>::infinity();
      for (Index b = 0; b < B; ++b)
        for (Index h = 0; h < H; ++h) {
          auto P = c.probs.middleCols((b * H + h) * Lq, Lq);
          // Product first, then scale in place: `(A * B) * s` would evaluate A * B into a heap temporary.
          P.noalias() = k.block(h * dh, b * Lk, dh, Lk).transpose() * q.block(h * dh, b * Lq, dh, Lq);
          P *= scale;
          for (Index j = 0; j < Lq; ++j) {
            auto col = P.col(j);
            for (Index i = 0; i < Lk; ++i)
              if ((causal && i > j) || (pad && (*pad)(i, b))) col(i) = ninf;
            const T m = col.maxCoeff();
            if (m == ninf) {  // every key masked
              col.setZero();
              continue;
            }
            col.array() = (col.array() - m).exp();
            col /= col.sum();
          }
          if (use_drop) {
            ensure_shape(c.tmp, Lk, Lq);  // an expression operand would make the product allocate a temporary
            c.tmp = P.cwiseProduct(c.drop.middleCols((b * H + h) * Lq, Lq));
            c.heads.block(h * dh, b * Lq, dh, Lq).noalias() = v.block(h * dh, b * Lk, dh, Lk) * c.tmp;
          } else {
            c.heads.block(h * dh, b * Lq, dh, Lq).noalias() = v.block(h * dh, b * Lk, dh, Lk) * P;
          }
        }
    }
    typename Linear<T>::Cache lc;
    out_.forward(c.heads, y, lc, ctx);
  }

  // dq, dk, dv: row blocks of the gradient buffers, shaped like q, k, v; every element is written.
  template <class Q, class K, class V, class DQ, class DK, class DV>
  void attend_backward(Cache& c, const Q& q, const K& k, const V& v, DQ dq, DK dk, DV dv, const Mat<T>& dy, const Context& ctx,
                       Index Lq, Index Lk) {
    typename Linear<T>::Cache lc;
    out_.backward(c.heads, dy, dy, &c.dheads, lc, ctx);
    const Index B = q.cols() / Lq, H = cfg_.heads, dh = cfg_.dim / H;
    const T scale = T(1) / std::sqrt(T(dh));
    const bool use_drop = c.drop.size() > 0;
    CLAM_PHASE("attention core bwd");
    using Core = detail::AttentionCore<T>;
    if (Core::applies(dh, Lk)) {
      ensure_shape(c.packed, Core::packed_size(dh, Lk), 1);
      ensure_shape(c.scores, Core::padded_keys(Lk), Lq);
      for (Index b = 0; b < B; ++b)
        for (Index h = 0; h < H; ++h) {
          const Index off = (b * H + h) * Lq * Lk;
          Core::backward(block(q, k, v, h, b, dh, Lq, Lk), scale, c.probs.data() + off, use_drop ? c.drop.data() + off : nullptr,
                         &c.dheads(h * dh, b * Lq), c.dheads.outerStride(), &dq.coeffRef(h * dh, b * Lq), dq.outerStride(),
                         &dk.coeffRef(h * dh, b * Lk), dk.outerStride(), &dv.coeffRef(h * dh, b * Lk), dv.outerStride(), c.packed.data(),
                         c.scores.data());
        }
      return;
    }
    ensure_shape(c.scores, Lk, Lq);
    for (Index b = 0; b < B; ++b)
      for (Index h = 0; h < H; ++h) {
        const auto P = c.probs.middleCols((b * H + h) * Lq, Lq);
        const auto dO = c.dheads.block(h * dh, b * Lq, dh, Lq);
        if (use_drop) {
          const auto D = c.drop.middleCols((b * H + h) * Lq, Lq);
          ensure_shape(c.tmp, Lk, Lq);
          c.tmp = P.cwiseProduct(D);
          dv.block(h * dh, b * Lk, dh, Lk).noalias() = dO * c.tmp.transpose();
          c.scores.noalias() = v.block(h * dh, b * Lk, dh, Lk).transpose() * dO;
          c.scores.array() *= D.array();
        } else {
          dv.block(h * dh, b * Lk, dh, Lk).noalias() = dO * P.transpose();
          c.scores.noalias() = v.block(h * dh, b * Lk, dh, Lk).transpose() * dO;
        }
        // softmax backward per query column: dS = P * (dP - sum(P * dP))
        for (Index j = 0; j < Lq; ++j) {
          const T s = P.col(j).dot(c.scores.col(j));
          c.scores.col(j).array() = P.col(j).array() * (c.scores.col(j).array() - s);
        }
        dq.block(h * dh, b * Lq, dh, Lq).noalias() = k.block(h * dh, b * Lk, dh, Lk) * c.scores;
        dq.block(h * dh, b * Lq, dh, Lq) *= scale;
        dk.block(h * dh, b * Lk, dh, Lk).noalias() = q.block(h * dh, b * Lq, dh, Lq) * c.scores.transpose();
        dk.block(h * dh, b * Lk, dh, Lk) *= scale;
      }
  }

  Config cfg_;
  Param<T> in_w_, in_b_;
  Linear<T> out_;
};

}  // namespace clam
