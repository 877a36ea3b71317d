#pragma once
// Regression metrics for decoded actions: R^2 (mean over output dimensions of 1 - SSE / SST, as
// scikit-learn's uniform average), the variance-weighted R^2 (1 - sum SSE / sum SST, scikit-learn's
// "variance_weighted": a dimension the target barely varies in, such as a gripper held open, cannot
// dominate it) and MSE.
#include <string>

#include "../core/error.hpp"
#include "../core/tensor.hpp"

namespace clam {

struct RegressionScore {
  double r2 = 0, mse = 0;
  double r2_weighted = 0;
  Index count = 0;
};

template <class T>
RegressionScore regression_score(const Mat<T>& pred, const Mat<T>& target) {
  if (pred.rows() != target.rows() || pred.cols() != target.cols() || pred.cols() == 0)
    throw ShapeError("regression_score: prediction " + detail::shape_str(pred.rows(), pred.cols()) + " vs target " +
                     detail::shape_str(target.rows(), target.cols()));
  RegressionScore s;
  s.count = pred.cols();
  double r2 = 0, sse_all = 0, sst_all = 0;
  Index dims = 0;
  for (Index i = 0; i < pred.rows(); ++i) {
    const auto t = target.row(i).template cast<double>();
    const auto p = pred.row(i).template cast<double>();
    const double mean = t.mean();
    const double sst = (t.array() - mean).square().sum();
    const double sse = (p - t).squaredNorm();
    s.mse += sse;
    sse_all += sse;
    sst_all += sst;
    if (sst > 1e-12) {
      r2 += 1.0 - sse / sst;
      ++dims;
    }
  }
  s.mse /= double(pred.size());
  s.r2 = dims ? r2 / double(dims) : 0.0;
  s.r2_weighted = sst_all > 1e-12 ? 1.0 - sse_all / sst_all : 0.0;
  return s;
}

}  // namespace clam
