#pragma once
// Per-feature mean / standard deviation, fitted on training data, stored with the model and
// applied inside the run-time policy. Constant features get std 1 (they carry no signal, and
// dividing by ~0 would amplify noise).
#include <cmath>
#include <span>
#include <string>
#include <utility>
#include <vector>

#include "../core/error.hpp"
#include "../core/tensor.hpp"
#include "../io/checkpoint.hpp"

namespace clam {

template <class T = float>
class Normalizer {
 public:
  Normalizer() = default;
  explicit Normalizer(Index dim) : mean_(Vec<T>::Zero(dim)), std_(Vec<T>::Ones(dim)), inv_std_(Vec<T>::Ones(dim)) {}
  // Given statistics (e.g. a FrameStore's per-channel normalisation); deviations must be positive.
  Normalizer(Vec<T> mean, Vec<T> stddev) : mean_(std::move(mean)), std_(std::move(stddev)) {
    if (mean_.size() != std_.size() || !mean_.allFinite() || !std_.allFinite() || (std_.array() <= T(0)).any())
      throw ConfigError("Normalizer: need as many finite means as positive finite deviations");
    inv_std_ = std_.cwiseInverse();
  }

  void fit(const Mat<T>& x, double min_std = 1e-6) {
    if (x.cols() < 1) throw DataError("Normalizer::fit: no samples");
    const Index d = x.rows();
    Vec<double> m = Vec<double>::Zero(d), s = Vec<double>::Zero(d);
    for (Index j = 0; j < x.cols(); ++j) m += x.col(j).template cast<double>();
    m /= double(x.cols());
    for (Index j = 0; j < x.cols(); ++j) s += (x.col(j).template cast<double>() - m).array().square().matrix();
    s = (s / double(x.cols())).array().sqrt();
    for (Index i = 0; i < d; ++i)
      if (s(i) < min_std) s(i) = 1.0;
    mean_ = m.cast<T>();
    std_ = s.cast<T>();
    inv_std_ = std_.cwiseInverse();
  }
  Index dim() const { return mean_.size(); }
  const Vec<T>& mean() const { return mean_; }
  const Vec<T>& stddev() const { return std_; }

  // In place, on every column of a (dim * k, n) matrix of k stacked frames (windows).
  void normalize(Mat<T>& x) const {
    check(x.rows());
    const Index k = x.rows() / dim();
    for (Index f = 0; f < k; ++f)
      x.middleRows(f * dim(), dim()) = ((x.middleRows(f * dim(), dim()).colwise() - mean_).array().colwise() * inv_std_.array()).matrix();
  }
  void denormalize(Mat<T>& x) const {
    check(x.rows());
    const Index k = x.rows() / dim();
    for (Index f = 0; f < k; ++f)
      x.middleRows(f * dim(), dim()) = ((x.middleRows(f * dim(), dim()).array().colwise() * std_.array()).matrix().colwise() + mean_);
  }
  // Allocation-free single-vector forms for the control loop.
  template <class In, class Out>
  void normalize_vector(const In& in, Out& out) const {
    out = (in - mean_).cwiseProduct(inv_std_);
  }
  template <class In, class Out>
  void denormalize_vector(const In& in, Out& out) const {
    out = in.cwiseProduct(std_) + mean_;
  }

  void save(Checkpoint& ck, const std::string& prefix) const {
    ck.put<T>(prefix + "mean", mean_.data(), {static_cast<std::uint64_t>(dim())});
    ck.put<T>(prefix + "std", std_.data(), {static_cast<std::uint64_t>(dim())});
  }
  // Shapes are checked before anything is allocated (expect_dim may come from the same file).
  void load(const Checkpoint& ck, const std::string& prefix, Index expect_dim) {
    const std::vector<std::uint64_t> shape{static_cast<std::uint64_t>(expect_dim)};
    ck.expect<T>(prefix + "mean", shape);
    ck.expect<T>(prefix + "std", shape);
    Vec<T> m(expect_dim), s(expect_dim);
    ck.get<T>(prefix + "mean", std::span<T>(m.data(), expect_dim), shape);
    ck.get<T>(prefix + "std", std::span<T>(s.data(), expect_dim), shape);
    for (Index i = 0; i < expect_dim; ++i) {
      if (!std::isfinite(m(i)))
        throw CheckpointError(ck.source() + ": tensor '" + prefix + "mean' holds a non-finite value at " + std::to_string(i));
      if (!(s(i) > 0) || !std::isfinite(s(i)))
        throw CheckpointError(ck.source() + ": tensor '" + prefix + "std' holds " + std::to_string(s(i)) + " at " + std::to_string(i) +
                              " (a standard deviation must be positive and finite)");
    }
    mean_ = m;
    std_ = s;
    inv_std_ = std_.cwiseInverse();
  }

 private:
  void check(Index rows) const {
    if (dim() == 0 || rows % dim() != 0)
      throw ShapeError("Normalizer: " + std::to_string(rows) + " rows is not a multiple of the fitted dimension " + std::to_string(dim()));
  }
  Vec<T> mean_, std_, inv_std_;
};

}  // namespace clam
