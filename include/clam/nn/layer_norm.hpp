#pragma once
// LayerNorm over the features of each column (PyTorch nn.LayerNorm(d), biased variance).
#include "../core/error.hpp"
#include "../core/layer.hpp"
#include "../core/phase_timer.hpp"

namespace clam {

template <class T = float>
class LayerNorm {
 public:
  using Scalar = T;
  struct Config {
    Index features = 0;
    double eps = 1e-5;
    bool affine = true;
  };
  struct Cache {
    Mat<T> xhat;                                    // normalised input
    Eigen::Matrix<T, 1, Eigen::Dynamic> rstd;       // 1 / sqrt(var + eps) per column
    Eigen::Matrix<T, 1, Eigen::Dynamic> tmp;
  };

  explicit LayerNorm(const Config& c) : cfg_(c), weight_(c.features, c.affine ? 1 : 0), bias_(c.features, c.affine ? 1 : 0) {
    require(c.features > 0, "LayerNorm: features must be positive");
    require(c.eps > 0, "LayerNorm: eps must be positive");
  }
  Index in_features() const { return cfg_.features; }
  Index out_features() const { return cfg_.features; }

  template <class V>
  void visit_params(V&& v) {
    if (!cfg_.affine) return;
    v("weight", weight_);
    v("bias", bias_);
  }
  void init(Rng&) {
    if (!cfg_.affine) return;
    weight_.value().setOnes();
    bias_.value().setZero();
  }

  void forward(const Mat<T>& x, Mat<T>& y, Cache& c, const Context&) const {
    CLAM_PHASE("layernorm fwd");
    const Index d = x.rows(), n = x.cols();
    ensure_shape(c.xhat, d, n);
    ensure_shape(c.rstd, 1, n);
    ensure_shape(y, d, n);
    const T inv_d = T(1) / T(d);
    for (Index j = 0; j < n; ++j) {
      const auto col = x.col(j);
      const T mean = col.sum() * inv_d;
      const T var = (col.array() - mean).square().sum() * inv_d;
      const T r = T(1) / std::sqrt(var + T(cfg_.eps));
      c.rstd(j) = r;
      c.xhat.col(j).array() = (col.array() - mean) * r;
    }
    if (cfg_.affine)
      y.array() = (c.xhat.array().colwise() * weight_.value().col(0).array()).colwise() + bias_.value().col(0).array();
    else
      y = c.xhat;
  }
  void backward(const Mat<T>&, const Mat<T>&, const Mat<T>& dy, Mat<T>* dx, Cache& c, const Context&) {
    CLAM_PHASE("layernorm bwd");
    const Index d = dy.rows(), n = dy.cols();
    if (cfg_.affine) {
      weight_.grad().col(0) += (dy.array() * c.xhat.array()).rowwise().sum().matrix();
      bias_.grad().col(0) += dy.rowwise().sum();
    }
    if (!dx) return;
    ensure_shape(*dx, d, n);
    // dxhat = dy * gamma; dx = rstd * (dxhat - mean(dxhat) - xhat * mean(dxhat * xhat))
    if (cfg_.affine)
      dx->array() = dy.array().colwise() * weight_.value().col(0).array();
    else
      *dx = dy;
    const T inv_d = T(1) / T(d);
    for (Index j = 0; j < n; ++j) {
      auto g = dx->col(j);
      const T m1 = g.sum() * inv_d;
      const T m2 = g.dot(c.xhat.col(j)) * inv_d;
      g.array() = c.rstd(j) * (g.array() - m1 - c.xhat.col(j).array() * m2);
    }
  }
  Param<T>& weight() { return weight_; }
  Param<T>& bias() { return bias_; }

 private:
  Config cfg_;
  Param<T> weight_, bias_;
};

}  // namespace clam
