#pragma once
// Mean squared error, mean over all elements (PyTorch's reduction='mean'), optionally masked:
// mask(i, j) in {0, 1} (or a single row broadcast over features); the mean is over kept elements.
#include <string>

#include "../core/error.hpp"
#include "../core/phase_timer.hpp"
#include "../core/tensor.hpp"

namespace clam {

struct MseLoss {
  // Returns the loss and writes dL/dpred * scale into grad (scale lets callers weight a loss term).
  template <class T>
  static T forward_backward(const Mat<T>& pred, const Mat<T>& target, Mat<T>* grad, T scale = T(1),
                            const Mat<T>* mask = nullptr) {
    CLAM_PHASE("loss");
    check(pred, target, mask);
    if (!mask) {
      const T n = T(pred.size());
      const T loss = (pred - target).squaredNorm() / n;
      if (grad) {
        ensure_shape(*grad, pred.rows(), pred.cols());
        grad->noalias() = (pred - target) * (T(2) * scale / n);
      }
      return loss;
    }
    const bool per_column = mask->rows() == 1;
    const T kept = per_column ? mask->sum() * T(pred.rows()) : mask->sum();
    if (kept <= T(0)) throw ShapeError("MseLoss: the mask keeps no element");
    T loss = 0;
    if (grad) ensure_shape(*grad, pred.rows(), pred.cols());
    for (Index j = 0; j < pred.cols(); ++j)
      for (Index i = 0; i < pred.rows(); ++i) {
        const T m = per_column ? (*mask)(0, j) : (*mask)(i, j);
        const T d = pred(i, j) - target(i, j);
        loss += m * d * d;
        if (grad) (*grad)(i, j) = T(2) * scale * m * d / kept;
      }
    return loss / kept;
  }
  template <class T>
  static T value(const Mat<T>& pred, const Mat<T>& target, const Mat<T>* mask = nullptr) {
    return forward_backward<T>(pred, target, nullptr, T(1), mask);
  }

 private:
  template <class T>
  static void check(const Mat<T>& p, const Mat<T>& t, const Mat<T>* mask) {
    if (p.rows() != t.rows() || p.cols() != t.cols())
      throw ShapeError("MseLoss: prediction " + detail::shape_str(p.rows(), p.cols()) + " vs target " +
                       detail::shape_str(t.rows(), t.cols()));
    if (mask && !((mask->rows() == p.rows() || mask->rows() == 1) && mask->cols() == p.cols()))
      throw ShapeError("MseLoss: mask " + detail::shape_str(mask->rows(), mask->cols()) + " does not fit " +
                       detail::shape_str(p.rows(), p.cols()));
  }
};

}  // namespace clam
