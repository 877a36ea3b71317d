#pragma once
// The loss slot of the trainers (Stage1Trainer, SupervisedTrainer, DynamoPretrainer): a type with
//   static T forward_backward<T>(const Mat<T>& pred, const Mat<T>& target, Mat<T>* grad, T scale)
// that returns the loss and writes scale * dL/dpred into *grad (grad may be nullptr). MseLoss and
// CosineLoss are two; CLAM_REQUIRE_LOSS(L, T) turns a mismatch into one readable line.
#include <concepts>

#include "../core/tensor.hpp"

namespace clam {

template <class L, class T>
concept LossFunction = requires(const Mat<T>& pred, const Mat<T>& target, Mat<T>* grad, T scale) {
  { L::template forward_backward<T>(pred, target, grad, scale) } -> std::convertible_to<T>;
};

#define CLAM_REQUIRE_LOSS(L, T) \
  static_assert(::clam::LossFunction<L, T>, #L " must define static T forward_backward<T>(pred, target, Mat<T>* grad, T scale)")

}  // namespace clam
