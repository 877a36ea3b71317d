#pragma once
// The latent action model families the methods train (MethodProperties::backbone), and the
// latents (MethodProperties::latent), as types. LamVariant<B> says, for one family, which
// LatentActionModel it builds for a quantizer Q, which sizes describe it, and how they are made
// from a MethodConfig; visit_lam calls a generic function with the (variant, quantizer) pair of
// a method, so one trainer serves every family. A new family (e.g. ST-ViViT for images) is one
// Backbone value, one LamVariant specialisation and its entry in kBackbones.
#include <iterator>
#include <type_traits>
#include <utility>

#include "../models/mlp_variant.hpp"
#include "../models/st_vivit_variant.hpp"
#include "../models/transformer_variant.hpp"
#include "../quant/continuous.hpp"
#include "../quant/vector_quantizer.hpp"
#include "method_config.hpp"

namespace clam {

template <Backbone B>
struct LamVariant;

// MLP IDM and FDM (the paper's MLP-CLAM): everything from MethodConfig::sizes.
template <>
struct LamVariant<Backbone::mlp> {
  static constexpr const char* name = "mlp";
  using Sizes = MlpSizes;
  template <template <class> class Q>
  using Lam = MlpLatentActionModel<float, Q>;
  static Sizes sizes(const MethodConfig& cfg) { return cfg.sizes; }
  template <template <class> class Q>
  static typename Lam<Q>::Config lam_config(const Sizes& s, const typename Q<float>::Config& qc) {
    return mlp_lam_config<float, Q>(s, qc);
  }
};

// Transformer IDM and FDM over the window's frames: MethodConfig::transformer with the shared
// sizes from MethodConfig::sizes.
template <>
struct LamVariant<Backbone::transformer> {
  static constexpr const char* name = "transformer";
  using Sizes = TransformerSizes;
  template <template <class> class Q>
  using Lam = TransformerLatentActionModel<float, Q>;
  static Sizes sizes(const MethodConfig& cfg) {
    TransformerSizes t = cfg.transformer;
    t.shared = cfg.sizes;
    return t;
  }
  template <template <class> class Q>
  static typename Lam<Q>::Config lam_config(const Sizes& s, const typename Q<float>::Config& qc) {
    return transformer_lam_config<float, Q>(s, qc);
  }
};

// ST-ViViT IDM and FDM over image frames (models/st_vivit_variant.hpp): MethodConfig::vivit with
// the frame shape train_method takes from the data and the shared sizes from MethodConfig::sizes.
template <>
struct LamVariant<Backbone::st_vivit> {
  static constexpr const char* name = "st_vivit";
  using Sizes = StVivitSizes;
  template <template <class> class Q>
  using Lam = StVivitLatentActionModel<float, Q>;
  static Sizes sizes(const MethodConfig& cfg) {
    StVivitSizes v = cfg.vivit;
    v.shared = cfg.sizes;
    return v;
  }
  template <template <class> class Q>
  static typename Lam<Q>::Config lam_config(const Sizes& s, const typename Q<float>::Config& qc) {
    return st_vivit_lam_config<float, Q>(s, qc);
  }
};

// Every Backbone with a LamVariant, in the order the loaders try their names.
inline constexpr Backbone kBackbones[] = {Backbone::mlp, Backbone::transformer, Backbone::st_vivit};

// f.template operator()<LamVariant<b>>() for a backbone known at run time.
template <std::size_t I = 0, class F>
decltype(auto) visit_backbone(Backbone b, F&& f) {
  if constexpr (I + 1 < std::size(kBackbones)) {
    if (b != kBackbones[I]) return visit_backbone<I + 1>(b, std::forward<F>(f));
  } else {
    if (b != kBackbones[I]) throw ConfigError("visit_backbone: backbone " + std::to_string(static_cast<int>(b)) + " has no LamVariant");
  }
  return f.template operator()<LamVariant<kBackbones[I]>>();
}

// f.template operator()<Q>() for the quantizer template of a latent.
template <class F>
decltype(auto) visit_latent(LatentKind k, F&& f) {
  switch (k) {
    case LatentKind::continuous:
      return f.template operator()<Continuous>();
    case LatentKind::vector_quantized:
      return f.template operator()<VectorQuantizer>();
    case LatentKind::none:
      break;
  }
  throw ConfigError("visit_latent: the method has no latent action model");
}

// f.template operator()<Variant, Q>() for a method's backbone and latent.
template <class F>
decltype(auto) visit_lam(const MethodProperties& p, F&& f) {
  return visit_backbone(p.backbone, [&]<class Variant>() -> decltype(auto) {
    return visit_latent(p.latent, [&]<template <class> class Q>() -> decltype(auto) { return f.template operator()<Variant, Q>(); });
  });
}

// The quantizer of a method from MethodConfig (latent_dim from its sizes; VQ: codebook,
// commitment, dead-code threshold, and the method's seed for seeding and restarts).
template <template <class> class Q>
typename Q<float>::Config method_quantizer_config(const MethodConfig& cfg) {
  if constexpr (std::is_same_v<Q<float>, VectorQuantizer<float>>) {
    typename VectorQuantizer<float>::Config qc;
    qc.latent_dim = cfg.sizes.latent_dim;
    qc.codebook_size = cfg.codebook_size;
    qc.commitment = cfg.commitment;
    qc.dead_code_threshold = cfg.dead_code_threshold;
    qc.seed = cfg.seed;
    return qc;
  } else {
    static_assert(std::is_same_v<Q<float>, Continuous<float>>, "method_quantizer_config: add the new quantizer here");
    return {.latent_dim = cfg.sizes.latent_dim};
  }
}

}  // namespace clam
