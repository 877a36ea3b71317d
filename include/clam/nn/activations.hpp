#pragma once
// Element-wise activations. Each is a Layer with no parameters; in/out features are set by the
// container (Sequential passes the previous width) or by Config::features.
#include <algorithm>
#include <cmath>
#include <type_traits>

#include "../core/layer.hpp"

namespace clam {

namespace detail {
// CRTP base: Derived provides value(x) and derivative(x, y) as Eigen array expressions, or
// gradient(x, y, dy) = dy * derivative when that has a cheaper form.
template <class Derived, class T>
class Pointwise : public NoParameters {
 public:
  using Scalar = T;
  struct Cache {};
  Index in_features() const { return features_; }
  Index out_features() const { return features_; }
  void set_features(Index f) { features_ = f; }

  void forward(const Mat<T>& x, Mat<T>& y, Cache&, const Context&) const {
    ensure_shape(y, x.rows(), x.cols());
    y.array() = self().value(x.array());
  }
  void backward(const Mat<T>& x, const Mat<T>& y, const Mat<T>& dy, Mat<T>* dx, Cache&, const Context&) {
    if (!dx) return;
    ensure_shape(*dx, dy.rows(), dy.cols());
    if constexpr (requires { self().gradient(x.array(), y.array(), dy.array()); })
      dx->array() = self().gradient(x.array(), y.array(), dy.array());
    else
      dx->array() = dy.array() * self().derivative(x.array(), y.array());
  }

 protected:
  Index features_ = 0;

 private:
  const Derived& self() const { return static_cast<const Derived&>(*this); }
};
}  // namespace detail

template <class T = float>
class Relu : public detail::Pointwise<Relu<T>, T> {
 public:
  struct Config {
    Index features = 0;
  };
  explicit Relu(const Config& c = {}) { this->features_ = c.features; }
  template <class A>
  auto value(const A& x) const { return x.max(T(0)); }
  template <class A, class B>
  auto derivative(const A& x, const B&) const { return (x > T(0)).template cast<T>(); }
  // dy * derivative as a select: Eigen does not vectorise the bool -> T cast (10x slower).
  // dy * 0 (not a literal 0) keeps the product's sign of zero and NaNs: bitwise dy * derivative.
  template <class A, class B, class G>
  auto gradient(const A& x, const B&, const G& dy) const { return (x > T(0)).select(dy, dy * T(0)); }
};

template <class T = float>
class LeakyRelu : public detail::Pointwise<LeakyRelu<T>, T> {
 public:
  struct Config {
    Index features = 0;
    double negative_slope = 0.01;  // PyTorch's default; the CLAM reference uses 0.2
  };
  explicit LeakyRelu(const Config& c = {}) : slope_(static_cast<T>(c.negative_slope)) { this->features_ = c.features; }
  template <class A>
  auto value(const A& x) const { return (x > T(0)).select(x, x * slope_); }
  template <class A, class B>
  auto derivative(const A& x, const B&) const { return (x > T(0)).template cast<T>() * (T(1) - slope_) + slope_; }
  // dy * derivative as a select (the cast above is not vectorised); bitwise the same, as
  // (1 - slope) + slope rounds to exactly 1.
  template <class A, class B, class G>
  auto gradient(const A& x, const B&, const G& dy) const { return (x > T(0)).select(dy, dy * slope_); }
  T slope() const { return slope_; }

 private:
  T slope_;
};

template <class T = float>
class Tanh : public detail::Pointwise<Tanh<T>, T> {
 public:
  struct Config {
    Index features = 0;
  };
  explicit Tanh(const Config& c = {}) { this->features_ = c.features; }
  template <class A>
  auto value(const A& x) const { return x.tanh(); }
  template <class A, class B>
  auto derivative(const A&, const B& y) const { return T(1) - y.square(); }
};

template <class T = float>
class Sigmoid : public detail::Pointwise<Sigmoid<T>, T> {
 public:
  struct Config {
    Index features = 0;
  };
  explicit Sigmoid(const Config& c = {}) { this->features_ = c.features; }
  template <class A>
  auto value(const A& x) const { return T(1) / (T(1) + (-x).exp()); }
  template <class A, class B>
  auto derivative(const A&, const B& y) const { return y * (T(1) - y); }
};

template <class T = float>
class Silu : public detail::Pointwise<Silu<T>, T> {
 public:
  struct Config {
    Index features = 0;
  };
  explicit Silu(const Config& c = {}) { this->features_ = c.features; }
  template <class A>
  auto value(const A& x) const { return x / (T(1) + (-x).exp()); }
  template <class A, class B>
  auto derivative(const A& x, const B&) const {
    auto s = T(1) / (T(1) + (-x).exp());
    return s * (T(1) + x * (T(1) - s));
  }
};

enum class GeluApproximation { none, tanh };

namespace detail {
// erf for float, vectorised: the rational approximation Eigen itself uses for float erf
// (unsupported/Eigen/SpecialFunctions, generic_fast_erf_float; within 4e-7 of glibc's erff, i.e.
// float rounding level). glibc's scalar erff costs ~25 ns per element and, as a scalar functor,
// also keeps the rest of the GELU expression (exp included) from vectorising.
// For each chunk of up to 256 elements of in[0, n): erf(scale * in) into a stack chunk, then
// use(i, len, erf_chunk) while the chunk is in registers / L1, so a caller's formula around the
// erf costs no pass over memory of its own.
template <class T, class Use>
void erf_scaled_chunks(const T* in, Index n, T scale, Use&& use) {
  using Chunk = Eigen::Array<T, Eigen::Dynamic, 1, 0, 256, 1>;
  for (Index i = 0; i < n; i += 256) {
    const Index len = std::min<Index>(256, n - i);
    const Eigen::Map<const Eigen::Array<T, Eigen::Dynamic, 1>> xi(in + i, len);
    Chunk x = (xi * scale).max(T(-4)).min(T(4));
    const Chunk x2 = x * x;
    Chunk p = x2 * T(-2.72614225801306e-10) + T(2.77068142495902e-08);
    p = x2 * p + T(-2.10102402082508e-06);
    p = x2 * p + T(-5.69250639462346e-05);
    p = x2 * p + T(-7.34990630326855e-04);
    p = x2 * p + T(-2.95459980854025e-03);
    p = x2 * p + T(-1.60960333262415e-02);
    p = x * p;
    Chunk q = x2 * T(-1.45660718464996e-05) + T(-2.13374055278905e-04);
    q = x2 * q + T(-1.68282697438203e-03);
    q = x2 * q + T(-7.37332916720468e-03);
    q = x2 * q + T(-1.42647390514189e-02);
    const Chunk erf = p / q;
    use(i, len, erf);
  }
}
}  // namespace detail

// GELU, exact (erf) or PyTorch's tanh approximation.
template <class T = float>
class Gelu : public detail::Pointwise<Gelu<T>, T> {
 public:
  struct Config {
    Index features = 0;
    GeluApproximation approximate = GeluApproximation::none;
  };
  explicit Gelu(const Config& c = {}) : approx_(c.approximate) { this->features_ = c.features; }

  void forward(const Mat<T>& x, Mat<T>& y, typename Gelu::Cache&, const Context&) const {
    ensure_shape(y, x.rows(), x.cols());
    if (approx_ == GeluApproximation::none) {
      if constexpr (std::is_same_v<T, float>) {
        const T* xd = x.data();
        T* yd = y.data();
        detail::erf_scaled_chunks(xd, x.size(), T(M_SQRT1_2), [&](Index i, Index len, const auto& erf) {
          const Eigen::Map<const Eigen::Array<T, Eigen::Dynamic, 1>> xi(xd + i, len);
          Eigen::Map<Eigen::Array<T, Eigen::Dynamic, 1>>(yd + i, len) = T(0.5) * xi * (T(1) + erf);
        });
        return;
      }
      {
        y.array() = T(0.5) * x.array() * (T(1) + (x.array() * T(M_SQRT1_2)).unaryExpr([](T v) { return std::erf(v); }));
      }
    } else {
      const T k = T(std::sqrt(2.0 / M_PI));
      y.array() = T(0.5) * x.array() * (T(1) + (k * (x.array() + T(0.044715) * x.array().cube())).tanh());
    }
  }
  void backward(const Mat<T>& x, const Mat<T>&, const Mat<T>& dy, Mat<T>* dx, typename Gelu::Cache&, const Context&) {
    if (!dx) return;
    ensure_shape(*dx, dy.rows(), dy.cols());
    const auto xa = x.array();
    if (approx_ == GeluApproximation::none) {
      const T inv_sqrt_2pi = T(0.5 * M_2_SQRTPI * M_SQRT1_2);  // 1/sqrt(2 pi)
      if constexpr (std::is_same_v<T, float>) {
        const T* xd = x.data();
        const T* gd = dy.data();
        T* od = dx->data();
        detail::erf_scaled_chunks(xd, x.size(), T(M_SQRT1_2), [&](Index i, Index len, const auto& erf) {
          using A = Eigen::Array<T, Eigen::Dynamic, 1>;
          const Eigen::Map<const A> xi(xd + i, len), gi(gd + i, len);
          Eigen::Map<A>(od + i, len) = gi * (T(0.5) * (T(1) + erf) + xi * inv_sqrt_2pi * (T(-0.5) * xi.square()).exp());
        });
        return;
      }
      dx->array() = dy.array() * (T(0.5) * (T(1) + (xa * T(M_SQRT1_2)).unaryExpr([](T v) { return std::erf(v); })) + xa * inv_sqrt_2pi * (T(-0.5) * xa.square()).exp());
    } else {
      const T k = T(std::sqrt(2.0 / M_PI));
      const auto u = k * (xa + T(0.044715) * xa.cube());
      const auto t = u.tanh();
      dx->array() = dy.array() * (T(0.5) * (T(1) + t) + T(0.5) * xa * (T(1) - t.square()) * k * (T(1) + T(3 * 0.044715) * xa.square()));
    }
  }
  GeluApproximation approximation() const { return approx_; }

 private:
  GeluApproximation approx_;
};

// Identity: useful as the "no output activation" choice in templates.
template <class T = float>
class Identity : public detail::Pointwise<Identity<T>, T> {
 public:
  struct Config {
    Index features = 0;
  };
  explicit Identity(const Config& c = {}) { this->features_ = c.features; }
  template <class A>
  auto value(const A& x) const { return x; }
  template <class A, class B>
  auto derivative(const A& x, const B&) const { return x * T(0) + T(1); }
};

}  // namespace clam
