// Quantizers: VectorQuantizer (L2 / cosine, EMA / gradient codebook) and Fsq.
//
// Gradient checks. A straight-through quantizer's backward is by design NOT the derivative of its
// forward (which is piecewise constant), so check_layer does not apply. Instead each check writes
// the surrogate objective that the straight-through estimator differentiates and compares backward
// with its central differences (check_probes, the generic form of check_layer):
//   VQ input:     sum(s(z_e) .* dz) + commitment_loss(z_e)       (s = identity or x / ||x||)
//   VQ codebook:  codebook_loss(codebook)                        (gradient mode only)
//   FSQ input:    sum(bound(z_e) / (L / 2) .* dz)
// The nearest-code choice must not flip under the finite-difference step: inputs sit near codes
// and the test asserts the assignment margin.
#include <clam/clam.hpp>
#include <clam/nn/gradient_check.hpp>
#include <clam/quant/continuous.hpp>
#include <clam/quant/fsq.hpp>
#include <clam/quant/quantizer.hpp>
#include <clam/quant/vector_quantizer.hpp>
#include <doctest/doctest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <functional>
#include <optional>
#include <set>
#include <string>
#include <vector>

using namespace clam;
using M = Mat<double>;
using VQ = VectorQuantizer<double>;

static_assert(QuantizerType<VectorQuantizer<float>>);
static_assert(QuantizerType<VectorQuantizer<double>>);
static_assert(QuantizerType<Fsq<float>>);
static_assert(QuantizerType<Fsq<double>>);
static_assert(QuantizerType<Continuous<float>>);
static_assert(VectorQuantizer<float>::is_discrete && Fsq<float>::is_discrete && !Continuous<float>::is_discrete);

namespace {

M random_matrix(Index rows, Index cols, std::uint64_t seed, double lo = -1, double hi = 1) {
  Rng r(seed);
  M x(rows, cols);
  fill_uniform(x, r, lo, hi);
  return x;
}
M normalized(const M& x) {
  M u = x;
  for (Index n = 0; n < u.cols(); ++n) u.col(n) /= u.col(n).norm();
  return u;
}
template <class F>
std::string config_error(F&& make) {
  try {
    make();
  } catch (const ConfigError& e) {
    return e.what();
  }
  return "(no ConfigError)";
}

// n points from Gaussian blobs around the columns of `centres` (D, C), each blob equally likely.
M blobs(const M& centres, Index n, double sd, Rng& r, std::vector<Index>* label = nullptr) {
  M x(centres.rows(), n);
  if (label) label->resize(static_cast<std::size_t>(n));
  for (Index j = 0; j < n; ++j) {
    const Index c = static_cast<Index>(r.below(static_cast<std::uint64_t>(centres.cols())));
    if (label) (*label)[static_cast<std::size_t>(j)] = c;
    for (Index i = 0; i < x.rows(); ++i) x(i, j) = centres(i, c) + sd * r.normal();
  }
  return x;
}

struct VqGradResult {
  double formula = 0, input = 0, codebook = 0, accumulate = 0;
  bool ema_grads_zero = true;
};

// The gradient checks of one VectorQuantizer mode (see the file comment).
VqGradResult vq_gradients(bool ema, bool cosine) {
  VQ::Config cfg;
  cfg.latent_dim = 4;
  cfg.codebook_size = 6;
  cfg.commitment = 0.7;
  cfg.ema = ema;
  cfg.cosine = cosine;
  cfg.data_init = false;
  Network<VQ> net(cfg, 3);
  VQ& q = net.net();
  const Index D = 4, K = 6, N = 9;
  // Inputs near codes (scaled in cosine mode, which must not matter), so no tie is near.
  Rng r(11);
  M codes(D, K);
  fill_normal(codes, r, 0.0, 1.0);
  q.set_codebook(codes);
  M x(D, N);
  for (Index n = 0; n < N; ++n)
    for (Index i = 0; i < D; ++i) x(i, n) = (cosine ? 1.7 : 1.0) * q.codebook().value()(i, n % K) + 0.15 * r.normal();
  const M gy = random_matrix(D, N, 12);

  VQ::Cache c;
  M z, dx;
  const Context ctx = Context::eval();
  q.forward(x, z, c, ctx);
  const std::vector<Index> idx0 = c.indices;
  {  // assignment margin: best vs second-best distance (or similarity)
    const M s = cosine ? normalized(x) : x;
    M E = q.codebook().value();
    if (cosine) E = normalized(E);
    double margin = 1e9;
    for (Index n = 0; n < N; ++n) {
      std::vector<double> d;
      for (Index k = 0; k < K; ++k) d.push_back((s.col(n) - E.col(k)).squaredNorm());
      std::sort(d.begin(), d.end());
      margin = std::min(margin, d[1] - d[0]);
    }
    CHECK(margin > 1e-3);
  }
  net.zero_grad();
  q.backward(x, z, gy, &dx, c, ctx);
  const std::vector<double> g1(net.params().grads(), net.params().grads() + net.params().buffer_size());

  VqGradResult res;
  const double numel = static_cast<double>(D * N);
  if (!cosine) res.formula = (dx - (gy + 2 * cfg.commitment * (x - z) / numel)).cwiseAbs().maxCoeff();

  VQ::Cache ct;
  M zt;
  bool flipped = false;
  auto loss_input = [&] {
    q.forward(x, zt, ct, ctx);
    flipped |= ct.indices != idx0;
    const M s = cosine ? normalized(x) : x;
    return (s.array() * gy.array()).sum() + ct.commitment_loss;
  };
  std::string worst;
  res.input = check_probes({{"z_e", x.data(), dx.data(), x.size()}}, loss_input, 1e-6, 1000, &worst);
  INFO("input: " << worst);

  // Buffers (the EMA codebook and sums, the usage counts) are not learned: their gradient stays
  // exactly zero in every mode; with EMA there are no parameters at all.
  const auto& buf = net.buffers();
  for (std::size_t i = 0; i < buf.buffer_size(); ++i) res.ema_grads_zero &= buf.grads()[i] == 0.0;
  REQUIRE(buf.find("ema_cluster_size") != nullptr);
  if (ema) {
    res.ema_grads_zero &= net.params().count() == 0;
  } else {
    const auto* cb = net.params().find("codebook");
    REQUIRE(cb != nullptr);
    auto loss_codebook = [&] {
      q.forward(x, zt, ct, ctx);
      flipped |= ct.indices != idx0;
      return static_cast<double>(ct.codebook_loss);
    };
    res.codebook = check_probes({{"codebook", net.params().values() + cb->offset, g1.data() + cb->offset, cb->size()}},
                                loss_codebook, 1e-6, 1000, &worst);
    INFO("codebook: " << worst);
    q.forward(x, z, c, ctx);
    net.zero_grad();
    q.backward(x, z, gy, &dx, c, ctx);
    q.backward(x, z, gy, &dx, c, ctx);
    for (std::size_t i = 0; i < g1.size(); ++i)
      res.accumulate = std::max(res.accumulate, std::abs(net.params().grads()[i] - 2 * g1[i]) / std::max(1.0, std::abs(g1[i])));
  }
  CHECK_FALSE(flipped);
  return res;
}

void report_vq(const char* name, const VqGradResult& r, bool ema, bool cosine) {
  char formula[16] = "   n/a  ";
  if (!cosine) std::snprintf(formula, sizeof formula, "%.2e", r.formula);
  std::printf("gradcheck VectorQuantizer %-18s formula %s  input %.2e  codebook %.2e  accumulate %.2e  %s\n", name, formula,
              r.input, r.codebook, r.accumulate, ema ? (r.ema_grads_zero ? "all param grads == 0" : "PARAM GRAD != 0") : "");
  if (!cosine) CHECK(r.formula < 1e-14);
  CHECK(r.input < 1e-6);
  CHECK(r.codebook < 1e-6);
  CHECK(r.accumulate < 1e-12);
  CHECK(r.ema_grads_zero);
}

struct BlobResult {
  double perplexity = 0;
  Index separated = 0;  // blobs whose most frequent code is no other blob's most frequent code
};
// Trains a quantizer on batches of 256 from 16-ish blobs (with an optimizer: a gradient codebook),
// then measures on a fresh batch of 4096.
BlobResult train_on_blobs(Network<VQ>& net, const M& centres, double sd, int steps, Adam<double>* opt, Rng& r) {
  VQ& q = net.net();
  VQ::Cache c;
  M z, dx;
  const Context ctx = Context::eval();
  for (int t = 0; t < steps; ++t) {
    const M x = blobs(centres, 256, sd, r);
    q.forward(x, z, c, ctx);
    if (opt) {
      net.zero_grad();
      q.backward(x, z, M::Zero(z.rows(), z.cols()), &dx, c, ctx);
      opt->step(net.params());
    }
    q.update(x, c);
  }
  std::vector<Index> label;
  const M x = blobs(centres, 4096, sd, r, &label);
  q.forward(x, z, c, ctx);
  const Index C = centres.cols(), K = q.codebook_size();
  M counts = M::Zero(K, C);
  for (std::size_t n = 0; n < label.size(); ++n) counts(c.indices[n], label[n]) += 1;
  std::vector<Index> major(static_cast<std::size_t>(C));
  for (Index b = 0; b < C; ++b) counts.col(b).maxCoeff(&major[static_cast<std::size_t>(b)]);
  BlobResult res;
  res.perplexity = q.perplexity(c);
  for (Index b = 0; b < C; ++b) res.separated += std::count(major.begin(), major.end(), major[static_cast<std::size_t>(b)]) == 1;
  return res;
}

}  // namespace

// ---------------------------------------------------------------- configuration

TEST_CASE("quantizer configs: errors name the field and the value") {
  auto vq = [](auto edit) {
    return config_error([&] {
      VQ::Config c;
      c.latent_dim = 4;
      edit(c);
      VQ q(c);
    });
  };
  std::string m = vq([](VQ::Config& c) { c.latent_dim = 0; });
  CHECK(m.find("latent_dim") != std::string::npos);
  m = vq([](VQ::Config& c) { c.codebook_size = -3; });
  CHECK((m.find("codebook_size") != std::string::npos && m.find("-3") != std::string::npos));
  m = vq([](VQ::Config& c) { c.decay = 1.0; });
  CHECK((m.find("decay") != std::string::npos && m.find("1.0") != std::string::npos));
  m = vq([](VQ::Config& c) { c.commitment = -0.25; });
  CHECK((m.find("commitment") != std::string::npos && m.find("-0.25") != std::string::npos));
  m = vq([](VQ::Config& c) { c.eps = 0; });
  CHECK(m.find("eps") != std::string::npos);
  m = vq([](VQ::Config& c) { c.dead_code_threshold = -1; });
  CHECK(m.find("dead_code_threshold") != std::string::npos);
  m = vq([](VQ::Config& c) { c.restart_noise = -1; });
  CHECK(m.find("restart_noise") != std::string::npos);

  m = config_error([] { Fsq<float> f(Fsq<float>::Config{.levels = {8, 1, 5}}); });
  CHECK((m.find("levels[1]") != std::string::npos && m.find("got 1") != std::string::npos));
  m = config_error([] { Fsq<float> f(Fsq<float>::Config{.levels = {}}); });
  CHECK(m.find("levels") != std::string::npos);
  m = config_error([] { Fsq<float> f(Fsq<float>::Config{.levels = {1024, 1024, 1024, 4}}); });
  CHECK(m.find("2^31") != std::string::npos);

  Network<VQ> net(VQ::Config{.latent_dim = 3}, 1);
  M bad(4, 2), z;
  VQ::Cache c;
  CHECK_THROWS_AS(net.net().forward(bad, z, c, Context::eval()), ShapeError);
}

TEST_CASE("VectorQuantizer: parameters, buffers, their names and shapes (what checkpoints store)") {
  VQ::Config cfg;
  cfg.latent_dim = 5;
  cfg.codebook_size = 7;
  Network<VQ> ema(cfg, 1);
  CHECK(ema.params().entries().empty());  // an EMA codebook is state, not a parameter: no optimizer sees it
  const auto& b = ema.buffers().entries();
  REQUIRE(b.size() == 3);
  CHECK(b[0].name == "codebook");
  CHECK((b[0].rows == 5 && b[0].cols == 7));
  CHECK(b[1].name == "ema_cluster_size");
  CHECK((b[1].rows == 7 && b[1].cols == 1));
  CHECK(b[2].name == "ema_embed_sum");
  CHECK((b[2].rows == 5 && b[2].cols == 7));
  cfg.ema = false;
  Network<VQ> grad(cfg, 1);
  REQUIRE(grad.params().entries().size() == 1);  // the codebook is learned by gradient
  CHECK(grad.params().entries()[0].name == "codebook");
  REQUIRE(grad.buffers().entries().size() == 1);  // no EMA sums in gradient mode; usage counts stay state
  CHECK(grad.buffers().entries()[0].name == "ema_cluster_size");
  // Checkpoint names are the same in both modes (save_network writes both sets under one prefix).
  for (Network<VQ>* n : {&ema, &grad}) {
    Checkpoint ck;
    save_network(ck, "quantizer.", *n);
    CHECK(ck.has("quantizer.codebook"));
    CHECK(ck.has("quantizer.ema_cluster_size"));
  }
}

TEST_CASE("VectorQuantizer: an optimizer step in gradient mode leaves the usage counts alone") {
  VQ::Config cfg;
  cfg.latent_dim = 3;
  cfg.codebook_size = 4;
  cfg.ema = false;
  cfg.data_init = false;
  Network<VQ> net(cfg, 2);
  const std::vector<double> counts(net.buffers().values(), net.buffers().values() + net.buffers().buffer_size());
  AdamW<double> opt(AdamW<double>::Config{.lr = 0.1, .weight_decay = 0.5});  // decay would shrink any tensor it sees
  M x = random_matrix(3, 8, 4), z, dx;
  VQ::Cache c;
  net.net().forward(x, z, c, Context::eval());
  net.zero_grad();
  net.net().backward(x, z, M::Zero(3, 8), &dx, c, Context::eval());
  const M before = net.net().codebook().value();
  opt.step(net.params(), 1.0);
  CHECK(net.net().codebook().value() != before);
  CHECK(std::equal(counts.begin(), counts.end(), net.buffers().values()));
}

// ---------------------------------------------------------------- forward

TEST_CASE("VectorQuantizer: forward picks the nearest code and records indices, losses, histogram") {
  for (bool ema : {true, false}) {
    VQ::Config cfg;
    cfg.latent_dim = 3;
    cfg.codebook_size = 5;
    cfg.commitment = 0.25;
    cfg.ema = ema;
    Network<VQ> net(cfg, 2);
    const VQ& q = net.net();
    const M x = random_matrix(3, 40, 3, -2, 2);
    VQ::Cache c;
    M z;
    q.forward(x, z, c, Context::eval());
    const auto& E = q.codebook().value();
    double sq = 0;
    std::vector<Index> hist(5, 0);
    for (Index n = 0; n < x.cols(); ++n) {
      Index best = 0;
      for (Index k = 1; k < 5; ++k)
        if ((x.col(n) - E.col(k)).squaredNorm() < (x.col(n) - E.col(best)).squaredNorm()) best = k;
      CHECK(q.indices(c)[static_cast<std::size_t>(n)] == best);
      CHECK(z.col(n) == M(E.col(best)));
      sq += (x.col(n) - E.col(best)).squaredNorm();
      ++hist[static_cast<std::size_t>(best)];
    }
    CHECK(c.histogram == hist);
    const double mse = sq / (3 * 40);
    CHECK(c.quantization_error == doctest::Approx(mse).epsilon(1e-12));
    CHECK(c.commitment_loss == doctest::Approx(0.25 * mse).epsilon(1e-12));
    CHECK(c.codebook_loss == doctest::Approx(ema ? 0.0 : mse).epsilon(1e-12));
    CHECK(q.aux_loss(c) == doctest::Approx(ema ? 0.25 * mse : 1.25 * mse).epsilon(1e-12));
    // Training mode gives the same result (the forward does not depend on it) and is const.
    Rng rng(1);
    VQ::Cache c2;
    M z2;
    q.forward(x, z2, c2, Context::train(rng));
    CHECK(z2 == z);
    // decode(indices) reproduces z.
    M zd;
    q.decode(q.indices(c), zd);
    CHECK(zd == z);
  }
}

TEST_CASE("VectorQuantizer: cosine mode picks the most similar code, outputs unit codes, ignores scale") {
  VQ::Config cfg;
  cfg.latent_dim = 4;
  cfg.codebook_size = 9;
  cfg.cosine = true;
  Network<VQ> net(cfg, 4);
  const VQ& q = net.net();
  const M x = random_matrix(4, 30, 5);
  VQ::Cache c;
  M z;
  q.forward(x, z, c, Context::eval());
  const M E = normalized(q.codebook().value());
  for (Index k = 0; k < 9; ++k) CHECK(q.codebook().value().col(k).norm() == doctest::Approx(1.0).epsilon(1e-12));
  for (Index n = 0; n < x.cols(); ++n) {
    Index best = 0;
    for (Index k = 1; k < 9; ++k)
      if (E.col(k).dot(x.col(n)) > E.col(best).dot(x.col(n))) best = k;
    CHECK(c.indices[static_cast<std::size_t>(n)] == best);
    CHECK(z.col(n).norm() == doctest::Approx(1.0).epsilon(1e-12));
    CHECK((z.col(n) - E.col(best)).norm() < 1e-12);
  }
  VQ::Cache c2;
  M z2;
  q.forward(M(3.7 * x), z2, c2, Context::eval());
  CHECK(c2.indices == c.indices);
  CHECK((z2 - z).norm() < 1e-12);
  CHECK(c2.commitment_loss == doctest::Approx(c.commitment_loss).epsilon(1e-12));
}

// ---------------------------------------------------------------- gradients

TEST_CASE("gradients: VectorQuantizer straight-through + commitment (+ codebook loss)") {
  report_vq("L2, EMA", vq_gradients(true, false), true, false);
  report_vq("L2, gradient", vq_gradients(false, false), false, false);
  report_vq("cosine, EMA", vq_gradients(true, true), true, true);
  report_vq("cosine, gradient", vq_gradients(false, true), false, true);
}

TEST_CASE("gradients: Fsq straight-through equals the derivative of the bounding function") {
  for (const std::vector<int>& levels : {std::vector<int>{8, 5, 5, 5}, std::vector<int>{2, 3, 4, 7, 16}}) {
    Fsq<double> f({.levels = levels});
    const Index d = static_cast<Index>(levels.size());
    M x = random_matrix(d, 11, 21, -2.5, 2.5);
    const M gy = random_matrix(d, 11, 22);
    Fsq<double>::Cache c;
    M z, dx, b;
    f.forward(x, z, c, Context::eval());
    f.backward(x, z, gy, &dx, c, Context::eval());
    auto loss = [&] {
      f.bounded(x, b);
      return (b.array() * gy.array()).sum();
    };
    std::string worst;
    const double err = check_probes({{"z_e", x.data(), dx.data(), x.size()}}, loss, 1e-6, 1000, &worst);
    std::printf("gradcheck Fsq %-30s input %.2e\n", levels.size() == 4 ? "[8,5,5,5]" : "[2,3,4,7,16]", err);
    INFO(worst);
    CHECK(err < 1e-6);
    // Forward is the rounded bound: z * (L / 2) is an integer within 1/2 of bound(z_e).
    f.bounded(x, b);
    for (Index n = 0; n < x.cols(); ++n)
      for (Index i = 0; i < d; ++i) {
        const double hw = levels[static_cast<std::size_t>(i)] / 2;
        CHECK(z(i, n) * hw == std::round(z(i, n) * hw));
        CHECK(std::abs(z(i, n) - b(i, n)) <= 0.5 / hw + 1e-12);
      }
    CHECK(f.aux_loss(c) == 0.0);
  }
}

// ---------------------------------------------------------------- EMA

TEST_CASE("VectorQuantizer: one EMA update follows the Sonnet / VQ-VAE-2 formulas exactly") {
  VQ::Config cfg;
  cfg.latent_dim = 2;
  cfg.codebook_size = 3;
  cfg.decay = 0.9;
  cfg.restart = false;
  cfg.data_init = false;
  Network<VQ> net(cfg, 1);
  VQ& q = net.net();
  M E0(2, 3);
  E0 << 0, 4, 0,  //
      0, 0, 4;
  q.set_codebook(E0);
  M x(2, 5);
  x << 0.5, -0.2, 3.5, 4.4, 0.1,  //
      0.1, 0.3, 0.2, -0.1, 3.0;
  VQ::Cache c;
  M z;
  q.forward(x, z, c, Context::eval());
  REQUIRE(c.indices == std::vector<Index>{0, 0, 1, 1, 2});
  q.update(x, c);
  // cs' = d cs + (1-d) n_k;  es' = d es + (1-d) sum_k x;  e = es' / laplace(cs')
  const double d = 0.9, prior = 2.0, eps = 1e-5;
  const Eigen::Vector3d counts(2, 2, 1);
  const Eigen::Vector3d cs = d * prior * Eigen::Vector3d::Ones() + (1 - d) * counts;
  M sums(2, 3);
  sums.col(0) = x.col(0) + x.col(1);
  sums.col(1) = x.col(2) + x.col(3);
  sums.col(2) = x.col(4);
  const M es = d * prior * E0 + (1 - d) * sums;
  const double total = cs.sum();
  for (Index k = 0; k < 3; ++k) {
    const double smoothed = (cs(k) + eps) / (total + 3 * eps) * total;
    CHECK((q.codebook().value().col(k) - es.col(k) / smoothed).norm() < 1e-12);
    CHECK(q.ema_cluster_size().value()(k, 0) == doctest::Approx(cs(k)).epsilon(1e-14));
  }
  CHECK((q.ema_embed_sum().value() - es).norm() < 1e-12);
}

TEST_CASE("VectorQuantizer: EMA updates move the codes to the means of their clusters") {
  VQ::Config cfg;
  cfg.latent_dim = 2;
  cfg.codebook_size = 4;
  cfg.data_init = false;
  Network<VQ> net(cfg, 1);
  VQ& q = net.net();
  M centres(2, 4);
  centres << 3, -3, 3, -3,  //
      3, 3, -3, -3;
  M start = centres;
  start.row(0).array() += 0.8;
  start.row(1).array() -= 0.6;  // 1.0 from its centre, ~5 from the others
  q.set_codebook(start);
  Rng r(31);
  VQ::Cache c;
  M z;
  for (int t = 0; t < 400; ++t) {
    const M x = blobs(centres, 256, 0.3, r);
    q.forward(x, z, c, Context::eval());
    q.update(x, c);
  }
  double worst = 0;
  for (Index k = 0; k < 4; ++k) worst = std::max(worst, (q.codebook().value().col(k) - centres.col(k)).norm());
  std::printf("ema: after 400 updates the codes are within %.4f of the cluster centres\n", worst);
  CHECK(worst < 0.02);
  CHECK(q.restarts() == 0);  // every code gets ~64 assignments per batch, far above the threshold
  CHECK(q.usage(10) == 1.0);
}

TEST_CASE("VectorQuantizer: dead-code restarts revive codes that start far from the data") {
  M centres(2, 4);
  centres << 2, -2, 2, -2,  //
      2, 2, -2, -2;
  M far(2, 8);
  for (Index k = 0; k < 8; ++k) far.col(k) << 50.0 + static_cast<double>(k), 50.0;
  for (bool ema : {true, false}) {
    double usage[2] = {0, 0};
    for (bool restart : {false, true}) {
      VQ::Config cfg;
      cfg.latent_dim = 2;
      cfg.codebook_size = 8;
      cfg.ema = ema;
      cfg.restart = restart;
      cfg.data_init = false;
      cfg.seed = 5;
      Network<VQ> net(cfg, 1);
      VQ& q = net.net();
      q.set_codebook(far);
      Rng r(41);
      VQ::Cache c;
      M z;
      for (int t = 0; t < 100; ++t) {
        const M x = blobs(centres, 128, 0.3, r);
        q.forward(x, z, c, Context::eval());
        q.update(x, c);
      }
      usage[restart] = q.usage(10);
      std::printf("restart (%s): usage over the last 10 updates %.3f with restarts %s (%lld restarted)\n",
                  ema ? "EMA" : "gradient", usage[restart], restart ? "on" : "off", static_cast<long long>(q.restarts()));
    }
    CHECK(usage[0] <= 0.125);  // without restarts one code takes everything
    CHECK(usage[1] >= 0.75);
  }
}

TEST_CASE("VectorQuantizer: no collapse on 16 Gaussian blobs with 32 codes") {
  const Index D = 8, C = 16;
  Rng cr(51);
  M centres(D, C);
  fill_normal(centres, cr, 0.0, 4.0);
  auto run = [&](VQ::Config cfg, const char* name, bool cosine_data, bool optimise) {
    const M cs = cosine_data ? M(3.0 * normalized(centres)) : centres;
    Network<VQ> net(cfg, 7);
    Rng r(52);
    std::optional<Adam<double>> opt;
    if (optimise) {
      Adam<double>::Config oc;
      oc.lr = 0.05;
      opt.emplace(oc);
    }
    const BlobResult b = train_on_blobs(net, cs, cosine_data ? 0.15 : 0.5, 300, opt ? &*opt : nullptr, r);
    std::printf("perplexity %-44s %5.2f  blobs with their own code %2lld/16  usage %.2f  restarts %lld\n", name, b.perplexity,
                static_cast<long long>(b.separated), net.net().usage(10), static_cast<long long>(net.net().restarts()));
    return b;
  };
  VQ::Config cfg;
  cfg.latent_dim = D;
  cfg.codebook_size = 32;
  cfg.seed = 3;
  const BlobResult guarded = run(cfg, "EMA, data init, restarts (defaults)", false, false);
  CHECK(guarded.perplexity > 10);
  CHECK(guarded.separated == 16);
  VQ::Config cos = cfg;
  cos.cosine = true;
  const BlobResult cosine = run(cos, "EMA cosine, data init, restarts", true, false);
  CHECK(cosine.perplexity > 10);
  CHECK(cosine.separated == 16);
  VQ::Config grad = cfg;
  grad.ema = false;
  const BlobResult gradient = run(grad, "gradient codebook (Adam 0.05), restarts", false, true);
  CHECK(gradient.perplexity > 10);
  CHECK(gradient.separated == 16);
  // What the guards are for: random codes, no seeding, no restarts merges blobs onto shared codes.
  VQ::Config bare = cfg;
  bare.data_init = false;
  bare.restart = false;
  const BlobResult unguarded = run(bare, "EMA, random init, no restarts (unguarded)", false, false);
  CHECK(unguarded.perplexity < 0.5 * guarded.perplexity);
  CHECK(unguarded.separated < 16);
}

TEST_CASE("VectorQuantizer: data-dependent seeding happens once and survives a checkpoint") {
  VQ::Config cfg;
  cfg.latent_dim = 3;
  cfg.codebook_size = 8;
  cfg.seed = 9;
  Network<VQ> net(cfg, 1);
  VQ& q = net.net();
  CHECK_FALSE(q.seeded());
  Rng r(61);
  const M x = random_matrix(3, 64, 62, 10, 11);  // far from N(0, 1) codes
  VQ::Cache c;
  M z;
  q.forward(x, z, c, Context::eval());
  q.update(x, c);
  CHECK(q.seeded());
  for (Index k = 0; k < 8; ++k) {  // every seed is a batch vector (plus 1e-3 relative noise)
    double best = 1e9;
    for (Index n = 0; n < x.cols(); ++n) best = std::min(best, (q.codebook().value().col(k) - x.col(n)).norm());
    CHECK(best < 0.1);
  }
  std::set<Index> distinct;
  q.forward(x, z, c, Context::eval());
  for (Index i : c.indices) distinct.insert(i);
  CHECK(distinct.size() >= 6);  // k-means++ spreads the seeds

  // Reloaded into a fresh (unseeded) quantizer, the next update is the same EMA step as the
  // original's, not a second seeding. (Restarts off: they would draw from differently used Rngs.)
  Checkpoint ck;
  save_network(ck, "quantizer.", net);
  cfg.restart = false;
  Network<VQ> loaded(cfg, 2);
  CHECK_FALSE(loaded.net().seeded());
  load_network(ck, "quantizer.", loaded);
  CHECK(loaded.net().seeded());
  Network<VQ> original(cfg, 1);
  original.buffers().copy_values_from(net.buffers());
  for (Network<VQ>* n : {&loaded, &original}) {
    VQ::Cache c2;
    n->net().forward(x, z, c2, Context::eval());
    n->net().update(x, c2);
  }
  CHECK(loaded.net().codebook().value() == original.net().codebook().value());
  CHECK((loaded.net().codebook().value() - M(net.net().codebook().value())).cwiseAbs().maxCoeff() < 0.2);
}

TEST_CASE("VectorQuantizer: training is deterministic given the seeds") {
  auto train = [](std::uint64_t seed) {
    VQ::Config cfg;
    cfg.latent_dim = 4;
    cfg.codebook_size = 16;
    cfg.seed = seed;
    Network<VQ> net(cfg, 1);
    Rng r(71);
    M centres(4, 3);
    fill_normal(centres, r, 0.0, 3.0);
    VQ::Cache c;
    M z;
    for (int t = 0; t < 30; ++t) {
      const M x = blobs(centres, 64, 0.3, r);
      net.net().forward(x, z, c, Context::eval());
      net.net().update(x, c);
    }
    CHECK(net.net().restarts() > 0);
    return M(net.net().codebook().value());
  };
  const M a = train(1), b = train(1), other = train(2);
  CHECK(a == b);
  CHECK(a != other);
}

// ---------------------------------------------------------------- FSQ

TEST_CASE("Fsq: the code grid round-trips and the indices are a bijection onto [0, prod(levels))") {
  for (const std::vector<int>& levels : {std::vector<int>{8, 5, 5, 5}, std::vector<int>{2, 3, 4}}) {
    Fsq<double> f({.levels = levels});
    const Index d = static_cast<Index>(levels.size());
    Index size = 1;
    for (int L : levels) size *= L;
    REQUIRE(f.codebook_size() == size);
    std::vector<Index> all(static_cast<std::size_t>(size));
    for (Index i = 0; i < size; ++i) all[static_cast<std::size_t>(i)] = i;
    M grid;
    f.decode(all, grid);
    // index -> code -> index, and the codes are distinct points of [-1, 1]^d.
    std::set<std::vector<double>> points;
    for (Index i = 0; i < size; ++i) {
      CHECK(f.index_of(grid.col(i)) == i);
      CHECK(grid.col(i).cwiseAbs().maxCoeff() <= 1.0);
      points.insert(std::vector<double>(grid.col(i).data(), grid.col(i).data() + d));
    }
    CHECK(static_cast<Index>(points.size()) == size);
    // A pre-image of every grid point (bound^-1 of a value that rounds to it) quantises to exactly
    // that point, with that index: forward reaches all prod(levels) codes, each once.
    M ze(d, size);
    for (Index i = 0; i < size; ++i)
      for (Index j = 0; j < d; ++j) {
        const int L = levels[static_cast<std::size_t>(j)];
        const double half_l = (L - 1) * (1 - 1e-3) / 2, offset = L % 2 == 0 ? 0.5 : 0.0;
        const double shift = std::tan(offset / half_l);
        const double q = grid(j, i) * (L / 2);  // the integer level
        const double b = q - 0.25 * ((q + offset > 0) - (q + offset < 0));  // rounds to q, inside the range
        ze(j, i) = std::atanh((b + offset) / half_l) - shift;
      }
    Fsq<double>::Cache c;
    M z;
    f.forward(ze, z, c, Context::eval());
    CHECK(z == grid);
    CHECK(c.indices == all);
    CHECK(f.perplexity(c) == doctest::Approx(static_cast<double>(size)).epsilon(1e-9));
    // bound(0) ~ 0 (the shift of even levels): zero maps to the zero code.
    f.forward(M::Zero(d, 1), z, c, Context::eval());
    CHECK(z.cwiseAbs().maxCoeff() == 0.0);
    // Large inputs saturate at the extreme levels instead of leaving the grid.
    f.forward(M::Constant(d, 1, 40.0), z, c, Context::eval());
    CHECK(c.indices[0] >= 0);
    CHECK(c.indices[0] < size);
    CHECK_THROWS_AS(f.decode(std::vector<Index>{size}, z), ShapeError);
  }
}

TEST_CASE("Fsq: float forward agrees with double and perplexity counts the codes used") {
  Fsq<float> f(Fsq<float>::Config{});
  Fsq<double> g(Fsq<double>::Config{});
  const M x = random_matrix(4, 200, 81, -3, 3);
  Fsq<float>::Cache cf;
  Fsq<double>::Cache cd;
  Mat<float> zf;
  M zd;
  f.forward(x.cast<float>(), zf, cf, Context::eval());
  g.forward(x, zd, cd, Context::eval());
  Index differ = 0;
  for (std::size_t i = 0; i < cf.indices.size(); ++i) differ += cf.indices[i] != cd.indices[i];
  CHECK(differ <= 1);  // only an input within float precision of a rounding boundary may differ
  // Two codes used equally often: perplexity 2.
  M two(4, 6);
  for (Index n = 0; n < 6; ++n) two.col(n).setConstant(n % 2 ? 2.0 : -2.0);
  g.forward(two, zd, cd, Context::eval());
  CHECK(g.perplexity(cd) == doctest::Approx(2.0));
}

TEST_CASE("VectorQuantizer<float>: the float build trains as the double one does") {
  for (bool cosine : {false, true}) {
    VectorQuantizer<float>::Config cfg;
    cfg.latent_dim = 4;
    cfg.codebook_size = 16;
    cfg.cosine = cosine;
    Network<VectorQuantizer<float>> net(cfg, 1);
    auto& q = net.net();
    Rng r(91);
    M centres(4, 8);
    fill_normal(centres, r, 0.0, 3.0);
    VectorQuantizer<float>::Cache c;
    Mat<float> z, dx;
    for (int t = 0; t < 100; ++t) {
      const Mat<float> x = blobs(centres, 128, 0.2, r).cast<float>();
      q.forward(x, z, c, Context::eval());
      q.backward(x, z, z, &dx, c, Context::eval());
      q.update(x, c);
    }
    const Mat<float> x = blobs(centres, 2048, 0.2, r).cast<float>();
    q.forward(x, z, c, Context::eval());
    std::printf("perplexity VectorQuantizer<float> %-22s %5.2f on 8 blobs, 16 codes\n", cosine ? "cosine" : "L2", q.perplexity(c));
    CHECK(q.perplexity(c) > 6);
    CHECK(z.allFinite());
    CHECK(net.params().count() == 0);
    for (std::size_t i = 0; i < net.buffers().buffer_size(); ++i) CHECK(net.buffers().grads()[i] == 0.0f);
  }
}
