// Optimizers against hand-computed first steps and PyTorch's torch.optim (fixtures), schedules,
// per-group learning rate / weight decay, global-norm clipping, an MLP regression whose loss falls
// by 100x, bitwise determinism of training, and clipping folded into the update (step_scaled).
#include <clam/clam.hpp>
#include <doctest/doctest.h>
#include <xtensor/xnpy.hpp>

#include <cmath>
#include <cstdio>
#include <cstring>
#include <string>
#include <vector>
#include "support/test_data_dir.hpp"

using namespace clam;

namespace {
// Two named tensors: "body.weight" (2 values) and "norm.weight" (1 value).
struct Toy {
  using Scalar = double;
  struct Config {};
  explicit Toy(const Config&) {}
  template <class V>
  void visit_params(V&& v) {
    v("body.weight", w);
    v("norm.weight", n);
  }
  void init(Rng&) {}
  Param<double> w{2, 1}, n{1, 1};
};

struct ToyNet {
  Network<Toy> net{Toy::Config{}};
  double& w(int i) { return net.net().w.value()(i, 0); }
  double& n() { return net.net().n.value()(0, 0); }
  void set(double w0, double w1, double n0) {
    w(0) = w0;
    w(1) = w1;
    n() = n0;
  }
  void grad(double g0, double g1, double gn) {
    net.zero_grad();
    net.net().w.grad()(0, 0) = g0;
    net.net().w.grad()(1, 0) = g1;
    net.net().n.grad()(0, 0) = gn;
  }
  ParameterSet<double>& params() { return net.params(); }
};

// |a - b| <= tol * max(1, |b|)
void check_close(double a, double b, double tol = 1e-14) {
  INFO("actual " << a << " expected " << b);
  CHECK(std::abs(a - b) <= tol * std::max(1.0, std::abs(b)));
}
}  // namespace

// ---------------------------------------------------------------- hand-computed first steps

TEST_CASE("Sgd with momentum and weight decay: first two steps by hand") {
  ToyNet t;
  t.set(1.0, -2.0, 0.5);
  Sgd<double> opt({/*lr*/ 0.1, /*momentum*/ 0.9, /*dampening*/ 0.0, /*weight_decay*/ 0.01});
  // Step 1: d = g + wd p; the buffer starts as d; p -= lr * buf.
  //   w0: d = 0.5 + 0.01*1 = 0.51        -> p = 1 - 0.1*0.51 = 0.949
  //   w1: d = 0.25 + 0.01*(-2) = 0.23    -> p = -2 - 0.1*0.23 = -2.023
  //   n : d = -1 + 0.01*0.5 = -0.995     -> p = 0.5 + 0.0995 = 0.5995
  t.grad(0.5, 0.25, -1.0);
  opt.step(t.params());
  check_close(t.w(0), 0.949);
  check_close(t.w(1), -2.023);
  check_close(t.n(), 0.5995);
  CHECK(opt.steps() == 1);
  // Step 2: buf = 0.9 buf + d.
  //   w0: d = -1 + 0.01*0.949 = -0.99051;  buf = 0.9*0.51 - 0.99051 = -0.53151;  p = 0.949 + 0.053151 = 1.002151
  //   w1: d = 2 + 0.01*(-2.023) = 1.97977; buf = 0.9*0.23 + 1.97977 = 2.18677;   p = -2.023 - 0.218677 = -2.241677
  //   n : d = 0 + 0.01*0.5995 = 0.005995;  buf = 0.9*(-0.995) + 0.005995 = -0.889505; p = 0.5995 + 0.0889505 = 0.6884505
  t.grad(-1.0, 2.0, 0.0);
  opt.step(t.params());
  check_close(t.w(0), 1.002151);
  check_close(t.w(1), -2.241677);
  check_close(t.n(), 0.6884505);
}

TEST_CASE("Sgd: plain, dampening, Nesterov, and the lr factor of a schedule") {
  {
    ToyNet t;
    t.set(1.0, 2.0, 3.0);
    Sgd<double> opt({.lr = 0.5});
    t.grad(0.2, -0.4, 1.0);
    opt.step(t.params(), /*lr_factor*/ 0.5);  // effective lr 0.25
    check_close(t.w(0), 1.0 - 0.25 * 0.2);
    check_close(t.w(1), 2.0 + 0.25 * 0.4);
    check_close(t.n(), 3.0 - 0.25);
  }
  {
    // Nesterov: buf as above, update direction d + momentum * buf.
    ToyNet t;
    t.set(1.0, 0.0, 0.0);
    Sgd<double> opt({.lr = 0.1, .momentum = 0.9, .dampening = 0.0, .weight_decay = 0.0, .nesterov = true});
    t.grad(1.0, 0.0, 0.0);
    opt.step(t.params());  // buf = 1; dir = 1 + 0.9*1 = 1.9; p = 1 - 0.19 = 0.81
    check_close(t.w(0), 0.81);
    t.grad(2.0, 0.0, 0.0);
    opt.step(t.params());  // buf = 0.9 + 2 = 2.9; dir = 2 + 0.9*2.9 = 4.61; p = 0.81 - 0.461 = 0.349
    check_close(t.w(0), 0.349);
  }
  {
    // Dampening 0.5: the first buffer is d itself (PyTorch), later ones mix in (1 - 0.5) d.
    ToyNet t;
    t.set(0.0, 0.0, 0.0);
    Sgd<double> opt({.lr = 1.0, .momentum = 0.5, .dampening = 0.5});
    t.grad(1.0, 0.0, 0.0);
    opt.step(t.params());  // buf = 1; p = -1
    check_close(t.w(0), -1.0);
    t.grad(1.0, 0.0, 0.0);
    opt.step(t.params());  // buf = 0.5*1 + 0.5*1 = 1; p = -2
    check_close(t.w(0), -2.0);
  }
  CHECK_THROWS_AS(Sgd<double>({0.1, 0.0, 0.0, 0.0, true}), ConfigError);  // Nesterov needs momentum
  CHECK_THROWS_AS(Sgd<double>({-1.0}), ConfigError);
}

TEST_CASE("Adam (L2 weight decay): first two steps by hand") {
  ToyNet t;
  t.set(1.0, -2.0, 0.5);
  Adam<double> opt({/*lr*/ 0.01, 0.9, 0.999, 1e-8, /*weight_decay*/ 0.1});
  const double lr = 0.01, b1 = 0.9, b2 = 0.999, eps = 1e-8, wd = 0.1;
  double p[3] = {1.0, -2.0, 0.5}, m[3] = {0, 0, 0}, v[3] = {0, 0, 0};
  const double g1[3] = {0.5, 0.25, -1.0}, g2[3] = {-1.0, 2.0, 0.0};
  // Step 1 written out: g' = g + wd p = (0.6, 0.05, -0.95); m = 0.1 g'; v = 0.001 g'^2;
  // bias corrections 0.1 and 0.001, so p -= 0.1 * m / (sqrt(v / 0.001) + eps) = lr * g' / (|g'| + eps):
  // (1 - 0.01 * 0.6 / (0.6 + 1e-8), -2 - 0.01 * 0.05 / (0.05 + 1e-8), 0.5 + 0.01 * 0.95 / (0.95 + 1e-8)).
  const double step1[3] = {1.0 - 0.01 * 0.6 / (0.6 + 1e-8), -2.0 - 0.01 * 0.05 / (0.05 + 1e-8), 0.5 + 0.01 * 0.95 / (0.95 + 1e-8)};
  t.grad(g1[0], g1[1], g1[2]);
  opt.step(t.params());
  check_close(t.w(0), step1[0]);
  check_close(t.w(1), step1[1]);
  check_close(t.n(), step1[2]);
  CHECK(t.w(0) == doctest::Approx(0.99).epsilon(1e-7));  // ~ p - lr * sign(g') on the first step
  CHECK(t.w(1) == doctest::Approx(-2.01).epsilon(1e-7));
  // Reference recursion (PyTorch's formula) for both steps.
  for (int s = 1; s <= 2; ++s) {
    const double* g = s == 1 ? g1 : g2;
    const double bc1 = 1 - std::pow(b1, s), bc2 = 1 - std::pow(b2, s);
    for (int i = 0; i < 3; ++i) {
      const double gi = g[i] + wd * p[i];
      m[i] = b1 * m[i] + (1 - b1) * gi;
      v[i] = b2 * v[i] + (1 - b2) * gi * gi;
      p[i] -= (lr / bc1) * m[i] / (std::sqrt(v[i]) / std::sqrt(bc2) + eps);
    }
    if (s == 1) {
      check_close(p[0], step1[0]);
      check_close(p[1], step1[1]);
      check_close(p[2], step1[2]);
    }
  }
  t.grad(g2[0], g2[1], g2[2]);
  opt.step(t.params());
  check_close(t.w(0), p[0]);
  check_close(t.w(1), p[1]);
  check_close(t.n(), p[2]);
  CHECK(opt.steps() == 2);
}

TEST_CASE("AdamW (decoupled weight decay): first two steps by hand") {
  ToyNet t;
  t.set(1.0, -2.0, 0.5);
  AdamW<double> opt({.lr = 0.01, .beta1 = 0.9, .beta2 = 0.999, .eps = 1e-8, .weight_decay = 0.1});
  // Step 1: p *= 1 - lr wd = 0.999 first, then the Adam step on the raw gradient (|g| / (|g| + eps)):
  //   w0: 0.999 - 0.01 * 0.5 / (0.5 + 1e-8)      ~ 0.989
  //   w1: -1.998 - 0.01 * 0.25 / (0.25 + 1e-8)   ~ -2.008
  //   n : 0.4995 + 0.01 * 1 / (1 + 1e-8)         ~ 0.5095
  t.grad(0.5, 0.25, -1.0);
  opt.step(t.params());
  const double s1[3] = {0.999 - 0.01 * 0.5 / (0.5 + 1e-8), -1.998 - 0.01 * 0.25 / (0.25 + 1e-8), 0.4995 + 0.01 * 1.0 / (1.0 + 1e-8)};
  check_close(t.w(0), s1[0]);
  check_close(t.w(1), s1[1]);
  check_close(t.n(), s1[2]);
  CHECK(t.w(0) == doctest::Approx(0.989).epsilon(1e-7));
  // Step 2 with g = (-1, 2, 0): m = 0.9 m1 + 0.1 g, v = 0.999 v1 + 0.001 g^2, bc1 = 0.19, bc2 = 0.001999.
  const double g1[3] = {0.5, 0.25, -1.0}, g2[3] = {-1.0, 2.0, 0.0};
  double expect[3];
  for (int i = 0; i < 3; ++i) {
    const double m1 = 0.1 * g1[i], v1 = 0.001 * g1[i] * g1[i];
    const double m2 = 0.9 * m1 + 0.1 * g2[i], v2 = 0.999 * v1 + 0.001 * g2[i] * g2[i];
    const double decayed = s1[i] * (1 - 0.01 * 0.1);
    expect[i] = decayed - (0.01 / 0.19) * m2 / (std::sqrt(v2) / std::sqrt(1 - 0.999 * 0.999) + 1e-8);
  }
  t.grad(g2[0], g2[1], g2[2]);
  opt.step(t.params());
  check_close(t.w(0), expect[0]);
  check_close(t.w(1), expect[1]);
  check_close(t.n(), expect[2]);
}

// ---------------------------------------------------------------- against torch.optim

namespace {
std::vector<double> npy(const std::string& name) {
  const std::string path = std::string(CLAM_TEST_DATA_DIR) + "/torch/" + name + ".npy";
  auto a = xt::load_npy<double>(path);
  return std::vector<double>(a.begin(), a.end());
}
struct Vec6 {
  using Scalar = double;
  struct Config {};
  explicit Vec6(const Config&) {}
  template <class V>
  void visit_params(V&& v) {
    v("p", p);
  }
  void init(Rng&) {}
  Param<double> p{6, 1};
};
template <class Opt>
void torch_case(const std::string& name, Opt& opt, const char* state1, const char* state2) {
  Network<Vec6> net{Vec6::Config{}};
  const auto p0 = npy(name + ".param0");
  REQUIRE(p0.size() == 6);
  std::copy(p0.begin(), p0.end(), net.params().values());
  double worst = 0;
  for (int s = 1; s <= 3; ++s) {
    const auto g = npy(name + ".grad" + std::to_string(s));
    net.zero_grad();
    std::copy(g.begin(), g.end(), net.params().grads());
    opt.step(net.params());
    Checkpoint ck;
    opt.save(ck, "opt.");
    std::vector<std::pair<std::string, std::vector<double>>> want{{"param", npy(name + ".param" + std::to_string(s))}};
    for (const char* st : {state1, state2})
      if (st) want.push_back({st, npy(name + "." + st + std::to_string(s))});
    for (const auto& [what, ref] : want) {
      std::vector<double> got(net.params().buffer_size());
      if (what == "param")
        std::copy(net.params().values(), net.params().values() + got.size(), got.begin());
      else
        ck.get<double>(std::string("opt.") + (what == "exp_avg" ? "m" : what == "exp_avg_sq" ? "v" : what),
                       std::span<double>(got), {got.size()});
      for (int i = 0; i < 6; ++i) {
        const double e = std::abs(got[i] - ref[i]) / std::max(1e-3, std::abs(ref[i]));
        worst = std::max(worst, e);
        INFO(name << " step " << s << " " << what << "[" << i << "]: " << got[i] << " vs torch " << ref[i]);
        CHECK(e < 1e-12);
      }
    }
  }
  std::printf("torch.optim %-14s 3 steps, max relative error %.2e\n", name.c_str(), worst);
}
}  // namespace

TEST_CASE("Adam, AdamW and SGD match torch.optim for three steps (PyTorch fixtures)") {
  Adam<double> adam({.lr = 1e-2, .beta1 = 0.9, .beta2 = 0.999, .eps = 1e-8, .weight_decay = 0.1});
  torch_case("adam", adam, "exp_avg", "exp_avg_sq");
  AdamW<double> adamw({.lr = 1e-2, .beta1 = 0.9, .beta2 = 0.999, .eps = 1e-8, .weight_decay = 0.1});
  torch_case("adamw", adamw, "exp_avg", "exp_avg_sq");
  Sgd<double> sgd({.lr = 0.1, .momentum = 0.9, .dampening = 0.0, .weight_decay = 0.01});
  torch_case("sgd_momentum", sgd, "momentum_buffer", nullptr);
}

// ---------------------------------------------------------------- schedules

TEST_CASE("LrSchedule: constant, linear warm-up, warm-up + cosine") {
  const auto c = LrSchedule::constant();
  for (std::int64_t s : {0, 1, 1000, 1000000}) CHECK(c.factor(s) == 1.0);

  const auto w = LrSchedule::linear_warmup(10, 0.1);
  CHECK(w.factor(0) == doctest::Approx(0.1));
  CHECK(w.factor(5) == doctest::Approx(0.1 + 0.9 * 5 / 10.0));  // 0.55
  CHECK(w.factor(9) == doctest::Approx(0.91));
  CHECK(w.factor(10) == 1.0);
  CHECK(w.factor(1000) == 1.0);
  for (std::int64_t s = 1; s <= 10; ++s) CHECK(w.factor(s) > w.factor(s - 1));
  const auto ref = LrSchedule::linear_warmup(25000);  // the CLAM reference: from 1e-3
  CHECK(ref.factor(0) == doctest::Approx(1e-3));
  CHECK(ref.factor(12500) == doctest::Approx(1e-3 + (1 - 1e-3) * 0.5));

  // warmup 10, total 110, floor 0.1, start 0.2
  const auto cs = LrSchedule::warmup_cosine(10, 110, 0.1, 0.2);
  CHECK(cs.factor(0) == doctest::Approx(0.2));
  CHECK(cs.factor(5) == doctest::Approx(0.6));
  CHECK(cs.factor(10) == doctest::Approx(1.0));
  CHECK(cs.factor(60) == doctest::Approx(0.1 + 0.9 * 0.5 * (1 + std::cos(M_PI * 0.5))));  // half-way: 0.55
  CHECK(cs.factor(35) == doctest::Approx(0.1 + 0.9 * 0.5 * (1 + std::cos(M_PI * 0.25))));
  CHECK(cs.factor(110) == doctest::Approx(0.1));
  CHECK(cs.factor(10000) == doctest::Approx(0.1));  // stays at the floor after `total`
  for (std::int64_t s = 11; s <= 110; ++s) CHECK(cs.factor(s) <= cs.factor(s - 1));
  const auto zero_warm = LrSchedule::warmup_cosine(0, 100);
  CHECK(zero_warm.factor(0) == doctest::Approx(1.0));
  CHECK(zero_warm.factor(100) == doctest::Approx(0.0));

  CHECK_THROWS_AS(LrSchedule::warmup_cosine(10, 10), ConfigError);
  CHECK_THROWS_AS(LrSchedule::linear_warmup(-1), ConfigError);
  CHECK_THROWS_AS(LrSchedule::linear_warmup(5, 0.0), ConfigError);

  // The factor scales the optimizer's rate: SGD with lr 1 and factor(5) = 0.6 moves by 0.6 g.
  ToyNet t;
  t.set(0, 0, 0);
  Sgd<double> opt({.lr = 1.0});
  t.grad(1, 1, 1);
  opt.step(t.params(), cs.factor(5));
  check_close(t.w(0), -0.6, 1e-12);
}

// ---------------------------------------------------------------- parameter groups

TEST_CASE("param groups: lr and weight decay by name prefix, first match wins") {
  {
    // Default lr 0.1 / wd 0.01; "norm." gets lr 0.5 and no decay; "body.weight" keeps the defaults.
    ToyNet t;
    t.set(1.0, -1.0, 2.0);
    Sgd<double> opt({.lr = 0.1, .momentum = 0.0, .dampening = 0.0, .weight_decay = 0.01});
    opt.add_group({"norm.", 0.5, 0.0});
    opt.add_group({"norm", 9.0, 9.0});  // never reached: "norm." matched first
    t.grad(1.0, 1.0, 1.0);
    opt.step(t.params());
    check_close(t.w(0), 1.0 - 0.1 * (1.0 + 0.01 * 1.0));    // 0.899
    check_close(t.w(1), -1.0 - 0.1 * (1.0 - 0.01 * 1.0));   // -1.099
    check_close(t.n(), 2.0 - 0.5 * 1.0);                    // 1.5, no decay
  }
  {
    // A rule may set only one of the two: here only wd (lr stays the default).
    ToyNet t;
    t.set(1.0, 1.0, 1.0);
    Sgd<double> opt({.lr = 0.1, .momentum = 0.0, .dampening = 0.0, .weight_decay = 0.0});
    opt.add_group({"body", std::nullopt, 1.0});
    t.grad(0.0, 0.0, 0.0);
    opt.step(t.params());
    check_close(t.w(0), 1.0 - 0.1 * 1.0);  // decayed
    check_close(t.n(), 1.0);               // untouched
  }
  {
    // AdamW: no decay on norm parameters, a smaller lr for the body.
    ToyNet t;
    t.set(1.0, -2.0, 0.5);
    AdamW<double> opt({.lr = 0.01, .beta1 = 0.9, .beta2 = 0.999, .eps = 1e-8, .weight_decay = 0.1});
    opt.add_group({"norm", std::nullopt, 0.0});
    opt.add_group({"body", 0.001, std::nullopt});
    t.grad(0.5, 0.25, -1.0);
    opt.step(t.params());
    check_close(t.w(0), 1.0 * (1 - 0.001 * 0.1) - 0.001 * 0.5 / (0.5 + 1e-8));
    check_close(t.w(1), -2.0 * (1 - 0.001 * 0.1) - 0.001 * 0.25 / (0.25 + 1e-8));
    check_close(t.n(), 0.5 + 0.01 * 1.0 / (1.0 + 1e-8));  // lr 0.01, no decay
  }
  {
    // resolve_groups spans cover exactly the named tensors (padding never updated).
    ToyNet t;
    std::vector<GroupRule> rules{{"norm", 0.5, 0.0}};
    const auto spans = resolve_groups(t.params(), rules, 0.1, 0.01);
    REQUIRE(spans.size() == 2);
    CHECK(spans[0].offset == 0);
    CHECK(spans[0].size == 2);
    CHECK(spans[0].lr == 0.1);
    CHECK(spans[0].weight_decay == 0.01);
    CHECK(spans[1].offset == 8);  // 64-byte aligned: 8 doubles
    CHECK(spans[1].size == 1);
    CHECK(spans[1].lr == 0.5);
    CHECK(spans[1].weight_decay == 0.0);
  }
}

// ---------------------------------------------------------------- clipping

TEST_CASE("clip_grad_norm: global norm over several parameter sets") {
  ToyNet a, b;
  a.grad(3.0, 0.0, 4.0);   // |a| = 5
  b.grad(0.0, 12.0, 0.0);  // |b| = 12, global 13
  const double norm = clip_grad_norm(6.5, a.params(), b.params());
  check_close(norm, 13.0);
  const double coef = 6.5 / (13.0 + 1e-6);
  check_close(a.net.net().w.grad()(0, 0), 3.0 * coef);
  check_close(a.net.net().n.grad()(0, 0), 4.0 * coef);
  check_close(b.net.net().w.grad()(1, 0), 12.0 * coef);
  double sq = 0;
  for (auto* p : {&a.params(), &b.params()})
    for (std::size_t i = 0; i < p->buffer_size(); ++i) sq += p->grads()[i] * p->grads()[i];
  check_close(std::sqrt(sq), 6.5, 1e-6);
  // Below the threshold nothing changes (and the norm is still returned).
  const double n2 = clip_grad_norm(100.0, a.params(), b.params());
  check_close(n2, 6.5, 1e-6);
  check_close(a.net.net().w.grad()(0, 0), 3.0 * coef);
  // One set, float.
  Network<Linear<float>> lin(Linear<float>::Config{.in = 3, .out = 2}, 1);
  lin.zero_grad();
  lin.net().weight().grad().setConstant(1.0f);  // 6 ones, bias 0: norm sqrt(6)
  const float nf = clip_grad_norm(1.0f, lin.params());
  CHECK(nf == doctest::Approx(std::sqrt(6.0f)));
  CHECK(lin.net().weight().grad().norm() == doctest::Approx(1.0f).epsilon(1e-5));
}

// ---------------------------------------------------------------- training

namespace {
using Net = Mlp<float>;
struct Data {
  Mat<float> x, y;
};
// A fixed smooth target R^4 -> R^2 on 256 points of [-1, 1]^4.
Data make_data(std::uint64_t seed, Index n = 256) {
  Rng r(seed);
  Data d{Mat<float>(4, n), Mat<float>(2, n)};
  fill_uniform(d.x, r, -1, 1);
  for (Index j = 0; j < n; ++j) {
    const float a = d.x(0, j), b = d.x(1, j), c = d.x(2, j), e = d.x(3, j);
    d.y(0, j) = std::sin(1.5f * a) * std::cos(b) + 0.5f * c;
    d.y(1, j) = a * e + 0.3f * std::tanh(2.0f * c) - 0.2f;
  }
  return d;
}
struct Trained {
  Network<Net> net;
  float first_loss, last_loss;
};
// AdamW with a warm-up + cosine schedule, minibatches of 64 drawn with Rng::below.
Trained train(std::uint64_t init_seed, std::uint64_t batch_seed, int steps) {
  Trained t{Network<Net>(Net::Config{.in = 4, .hidden = {32, 32}, .out = 2, .activation = {.negative_slope = 0.2}}, init_seed), 0, 0};
  const Data d = make_data(7);
  AdamW<float> opt({.lr = 3e-3, .beta1 = 0.9, .beta2 = 0.999, .eps = 1e-8, .weight_decay = 1e-4});
  const auto sched = LrSchedule::warmup_cosine(50, steps, 0.05, 0.1);
  Rng batch_rng(batch_seed);
  const Index B = 64;
  Mat<float> xb(4, B), yb(2, B), pred, grad;
  Net::Cache cache;
  const Context ctx = Context::eval();  // no dropout in an Mlp: eval and train are the same
  for (int s = 0; s < steps; ++s) {
    for (Index j = 0; j < B; ++j) {
      const auto k = static_cast<Index>(batch_rng.below(static_cast<std::uint64_t>(d.x.cols())));
      xb.col(j) = d.x.col(k);
      yb.col(j) = d.y.col(k);
    }
    t.net.zero_grad();
    t.net.forward(xb, pred, cache, ctx);
    MseLoss::forward_backward(pred, yb, &grad);
    t.net.backward(xb, pred, grad, nullptr, cache, ctx);
    clip_grad_norm(1.0f, t.net.params());
    opt.step(t.net.params(), sched.factor(s));
  }
  return t;
}
float full_loss(const Network<Net>& net) {
  const Data d = make_data(7);
  Mat<float> pred;
  Net::Cache c;
  net.forward(d.x, pred, c, Context::eval());
  return MseLoss::value(pred, d.y);
}
}  // namespace

TEST_CASE("MLP regression 4->[32,32]->2 with AdamW: the loss falls by at least 100x") {
  const Network<Net> init(Net::Config{.in = 4, .hidden = {32, 32}, .out = 2, .activation = {.negative_slope = 0.2}}, 1);
  const float before = full_loss(init);
  Trained t = train(1, 2, 3000);
  const float after = full_loss(t.net);
  std::printf("mlp regression: loss %.5f -> %.7f (%.0fx lower)\n", before, after, before / after);
  CHECK(std::isfinite(after));
  CHECK(before / after >= 100.0f);
}

TEST_CASE("training is deterministic: same seeds give bitwise identical parameters") {
  Trained a = train(3, 4, 200), b = train(3, 4, 200), c = train(3, 5, 200);
  REQUIRE(a.net.params().buffer_size() == b.net.params().buffer_size());
  const std::size_t bytes = a.net.params().buffer_size() * sizeof(float);
  CHECK(std::memcmp(a.net.params().values(), b.net.params().values(), bytes) == 0);
  CHECK(std::memcmp(a.net.params().values(), c.net.params().values(), bytes) != 0);  // other batches
}

// ---------------------------------------------------------------- clipping folded into the update

namespace {
// A network whose buffer has 16-element vector runs and a scalar tail (Linear 13 -> 7: 91 + 7).
template <class T>
void fill_grads(Network<Linear<T>>& n, std::uint64_t seed) {
  Rng r(seed);
  auto g = n.params().grad_vector();
  fill_normal(g, r, 0.0, 2.0);
}
template <class T>
Network<Linear<T>> lin_with_grads(std::uint64_t seed) {
  Network<Linear<T>> n(typename Linear<T>::Config{13, 7}, seed);
  fill_grads(n, seed + 100);
  return n;
}
template <class T>
bool same_values(const ParameterSet<T>& a, const ParameterSet<T>& b) {
  return std::memcmp(a.values(), b.values(), a.buffer_size() * sizeof(T)) == 0;
}
template <class T, class Opt>
void check_scaled_step(Opt oa, Opt ob) {
  auto a = lin_with_grads<T>(1), b = lin_with_grads<T>(1);
  for (int s = 0; s < 3; ++s) {
    fill_grads(a, 200 + s);  // fresh gradients each step (clip_grad_norm left b's scaled)
    fill_grads(b, 200 + s);
    const T norm = grad_norm(a.params());
    const T coef = clip_coefficient(T(1.5), norm);
    CHECK(coef < T(1));
    clip_grad_norm(T(1.5), b.params());  // scales b's gradients in place, then a plain step
    ob.step(b.params(), 0.7);
    step_scaled(oa, a.params(), 0.7, coef);  // a's gradients stay unscaled
    CHECK(same_values(a.params(), b.params()));
  }
}
}  // namespace

TEST_CASE("step_scaled (clip folded into the update) gives bitwise the parameters of clip_grad_norm + step") {
  check_scaled_step<float>(AdamW<float>({1e-2, 0.9, 0.999, 1e-8, 0.05}), AdamW<float>({1e-2, 0.9, 0.999, 1e-8, 0.05}));
  check_scaled_step<double>(AdamW<double>({1e-2, 0.9, 0.999, 1e-8, 0.05}), AdamW<double>({1e-2, 0.9, 0.999, 1e-8, 0.05}));
  check_scaled_step<float>(Adam<float>({1e-2, 0.9, 0.999, 1e-8, 0.05}), Adam<float>({1e-2, 0.9, 0.999, 1e-8, 0.05}));
  // No step(p, f, scale): the gradients are scaled in place first.
  check_scaled_step<float>(Sgd<float>({1e-2, 0.9, 0.0, 0.01, false}), Sgd<float>({1e-2, 0.9, 0.0, 0.01, false}));
  // AdamW leaves the gradients as they were; a coefficient of 1 is exactly a plain step.
  auto a = lin_with_grads<float>(2), b = lin_with_grads<float>(2), c = lin_with_grads<float>(2);
  const std::vector<float> g(a.params().grads(), a.params().grads() + a.params().buffer_size());
  AdamW<float> oa, ob, oc;
  step_scaled(oa, a.params(), 1.0, 0.25f);
  CHECK(std::memcmp(g.data(), a.params().grads(), g.size() * sizeof(float)) == 0);
  step_scaled(ob, b.params(), 1.0, 1.0f);
  oc.step(c.params());
  CHECK(same_values(b.params(), c.params()));
  CHECK(clip_coefficient(2.0f, 1.0f) == 1.0f);
  CHECK(clip_coefficient(1.0f, 3.0f) == doctest::Approx(1.0 / 3.0));
}

TEST_CASE("grad_norm is clip_grad_norm's norm over several sets") {
  ToyNet a, b;
  a.grad(3.0, 0.0, 4.0);
  b.grad(0.0, 12.0, 0.0);
  check_close(grad_norm(a.params(), b.params()), 13.0);
  CHECK(grad_norm(a.params(), b.params()) == clip_grad_norm(100.0, a.params(), b.params()));
}
