#pragma once
// LayerNorm over the features of each column (PyTorch nn.LayerNorm(d), biased variance).
// Memory-bound, so both passes work column by column while the column is in L1: the forward
// reads x once and writes y (mean and 1 / std per column are kept, not the normalised input);
// the backward reads x and dy once, recomputes the normalised column, and writes dx, with
// dgamma / dbeta summed over the columns into per-feature accumulators.
// The sweeps over a column are written with Eigen's packet primitives (SSE2 / AVX2 / AVX-512,
// whatever the build enables) so that the backward's two reductions (mean of dxhat and of
// dxhat * xhat) ride along the sweep that normalises the column: two sweeps per column instead of
// four (measured at d 256 x 2048 columns: backward 119 -> 94 us, forward 80 -> 68 us; the variance
// stays two-pass).
#include <cmath>

#include "../core/error.hpp"
#include "../core/layer.hpp"
#include "../core/packet_code.hpp"
#include "../core/phase_timer.hpp"

CLAM_PACKET_CODE_BEGIN

namespace clam::detail {

// sum_i f(x_i) over one column, f(v) = v (Squares false) or (v - mean)^2 (true): four packet
// accumulators (the adds are latency-bound with one), then the scalar tail.
template <bool Squares, class T>
T ln_column_sum(const T* x, Index d, T mean) {
  namespace ei = Eigen::internal;
  using P = PacketOf<T>;
  constexpr Index S = kPacketLanes<T>;
  const P pm = ei::pset1<P>(mean);
  auto term = [&](Index i, P acc) {
    const P v = ei::ploadu<P>(x + i);
    if constexpr (Squares) {
      const P c = ei::psub(v, pm);
      return ei::pmadd(c, c, acc);
    } else {
      return ei::padd(v, acc);
    }
  };
  P a0 = ei::pset1<P>(T(0)), a1 = a0, a2 = a0, a3 = a0;
  Index i = 0;
  for (; i + 4 * S <= d; i += 4 * S) {
    a0 = term(i, a0);
    a1 = term(i + S, a1);
    a2 = term(i + 2 * S, a2);
    a3 = term(i + 3 * S, a3);
  }
  for (; i + S <= d; i += S) a0 = term(i, a0);
  T s = ei::predux(ei::padd(ei::padd(a0, a1), ei::padd(a2, a3)));
  for (; i < d; ++i) s += Squares ? (x[i] - mean) * (x[i] - mean) : x[i];
  return s;
}

// y = (x - mean) * r (* w + b when w, b are given).
template <class T>
void ln_normalise(const T* x, Index d, T mean, T r, const T* w, const T* b, T* y) {
  namespace ei = Eigen::internal;
  using P = PacketOf<T>;
  constexpr Index S = kPacketLanes<T>;
  const P pm = ei::pset1<P>(mean), pr = ei::pset1<P>(r);
  Index i = 0;
  if (w) {
    for (; i + S <= d; i += S)
      ei::pstoreu(y + i, ei::pmadd(ei::pmul(ei::psub(ei::ploadu<P>(x + i), pm), pr), ei::ploadu<P>(w + i), ei::ploadu<P>(b + i)));
    for (; i < d; ++i) y[i] = (x[i] - mean) * r * w[i] + b[i];
  } else {
    for (; i + S <= d; i += S) ei::pstoreu(y + i, ei::pmul(ei::psub(ei::ploadu<P>(x + i), pm), pr));
    for (; i < d; ++i) y[i] = (x[i] - mean) * r;
  }
}

// One sweep over a column of the backward: xhat = (x - mean) * r into `xhat`; dgamma += g * xhat
// and dbeta += g (when given); s1 = sum(dxhat), s2 = sum(dxhat * xhat) with dxhat = g * w (g
// without w).
template <class T>
void ln_backward_sweep(const T* x, const T* g, Index d, T mean, T r, const T* w, T* xhat, T* dgamma, T* dbeta, T& s1,
                       T& s2) {
  namespace ei = Eigen::internal;
  using P = PacketOf<T>;
  constexpr Index S = kPacketLanes<T>;
  const P pm = ei::pset1<P>(mean), pr = ei::pset1<P>(r);
  P a1 = ei::pset1<P>(T(0)), a2 = a1;
  Index i = 0;
  for (; i + S <= d; i += S) {
    const P h = ei::pmul(ei::psub(ei::ploadu<P>(x + i), pm), pr);
    const P gi = ei::ploadu<P>(g + i);
    ei::pstoreu(xhat + i, h);
    if (dgamma) {
      ei::pstoreu(dgamma + i, ei::pmadd(gi, h, ei::ploadu<P>(dgamma + i)));
      ei::pstoreu(dbeta + i, ei::padd(gi, ei::ploadu<P>(dbeta + i)));
    }
    const P gw = w ? ei::pmul(gi, ei::ploadu<P>(w + i)) : gi;
    a1 = ei::padd(a1, gw);
    a2 = ei::pmadd(gw, h, a2);
  }
  s1 = ei::predux(a1);
  s2 = ei::predux(a2);
  for (; i < d; ++i) {
    const T h = (x[i] - mean) * r;
    xhat[i] = h;
    if (dgamma) {
      dgamma[i] += g[i] * h;
      dbeta[i] += g[i];
    }
    const T gw = w ? g[i] * w[i] : g[i];
    s1 += gw;
    s2 += gw * h;
  }
}

// dx = r * (g * w - m1 - xhat * m2) (g without w).
template <class T>
void ln_input_gradient(const T* g, const T* xhat, Index d, T r, T m1, T m2, const T* w, T* dx) {
  namespace ei = Eigen::internal;
  using P = PacketOf<T>;
  constexpr Index S = kPacketLanes<T>;
  const P pr = ei::pset1<P>(r), p1 = ei::pset1<P>(m1), p2 = ei::pset1<P>(m2);
  Index i = 0;
  for (; i + S <= d; i += S) {
    const P gi = ei::ploadu<P>(g + i);
    const P gw = w ? ei::pmul(gi, ei::ploadu<P>(w + i)) : gi;
    ei::pstoreu(dx + i, ei::pmul(pr, ei::psub(ei::psub(gw, p1), ei::pmul(ei::ploadu<P>(xhat + i), p2))));
  }
  for (; i < d; ++i) dx[i] = r * ((w ? g[i] * w[i] : g[i]) - m1 - xhat[i] * m2);
}

}  // namespace clam::detail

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
    const T inv_d = T(1) / T(d), eps = T(cfg_.eps);  // multiplications: a division per column is on its critical path
    const T* w = cfg_.affine ? weight_.value().data() : nullptr;
    const T* b = cfg_.affine ? bias_.value().data() : nullptr;
    for (Index j = 0; j < n; ++j) {
      const T* xj = x.data() + j * d;
      const T mean = detail::ln_column_sum<false>(xj, d, T(0)) * inv_d;
      const T var = detail::ln_column_sum<true>(xj, d, mean) * inv_d;
      const T r = T(1) / std::sqrt(var + eps);
      c.mean(j) = mean;
      c.rstd(j) = r;
      detail::ln_normalise(xj, d, mean, r, w, b, y.data() + j * d);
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
    const T* w = affine ? weight_.value().data() : nullptr;
    const T inv_d = T(1) / T(d);
    for (Index j = 0; j < n; ++j) {
      const T* xj = x.data() + j * d;
      const T* gj = dy.data() + j * d;
      const T r = c.rstd(j);
      T m1 = 0, m2 = 0;  // mean(dxhat), mean(dxhat * xhat)
      detail::ln_backward_sweep(xj, gj, d, c.mean(j), r, w, c.xhat.data(), affine ? c.dgamma.data() : nullptr,
                                affine ? c.dbeta.data() : nullptr, m1, m2);
      if (dx) detail::ln_input_gradient(gj, c.xhat.data(), d, r, m1 * inv_d, m2 * inv_d, w, dx->data() + j * d);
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

CLAM_PACKET_CODE_END
