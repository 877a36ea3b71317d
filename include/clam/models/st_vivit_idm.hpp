#pragma once
// StVivitIdm: the ST-ViViT latent IDM f(z_e | o_{t-H..t}, o_{t+1}) over image frames (the
// paper's "CLAM Model Architectures"), a Layer.
//   input  the window ((H + 2) * h*w*c, B), oldest frame first (WindowSampler)
//   tokens FramePatchTokens: each frame cut into P x P patches (64x64x3, P = 16: 16 patches),
//          each linearly embedded, a learned CLS token per frame, learned space-time positions
//   body   N_E SpaceTimeBlocks (spatial attention within each frame, temporal attention across
//          frames per token position, feed-forward; skip, dropout and post-norm LayerNorm each)
//   z_e    Linear(dim -> out) on the CLS token of the LAST frame, o_{t+1}.
// Why that CLS token: the paper reads a latent action per time step from that step's CLS token;
// the action a_t is the one that produced o_{t+1}, so z_t belongs to frame t+1. The encoder's
// temporal attention is not causal by default, so every CLS token sees every frame after one
// block; with `causal = true` (frame t sees frames <= t) the CLS of o_{t+1} is the only one that
// sees both o_t and o_{t+1}, so the same choice stays right there.
// Parameter names: tokens.{patch_embed.proj.*, cls_token, pos_embedding},
// encoder.layers.<i>.<SpaceTimeBlock names>, head.*.
#include <string>

#include "../core/error.hpp"
#include "../core/layer.hpp"
#include "../data/frame_store.hpp"
#include "../nn/frame_patch_tokens.hpp"
#include "../nn/linear.hpp"
#include "../nn/repeat.hpp"
#include "../nn/space_time_block.hpp"
#include "transformer_variant.hpp"  // detail::token_of, detail::check_transformer_sizes

namespace clam {

template <class T = float>
class StVivitIdm {
 public:
  using Scalar = T;
  using Encoder = Stack<SpaceTimeBlock<T>>;
  struct Config {
    Index height = 64, width = 64, channels = 3, patch = 16;
    Index context = 1;  // frames o_{t-H} .. o_t, o_{t+1}: context + 2
    Index out = 0;      // z_e width (the quantizer's input width)
    Index dim = 256, heads = 4, ff_dim = 2048, layers = 3;
    double dropout = 0.1;
    FfnActivation activation = FfnActivation::gelu;
    bool norm_first = false;  // post-norm, as the paper
    double norm_eps = 1e-5;
    bool causal = false;      // temporal attention: frame t sees frames <= t only
  };
  struct Cache {
    typename FramePatchTokens<T>::Cache tok;
    typename Encoder::Cache enc;
    Mat<T> tokens, h;    // encoder input and output, (dim, B * L)
    Mat<T> dh, dtokens;  // backward
  };

  explicit StVivitIdm(const Config& c)
      : cfg_(checked(c)),
        tok_(typename FramePatchTokens<T>::Config{c.height, c.width, c.channels, c.patch, c.context + 2, c.dim, 1}),
        enc_(typename Encoder::Config{c.layers, typename SpaceTimeBlock<T>::Config{c.dim, c.heads, c.ff_dim, tok_.tokens_per_frame(), c.dropout,
                                                                                    c.activation, c.norm_first, c.causal, c.norm_eps}}),
        head_(typename Linear<T>::Config{c.dim, c.out}) {}

  Index in_features() const { return tok_.in_features(); }
  Index out_features() const { return cfg_.out; }
  FrameShape frame_shape() const { return {cfg_.height, cfg_.width, cfg_.channels}; }
  Index tokens() const { return tok_.tokens(); }  // per sample: (context + 2) * (patches + 1)
  const Config& config() const { return cfg_; }

  template <class V>
  void visit_params(V&& v) {
    visit_scoped(tok_, "tokens", v);
    visit_scoped(enc_, "encoder.layers", v);
    visit_scoped(head_, "head", v);
  }
  void init(Rng& rng) {
    tok_.init(rng);
    enc_.init(rng);
    head_.init(rng);
  }

  void forward(const Mat<T>& x, Mat<T>& y, Cache& c, const Context& ctx) const {
    check(x);
    const Index L = tokens();
    const Context ic = ctx.with_layout(L);
    tok_.forward(x, c.tokens, c.tok, ic);
    enc_.forward(c.tokens, c.h, c.enc, ic);
    ensure_shape(y, cfg_.out, x.cols());
    head_.apply(detail::token_of<T>(static_cast<const Mat<T>&>(c.h), L - 1, L), y);  // CLS of o_{t+1}
  }
  void backward(const Mat<T>& x, const Mat<T>&, const Mat<T>& dy, Mat<T>* dx, Cache& c, const Context& ctx) {
    const Index L = tokens();
    const Context ic = ctx.with_layout(L);
    ensure_shape(c.dh, cfg_.dim, c.h.cols());
    c.dh.setZero();  // only the CLS token of o_{t+1} feeds the head
    head_.backward(detail::token_of<T>(static_cast<const Mat<T>&>(c.h), L - 1, L), dy, detail::token_of<T>(c.dh, L - 1, L));
    enc_.backward(c.tokens, c.h, c.dh, &c.dtokens, c.enc, ic);
    tok_.backward(x, c.tokens, c.dtokens, dx, c.tok, ic);
  }

 private:
  static const Config& checked(const Config& c) {
    PatchGrid{c.height, c.width, c.channels, c.patch}.validate("StVivitIdm");
    detail::check_transformer_sizes("StVivitIdm", c.height * c.width * c.channels, c.context, c.dim, c.heads, c.ff_dim, c.layers, c.dropout,
                                    c.norm_eps);
    if (c.out <= 0) throw ConfigError("StVivitIdm: out must be positive (got " + std::to_string(c.out) + ")");
    return c;
  }
  void check(const Mat<T>& x) const {
    if (x.rows() != in_features())
      throw ShapeError("StVivitIdm: input has " + std::to_string(x.rows()) + " rows, expected (context + 2) frames of " +
                       frame_shape().str() + " = " + std::to_string(in_features()));
  }

  Config cfg_;
  FramePatchTokens<T> tok_;
  Encoder enc_;
  Linear<T> head_;
};

static_assert(Layer<StVivitIdm<float>>);

}  // namespace clam
