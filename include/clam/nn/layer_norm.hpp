#pragma once
// LayerNorm over the features of each column (PyTorch nn.LayerNorm(d), biased variance).
// Memory-bound, so both passes work column by column while the column is in L1: the forward
// reads x once and writes y (mean and 1 / std per column are kept, not the normalised input);
// the backward reads x and dy once, recomputes the normalised column, and writes dx, with
// dgamma / dbeta summed over the columns into per-feature accumulators.
#include <cmath>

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
    Eigen::Array<T, 1, Eigen::Dynamic> mean, rstd;  // per column: mean, 1 / sqrt(var + eps)
    Eigen::Array<T, Eigen::Dynamic, 1> xhat;        // backward scratch: one column
    Eigen::Array<T, Eigen::Dynamic, 1> dgamma, dbeta;  // backward: per-feature sums over the columns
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

  // y may not alias x: the backward recomputes the normalised input from x.
  void forward(const Mat<T>& x, Mat<T>& y, Cache& c, const Context&) const {
    CLAM_PHASE("layernorm fwd");
    const Index d = x.rows(), n = x.cols();
    if (d != cfg_.features)
      throw ShapeError("LayerNorm: input has " + std::to_string(d) + " features, expected " + std::to_string(cfg_.features));
    ensure_shape(c.mean, 1, n);
    ensure_shape(c.rstd, 1, n);
    ensure_shape(y, d, n);
    const T inv_d = T(1) / T(d), eps = T(cfg_.eps);
    for (Index j = 0; j < n; ++j) {
      const auto xj = x.col(j).array();
      const T mean = xj.sum() * inv_d;
      const T var = (xj - mean).square().sum() * inv_d;
      const T r = T(1) / std::sqrt(var + eps);
      c.mean(j) = mean;
      c.rstd(j) = r;
      if (cfg_.affine)
        y.col(j).array() = (xj - mean) * r * weight_.value().col(0).array() + bias_.value().col(0).array();
      else
        y.col(j).array() = (xj - mean) * r;
    }
  }
  // dxhat = dy * gamma; dx = rstd * (dxhat - mean(dxhat) - xhat * mean(dxhat * xhat)).
  void backward(const Mat<T>& x, const Mat<T>&, const Mat<T>& dy, Mat<T>* dx, Cache& c, const Context&) {
    CLAM_PHASE("layernorm bwd");
    const Index d = dy.rows(), n = dy.cols();
    if (x.rows() != d || x.cols() != n || c.mean.size() != n)
      throw ShapeError("LayerNorm::backward: input, gradient and the last forward do not match");
    if (dx) ensure_shape(*dx, d, n);
    ensure_shape(c.xhat, d, 1);
    const bool affine = cfg_.affine;
    if (affine) {
      ensure_shape(c.dgamma, d, 1);
      ensure_shape(c.dbeta, d, 1);
      c.dgamma.setZero();
      c.dbeta.setZero();
    }
    const T inv_d = T(1) / T(d);
    for (Index j = 0; j < n; ++j) {
      const auto gy = dy.col(j).array();
      {  // one sweep: the normalised column, and its terms of dgamma / dbeta
        const T* __restrict xj = x.data() + j * d;
        const T* __restrict gj = dy.data() + j * d;
        T* __restrict xh = c.xhat.data();
        const T mean = c.mean(j), r = c.rstd(j);
        if (affine) {
          T* __restrict dgamma = c.dgamma.data();
          T* __restrict dbeta = c.dbeta.data();
          for (Index i = 0; i < d; ++i) {
            xh[i] = (xj[i] - mean) * r;
            dgamma[i] += gj[i] * xh[i];
            dbeta[i] += gj[i];
          }
        } else {
          for (Index i = 0; i < d; ++i) xh[i] = (xj[i] - mean) * r;
        }
      }
      if (!dx) continue;
      if (affine) {
        const auto g = gy * weight_.value().col(0).array();
        const T m1 = g.sum() * inv_d;
        const T m2 = (g * c.xhat).sum() * inv_d;
        dx->col(j).array() = c.rstd(j) * (g - m1 - c.xhat * m2);
      } else {
        const T m1 = gy.sum() * inv_d;
        const T m2 = (gy * c.xhat).sum() * inv_d;
        dx->col(j).array() = c.rstd(j) * (gy - m1 - c.xhat * m2);
      }
    }
    if (affine) {
      weight_.grad().col(0) += c.dgamma.matrix();
      bias_.grad().col(0) += c.dbeta.matrix();
    }
  }
  Param<T>& weight() { return weight_; }
  Param<T>& bias() { return bias_; }

 private:
  Config cfg_;
  Param<T> weight_, bias_;
};

}  // namespace clam
