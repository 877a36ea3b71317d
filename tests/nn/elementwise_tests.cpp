// The fast forms of the element-wise and per-column layers against their plain formulas:
// dropout masks (same values and random stream as one uniform() per element), ReLU / LeakyReLU
// gradients (bitwise dy * derivative), GELU computed in chunks (in place or not, the same
// values), and LayerNorm against the textbook two-pass formula (its vectorised float sweeps too).
#include <clam/clam.hpp>
#include <doctest/doctest.h>

#include <cmath>
#include <cstring>
#include <limits>
#include <vector>

using namespace clam;

namespace {
template <class T>
bool same_bits(const Mat<T>& a, const Mat<T>& b) {
  return a.rows() == b.rows() && a.cols() == b.cols() &&
         (a.size() == 0 || std::memcmp(a.data(), b.data(), sizeof(T) * std::size_t(a.size())) == 0);
}
}  // namespace

TEST_CASE("dropout masks: the values and the random stream of one uniform() < p per element") {
  auto run = [](auto zero, double p, Index n) {
    using T = decltype(zero);
    const T keep = T(1.0 / (1.0 - p));
    Rng a(17), b(17);
    a.normal();  // a pending Box-Muller deviate must survive as well
    b.normal();
    std::vector<T> fast(static_cast<std::size_t>(n)), ref(static_cast<std::size_t>(n));
    detail::fill_dropout_mask(a, fast.data(), n, p, keep);
    for (Index i = 0; i < n; ++i) ref[static_cast<std::size_t>(i)] = b.uniform() < p ? T(0) : keep;
    const bool values = fast.empty() || std::memcmp(fast.data(), ref.data(), sizeof(T) * fast.size()) == 0;  // memcmp(null) is UB
    return values && a.state() == b.state();
  };
  for (double p : {0.0, 1e-9, 0.1, 0.5, 0.9, 0.999999})
    for (Index n : {0, 1, 17, 5000}) {
      CHECK(run(0.0f, p, n));
      CHECK(run(0.0, p, n));
    }
}

TEST_CASE("ReLU and LeakyReLU gradients are bitwise dy * derivative, NaN and signed zeros included") {
  const float nan = std::numeric_limits<float>::quiet_NaN();
  Mat<float> x(4, 3), dy(4, 3);
  x << 1.5f, -2.0f, 0.0f, -0.0f, 3.0f, nan, -1e-30f, 1e-30f, -7.0f, 2.0f, 0.5f, -0.5f;
  dy << -1.0f, 2.0f, -3.0f, 4.0f, nan, -0.0f, 0.25f, -8.0f, 1e-20f, -1e20f, 0.0f, -0.0f;
  Context ctx = Context::eval();
  {
    LeakyRelu<float> a({0, 0.2});
    LeakyRelu<float>::Cache c;
    Mat<float> y, dx;
    a.forward(x, y, c, ctx);
    a.backward(x, y, dy, &dx, c, ctx);
    const Mat<float> ref = (dy.array() * a.derivative(x.array(), y.array())).matrix();
    CHECK(same_bits(dx, ref));
  }
  {
    Relu<float> a;
    Relu<float>::Cache c;
    Mat<float> y, dx;
    a.forward(x, y, c, ctx);
    a.backward(x, y, dy, &dx, c, ctx);
    const Mat<float> ref = (dy.array() * a.derivative(x.array(), y.array())).matrix();
    CHECK(same_bits(dx, ref));
  }
}

TEST_CASE("GELU (erf) in chunks: the same values in place and out of place, within 1e-6 of std::erf") {
  Rng r(9);
  Mat<float> x(37, 29), dy(37, 29);  // 1073 elements: four full chunks of 256 and a short one
  fill_normal(x, r, 0.0, 2.0);
  fill_normal(dy, r, 0.0, 1.0);
  Gelu<float> g;
  Gelu<float>::Cache c;
  const Context ctx = Context::eval();
  Mat<float> y, dx;
  g.forward(x, y, c, ctx);
  g.backward(x, y, dy, &dx, c, ctx);
  Mat<float> y_in_place = x, dx_in_place = dy;
  g.forward(y_in_place, y_in_place, c, ctx);
  g.backward(x, y, dx_in_place, &dx_in_place, c, ctx);
  CHECK(same_bits(y, y_in_place));
  CHECK(same_bits(dx, dx_in_place));
  double err_y = 0, err_dx = 0;
  for (Index i = 0; i < x.size(); ++i) {
    const double v = x.data()[i], e = std::erf(v / std::sqrt(2.0));
    const double ry = 0.5 * v * (1 + e);
    const double rdx = dy.data()[i] * (0.5 * (1 + e) + v * std::exp(-0.5 * v * v) / std::sqrt(2 * M_PI));
    err_y = std::max(err_y, std::abs(y.data()[i] - ry) / std::max(1.0, std::abs(ry)));
    err_dx = std::max(err_dx, std::abs(dx.data()[i] - rdx) / std::max(1.0, std::abs(rdx)));
  }
  CHECK(err_y < 1e-6);
  CHECK(err_dx < 1e-6);
}

// LayerNorm in float: the packet sweeps (body and scalar tail, with and without gamma / beta)
// against the two-pass formula in double on the same inputs.
TEST_CASE("LayerNorm's float sweeps match the two-pass formula in double") {
  for (const Index d : {Index(3), Index(37), Index(263)})
    for (const bool affine : {true, false}) {
      CAPTURE(d);
      CAPTURE(affine);
      const Index n = 5;
      Network<LayerNorm<float>> net(LayerNorm<float>::Config{d, 1e-5, affine}, 1);
      Rng r(9);
      if (affine) fill_uniform(net.params().value_vector(), r, 0.5, 1.5);
      Mat<float> x(d, n), gy(d, n), y, dx;
      fill_normal(x, r, 3.0, 2.0);
      fill_normal(gy, r, 0.0, 1.0);
      LayerNorm<float>::Cache c;
      const Context ctx = Context::eval();
      net.forward(x, y, c, ctx);
      net.zero_grad();
      net.backward(x, y, gy, &dx, c, ctx);
      Eigen::ArrayXd gamma = Eigen::ArrayXd::Ones(d), dgamma = Eigen::ArrayXd::Zero(d), dbeta = Eigen::ArrayXd::Zero(d);
      Eigen::ArrayXd beta = Eigen::ArrayXd::Zero(d);
      if (affine) {
        gamma = net.net().weight().value().col(0).cast<double>().array();
        beta = net.net().bias().value().col(0).cast<double>().array();
      }
      double err_y = 0, err_dx = 0, scale_dx = 0;
      for (Index j = 0; j < n; ++j) {
        const Eigen::ArrayXd xj = x.col(j).cast<double>().array(), gj = gy.col(j).cast<double>().array();
        const double mean = xj.mean(), rstd = 1 / std::sqrt((xj - mean).square().mean() + 1e-5);
        const Eigen::ArrayXd xhat = (xj - mean) * rstd, g = gj * gamma;
        const Eigen::ArrayXd dxref = rstd * (g - g.mean() - xhat * (g * xhat).mean());
        err_y = std::max(err_y, (y.col(j).cast<double>().array() - (xhat * gamma + beta)).abs().maxCoeff());
        err_dx = std::max(err_dx, (dx.col(j).cast<double>().array() - dxref).abs().maxCoeff());
        scale_dx = std::max(scale_dx, dxref.abs().maxCoeff());
        dgamma += gj * xhat;
        dbeta += gj;
      }
      CHECK(err_y < 1e-5);
      CHECK(err_dx < 1e-5 * scale_dx);
      if (affine) {
        CHECK((net.net().weight().grad().col(0).cast<double>().array() - dgamma).abs().maxCoeff() < 1e-5 * (1 + dgamma.abs().maxCoeff()));
        CHECK((net.net().bias().grad().col(0).cast<double>().array() - dbeta).abs().maxCoeff() < 1e-5 * (1 + dbeta.abs().maxCoeff()));
      }
    }
}

TEST_CASE("LayerNorm matches the two-pass formula; backward checks its input against the forward") {
  const Index d = 37, n = 11;
  Network<LayerNorm<double>> net(LayerNorm<double>::Config{d}, 1);
  Rng r(4);
  fill_uniform(net.params().value_vector(), r, 0.5, 1.5);
  Mat<double> x(d, n), gy(d, n), y, dx;
  fill_normal(x, r, 3.0, 2.0);  // a large mean: the two-pass variance matters
  fill_normal(gy, r, 0.0, 1.0);
  LayerNorm<double>::Cache c;
  const Context ctx = Context::eval();
  net.forward(x, y, c, ctx);
  net.zero_grad();
  net.backward(x, y, gy, &dx, c, ctx);
  const auto gamma = net.net().weight().value().col(0).array(), beta = net.net().bias().value().col(0).array();
  Vec<double> dgamma = Vec<double>::Zero(d), dbeta = Vec<double>::Zero(d);
  double err = 0;
  for (Index j = 0; j < n; ++j) {
    const double mean = x.col(j).mean();
    const double var = (x.col(j).array() - mean).square().mean();
    const Eigen::ArrayXd xhat = (x.col(j).array() - mean) / std::sqrt(var + 1e-5);
    const Eigen::ArrayXd yref = xhat * gamma + beta;
    const Eigen::ArrayXd g = gy.col(j).array() * gamma;
    const Eigen::ArrayXd dxref = (g - g.mean() - xhat * (g * xhat).mean()) / std::sqrt(var + 1e-5);
    dgamma.array() += gy.col(j).array() * xhat;
    dbeta += gy.col(j);
    err = std::max({err, (y.col(j).array() - yref).abs().maxCoeff(), (dx.col(j).array() - dxref).abs().maxCoeff()});
  }
  err = std::max({err, (net.net().weight().grad().col(0) - dgamma).cwiseAbs().maxCoeff(),
                  (net.net().bias().grad().col(0) - dbeta).cwiseAbs().maxCoeff()});
  CHECK(err < 1e-12);
  // Without an input gradient only the parameters get theirs; a backward on a different input shape is refused.
  net.zero_grad();
  net.backward(x, y, gy, nullptr, c, ctx);
  CHECK((net.net().weight().grad().col(0) - dgamma).cwiseAbs().maxCoeff() < 1e-12);
  Mat<double> other(d, n + 1);
  CHECK_THROWS_AS(net.backward(other, y, gy, &dx, c, ctx), ShapeError);
  Mat<double> wrong(d + 1, n);
  CHECK_THROWS_WITH_AS(net.forward(wrong, y, c, ctx), doctest::Contains("38 features, expected 37"), ShapeError);
}
