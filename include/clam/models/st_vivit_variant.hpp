#pragma once
// The ST-ViViT variant of CLAM for image observations (paper, "CLAM Model Architectures"):
// StVivitIdm (st_vivit_idm.hpp) and StVivitFdm (st_vivit_fdm.hpp) over 64x64x3 frames cut into
// 16 patches of 16 x 16, the MLP action decoder (and stage-2 latent policy sizes) of the other
// variants. It composes with LatentActionModel, every quantizer and Stage1Trainer like the MLP
// and Transformer variants: the window is the same (H + 2) * obs_dim column, obs_dim = h*w*c.
//
// Sizes: the paper gives no table of its own for ST-ViViT, so the defaults are its Transformer
// CLAM table (model dim 256, feed-forward 2048, 4 heads, 3 encoder and 3 decoder blocks,
// dropout 0.1, post-norm, GELU, learned positions) on its ST-ViViT input (64x64x3, patch 16,
// a CLS token per frame), with the shared sizes of the MLP variant (latent 16, context 1 =
// windows of 3 frames). small() is a preset that trains on 2 CPU cores (docs/method.md).
// Images take the decoder loss weight beta = 0.01 (the reference's default for images:
// kImageDecoderLossWeight): a mean pixel MSE is far smaller than an action MSE.
#include "../quant/continuous.hpp"
#include "latent_action_model.hpp"
#include "mlp_variant.hpp"
#include "st_vivit_fdm.hpp"
#include "st_vivit_idm.hpp"

namespace clam {

inline constexpr double kImageDecoderLossWeight = 0.01;

// An ST-ViViT latent action model with the quantizer of your choice (Continuous = CLAM); the
// action decoder is the MLP variant's.
template <class T = float, template <class> class Quant = Continuous>
using StVivitLatentActionModel = LatentActionModel<StVivitIdm<T>, StVivitFdm<T>, Quant<T>, MlpNet<T>>;

struct StVivitSizes {
  // act_dim, context, latent_dim, the action decoder and the latent policy (the MLP variant's
  // conventions; idm_hidden / fdm_hidden are not used). obs_dim is the frame's h*w*c: leave it 0
  // or set it to that.
  MlpSizes shared{};
  Index height = 64, width = 64, channels = 3, patch = 16;
  Index dim = 256, heads = 4, ff_dim = 2048;
  Index encoder_layers = 3;  // IDM (N_E)
  Index decoder_layers = 3;  // FDM
  double dropout = 0.1;
  FfnActivation activation = FfnActivation::gelu;
  bool norm_first = false;
  bool idm_causal = false;  // the IDM may see every frame of its window

  FrameShape frame() const { return {height, width, channels}; }

  // The paper's sizes for frames of `f` (patch 16).
  static StVivitSizes paper(FrameShape f, Index act_dim) {
    StVivitSizes s;
    s.height = f.height;
    s.width = f.width;
    s.channels = f.channels;
    s.shared.obs_dim = f.size();
    s.shared.act_dim = act_dim;
    return s;
  }
  // Trains on 2 CPU cores: dim 64, 4 heads, feed-forward 128, 2 + 2 blocks, no dropout, latent 8,
  // 128-wide action decoder and policy; patch 16 (16 patches at 64x64, 4 at 32x32). Measured: a
  // stage-1 step at batch 32 on 64x64x3 frames takes ~48 ms of CPU on one core (OpenBLAS build;
  // plain Eigen ~65 ms; docs/performance.md).
  static StVivitSizes small(FrameShape f, Index act_dim) {
    StVivitSizes s = paper(f, act_dim);
    s.dim = 64;
    s.heads = 4;
    s.ff_dim = 128;
    s.encoder_layers = s.decoder_layers = 2;
    s.dropout = 0.0;
    s.shared.latent_dim = 8;
    s.shared.decoder_embedding = s.shared.policy_embedding = 128;
    s.shared.decoder_hidden = {128, 128};
    s.shared.policy_hidden = {128, 128};
    return s;
  }
};

namespace detail {
inline void check_st_vivit_obs_dim(const StVivitSizes& s) {
  if (s.shared.obs_dim != 0 && s.shared.obs_dim != s.frame().size())
    throw ConfigError("StVivitSizes: shared.obs_dim is " + std::to_string(s.shared.obs_dim) + " but " + s.frame().str() + " frames have " +
                      std::to_string(s.frame().size()) + " pixels");
}
// The fields the IDM and FDM Configs share, from the variant's sizes.
template <class C>
void set_st_vivit_body(C& c, const StVivitSizes& s, Index layers) {
  c.height = s.height;
  c.width = s.width;
  c.channels = s.channels;
  c.patch = s.patch;
  set_attention_body(c, s, layers);
}
}  // namespace detail

template <class T = float>
typename StVivitIdm<T>::Config st_vivit_idm_config(const StVivitSizes& s, Index out) {
  typename StVivitIdm<T>::Config c;
  detail::set_st_vivit_body(c, s, s.encoder_layers);
  c.out = out;
  c.causal = s.idm_causal;
  return c;
}

template <class T = float>
typename StVivitFdm<T>::Config st_vivit_fdm_config(const StVivitSizes& s, Index latent_dim) {
  typename StVivitFdm<T>::Config c;
  detail::set_st_vivit_body(c, s, s.decoder_layers);
  c.latent_dim = latent_dim;
  return c;
}

template <class T = float, template <class> class Quant = Continuous>
typename StVivitLatentActionModel<T, Quant>::Config st_vivit_lam_config(const StVivitSizes& s, const typename Quant<T>::Config& qc) {
  detail::check_st_vivit_obs_dim(s);
  MlpSizes shared = s.shared;
  shared.obs_dim = s.frame().size();
  typename StVivitLatentActionModel<T, Quant>::Config c;
  c.obs_dim = shared.obs_dim;
  c.act_dim = shared.act_dim;
  c.context = shared.context;
  c.quant = qc;
  const Quant<T> q(qc);
  c.idm = st_vivit_idm_config<T>(s, q.in_features());
  c.fdm = st_vivit_fdm_config<T>(s, q.out_features());
  c.decoder = mlp_decoder_config<T>(shared, q.out_features());
  return c;
}

// CLAM's default: a continuous latent of s.shared.latent_dim.
template <class T = float>
typename StVivitLatentActionModel<T>::Config st_vivit_clam_config(const StVivitSizes& s) {
  return st_vivit_lam_config<T, Continuous>(s, typename Continuous<T>::Config{s.shared.latent_dim});
}

}  // namespace clam
