#pragma once
// StVivitFdm: the ST-ViViT latent FDM g(o_{t+1} | o_{t-H..t}, z) over image frames, a Layer.
//   input  [context frames ((H + 1) * h*w*c rows); z (latent_dim rows)], B columns: what
//          LatentActionModel::predict_next builds. o_{t+1} is not among the inputs, so the FDM
//          cannot see its target whatever its attention does.
//   tokens FramePatchTokens over the H + 1 context frames (patches only, no CLS), learned
//          space-time positions; z -> Linear(latent -> dim): one memory token per sample
//   body   N_D SpaceTimeDecoderBlocks: spatial attention, causal temporal attention (frame t sees
//          frames <= t: scores of later frames are -inf), cross-attention to the latent-action
//          memory, feed-forward; skip, dropout and post-norm LayerNorm each (the paper's decoder
//          block). With one memory token each block injects a learned affine function of z into
//          every token, so z conditions all N_D blocks and dL/dz flows back through all of them.
//   output the patch tokens of the last context frame o_t -> PatchUnembedding (Linear(dim ->
//          P*P*c) per token, patches put back in raster order) -> o_hat_{t+1}, h*w*c pixels.
// Parameter names: tokens.{patch_embed.proj.*, pos_embedding}, latent_embed.*,
// decoder.layers.<i>.<SpaceTimeDecoderBlock names>, head.proj.*.
#include <string>
#include <vector>

#include "../core/error.hpp"
#include "../core/layer.hpp"
#include "../data/frame_store.hpp"
#include "../nn/frame_patch_tokens.hpp"
#include "../nn/linear.hpp"
#include "../nn/patch_unembedding.hpp"
#include "../nn/space_time_decoder_block.hpp"
#include "transformer_variant.hpp"  // detail::check_transformer_sizes

namespace clam {

template <class T = float>
class StVivitFdm {
 public:
  using Scalar = T;
  using Block = SpaceTimeDecoderBlock<T>;
  struct Config {
    Index height = 64, width = 64, channels = 3, patch = 16;
    Index context = 1;  // context frames o_{t-H} .. o_t: context + 1
    Index latent_dim = 0;
    Index dim = 256, heads = 4, ff_dim = 2048, layers = 3;
    double dropout = 0.1;
    FfnActivation activation = FfnActivation::gelu;
    bool norm_first = false;
    double norm_eps = 1e-5;
  };
  struct Cache {
    typename FramePatchTokens<T>::Cache tok;
    typename PatchUnembedding<T>::Cache un;
    std::vector<typename Block::Cache> layers;
    std::vector<Mat<T>> out;     // output of each decoder block, (dim, B * L)
    Mat<T> z, tokens, mem, last;  // latent (latent, B), tokens, memory (dim, B), o_t's patch tokens (dim, B * np)
    Mat<T> dlast, dh, g[2], dmem;
  };

  explicit StVivitFdm(const Config& c)
      : cfg_(checked(c)),
        tok_(typename FramePatchTokens<T>::Config{c.height, c.width, c.channels, c.patch, c.context + 1, c.dim, 0}),
        zemb_(typename Linear<T>::Config{c.latent_dim, c.dim}),
        head_(typename PatchUnembedding<T>::Config{c.height, c.width, c.channels, c.patch, c.dim}) {
    layers_.reserve(static_cast<std::size_t>(c.layers));
    for (Index i = 0; i < c.layers; ++i)
      layers_.emplace_back(typename Block::Config{c.dim, c.heads, c.ff_dim, tok_.tokens_per_frame(), c.dropout, c.activation, c.norm_first,
                                                  true, c.norm_eps});
  }

  Index in_features() const { return tok_.in_features() + cfg_.latent_dim; }
  Index out_features() const { return head_.out_features(); }
  FrameShape frame_shape() const { return {cfg_.height, cfg_.width, cfg_.channels}; }
  Index tokens() const { return tok_.tokens(); }  // per sample: (context + 1) * patches
  const Config& config() const { return cfg_; }

  template <class V>
  void visit_params(V&& v) {
    visit_scoped(tok_, "tokens", v);
    visit_scoped(zemb_, "latent_embed", v);
    for (std::size_t i = 0; i < layers_.size(); ++i) visit_scoped(layers_[i], "decoder.layers." + std::to_string(i), v);
    visit_scoped(head_, "head", v);
  }
  void init(Rng& rng) {
    tok_.init(rng);
    zemb_.init(rng);
    for (auto& l : layers_) l.init(rng);
    head_.init(rng);
  }

  void forward(const Mat<T>& x, Mat<T>& y, Cache& c, const Context& ctx) const {
    check(x);
    const Index B = x.cols(), L = tokens(), n = static_cast<Index>(layers_.size());
    const Context ic = ctx.with_layout(L, 1);
    tok_.embed(x.data(), B, x.rows(), c.tokens, c.tok);  // the context rows only
    ensure_shape(c.z, cfg_.latent_dim, B);
    c.z = x.bottomRows(cfg_.latent_dim);
    ensure_shape(c.mem, cfg_.dim, B);
    zemb_.apply(c.z, c.mem);
    c.layers.resize(layers_.size());
    c.out.resize(layers_.size());
    const Mat<T>* in = &c.tokens;
    for (Index i = 0; i < n; ++i) {
      layers_[static_cast<std::size_t>(i)].forward(*in, c.mem, c.out[static_cast<std::size_t>(i)], c.layers[static_cast<std::size_t>(i)], ic);
      in = &c.out[static_cast<std::size_t>(i)];
    }
    last_frame_tokens(c.out.back(), B, c.last);
    head_.forward(c.last, y, c.un, ic);
  }
  void backward(const Mat<T>& x, const Mat<T>& y, const Mat<T>& dy, Mat<T>* dx, Cache& c, const Context& ctx) {
    const Index B = x.cols(), L = tokens(), n = static_cast<Index>(layers_.size()), np = tok_.num_patches();
    const Context ic = ctx.with_layout(L, 1);
    head_.backward(c.last, y, dy, &c.dlast, c.un, ic);
    const Mat<T>& h = c.out.back();
    ensure_shape(c.dh, cfg_.dim, h.cols());
    c.dh.setZero();
    for (Index b = 0; b < B; ++b) c.dh.middleCols(b * L + L - np, np) = c.dlast.middleCols(b * np, np);
    ensure_shape(c.dmem, cfg_.dim, B);
    c.dmem.setZero();  // the decoder blocks ADD their memory gradients
    const Mat<T>* g = &c.dh;
    int buf = 0;
    for (Index i = n; i-- > 0;) {
      const auto k = static_cast<std::size_t>(i);
      const Mat<T>& in = i == 0 ? c.tokens : c.out[k - 1];
      layers_[k].backward(in, c.mem, c.out[k], *g, &c.g[buf], &c.dmem, c.layers[k], ic);
      g = &c.g[buf];
      buf ^= 1;
    }
    zemb_.weight().grad().noalias() += c.dmem * c.z.transpose();
    zemb_.bias().grad().col(0) += c.dmem.rowwise().sum();
    if (dx) ensure_shape(*dx, in_features(), B);
    tok_.embed_backward(*g, dx ? dx->data() : nullptr, B, in_features(), c.tok);
    if (dx) dx->bottomRows(cfg_.latent_dim).noalias() = zemb_.weight().value().transpose() * c.dmem;
  }

 private:
  // The patch tokens of frame o_t (the last context frame) of every sample, (dim, B * np).
  void last_frame_tokens(const Mat<T>& h, Index B, Mat<T>& out) const {
    const Index L = tokens(), np = tok_.num_patches();
    ensure_shape(out, cfg_.dim, B * np);
    for (Index b = 0; b < B; ++b) out.middleCols(b * np, np) = h.middleCols(b * L + L - np, np);
  }
  static const Config& checked(const Config& c) {
    PatchGrid{c.height, c.width, c.channels, c.patch}.validate("StVivitFdm");
    detail::check_transformer_sizes("StVivitFdm", c.height * c.width * c.channels, c.context, c.dim, c.heads, c.ff_dim, c.layers, c.dropout,
                                    c.norm_eps);
    if (c.latent_dim <= 0) throw ConfigError("StVivitFdm: latent_dim must be positive (got " + std::to_string(c.latent_dim) + ")");
    return c;
  }
  void check(const Mat<T>& x) const {
    if (x.rows() != in_features())
      throw ShapeError("StVivitFdm: input has " + std::to_string(x.rows()) + " rows, expected (context + 1) frames of " +
                       frame_shape().str() + " + latent_dim = " + std::to_string(in_features()));
  }

  Config cfg_;
  FramePatchTokens<T> tok_;
  Linear<T> zemb_;
  std::vector<Block> layers_;
  PatchUnembedding<T> head_;
};

static_assert(Layer<StVivitFdm<float>>);

}  // namespace clam
