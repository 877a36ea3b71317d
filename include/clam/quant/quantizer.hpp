#pragma once
// The Quantizer concept: what sits between the IDM output z_e and the latent action z that the
// FDM and the action decoder see. Continuous (identity / Gaussian), VectorQuantizer (VQ-VAE with
// straight-through gradients and EMA codebook) and Fsq are interchangeable.
// Required (each part named, so CLAM_REQUIRE_QUANTIZER gives one line per missing member):
//  - a Layer: in_features() is the width of the IDM output, out_features() the latent width seen
//    downstream; forward(z_e, z, cache, ctx) const; backward(z_e, z, dz, dz_e, cache, ctx) adds
//    the auxiliary loss gradient (commitment, KL) itself, weighted by its Config.
//  - aux_loss(cache) const: the value of that auxiliary term for the last forward (0 if none).
//  - update(z_e, cache): state changes that are not gradient steps (EMA codebook, dead-code
//    restart); called once per training step after forward. A no-op for Continuous.
//  - static is_discrete: true when z takes values in a finite set.
// Optional hooks, with the defaults the trainers use when a quantizer has none:
//  - has_aux_gradient() const -> bool: whether backward adds an auxiliary gradient (into dz_e or
//    the parameter gradients). When false, the joint action pass back-propagates through the
//    quantizer once; when true (the default, always correct) it removes the auxiliary part by
//    running backward twice and restoring the parameter gradients.
//  - visit_buffers(v) (core/layer.hpp, HasBuffers): tensors that are state but not trained by
//    gradient; they are checkpointed with the model and never handed to an optimizer. Whether
//    the quantizer is stepped by the LAM's optimizer follows from whether it has parameters.
//  - save_state(ck, prefix) const / load_state(ck, prefix) (HasTrainingState): training state
//    that is neither a parameter nor a buffer (VectorQuantizer's restart generator); the
//    Stage1Trainer saves it with the training state so that a resumed run continues exactly.
//    load_state must validate everything before it changes anything.
#include <concepts>
#include <string>

#include "../core/layer.hpp"
#include "../io/checkpoint.hpp"

namespace clam {

template <class Q>
concept HasAuxLoss = requires(const Q& q, typename Q::Cache& c) {
  { q.aux_loss(c) } -> std::convertible_to<typename Q::Scalar>;
};
template <class Q>
concept HasUpdate = requires(Q& q, const Mat<typename Q::Scalar>& x, typename Q::Cache& c) { q.update(x, c); };
template <class Q>
concept HasDiscreteFlag = requires {
  { Q::is_discrete } -> std::convertible_to<bool>;
};
template <class Q>
concept QuantizerType = Layer<Q> && HasAuxLoss<Q> && HasUpdate<Q> && HasDiscreteFlag<Q>;

template <class Q>
concept HasTrainingState = requires(const Q& cq, Q& q, Checkpoint& ck, const Checkpoint& cck, const std::string& prefix) {
  cq.save_state(ck, prefix);
  q.load_state(cck, prefix);
};

// See has_aux_gradient() above; true when the quantizer does not say.
template <class Q>
bool quantizer_has_aux_gradient(const Q& q) {
  if constexpr (requires {
                  { q.has_aux_gradient() } -> std::convertible_to<bool>;
                })
    return q.has_aux_gradient();
  else
    return true;
}

#define CLAM_REQUIRE_QUANTIZER(Q)                                                                                       \
  CLAM_REQUIRE_LAYER(Q);                                                                                                \
  static_assert(::clam::HasAuxLoss<Q>, #Q " must define aux_loss(cache) const, the auxiliary loss of the last forward"); \
  static_assert(::clam::HasUpdate<Q>, #Q " must define update(z_e, cache), called once per training step (may do nothing)"); \
  static_assert(::clam::HasDiscreteFlag<Q>, #Q " must define static constexpr bool is_discrete")

}  // namespace clam
