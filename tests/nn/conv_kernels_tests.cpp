// The register-tiled kernels of core/conv_kernels.hpp against plain sums in double, in float:
//  - Conv2d's forward and both gradients, over shapes that cross every tile boundary: 1 to 5
//    packets of output channels (one to four per block, the last one partial), pixel counts that
//    leave a tail after the register tiles, weight-gradient runs of one to several packets with a
//    partial last one, channel counts that leave every power-of-two tail, strides 1 and 2 (the
//    input gradient's product + col2im path), paddings 0 to 2, kernels 1 to 5;
//  - the small-lhs products of product_into / product_add (core/gemm.hpp): W x, W^T g and g x^T,
//    into and added to, on matrices and strided blocks, column counts with tails.
// Built twice (tests/nn/CMakeLists.txt): with the project's flags and, where the compiler takes
// it, with -march=native, so that the AVX2 / AVX-512 tiles run too, not only the SSE2 ones.
// Each value must lie within the float bound 2 * K * u * sum |terms| of the double result (K terms).
#include <clam/core/network.hpp>
#include <clam/core/rng.hpp>
#include <clam/core/gemm.hpp>
#include <clam/nn/conv2d.hpp>
#include <doctest/doctest.h>

#include <cmath>
#include <limits>
#include <string>

using namespace clam;

namespace {

struct Reference {
  Mat<double> y, y_abs, dx, dx_abs, dw, dw_abs, db;
};

// The convolution and its gradients by the definition, with the sums of |terms| for the bounds.
Reference reference(const Conv2d<float>::Config& c, const Mat<float>& w, const Mat<float>& b, const Mat<float>& x, const Mat<float>& dy) {
  const Index k = c.kernel, s = c.stride, p = c.padding, H = c.height, W = c.width, ci_n = c.in_channels, co_n = c.out_channels;
  const Index Ho = (H + 2 * p - k) / s + 1, Wo = (W + 2 * p - k) / s + 1, B = x.cols();
  Reference r;
  r.y.setZero(Ho * Wo * co_n, B);
  r.y_abs.setZero(Ho * Wo * co_n, B);
  r.dx.setZero(H * W * ci_n, B);
  r.dx_abs.setZero(H * W * ci_n, B);
  r.dw.setZero(co_n, k * k * ci_n);
  r.dw_abs.setZero(co_n, k * k * ci_n);
  r.db.setZero(co_n, 1);
  for (Index n = 0; n < B; ++n)
    for (Index oy = 0; oy < Ho; ++oy)
      for (Index ox = 0; ox < Wo; ++ox)
        for (Index o = 0; o < co_n; ++o) {
          const Index out = (oy * Wo + ox) * co_n + o;
          const double g = dy(out, n);
          if (c.bias) r.y(out, n) += b(o, 0), r.y_abs(out, n) += std::abs(b(o, 0)), r.db(o, 0) += g;
          for (Index ky = 0; ky < k; ++ky)
            for (Index kx = 0; kx < k; ++kx) {
              const Index iy = oy * s - p + ky, ix = ox * s - p + kx;
              if (iy < 0 || iy >= H || ix < 0 || ix >= W) continue;
              for (Index i = 0; i < ci_n; ++i) {
                const Index in = (iy * W + ix) * ci_n + i, col = (ky * k + kx) * ci_n + i;
                const double wv = w(o, col), xv = x(in, n);
                r.y(out, n) += wv * xv, r.y_abs(out, n) += std::abs(wv * xv);
                r.dw(o, col) += g * xv, r.dw_abs(o, col) += std::abs(g * xv);
                r.dx(in, n) += wv * g, r.dx_abs(in, n) += std::abs(wv * g);
              }
            }
        }
  return r;
}

// max over the values of |got - want| / (2 * terms * u * sum|terms|); below 1 passes.
double worst(const Mat<float>& got, const Mat<double>& want, const Mat<double>& abs_sum, double terms) {
  REQUIRE(got.rows() == want.rows());
  REQUIRE(got.cols() == want.cols());
  const double u = std::numeric_limits<float>::epsilon() / 2;
  double m = 0;
  for (Index j = 0; j < got.cols(); ++j)
    for (Index i = 0; i < got.rows(); ++i) {
      const double bound = 2 * terms * u * abs_sum(i, j) + std::numeric_limits<float>::min();
      m = std::max(m, std::abs(double(got(i, j)) - want(i, j)) / bound);
    }
  return m;
}

}  // namespace

TEST_CASE("Conv2d: forward and both gradients match the plain convolution across tile boundaries") {
  const struct {
    Conv2d<float>::Config cfg;
    Index batch;
  } cases[] = {
      {{9, 7, 3, 16, 3, 1, 1}, 2},    // one full packet of output channels (AVX-512), pixel tail
      {{8, 8, 16, 32, 3, 1, 1}, 3},   // the encoder's shape: two packets, runs of three packets
      {{6, 5, 5, 17, 3, 1, 1}, 2},    // a partial last packet, odd input channels
      {{5, 6, 20, 70, 3, 1, 1}, 1},   // five packets: a block of four and one of a partial packet
      {{7, 7, 8, 48, 5, 1, 2}, 2},    // three packets, kernel 5, padding 2, long runs
      {{6, 9, 1, 3, 2, 1, 0}, 3},     // even kernel, no padding, one input channel
      {{9, 8, 6, 33, 3, 2, 1}, 2},    // stride 2: the input gradient by product + col2im
      {{8, 7, 4, 5, 4, 2, 0, false}, 2},  // stride 2, no bias
      {{5, 5, 13, 31, 1, 2, 0}, 2},   // a strided 1x1 convolution (not the pointwise product)
      {{40, 40, 2, 7, 3, 1, 1}, 5},   // chunks of 4096 output pixels (two images), a short last one
  };
  for (const auto& [cfg, B] : cases) {
    INFO(cfg.height << "x" << cfg.width << "x" << cfg.in_channels << " -> " << cfg.out_channels << ", kernel " << cfg.kernel << ", stride "
                    << cfg.stride << ", padding " << cfg.padding << ", B " << B);
    Network<Conv2d<float>> conv(cfg, 7);
    Rng r(11);
    Mat<float> x(conv.in_features(), B), dy(conv.out_features(), B), y, dx;
    fill_uniform(x, r, -1.0, 1.0);
    fill_uniform(dy, r, -1.0, 1.0);
    Conv2d<float>::Cache c;
    conv.forward(x, y, c, Context::eval());
    conv.zero_grad();
    conv.backward(x, y, dy, &dx, c, Context::eval());
    const Conv2d<float>& layer = conv.net();
    const Mat<float> bias = cfg.bias ? Mat<float>(layer.bias().value()) : Mat<float>();
    const Reference want = reference(cfg, layer.weight().value(), bias, x, dy);
    const double k_terms = double(cfg.kernel * cfg.kernel * cfg.in_channels + 1);
    const double pixels = double(conv.out_features() / cfg.out_channels * B);
    CHECK(worst(y, want.y, want.y_abs, k_terms) < 1);
    CHECK(worst(dx, want.dx, want.dx_abs, double(cfg.kernel * cfg.kernel * cfg.out_channels)) < 1);
    CHECK(worst(layer.weight().grad(), want.dw, want.dw_abs, pixels) < 1);
    if (cfg.bias) CHECK((layer.bias().grad().cast<double>() - want.db).cwiseAbs().maxCoeff() < 1e-6 * pixels);
    CHECK(want.dw.cwiseAbs().maxCoeff() > 0);
  }
}

TEST_CASE("Conv2d: a second call with the same cache gives the same results (no state left in the buffers)") {
  Network<Conv2d<float>> conv(Conv2d<float>::Config{10, 10, 16, 32, 3, 1, 1}, 5);
  Rng r(3);
  Mat<float> x(conv.in_features(), 6), dy(conv.out_features(), 6), small(conv.in_features(), 1), y1, y2, dx1, dx2, ys;
  fill_uniform(x, r, -1.0, 1.0);
  fill_uniform(dy, r, -1.0, 1.0);
  fill_uniform(small, r, -1.0, 1.0);
  Conv2d<float>::Cache c;
  conv.forward(x, y1, c, Context::eval());
  conv.zero_grad();
  conv.backward(x, y1, dy, &dx1, c, Context::eval());
  const Mat<float> dw1 = conv.net().weight().grad();
  conv.forward(small, ys, c, Context::eval());  // a different batch size in between
  conv.forward(x, y2, c, Context::eval());
  conv.zero_grad();
  conv.backward(x, y2, dy, &dx2, c, Context::eval());
  CHECK(y2 == y1);
  CHECK(dx2 == dx1);
  CHECK(conv.net().weight().grad() == dw1);
}

TEST_CASE("small-lhs products (W x, W^T g, g x^T) by the register-tiled kernels: the double-precision product, blocks, accumulation") {
  constexpr Index S = detail::kPacketLanes<float>;
  // m: whole packets for every packet width (16 floats with AVX-512), 1 to 5 packets per column;
  // n: at least kDirectMinColumns, with pixel-tile tails; k: short, odd and long sums.
  const Index shapes[][3] = {{16, 32, 1}, {32, 37, 64}, {64, 100, 7}, {48, 61, 256}, {80, 140, 130}, {256, 33, 64}, {32, 150, 64}, {48, 200, 48}, {16, 129, 16}};
  for (const auto& s : shapes) {
    const Index m = s[0], n = s[1], k = s[2];
    INFO(m << "x" << n << "x" << k);
    REQUIRE(m % S == 0);
    REQUIRE(detail::direct_lhs_sizes<float>(m, n, k));
    Rng r(static_cast<std::uint64_t>(m * 1000 + n * 10 + k));
    Mat<float> Wfull(m + 3, k + 1), Xfull(k + 2, n), Wt(k, m), G(m, n);
    for (Mat<float>* a : {&Wfull, &Xfull, &Wt, &G}) fill_uniform(*a, r, -1.0, 1.0);
    const auto W = Wfull.block(1, 1, m, k);  // outer stride m + 3
    const auto X = Xfull.topRows(k);         // outer stride k + 2
    auto near = [&](const Mat<float>& got, const Eigen::MatrixXd& want, const Eigen::MatrixXd& abs_sum, double terms) {
      return worst(got, want, abs_sum, terms) < 1;
    };
    // W x and W^T g, into and added to.
    const Eigen::MatrixXd y = W.cast<double>() * X.cast<double>(), y_abs = W.cast<double>().cwiseAbs() * X.cast<double>().cwiseAbs();
    Mat<float> out(m, n), acc(m, n);
    fill_uniform(acc, r, -1.0, 1.0);
    const Eigen::MatrixXd acc0 = acc.cast<double>();
    product_into(out, W, X);
    CHECK(near(out, y, y_abs, double(k)));
    product_add(acc, W, X);
    CHECK(near(acc, acc0 + y, acc0.cwiseAbs() + y_abs, double(k + 1)));
    const Eigen::MatrixXd yt = Wt.transpose().cast<double>() * X.cast<double>();
    const Eigen::MatrixXd yt_abs = Wt.transpose().cast<double>().cwiseAbs() * X.cast<double>().cwiseAbs();
    product_into(out, Wt.transpose(), X);
    CHECK(near(out, yt, yt_abs, double(k)));
    // g x^T (m x k, summed over the n columns): x^T's rows (k values) must be whole packets.
    if (k % S == 0 && n >= detail::kDirectMinDepth) {
      Mat<float> dw(m, k), dw_acc(m, k);
      fill_uniform(dw_acc, r, -1.0, 1.0);
      const Eigen::MatrixXd dw0 = dw_acc.cast<double>();
      const Eigen::MatrixXd d = G.cast<double>() * X.cast<double>().transpose();
      const Eigen::MatrixXd d_abs = G.cast<double>().cwiseAbs() * X.cast<double>().cwiseAbs().transpose();
      product_into(dw, G, X.transpose());
      CHECK(near(dw, d, d_abs, double(n)));
      product_add(dw_acc, G, X.transpose());
      CHECK(near(dw_acc, dw0 + d, dw0.cwiseAbs() + d_abs, double(n + 1)));
    }
    // Deterministic: the same call gives the same bits.
    Mat<float> again(m, n);
    product_into(out, W, X);
    product_into(again, W, X);
    CHECK(again == out);
  }
  // The column-summing kernel on a shape that takes it: 64 x 64 weights, 1632 tokens (ST-ViViT small).
  Rng r(5);
  Mat<float> G(64, 1632), X(64, 1632), dw(64, 64);
  fill_uniform(G, r, -1.0, 1.0);
  fill_uniform(X, r, -1.0, 1.0);
  product_into(dw, G, X.transpose());
  const Eigen::MatrixXd d = G.cast<double>() * X.cast<double>().transpose();
  const Eigen::MatrixXd d_abs = G.cast<double>().cwiseAbs() * X.cast<double>().cwiseAbs().transpose();
  CHECK(worst(dw, d, d_abs, 1632.0) < 1);
}
