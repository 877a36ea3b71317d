#pragma once
// ActPolicyHead: an ACT-style (Zhao et al. 2023) chunked policy head, a Layer.
//   input  (in_dim, B * memory_tokens): the observation as tokens, column b * M + j is token j of
//          sample b: an ImpalaEncoder's feature-map tokens for images, StateTokens for states;
//   output (chunk * out, B): column b holds the chunk's k predictions one after the other,
//          rows i * out .. i * out + out - 1 for step i: k latent actions (CLAM) or k actions
//          (baselines); RuntimePolicy reads (latent_dim * chunk) outputs in this order.
// Computation:
//   memory  = memory_proj(x) (Linear in_dim -> dim) + fixed sinusoidal positions of the M tokens
//             (1-D, or 2-D over a grid of width grid_width for feature maps; none when
//             memory_positions = false, e.g. for StateTokens whose biases are per token);
//   queries = k learned tokens + fixed 1-D sinusoidal positions of the k chunk steps;
//   h       = `layers` TransformerDecoderLayers (self-attention over the k queries, causal by
//             default as the paper's "causal transformer decoder", cross-attention to the memory,
//             feed-forward; post-norm);
//   y       = head(h) (Linear dim -> out per query), written straight into the (chunk * out, B)
//             output, which has the bytes of (out, B * chunk).
// Deployed (Context::fixed_weights, what RuntimePolicy passes): the same values by fewer FLOPs,
// the memory projection folded into the layers' keys and values (forward_folded).
// Defaults: chunk 5 (the paper's, 1 s at 5 Hz) and width 512 (its "k x 512" queries); heads 8,
// ff 2048, 3 layers, dropout 0.1 and ReLU are ACT-like choices, not the paper's.
// Parameter names: memory_proj.*, queries (dim, chunk), decoder.layers.<i>.* (the names of
// nn.TransformerDecoderLayer), head.*.
#include <string>
#include <vector>

#include "../core/error.hpp"
#include "../core/gemm.hpp"
#include "../core/layer.hpp"
#include "linear.hpp"
#include "sinusoidal_embedding.hpp"
#include "transformer_decoder_layer.hpp"

namespace clam {

template <class T = float>
class ActPolicyHead {
 public:
  using Scalar = T;
  using Block = TransformerDecoderLayer<T>;
  struct Config {
    Index in_dim = 0, memory_tokens = 0;  // observation tokens: width and count per sample
    bool memory_positions = true;         // add fixed sinusoidal positions to the memory tokens
    Index grid_width = 0;                 // > 0: the tokens are a feature map of this width (2-D positions)
    Index chunk = 5, out = 0;             // k predictions of width out
    Index dim = 512, heads = 8, ff_dim = 2048, layers = 3;
    double dropout = 0.1;
    FfnActivation activation = FfnActivation::relu;
    bool norm_first = false;
    bool causal = true;  // step i of the chunk attends to steps <= i
    double norm_eps = 1e-5;
    double query_init_std = 0.02;
  };
  struct Cache {
    std::vector<typename Block::Cache> layers;
    std::vector<Mat<T>> out;  // output of every decoder layer, (dim, B * chunk)
    Mat<T> mem, q;            // memory tokens (dim, B * M), query tokens (dim, B * chunk)
    Mat<T> dmem, g[2];
    // Context::fixed_weights (a deployed head, RuntimePolicy): the memory's affine map folded into
    // every layer's keys and values, rows [2 dim i, 2 dim (i + 1)) of kv = kv_weight x + kv_offset
    // for layer i, and the first layer's self-attention half, which sees only the constant queries,
    // computed once (first_h1, first_q: one sample's residual stream and projected queries).
    bool folded = false, last_forward_folded = false;  // the latter: backward has nothing to work on
    Mat<T> kv_weight, kv_offset, first_h1, first_q;  // (2 dim layers, in_dim), (2 dim layers, M), (dim, k) x 2
    Mat<T> kv, h1, qp;                                // per call: (2 dim layers, B M), (dim, B k) x 2
  };

  explicit ActPolicyHead(const Config& c)
      : cfg_(checked(c)),
        memory_proj_(typename Linear<T>::Config{c.in_dim, c.dim}),
        queries_(c.dim, c.chunk),
        head_(typename Linear<T>::Config{c.dim, c.out}),
        query_pos_(sinusoidal_table<T>(c.dim, c.chunk)) {
    for (Index i = 0; i < c.layers; ++i)
      layers_.emplace_back(typename Block::Config{c.dim, c.heads, c.ff_dim, c.dropout, c.activation, c.norm_first, c.causal, c.norm_eps});
    if (c.memory_positions)
      memory_pos_ = c.grid_width > 0 ? sinusoidal_table_2d<T>(c.dim, c.memory_tokens / c.grid_width, c.grid_width)
                                     : sinusoidal_table<T>(c.dim, c.memory_tokens);
  }
  Index in_features() const { return cfg_.in_dim; }
  Index out_features() const { return cfg_.chunk * cfg_.out; }
  Index chunk() const { return cfg_.chunk; }
  const Config& config() const { return cfg_; }

  template <class V>
  void visit_params(V&& v) {
    visit_scoped(memory_proj_, "memory_proj", v);
    v("queries", queries_);
    for (std::size_t i = 0; i < layers_.size(); ++i) visit_scoped(layers_[i], "decoder.layers." + std::to_string(i), v);
    visit_scoped(head_, "head", v);
  }
  void init(Rng& rng) {
    memory_proj_.init(rng);
    fill_normal(queries_.value(), rng, 0.0, cfg_.query_init_std);
    for (auto& l : layers_) l.init(rng);
    head_.init(rng);
  }

  void forward(const Mat<T>& x, Mat<T>& y, Cache& c, const Context& ctx) const {
    c.last_forward_folded = ctx.fixed_weights && !ctx.training;
    if (c.last_forward_folded) return forward_folded(x, y, c, ctx);
    const Index M = cfg_.memory_tokens, k = cfg_.chunk, B = samples(x);
    ensure_shape(c.mem, cfg_.dim, x.cols());
    memory_proj_.apply(x, c.mem);
    if (cfg_.memory_positions)
      for (Index b = 0; b < B; ++b) c.mem.middleCols(b * M, M) += memory_pos_;
    ensure_shape(c.q, cfg_.dim, B * k);
    for (Index b = 0; b < B; ++b) c.q.middleCols(b * k, k) = queries_.value() + query_pos_;
    const Context dctx = ctx.with_layout(k, M);
    const std::size_t n = layers_.size();
    c.layers.resize(n);
    c.out.resize(n);
    const Mat<T>* in = &c.q;
    for (std::size_t i = 0; i < n; ++i) {
      layers_[i].forward(*in, c.mem, c.out[i], c.layers[i], dctx);
      in = &c.out[i];
    }
    ensure_shape(y, out_features(), B);
    MatMap<T> ym(y.data(), cfg_.out, B * k);
    head_.apply(*in, ym);
  }

  void backward(const Mat<T>& x, const Mat<T>&, const Mat<T>& dy, Mat<T>* dx, Cache& c, const Context& ctx) {
    if (c.last_forward_folded)
      throw ConfigError("ActPolicyHead::backward: the last forward ran with Context::inference (fixed weights), which keeps "
                        "nothing for a backward pass; run it with Context::train or Context::eval");
    const Index M = cfg_.memory_tokens, k = cfg_.chunk, B = samples(x);
    const std::size_t n = layers_.size();
    const ConstMatMap<T> g(dy.data(), cfg_.out, B * k);
    head_.weight().grad().noalias() += g * c.out[n - 1].transpose();
    head_.bias().grad().col(0) += g.rowwise().sum();
    ensure_shape(c.g[0], cfg_.dim, B * k);
    c.g[0].noalias() = head_.weight().value().transpose() * g;
    ensure_shape(c.dmem, cfg_.dim, x.cols());
    c.dmem.setZero();
    const Context dctx = ctx.with_layout(k, M);
    int buf = 0;
    for (std::size_t i = n; i-- > 0;) {
      const Mat<T>& in = i == 0 ? c.q : c.out[i - 1];
      layers_[i].backward(in, c.mem, c.out[i], c.g[buf], &c.g[buf ^ 1], &c.dmem, c.layers[i], dctx);
      buf ^= 1;
    }
    for (Index b = 0; b < B; ++b) queries_.grad() += c.g[buf].middleCols(b * k, k);
    memory_proj_.weight().grad().noalias() += c.dmem * x.transpose();
    memory_proj_.bias().grad().col(0) += c.dmem.rowwise().sum();
    if (!dx) return;
    ensure_shape(*dx, cfg_.in_dim, x.cols());
    dx->noalias() = memory_proj_.weight().value().transpose() * c.dmem;
  }

 private:
  // The forward of a head whose weights stay fixed (Context::fixed_weights), the same values up to
  // float rounding. Every layer's cross-attention keys and values are an affine map of the
  // memory, itself affine in the input tokens x: [k; v] = W_kv (W_m x + b_m + P) + b_kv, so
  // (W_kv W_m) and (W_kv (b_m + P) + b_kv) are computed once and each call makes one product of
  // in_dim-wide tokens instead of the memory projection plus a (2 dim x dim) product per layer (the
  // image policy: 32-wide CNN tokens against 512-wide keys, 16x fewer FLOPs for the keys and
  // values, 376 -> 174 MFLOP for the whole act()). The first layer's self-attention sees the
  // learned queries only, so its result is computed once too.
  void forward_folded(const Mat<T>& x, Mat<T>& y, Cache& c, const Context& ctx) const {
    const Index M = cfg_.memory_tokens, k = cfg_.chunk, B = samples(x), d = cfg_.dim;
    const Context dctx = ctx.with_layout(k, M);
    const std::size_t n = layers_.size();
    c.layers.resize(n);
    c.out.resize(n);
    if (!c.folded) fold(c, dctx);
    ensure_shape(c.kv, 2 * d * Index(n), B * M);
    for (Index b = 0; b < B; ++b) c.kv.middleCols(b * M, M) = c.kv_offset;
    product_add(c.kv, c.kv_weight, x);
    ensure_shape(c.h1, d, B * k);
    ensure_shape(c.qp, d, B * k);
    for (Index b = 0; b < B; ++b) {
      c.h1.middleCols(b * k, k) = c.first_h1;
      c.qp.middleCols(b * k, k) = c.first_q;
    }
    const Mat<T>* in = nullptr;
    for (std::size_t i = 0; i < n; ++i) {
      const auto kv = c.kv.middleRows(2 * d * Index(i), 2 * d);
      if (i == 0) {
        layers_[0].forward_projected(c.h1, c.qp, kv, c.out[0], c.layers[0], dctx);
      } else {
        const Mat<T>& query_in = layers_[i].self_attention_half(*in, c.layers[i], dctx);
        layers_[i].cross_attention().project_queries(query_in, c.qp);
        layers_[i].forward_projected(c.layers[i].h1, c.qp, kv, c.out[i], c.layers[i], dctx);
      }
      in = &c.out[i];
    }
    ensure_shape(y, out_features(), B);
    MatMap<T> ym(y.data(), cfg_.out, B * k);
    head_.apply(*in, ym);
  }
  // The tables of forward_folded, once per cache.
  void fold(Cache& c, const Context& dctx) const {
    const Index d = cfg_.dim, L = Index(layers_.size());
    Mat<T> offset = memory_proj_.bias().value().col(0).replicate(1, cfg_.memory_tokens);
    if (cfg_.memory_positions) offset += memory_pos_;
    c.kv_weight.resize(2 * d * L, cfg_.in_dim);
    c.kv_offset.resize(2 * d * L, cfg_.memory_tokens);
    for (Index i = 0; i < L; ++i)
      layers_[static_cast<std::size_t>(i)].cross_attention().fold_memory_map(memory_proj_.weight().value(), offset,
                                                                             c.kv_weight.middleRows(2 * d * i, 2 * d),
                                                                             c.kv_offset.middleRows(2 * d * i, 2 * d));
    const Mat<T> q = queries_.value() + query_pos_;  // one sample's queries
    typename Block::Cache first;
    const Mat<T>& query_in = layers_[0].self_attention_half(q, first, dctx);
    c.first_h1 = first.h1;
    layers_[0].cross_attention().project_queries(query_in, c.first_q);
    c.folded = true;
  }

  static const Config& checked(const Config& c) {
    auto need = [](bool ok, const std::string& m) { require(ok, "ActPolicyHead: " + m); };
    need(c.in_dim > 0 && c.memory_tokens > 0, "in_dim and memory_tokens must be positive (got " + std::to_string(c.in_dim) + ", " +
                                                  std::to_string(c.memory_tokens) + ")");
    need(c.chunk > 0 && c.out > 0, "chunk and out must be positive (got " + std::to_string(c.chunk) + ", " + std::to_string(c.out) + ")");
    need(c.layers >= 1, "layers must be at least 1 (got " + std::to_string(c.layers) + ")");
    need(c.grid_width >= 0 && (c.grid_width == 0 || c.memory_tokens % c.grid_width == 0),
         "memory_tokens " + std::to_string(c.memory_tokens) + " must be a whole number of grid rows of width " + std::to_string(c.grid_width));
    need(!c.memory_positions || c.grid_width == 0 || c.dim % 4 == 0, "2-D memory positions need dim divisible by 4 (got " +
                                                                          std::to_string(c.dim) + ")");
    return c;  // dim, heads, ff_dim and dropout are checked by the decoder layers
  }
  Index samples(const Mat<T>& x) const {
    if (x.rows() != cfg_.in_dim || x.cols() % cfg_.memory_tokens != 0)
      throw ShapeError("ActPolicyHead: input is " + detail::shape_str(x.rows(), x.cols()) + ", expected " + std::to_string(cfg_.in_dim) +
                       " rows and a multiple of memory_tokens " + std::to_string(cfg_.memory_tokens) + " columns");
    return x.cols() / cfg_.memory_tokens;
  }

  Config cfg_;
  Linear<T> memory_proj_;
  Param<T> queries_;
  std::vector<Block> layers_;
  Linear<T> head_;
  Mat<T> query_pos_, memory_pos_;  // fixed tables, not parameters
};

}  // namespace clam
