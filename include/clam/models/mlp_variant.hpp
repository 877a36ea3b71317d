#pragma once
// The MLP variant of CLAM (paper Table "MLP-CLAM"; defaults from the reference implementation):
// IDM [o_{t-H..t+1}] -> [1024, 1024] -> z, FDM [o_{t-H..t}, z] -> [1024, 1024] -> o_{t+1},
// decoder z -> 512 -> [1024, 1024, 1024] -> a, latent policy o_t -> 512 -> [1024, 1024] -> z,
// LeakyReLU(0.2) throughout. Sizes are configuration; the types stay the same.
#include <vector>

#include "../nn/activations.hpp"
#include "../nn/mlp.hpp"
#include "../quant/continuous.hpp"
#include "latent_action_model.hpp"

namespace clam {

template <class T = float>
using MlpNet = Mlp<T, LeakyRelu>;

// An MLP latent action model with the quantizer of your choice (Continuous = CLAM).
template <class T = float, template <class> class Quant = Continuous>
using MlpLatentActionModel = LatentActionModel<MlpNet<T>, MlpNet<T>, Quant<T>, MlpNet<T>>;

struct MlpSizes {
  Index obs_dim = 0, act_dim = 0, context = 1, latent_dim = 16;
  std::vector<Index> idm_hidden{1024, 1024}, fdm_hidden{1024, 1024};
  Index decoder_embedding = 512;
  std::vector<Index> decoder_hidden{1024, 1024, 1024};
  Index policy_embedding = 512;
  std::vector<Index> policy_hidden{1024, 1024};
  double negative_slope = 0.2;
  bool tanh_actions = false;  // bounded actions in [-1, 1] (then actions are not normalised)
  Index chunk = 1;            // latent actions predicted per policy call

  // Input widths of the IDM (the stacked window o_{t-H} .. o_{t+1}) and of the FDM (the context
  // frames o_{t-H} .. o_t and the latent).
  Index idm_inputs() const { return (context + 2) * obs_dim; }
  Index fdm_inputs(Index latent) const { return (context + 1) * obs_dim + latent; }

  // Controller-sized networks: every width 256 (fast enough for a 1 kHz loop on one core).
  static MlpSizes controller(Index obs_dim, Index act_dim) {
    MlpSizes s;
    s.obs_dim = obs_dim;
    s.act_dim = act_dim;
    s.idm_hidden = s.fdm_hidden = s.policy_hidden = {256, 256};
    s.decoder_hidden = {256, 256, 256};
    s.decoder_embedding = s.policy_embedding = 256;
    return s;
  }
};

namespace detail {
inline std::vector<Index> with_front(Index first, std::vector<Index> rest) {
  rest.insert(rest.begin(), first);
  return rest;
}
}  // namespace detail

template <class T = float>
typename MlpNet<T>::Config mlp_config(Index in, std::vector<Index> hidden, Index out, double slope,
                                       OutputActivation o = OutputActivation::none) {
  typename MlpNet<T>::Config c;
  c.in = in;
  c.hidden = std::move(hidden);
  c.out = out;
  c.activation.negative_slope = slope;
  c.output = o;
  return c;
}

// IDM output width for a quantizer (2x latent for a Gaussian latent).
template <class Q>
Index quantizer_input_width(const typename Q::Config& qc) {
  return Q(qc).in_features();
}

// The action decoder p(a | z): latent -> embedding -> hidden -> act_dim (tanh for bounded actions).
// Shared by every variant: only the IDM and FDM differ between them.
template <class T = float>
typename MlpNet<T>::Config mlp_decoder_config(const MlpSizes& s, Index latent) {
  return mlp_config<T>(latent, detail::with_front(s.decoder_embedding, s.decoder_hidden), s.act_dim, s.negative_slope,
                       s.tanh_actions ? OutputActivation::tanh : OutputActivation::none);
}

namespace detail {
// A LatentActionModel Config from the shared sizes, a quantizer Config, and builders of the IDM
// Config (given the quantizer's input width) and of the FDM Config (given the latent width); the
// action decoder is the MLP one every variant shares.
template <class Lam, class IdmFn, class FdmFn>
typename Lam::Config lam_config(const MlpSizes& s, const typename Lam::QuantNet::Config& qc, IdmFn&& idm, FdmFn&& fdm) {
  typename Lam::Config c;
  c.obs_dim = s.obs_dim;
  c.act_dim = s.act_dim;
  c.context = s.context;
  c.quant = qc;
  const typename Lam::QuantNet q(qc);
  const Index latent = q.out_features();
  c.idm = idm(q.in_features());
  c.fdm = fdm(latent);
  c.decoder = mlp_decoder_config<typename Lam::Scalar>(s, latent);
  return c;
}
}  // namespace detail

template <class T = float, template <class> class Quant = Continuous>
typename MlpLatentActionModel<T, Quant>::Config mlp_lam_config(const MlpSizes& s, const typename Quant<T>::Config& qc) {
  return detail::lam_config<MlpLatentActionModel<T, Quant>>(
      s, qc, [&](Index z_e) { return mlp_config<T>(s.idm_inputs(), s.idm_hidden, z_e, s.negative_slope); },
      [&](Index latent) { return mlp_config<T>(s.fdm_inputs(latent), s.fdm_hidden, s.obs_dim, s.negative_slope); });
}

// CLAM's default: a continuous latent of s.latent_dim.
template <class T = float>
typename MlpLatentActionModel<T>::Config mlp_clam_config(const MlpSizes& s) {
  return mlp_lam_config<T, Continuous>(s, {.latent_dim = s.latent_dim});
}

// Latent policy o_t -> chunk x latent (stage 2).
template <class T = float>
typename MlpNet<T>::Config mlp_policy_config(const MlpSizes& s, Index out_dim) {
  return mlp_config<T>(s.obs_dim, detail::with_front(s.policy_embedding, s.policy_hidden), out_dim * s.chunk, s.negative_slope);
}

}  // namespace clam
