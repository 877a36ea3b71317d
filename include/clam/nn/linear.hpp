#pragma once
// Fully connected layer y = W x + b, W of shape (out, in) as in PyTorch.
#include <cmath>

#include "../core/error.hpp"
#include "../core/gemm.hpp"
#include "../core/layer.hpp"
#include "../core/phase_timer.hpp"
#include "../core/row_sums.hpp"

namespace clam {

template <class T = float>
class Linear {
 public:
  using Scalar = T;
  struct Config {
    Index in = 0, out = 0;
    bool bias = true;
  };
  struct Cache {};

  explicit Linear(const Config& c) : cfg_(c), weight_(c.out, c.in), bias_(c.out, c.bias ? 1 : 0) {
    require(c.in > 0 && c.out > 0, "Linear: in and out must be positive (got in=" + std::to_string(c.in) +
                                       ", out=" + std::to_string(c.out) + ")");
  }
  Index in_features() const { return cfg_.in; }
  Index out_features() const { return cfg_.out; }
  const Config& config() const { return cfg_; }

  template <class V>
  void visit_params(V&& v) {
    v("weight", weight_);
    if (cfg_.bias) v("bias", bias_);
  }
  // PyTorch's default: kaiming_uniform(a = sqrt 5) on W, i.e. U(-1/sqrt(in), 1/sqrt(in)) for W and b.
  void init(Rng& rng) {
    const double bound = 1.0 / std::sqrt(static_cast<double>(cfg_.in));
    fill_uniform(weight_.value(), rng, -bound, bound);
    if (cfg_.bias) fill_uniform(bias_.value(), rng, -bound, bound);
  }

  template <class X, class Y>
  void apply(const X& x, Y& y) const {
    // With a bias, y starts as the broadcast bias and the product accumulates into it: Eigen zeroes
    // the destination of `y = W x` before accumulating, so this saves that pass and the separate
    // read-modify-write pass of `y += b` (the same with EIGEN_USE_BLAS, where beta is 1). The
    // products use core/gemm.hpp so that large ones do not allocate Eigen's packing blocks.
    if (cfg_.bias) {
      {
        CLAM_PHASE("bias fwd");
        y.colwise() = bias_.value().col(0);
      }
      CLAM_PHASE("gemm fwd");
      product_add(y, weight_.value(), x);
    } else {
      CLAM_PHASE("gemm fwd");
      product_into(y, weight_.value(), x);
    }
  }
  void forward(const Mat<T>& x, Mat<T>& y, Cache&, const Context&) const {
    ensure_shape(y, cfg_.out, x.cols());
    apply(x, y);
  }
  void backward(const Mat<T>& x, const Mat<T>&, const Mat<T>& dy, Mat<T>* dx, Cache&, const Context&) {
    if (!dx) return backward(x, dy);
    ensure_shape(*dx, cfg_.in, dy.cols());
    backward(x, dy, *dx);
  }
  // The backward of apply(x, y) for any Eigen input (a view of some columns, a strided token
  // map): ADDS dL/dW and dL/db. The second form also writes dL/dx into `dx`, any writable Eigen
  // expression of shape (in, columns) (a block of a larger gradient, a token map).
  template <class X>
  void backward(const X& x, const Mat<T>& dy) {
    {
      CLAM_PHASE("gemm dW");
      product_add(weight_.grad(), dy, x.transpose());
    }
    if (cfg_.bias) {
      CLAM_PHASE("bias grad");
      add_row_sums(bias_.grad().col(0), dy);  // core/row_sums.hpp: dy.rowwise().sum(), faster
    }
  }
  template <class X, class DX>
  void backward(const X& x, const Mat<T>& dy, DX&& dx) {
    backward(x, dy);
    CLAM_PHASE("gemm dx");
    product_into(dx, weight_.value().transpose(), dy);
  }

  Param<T>& weight() { return weight_; }
  Param<T>& bias() { return bias_; }
  const Param<T>& weight() const { return weight_; }
  const Param<T>& bias() const { return bias_; }

 private:
  Config cfg_;
  Param<T> weight_, bias_;
};

}  // namespace clam
