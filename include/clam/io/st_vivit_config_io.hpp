#pragma once
// ConfigIO for the ST-ViViT variant (models/st_vivit_variant.hpp): its IDM and FDM
// configurations and StVivitSizes, as io/model_config_io.hpp does for the Transformer variant, so
// lam.ckpt rebuilds an ST-ViViT latent action model from the file alone.
#include "../models/st_vivit_variant.hpp"
#include "model_config_io.hpp"

namespace clam {

namespace detail {
// The fields the ST-ViViT IDM and FDM Configs share (the frame, its patches, the blocks).
template <class IO, class C>
void st_vivit_body_fields(IO& io, C& c) {
  io("height", c.height);
  io("width", c.width);
  io("channels", c.channels);
  io("patch", c.patch);
  attention_body_fields(io, c);
}
}  // namespace detail

template <class T>
struct ConfigIO<StVivitIdm<T>> : detail::FieldConfigIO<ConfigIO<StVivitIdm<T>>, typename StVivitIdm<T>::Config> {
  static constexpr const char* type = "st_vivit_idm";
  template <class IO, class C>
  static void fields(IO& io, C& c) {
    detail::st_vivit_body_fields(io, c);
    io("out", c.out);
    io("causal", c.causal);
  }
};

template <class T>
struct ConfigIO<StVivitFdm<T>> : detail::FieldConfigIO<ConfigIO<StVivitFdm<T>>, typename StVivitFdm<T>::Config> {
  static constexpr const char* type = "st_vivit_fdm";
  template <class IO, class C>
  static void fields(IO& io, C& c) {
    detail::st_vivit_body_fields(io, c);
    io("latent_dim", c.latent_dim);
  }
};

template <>
struct ConfigIO<StVivitSizes> : detail::FieldConfigIO<ConfigIO<StVivitSizes>, StVivitSizes> {
  static constexpr const char* type = "st_vivit_sizes";
  template <class IO, class C>
  static void fields(IO& io, C& c) {
    io.template nested<ConfigIO<MlpSizes>>("shared.", c.shared);
    io("height", c.height);
    io("width", c.width);
    io("channels", c.channels);
    io("patch", c.patch);
    io("dim", c.dim);
    io("heads", c.heads);
    io("ff_dim", c.ff_dim);
    io("encoder_layers", c.encoder_layers);
    io("decoder_layers", c.decoder_layers);
    io("dropout", c.dropout);
    io("activation", c.activation);
    io("norm_first", c.norm_first);
    io("idm_causal", c.idm_causal);
  }
};

}  // namespace clam
