#pragma once
// ConfigIO for the latent action models: the quantizers' configurations (each stored under its
// own type name: continuous, vq, fsq), the Transformer IDM and FDM, a whole LatentActionModel (its
// sizes and every part), and the variants' sizes (MlpSizes, TransformerSizes). With these a saved
// model is rebuilt from its checkpoint alone (clam-annotate's lam.ckpt), whichever variant and
// quantizer it has. Each specialisation lists its fields once, in fields(io, config); the same
// list writes and reads them (detail::FieldConfigIO).
#include <charconv>
#include <cstdint>
#include <string>
#include <vector>

#include "../models/latent_action_model.hpp"
#include "../models/mlp_variant.hpp"
#include "../models/transformer_variant.hpp"
#include "../quant/continuous.hpp"
#include "../quant/fsq.hpp"
#include "../quant/vector_quantizer.hpp"
#include "config_io.hpp"

namespace clam {

namespace detail {
inline const char* ffn_activation_name(FfnActivation a) {
  switch (a) {
    case FfnActivation::relu:
      return "relu";
    case FfnActivation::gelu:
      return "gelu";
    case FfnActivation::gelu_tanh:
      return "gelu_tanh";
  }
  return "?";
}

// Writes each field as metadata "<prefix><key>" (numbers in their shortest exact form).
struct MetaOut {
  Checkpoint& ck;
  std::string prefix;
  void operator()(const char* k, const Index& v) { ck.set_meta(prefix + k, std::to_string(v)); }
  void operator()(const char* k, const std::uint64_t& v) { ck.set_meta(prefix + k, std::to_string(v)); }
  void operator()(const char* k, const double& v) { ck.set_meta(prefix + k, format_double(v)); }
  void operator()(const char* k, const bool& v) { ck.set_meta(prefix + k, v ? "1" : "0"); }
  void operator()(const char* k, const std::vector<Index>& v) { ck.set_meta(prefix + k, join_ints(v)); }
  void operator()(const char* k, const std::vector<int>& v) { ck.set_meta(prefix + k, join_ints(std::vector<Index>(v.begin(), v.end()))); }
  void operator()(const char* k, const FfnActivation& v) { ck.set_meta(prefix + k, ffn_activation_name(v)); }
  template <class IO, class C>
  void nested(const char* k, const C& c) {
    IO::save(ck, prefix + k, c);
  }
};

// Reads each field back as strictly as config_io.hpp does: a missing key or a malformed value is
// a CheckpointError naming the file and the key. Sizes are integers in [0, kMaxFileDim] (the
// constructors then refuse the zeros they cannot take), lists of sizes as split_ints reads them.
struct MetaIn {
  const Checkpoint& ck;
  std::string prefix;
  void operator()(const char* k, Index& v) const { v = meta_size(ck, prefix + k, 0, kMaxFileDim); }
  void operator()(const char* k, std::uint64_t& v) const {
    const std::string& text = ck.meta(prefix + k);
    const auto r = std::from_chars(text.data(), text.data() + text.size(), v);
    if (text.empty() || r.ec != std::errc() || r.ptr != text.data() + text.size())
      throw CheckpointError(ck.source() + ": metadata '" + prefix + k + "' is '" + text + "', expected an unsigned 64-bit integer");
  }
  void operator()(const char* k, double& v) const { v = meta_double(ck, prefix + k); }
  void operator()(const char* k, bool& v) const { v = meta_bool(ck, prefix + k); }
  void operator()(const char* k, std::vector<Index>& v) const { v = split_ints(ck.meta(prefix + k), ck.source() + ": metadata '" + prefix + k + "'"); }
  void operator()(const char* k, std::vector<int>& v) const {
    std::vector<Index> w;
    (*this)(k, w);
    v.assign(w.begin(), w.end());  // each at most kMaxFileDim: fits an int
  }
  void operator()(const char* k, FfnActivation& v) const {
    const std::string& s = ck.meta(prefix + k);
    for (FfnActivation a : {FfnActivation::relu, FfnActivation::gelu, FfnActivation::gelu_tanh})
      if (s == ffn_activation_name(a)) {
        v = a;
        return;
      }
    throw CheckpointError(ck.source() + ": metadata '" + prefix + k + "' is '" + s + "', expected relu, gelu or gelu_tanh");
  }
  template <class IO, class C>
  void nested(const char* k, C& c) const {
    c = IO::load(ck, prefix + k);
  }
};

// save / load for a ConfigIO specialisation Self with `static constexpr const char* type` and
// `template <class IO, class C> static void fields(IO&, C&)`.
template <class Self, class Config>
struct FieldConfigIO {
  using C = Config;
  static void save(Checkpoint& ck, const std::string& p, const C& c) {
    ck.set_meta(p + "type", Self::type);
    MetaOut out{ck, p};
    Self::fields(out, c);
  }
  static C load(const Checkpoint& ck, const std::string& p) {
    MetaIn in{ck, p};
    if (ck.meta(p + "type") != Self::type)
      throw CheckpointError(ck.source() + ": '" + p + "' is of type " + ck.meta(p + "type") + ", expected " + Self::type);
    C c{};
    Self::fields(in, c);
    return c;
  }
};
}  // namespace detail

// ---- quantizers

template <class T>
struct ConfigIO<Continuous<T>> : detail::FieldConfigIO<ConfigIO<Continuous<T>>, typename Continuous<T>::Config> {
  static constexpr const char* type = "continuous";
  template <class IO, class C>
  static void fields(IO& io, C& c) {
    io("latent_dim", c.latent_dim);
    io("gaussian", c.gaussian);
    io("kl_weight", c.kl_weight);
  }
};

template <class T>
struct ConfigIO<VectorQuantizer<T>> : detail::FieldConfigIO<ConfigIO<VectorQuantizer<T>>, typename VectorQuantizer<T>::Config> {
  static constexpr const char* type = "vq";
  template <class IO, class C>
  static void fields(IO& io, C& c) {
    io("latent_dim", c.latent_dim);
    io("codebook_size", c.codebook_size);
    io("commitment", c.commitment);
    io("ema", c.ema);
    io("decay", c.decay);
    io("eps", c.eps);
    io("dead_code_threshold", c.dead_code_threshold);
    io("restart", c.restart);
    io("cosine", c.cosine);
    io("data_init", c.data_init);
    io("restart_noise", c.restart_noise);
    io("seed", c.seed);
  }
};

template <class T>
struct ConfigIO<Fsq<T>> : detail::FieldConfigIO<ConfigIO<Fsq<T>>, typename Fsq<T>::Config> {
  static constexpr const char* type = "fsq";
  template <class IO, class C>
  static void fields(IO& io, C& c) {
    io("levels", c.levels);
  }
};

// ---- the Transformer variant's parts

namespace detail {
// The fields of every attention body over a window (Transformer and ST-ViViT IDM / FDM), in
// their order in the files.
template <class IO, class C>
void attention_body_fields(IO& io, C& c) {
  io("context", c.context);
  io("dim", c.dim);
  io("heads", c.heads);
  io("ff_dim", c.ff_dim);
  io("layers", c.layers);
  io("dropout", c.dropout);
  io("activation", c.activation);
  io("norm_first", c.norm_first);
  io("norm_eps", c.norm_eps);
}
// The fields the Transformer IDM and FDM Configs share.
template <class IO, class C>
void transformer_body_fields(IO& io, C& c) {
  io("obs_dim", c.obs_dim);
  attention_body_fields(io, c);
}
}  // namespace detail

template <class T>
struct ConfigIO<TransformerIdm<T>> : detail::FieldConfigIO<ConfigIO<TransformerIdm<T>>, typename TransformerIdm<T>::Config> {
  static constexpr const char* type = "transformer_idm";
  template <class IO, class C>
  static void fields(IO& io, C& c) {
    detail::transformer_body_fields(io, c);
    io("out", c.out);
    io("cls_token", c.cls_token);
  }
};

template <class T>
struct ConfigIO<TransformerFdm<T>> : detail::FieldConfigIO<ConfigIO<TransformerFdm<T>>, typename TransformerFdm<T>::Config> {
  static constexpr const char* type = "transformer_fdm";
  template <class IO, class C>
  static void fields(IO& io, C& c) {
    detail::transformer_body_fields(io, c);
    io("latent_dim", c.latent_dim);
    io("query_token", c.query_token);
  }
};

// ---- a whole latent action model: its sizes and each part under idm., fdm., quantizer., decoder.

template <class Idm, class Fdm, class Quant, class Decoder>
struct ConfigIO<LatentActionModel<Idm, Fdm, Quant, Decoder>>
    : detail::FieldConfigIO<ConfigIO<LatentActionModel<Idm, Fdm, Quant, Decoder>>, typename LatentActionModel<Idm, Fdm, Quant, Decoder>::Config> {
  static constexpr const char* type = "latent_action_model";
  template <class IO, class C>
  static void fields(IO& io, C& c) {
    io("obs_dim", c.obs_dim);
    io("act_dim", c.act_dim);
    io("context", c.context);
    io.template nested<ConfigIO<Idm>>("idm.", c.idm);
    io.template nested<ConfigIO<Fdm>>("fdm.", c.fdm);
    io.template nested<ConfigIO<Quant>>("quantizer.", c.quant);
    io.template nested<ConfigIO<Decoder>>("decoder.", c.decoder);
  }
};

// ---- the variants' sizes (what a method was configured with)

template <>
struct ConfigIO<MlpSizes> : detail::FieldConfigIO<ConfigIO<MlpSizes>, MlpSizes> {
  static constexpr const char* type = "mlp_sizes";
  template <class IO, class C>
  static void fields(IO& io, C& c) {
    io("obs_dim", c.obs_dim);
    io("act_dim", c.act_dim);
    io("context", c.context);
    io("latent_dim", c.latent_dim);
    io("idm_hidden", c.idm_hidden);
    io("fdm_hidden", c.fdm_hidden);
    io("decoder_embedding", c.decoder_embedding);
    io("decoder_hidden", c.decoder_hidden);
    io("policy_embedding", c.policy_embedding);
    io("policy_hidden", c.policy_hidden);
    io("negative_slope", c.negative_slope);
    io("tanh_actions", c.tanh_actions);
    io("chunk", c.chunk);
  }
};

template <>
struct ConfigIO<TransformerSizes> : detail::FieldConfigIO<ConfigIO<TransformerSizes>, TransformerSizes> {
  static constexpr const char* type = "transformer_sizes";
  template <class IO, class C>
  static void fields(IO& io, C& c) {
    io.template nested<ConfigIO<MlpSizes>>("shared.", c.shared);
    io("dim", c.dim);
    io("heads", c.heads);
    io("ff_dim", c.ff_dim);
    io("encoder_layers", c.encoder_layers);
    io("decoder_layers", c.decoder_layers);
    io("dropout", c.dropout);
    io("activation", c.activation);
    io("norm_first", c.norm_first);
    io("idm_cls_token", c.idm_cls_token);
    io("fdm_query_token", c.fdm_query_token);
  }
};

}  // namespace clam
