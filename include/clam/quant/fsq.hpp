#pragma once
// Finite Scalar Quantization (Mentzer et al. 2023, "Finite Scalar Quantization: VQ-VAE Made
// Simple"): each of the d = levels.size() latent dimensions is squashed into a bounded range and
// rounded to one of L_i values, so the codebook is the implicit grid of prod(L_i) points.
//   bound(x)_i = tanh(x_i + shift_i) * half_l_i - offset_i,   half_l = (L - 1)(1 - 1e-3) / 2
//   offset = 0.5 for even L (the reachable integers are then -L/2 .. L/2 - 1), 0 for odd L
//   shift  = tan(offset / half_l), as in the paper's code, so that bound(0) ~ 0
//   z = round(bound(z_e)) / (L / 2)  (in [-1, 1]);  straight-through: dz_e = dz * bound'(z_e) / (L / 2)
// tan(x) agrees with atanh(x) (which would centre exactly) to third order (bound(0) = -1.4e-5 for
// L = 8, -0.04 for L = 2: 0 rounds to 0 either way), and unlike atanh it stays defined for L = 2,
// where offset / half_l = 0.5 / 0.4995 > 1.
// Nothing is learned: no parameters, aux_loss 0, update() a no-op; no codebook can collapse.
// Code index: digit_i = round(bound)_i + L_i / 2 in [0, L_i), index = sum_i digit_i * prod_{j<i} L_j
// (the first dimension varies fastest, like the reference implementation's basis).
#include <algorithm>
#include <cmath>
#include <span>
#include <string>
#include <vector>

#include "../core/error.hpp"
#include "../core/layer.hpp"

namespace clam {

template <class T = float>
class Fsq : public NoParameters {
 public:
  using Scalar = T;
  static constexpr bool is_discrete = true;
  static constexpr double bound_eps = 1e-3;  // keeps round(bound) inside the L levels

  struct Config {
    std::vector<int> levels = {8, 5, 5, 5};
  };
  struct Cache {
    std::vector<Index> indices;  // code index per column
  };

  explicit Fsq(const Config& c) : cfg_(c) {
    require(!c.levels.empty(), "Fsq: levels must not be empty");
    double product = 1;
    for (std::size_t i = 0; i < c.levels.size(); ++i) {
      const int L = c.levels[i];
      require(L >= 2, "Fsq: levels[" + std::to_string(i) + "] must be >= 2 (got " + std::to_string(L) + ")");
      product *= L;
    }
    require(product <= 2147483648.0,
            "Fsq: levels give " + std::to_string(product) + " codes; at most 2^31 are supported");
    for (std::size_t i = 0; i < c.levels.size(); ++i) {
      const int L = c.levels[i];
      const double half_l = (L - 1) * (1.0 - bound_eps) / 2.0;
      const double offset = L % 2 == 0 ? 0.5 : 0.0;
      half_l_.push_back(T(half_l));
      offset_.push_back(T(offset));
      shift_.push_back(T(std::tan(offset / half_l)));
      half_width_.push_back(L / 2);
      basis_.push_back(size_);
      size_ *= L;
    }
  }

  Index in_features() const { return static_cast<Index>(cfg_.levels.size()); }
  Index out_features() const { return static_cast<Index>(cfg_.levels.size()); }
  Index codebook_size() const { return size_; }
  const std::vector<int>& levels() const { return cfg_.levels; }
  const Config& config() const { return cfg_; }

  // The smooth function that the straight-through backward differentiates: bound(z_e) / (L / 2).
  void bounded(const Mat<T>& ze, Mat<T>& out) const {
    check_rows(ze, "bounded");
    ensure_shape(out, ze.rows(), ze.cols());
    for (Index n = 0; n < ze.cols(); ++n)
      for (Index i = 0; i < ze.rows(); ++i) out(i, n) = bound(i, ze(i, n)) / T(half_width_[i]);
  }

  void forward(const Mat<T>& ze, Mat<T>& z, Cache& c, const Context&) const {
    check_rows(ze, "forward");
    const Index d = ze.rows(), N = ze.cols();
    ensure_shape(z, d, N);
    c.indices.resize(static_cast<std::size_t>(N));
    for (Index n = 0; n < N; ++n) {
      Index idx = 0;
      for (Index i = 0; i < d; ++i) {
        // nearbyint rounds half to even, as jnp.round and torch.round.
        const T q = std::nearbyint(bound(i, ze(i, n)));
        z(i, n) = q / T(half_width_[i]);
        idx += (static_cast<Index>(q) + half_width_[i]) * basis_[i];
      }
      c.indices[static_cast<std::size_t>(n)] = idx;
    }
  }

  void backward(const Mat<T>& ze, const Mat<T>&, const Mat<T>& dz, Mat<T>* dze, Cache&, const Context&) {
    if (!dze) return;
    ensure_shape(*dze, ze.rows(), ze.cols());
    for (Index n = 0; n < ze.cols(); ++n)
      for (Index i = 0; i < ze.rows(); ++i) {
        const T t = std::tanh(ze(i, n) + shift_[i]);
        (*dze)(i, n) = dz(i, n) * (T(1) - t * t) * half_l_[i] / T(half_width_[i]);
      }
  }

  T aux_loss(const Cache&) const { return T(0); }
  bool has_aux_gradient() const { return false; }
  void update(const Mat<T>&, Cache&) {}

  const std::vector<Index>& indices(const Cache& c) const { return c.indices; }

  // exp(entropy) of the last batch's code usage (1 = one code, codebook_size() = uniform).
  double perplexity(const Cache& c) const {
    if (c.indices.empty()) return 0.0;
    std::vector<Index> sorted(c.indices);  // the grid can be large: count runs instead of a histogram
    std::sort(sorted.begin(), sorted.end());
    const double n = static_cast<double>(sorted.size());
    double H = 0;
    for (std::size_t a = 0; a < sorted.size();) {
      std::size_t b = a;
      while (b < sorted.size() && sorted[b] == sorted[a]) ++b;
      const double p = static_cast<double>(b - a) / n;
      H -= p * std::log(p);
      a = b;
    }
    return std::exp(H);
  }

  // Index of a grid point (a column of forward's output).
  template <class V>
  Index index_of(const Eigen::MatrixBase<V>& code) const {
    if (code.size() != in_features())
      throw ShapeError("Fsq::index_of: code has " + std::to_string(code.size()) + " entries, expected " +
                       std::to_string(in_features()));
    Index idx = 0;
    for (Index i = 0; i < in_features(); ++i) {
      const Index digit = static_cast<Index>(std::nearbyint(code(i) * T(half_width_[i]))) + half_width_[i];
      if (digit < 0 || digit >= cfg_.levels[i])
        throw ShapeError("Fsq::index_of: entry " + std::to_string(i) + " = " + std::to_string(double(code(i))) +
                         " is off the grid of " + std::to_string(cfg_.levels[i]) + " levels");
      idx += digit * basis_[i];
    }
    return idx;
  }
  // Grid points for code indices (e.g. from a discrete latent policy).
  void decode(std::span<const Index> idx, Mat<T>& z) const {
    ensure_shape(z, in_features(), static_cast<Index>(idx.size()));
    for (std::size_t j = 0; j < idx.size(); ++j) {
      if (idx[j] < 0 || idx[j] >= size_)
        throw ShapeError("Fsq::decode: index " + std::to_string(idx[j]) + " out of range [0, " + std::to_string(size_) + ")");
      Index rest = idx[j];
      for (Index i = 0; i < in_features(); ++i) {
        const Index digit = rest % cfg_.levels[i];
        rest /= cfg_.levels[i];
        z(i, static_cast<Index>(j)) = T(digit - half_width_[i]) / T(half_width_[i]);
      }
    }
  }

 private:
  T bound(Index i, T x) const { return std::tanh(x + shift_[i]) * half_l_[i] - offset_[i]; }
  void check_rows(const Mat<T>& ze, const char* what) const {
    if (ze.rows() != in_features())
      throw ShapeError(std::string("Fsq::") + what + ": input has " + std::to_string(ze.rows()) + " rows, levels has " +
                       std::to_string(in_features()) + " entries");
  }

  Config cfg_;
  std::vector<T> half_l_, offset_, shift_;
  std::vector<Index> half_width_, basis_;
  Index size_ = 1;
};

}  // namespace clam
