#pragma once
// The Transformer variant of CLAM (paper appendix, "Transformer CLAM Model Hyperparameters"):
// 3 encoder layers (IDM) and 3 decoder layers (FDM), model dim 256, feed-forward 2048, 4 heads,
// dropout 0.1, post-norm, GELU, learned positional embedding. The action decoder (and the stage-2
// latent policy) stay the MLPs of the MLP variant, so everything downstream of z is shared.
//
//   IDM  TransformerIdm: window ((H + 2) * obs_dim, B) -> H + 2 frame tokens (a shared Linear
//        obs_dim -> dim on the reinterpreted (obs_dim, (H + 2) * B) buffer, no copy) + one learned
//        CLS token, + learned positions -> N post-norm encoder layers -> Linear(CLS) -> z_e.
//        Why a CLS token rather than the last frame token (o_{t+1}): z must summarise the
//        *transition*, not one frame; a dedicated token attends to all frames symmetrically and
//        does not have to keep o_{t+1}'s own content in the same residual stream (the paper's
//        ST-ViViT reads z from a CLS token too). `cls_token = false` reads the last token instead.
//   FDM  TransformerFdm: [context frames ((H + 1) * obs_dim); z (latent)] -> H + 1 frame tokens +
//        one learned query token (+ learned positions), and z -> one memory token (its own Linear
//        latent -> dim) -> N post-norm TransformerDecoderLayers: self-attention over the frame
//        tokens (not causal: every frame is context, the target o_{t+1} is not among the inputs),
//        cross-attention to the latent-action memory, feed-forward -> Linear(query token) -> o_{t+1}.
//        This is the paper's form (its decoder blocks cross-attend to the latent actions). With one
//        memory token the attention weights are trivially 1, so each layer's cross-attention
//        injects a learned affine function of z into every token: z conditions all N layers
//        rather than only the input, and the gradient dL/dz (which trains the IDM) flows through
//        all of them. `query_token = false` predicts from the last context frame (o_t) instead.
// Parameter names follow a PyTorch module with these attributes: idm: embed.{weight,bias},
// cls_token, pos_embedding, encoder.layers.<i>.<nn.TransformerEncoderLayer names>, head.*;
// fdm: embed.*, cls_token (the query token), pos_embedding, latent_embed.*,
// decoder.layers.<i>.<nn.TransformerDecoderLayer names>, head.*.
#include <string>
#include <vector>

#include "../core/error.hpp"
#include "../core/layer.hpp"
#include "../nn/feed_forward.hpp"
#include "../nn/frame_tokens.hpp"
#include "../nn/linear.hpp"
#include "../nn/repeat.hpp"
#include "../nn/transformer_decoder_layer.hpp"
#include "../nn/transformer_encoder_layer.hpp"
#include "latent_action_model.hpp"
#include "mlp_variant.hpp"

namespace clam {

namespace detail {
// Shared validation of the transformer sizes; `who` names the model, the message names the field.
inline void check_transformer_sizes(const char* who, Index obs_dim, Index context, Index dim, Index heads, Index ff_dim, Index layers,
                                    double dropout, double norm_eps) {
  auto need = [&](bool ok, const std::string& m) {
    if (!ok) throw ConfigError(std::string(who) + ": " + m);
  };
  need(obs_dim > 0, "obs_dim must be positive (got " + std::to_string(obs_dim) + ")");
  need(context >= 0, "context must be >= 0 (got " + std::to_string(context) + ")");
  need(dim > 0, "dim must be positive (got " + std::to_string(dim) + ")");
  need(heads > 0, "heads must be positive (got " + std::to_string(heads) + ")");
  need(dim % heads == 0, "dim (" + std::to_string(dim) + ") must be a multiple of heads (" + std::to_string(heads) + ")");
  need(ff_dim > 0, "ff_dim must be positive (got " + std::to_string(ff_dim) + ")");
  need(layers >= 1, "layers must be at least 1 (got " + std::to_string(layers) + ")");
  need(dropout >= 0 && dropout < 1, "dropout must be in [0, 1) (got " + std::to_string(dropout) + ")");
  need(norm_eps > 0, "norm_eps must be positive");
}
template <class T>
using StridedCols = Eigen::Map<const Mat<T>, 0, Eigen::OuterStride<>>;
template <class T>
using MutStridedCols = Eigen::Map<Mat<T>, 0, Eigen::OuterStride<>>;
// Token t of every sequence of a (d, L * B) token matrix, as a (d, B) view.
template <class T>
StridedCols<T> token_of(const Mat<T>& h, Index t, Index L) {
  return StridedCols<T>(h.data() + t * h.rows(), h.rows(), h.cols() / L, Eigen::OuterStride<>(L * h.rows()));
}
template <class T>
MutStridedCols<T> token_of(Mat<T>& h, Index t, Index L) {
  return MutStridedCols<T>(h.data() + t * h.rows(), h.rows(), h.cols() / L, Eigen::OuterStride<>(L * h.rows()));
}
// A Transformer layer's Config (encoder or decoder layer) from an IDM / FDM Config: not causal
// (every frame is context; the target o_{t+1} is never among the FDM's inputs).
template <class LayerConfig, class C>
LayerConfig transformer_block(const C& c) {
  return {.dim = c.dim, .heads = c.heads, .ff_dim = c.ff_dim, .dropout = c.dropout, .activation = c.activation,
          .norm_first = c.norm_first, .causal = false, .norm_eps = c.norm_eps};
}
}  // namespace detail

// ---------------------------------------------------------------------------------------------
// IDM: f(z_e | o_{t-H..t}, o_{t+1}).
template <class T = float>
class TransformerIdm {
 public:
  using Scalar = T;
  using Encoder = Stack<TransformerEncoderLayer<T>>;
  struct Config {
    Index obs_dim = 0, context = 1;  // input rows: (context + 2) * obs_dim
    Index out = 0;                   // z_e width (the quantizer's input width)
    Index dim = 256, heads = 4, ff_dim = 2048, layers = 3;
    double dropout = 0.1;
    FfnActivation activation = FfnActivation::gelu;
    bool norm_first = false;  // post-norm, as the paper
    double norm_eps = 1e-5;
    bool cls_token = true;    // read z from a learned summary token (else from the o_{t+1} token)
  };
  struct Cache {
    typename FrameTokens<T>::Cache tok;
    typename Encoder::Cache enc;
    Mat<T> tokens, h;    // encoder input and output, (dim, L * B)
    Mat<T> dh, dtokens;  // backward
  };

  explicit TransformerIdm(const Config& c)
      : cfg_(checked(c)),
        tok_({.frame_dim = c.obs_dim, .frames = c.context + 2, .dim = c.dim, .cls = c.cls_token ? 1 : 0}),
        enc_({.count = c.layers, .block = detail::transformer_block<typename TransformerEncoderLayer<T>::Config>(c)}),
        head_({.in = c.dim, .out = c.out}) {}

  Index in_features() const { return (cfg_.context + 2) * cfg_.obs_dim; }
  Index out_features() const { return cfg_.out; }
  Index tokens() const { return tok_.tokens(); }
  const Config& config() const { return cfg_; }

  template <class V>
  void visit_params(V&& v) {
    tok_.visit_params(v);  // embed.*, cls_token, pos_embedding at this level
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
    head_.apply(detail::token_of<T>(static_cast<const Mat<T>&>(c.h), L - 1, L), y);
  }
  void backward(const Mat<T>& x, const Mat<T>&, const Mat<T>& dy, Mat<T>* dx, Cache& c, const Context& ctx) {
    const Index L = tokens();
    const Context ic = ctx.with_layout(L);
    ensure_shape(c.dh, cfg_.dim, c.h.cols());
    c.dh.setZero();  // only the summary token feeds the head
    head_.backward(detail::token_of<T>(static_cast<const Mat<T>&>(c.h), L - 1, L), dy, detail::token_of<T>(c.dh, L - 1, L));
    enc_.backward(c.tokens, c.h, c.dh, &c.dtokens, c.enc, ic);
    tok_.backward(x, c.tokens, c.dtokens, dx, c.tok, ic);
  }

 private:
  static const Config& checked(const Config& c) {
    detail::check_transformer_sizes("TransformerIdm", c.obs_dim, c.context, c.dim, c.heads, c.ff_dim, c.layers, c.dropout, c.norm_eps);
    if (c.out <= 0) throw ConfigError("TransformerIdm: out must be positive (got " + std::to_string(c.out) + ")");
    return c;
  }
  void check(const Mat<T>& x) const {
    if (x.rows() != in_features())
      throw ShapeError("TransformerIdm: input has " + std::to_string(x.rows()) + " rows, expected (context + 2) * obs_dim = " +
                       std::to_string(in_features()));
  }

  Config cfg_;
  FrameTokens<T> tok_;
  Encoder enc_;
  Linear<T> head_;
};

// ---------------------------------------------------------------------------------------------
// FDM: g(o_{t+1} | o_{t-H..t}, z). Input rows: (context + 1) * obs_dim frames, then latent_dim.
template <class T = float>
class TransformerFdm {
 public:
  using Scalar = T;
  using Decoder = MemoryStack<TransformerDecoderLayer<T>>;
  struct Config {
    Index obs_dim = 0, context = 1, latent_dim = 0;
    Index dim = 256, heads = 4, ff_dim = 2048, layers = 3;
    double dropout = 0.1;
    FfnActivation activation = FfnActivation::gelu;
    bool norm_first = false;
    double norm_eps = 1e-5;
    bool query_token = true;  // predict from a learned query token (else from the o_t token)
  };
  struct Cache {
    typename FrameTokens<T>::Cache tok;
    typename Decoder::Cache dec;
    Mat<T> frames, z, tokens, mem, h;  // inputs split, frame tokens, latent memory (dim, B), decoder output
    Mat<T> dh, dmem, dtokens, dframes;
  };

  explicit TransformerFdm(const Config& c)
      : cfg_(checked(c)),
        tok_({.frame_dim = c.obs_dim, .frames = c.context + 1, .dim = c.dim, .cls = c.query_token ? 1 : 0}),
        zemb_({.in = c.latent_dim, .out = c.dim}),
        dec_({.count = c.layers, .block = detail::transformer_block<typename TransformerDecoderLayer<T>::Config>(c)}),
        head_({.in = c.dim, .out = c.obs_dim}) {}

  Index in_features() const { return frame_rows() + cfg_.latent_dim; }
  Index out_features() const { return cfg_.obs_dim; }
  Index tokens() const { return tok_.tokens(); }
  const Config& config() const { return cfg_; }

  template <class V>
  void visit_params(V&& v) {
    tok_.visit_params(v);
    visit_scoped(zemb_, "latent_embed", v);
    visit_scoped(dec_, "decoder.layers", v);
    visit_scoped(head_, "head", v);
  }
  void init(Rng& rng) {
    tok_.init(rng);
    zemb_.init(rng);
    dec_.init(rng);
    head_.init(rng);
  }

  void forward(const Mat<T>& x, Mat<T>& y, Cache& c, const Context& ctx) const {
    check(x);
    const Index L = tokens(), B = x.cols();
    const Context ic = ctx.with_layout(L, 1);
    ensure_shape(c.frames, frame_rows(), B);
    c.frames = x.topRows(frame_rows());
    ensure_shape(c.z, cfg_.latent_dim, B);
    c.z = x.bottomRows(cfg_.latent_dim);
    tok_.forward(c.frames, c.tokens, c.tok, ic);
    ensure_shape(c.mem, cfg_.dim, B);
    zemb_.apply(c.z, c.mem);
    dec_.forward(c.tokens, c.mem, c.h, c.dec, ic);
    ensure_shape(y, cfg_.obs_dim, B);
    head_.apply(detail::token_of<T>(static_cast<const Mat<T>&>(c.h), L - 1, L), y);
  }
  void backward(const Mat<T>& x, const Mat<T>&, const Mat<T>& dy, Mat<T>* dx, Cache& c, const Context& ctx) {
    const Index L = tokens(), B = x.cols();
    const Context ic = ctx.with_layout(L, 1);
    ensure_shape(c.dh, cfg_.dim, c.h.cols());
    c.dh.setZero();  // only the query token feeds the head
    head_.backward(detail::token_of<T>(static_cast<const Mat<T>&>(c.h), L - 1, L), dy, detail::token_of<T>(c.dh, L - 1, L));
    ensure_shape(c.dmem, cfg_.dim, B);
    c.dmem.setZero();  // the decoder layers ADD their memory gradients
    dec_.backward(c.tokens, c.mem, c.h, c.dh, &c.dtokens, &c.dmem, c.dec, ic);
    if (!dx) {
      zemb_.backward(c.z, c.dmem);
      tok_.backward(c.frames, c.tokens, c.dtokens, nullptr, c.tok, ic);
      return;
    }
    ensure_shape(*dx, in_features(), B);
    zemb_.backward(c.z, c.dmem, dx->bottomRows(cfg_.latent_dim));
    tok_.backward(c.frames, c.tokens, c.dtokens, &c.dframes, c.tok, ic);
    dx->topRows(frame_rows()) = c.dframes;
  }

 private:
  Index frame_rows() const { return (cfg_.context + 1) * cfg_.obs_dim; }
  static const Config& checked(const Config& c) {
    detail::check_transformer_sizes("TransformerFdm", c.obs_dim, c.context, c.dim, c.heads, c.ff_dim, c.layers, c.dropout, c.norm_eps);
    if (c.latent_dim <= 0) throw ConfigError("TransformerFdm: latent_dim must be positive (got " + std::to_string(c.latent_dim) + ")");
    return c;
  }
  void check(const Mat<T>& x) const {
    if (x.rows() != in_features())
      throw ShapeError("TransformerFdm: input has " + std::to_string(x.rows()) + " rows, expected (context + 1) * obs_dim + latent_dim = " +
                       std::to_string(in_features()));
  }

  Config cfg_;
  FrameTokens<T> tok_;
  Linear<T> zemb_;
  Decoder dec_;
  Linear<T> head_;
};

static_assert(Layer<TransformerIdm<float>>);
static_assert(Layer<TransformerFdm<float>>);

// A Transformer latent action model with the quantizer of your choice (Continuous = CLAM); the
// action decoder is the MLP variant's.
template <class T = float, template <class> class Quant = Continuous>
using TransformerLatentActionModel = LatentActionModel<TransformerIdm<T>, TransformerFdm<T>, Quant<T>, MlpNet<T>>;

struct TransformerSizes {
  // Observation, action, context and latent sizes, and the action decoder and latent policy: MLPs
  // with the MLP variant's sizes and conventions (its idm_hidden and fdm_hidden are not used).
  MlpSizes shared{};
  // Paper, "Transformer CLAM Model Hyperparameters".
  Index dim = 256, heads = 4, ff_dim = 2048;
  Index encoder_layers = 3;  // IDM
  Index decoder_layers = 3;  // FDM
  double dropout = 0.1;
  FfnActivation activation = FfnActivation::gelu;
  bool norm_first = false;
  bool idm_cls_token = true;
  bool fdm_query_token = true;

  // Test-sized: dim 32, 4 heads, ff 64, 2 + 2 layers, no dropout, 64-wide decoder.
  static TransformerSizes small(Index obs_dim, Index act_dim) {
    TransformerSizes s{.dim = 32, .heads = 4, .ff_dim = 64, .encoder_layers = 2, .decoder_layers = 2, .dropout = 0.0};
    s.shared.obs_dim = obs_dim;
    s.shared.act_dim = act_dim;
    s.shared.latent_dim = 8;
    s.shared.decoder_embedding = s.shared.policy_embedding = 64;
    s.shared.decoder_hidden = {64};
    s.shared.policy_hidden = {64, 64};
    return s;
  }
};

namespace detail {
// The attention sizes every body over a window takes from its variant's sizes (Transformer and
// ST-ViViT IDM / FDM: `S` has shared.context, dim, heads, ff_dim, dropout, activation, norm_first).
template <class C, class S>
void set_attention_body(C& c, const S& s, Index layers) {
  c.context = s.shared.context;
  c.dim = s.dim;
  c.heads = s.heads;
  c.ff_dim = s.ff_dim;
  c.layers = layers;
  c.dropout = s.dropout;
  c.activation = s.activation;
  c.norm_first = s.norm_first;
}
// The fields every Transformer part's Config shares, from the variant's sizes.
template <class C>
void set_transformer_body(C& c, const TransformerSizes& s, Index layers) {
  c.obs_dim = s.shared.obs_dim;
  set_attention_body(c, s, layers);
}
}  // namespace detail

template <class T = float>
typename TransformerIdm<T>::Config transformer_idm_config(const TransformerSizes& s, Index out) {
  typename TransformerIdm<T>::Config c;
  detail::set_transformer_body(c, s, s.encoder_layers);
  c.out = out;
  c.cls_token = s.idm_cls_token;
  return c;
}

template <class T = float>
typename TransformerFdm<T>::Config transformer_fdm_config(const TransformerSizes& s, Index latent_dim) {
  typename TransformerFdm<T>::Config c;
  detail::set_transformer_body(c, s, s.decoder_layers);
  c.latent_dim = latent_dim;
  c.query_token = s.fdm_query_token;
  return c;
}

template <class T = float, template <class> class Quant = Continuous>
typename TransformerLatentActionModel<T, Quant>::Config transformer_lam_config(const TransformerSizes& s,
                                                                               const typename Quant<T>::Config& qc) {
  return detail::lam_config<TransformerLatentActionModel<T, Quant>>(
      s.shared, qc, [&](Index z_e) { return transformer_idm_config<T>(s, z_e); },
      [&](Index latent) { return transformer_fdm_config<T>(s, latent); });
}

// CLAM's default: a continuous latent of s.shared.latent_dim.
template <class T = float>
typename TransformerLatentActionModel<T>::Config transformer_clam_config(const TransformerSizes& s) {
  return transformer_lam_config<T, Continuous>(s, {.latent_dim = s.shared.latent_dim});
}

}  // namespace clam
