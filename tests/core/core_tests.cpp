// Core: Rng determinism and distributions, ParameterSet layout and names, Network copy / move,
// the Layer concept (static checks), Embedding gradients, concat / split of features.
#include <clam/clam.hpp>
#include <clam/nn/gradient_check.hpp>
#include <doctest/doctest.h>

#include <cmath>
#include <cstdint>
#include <cstring>
#include <set>
#include <string>
#include <vector>

using namespace clam;

// ---------------------------------------------------------------- Rng

TEST_CASE("Rng: the stream is pinned (xoshiro256** seeded by splitmix64) and deterministic") {
  // Reference values from an independent Python implementation of splitmix64 + xoshiro256**.
  Rng a(0), b(42);
  CHECK(a() == 0x99ec5f36cb75f2b4ull);
  CHECK(a() == 0xbf6e1f784956452aull);
  CHECK(a() == 0x1a5f849d4933e6e0ull);
  CHECK(b() == 0x15780b2e0c2ec716ull);
  CHECK(b() == 0x6104d9866d113a7eull);
  CHECK(b() == 0xae17533239e499a1ull);

  Rng x(123), y(123), z(124);
  bool differs = false;
  for (int i = 0; i < 1000; ++i) {
    const auto vx = x(), vy = y(), vz = z();
    REQUIRE(vx == vy);
    differs |= vx != vz;
  }
  CHECK(differs);
  // reseed restarts the stream; normal() is deterministic too.
  x.reseed(7);
  y.reseed(7);
  for (int i = 0; i < 100; ++i) REQUIRE(x.normal() == y.normal());
}

TEST_CASE("Rng: state() / set_state() resume the stream exactly; split() gives independent streams") {
  Rng r(5);
  for (int i = 0; i < 17; ++i) r();
  const Rng::State saved = r.state();
  std::vector<std::uint64_t> expect;
  for (int i = 0; i < 50; ++i) expect.push_back(r());
  Rng q(999);
  q.set_state(saved);
  for (int i = 0; i < 50; ++i) REQUIRE(q() == expect[static_cast<std::size_t>(i)]);

  // An odd number of normal() calls leaves the pair's second deviate pending: it is state too.
  Rng n(6);
  n.normal();
  const Rng::State mid = n.state();
  CHECK(mid[4] == 1);
  std::vector<double> normals;
  for (int i = 0; i < 7; ++i) normals.push_back(n.normal());
  Rng m(1234);
  m.normal();  // a pending deviate of its own, which set_state must replace
  m.set_state(mid);
  for (int i = 0; i < 7; ++i) REQUIRE(m.normal() == normals[static_cast<std::size_t>(i)]);

  Rng parent(1);
  Rng c1 = parent.split(), c2 = parent.split();
  int equal = 0;
  for (int i = 0; i < 100; ++i) equal += c1() == c2();
  CHECK(equal == 0);
}

TEST_CASE("Rng: uniform / normal / below have the right moments and ranges") {
  Rng r(2024);
  const int n = 200000;
  double s = 0, s2 = 0, lo = 1, hi = 0;
  for (int i = 0; i < n; ++i) {
    const double u = r.uniform();
    REQUIRE(u >= 0.0);
    REQUIRE(u < 1.0);
    s += u;
    s2 += u * u;
    lo = std::min(lo, u);
    hi = std::max(hi, u);
  }
  double mean = s / n, var = s2 / n - mean * mean;
  // Standard error of the mean is sqrt(1/12 / n) = 6.5e-4: bounds of ~8 sigma.
  CHECK(std::abs(mean - 0.5) < 5e-3);
  CHECK(std::abs(var - 1.0 / 12.0) < 2e-3);
  CHECK(lo < 1e-3);
  CHECK(hi > 1 - 1e-3);

  double ns = 0, ns2 = 0, n4 = 0;
  for (int i = 0; i < n; ++i) {
    const double v = r.normal();
    ns += v;
    ns2 += v * v;
    n4 += v * v * v * v;
  }
  mean = ns / n;
  var = ns2 / n - mean * mean;
  CHECK(std::abs(mean) < 0.015);      // sigma 2.2e-3
  CHECK(std::abs(var - 1.0) < 0.03);  // sigma 3.2e-3
  CHECK(std::abs(n4 / n - 3.0) < 0.15);  // kurtosis of a normal is 3
  double ms = 0;
  for (int i = 0; i < 20000; ++i) ms += r.normal(3.0, 0.5);
  CHECK(std::abs(ms / 20000 - 3.0) < 0.03);

  std::vector<int> hist(7, 0);
  for (int i = 0; i < 70000; ++i) {
    const auto k = r.below(7);
    REQUIRE(k < 7u);
    ++hist[k];
  }
  for (int h : hist) CHECK(std::abs(h - 10000) < 600);
  const double u = r.uniform(-2.0, -1.0);
  CHECK(u >= -2.0);
  CHECK(u < -1.0);
}

// ---------------------------------------------------------------- ParameterSet

namespace {
using Seq = Sequential<Linear<float>, Relu<float>, Linear<float>, Tanh<float>, Linear<float>>;
Seq::Config seq_config() { return Seq::Config({.in = 3, .out = 5}, {}, {.in = 5, .out = 7}, {}, {.in = 7, .out = 2, .bias = false}); }

struct Dup {
  using Scalar = float;
  struct Config {};
  explicit Dup(const Config&) {}
  template <class V>
  void visit_params(V&& v) {
    v("weight", a_);
    v("weight", b_);
  }
  void init(Rng&) {}
  Param<float> a_{2, 2}, b_{2, 2};
};
}  // namespace

TEST_CASE("ParameterSet: PyTorch names, 64-byte aligned tensors, zero padding") {
  Network<Seq> net(seq_config(), 3);
  const auto& p = net.params();
  std::vector<std::string> names;
  for (const auto& e : p.entries()) names.push_back(e.name);
  CHECK(names == std::vector<std::string>{"0.weight", "0.bias", "2.weight", "2.bias", "4.weight"});
  CHECK(p.count() == 5 * 3 + 5 + 7 * 5 + 7 + 2 * 7);
  REQUIRE(p.find("2.weight") != nullptr);
  CHECK(p.find("2.weight")->rows == 7);
  CHECK(p.find("2.weight")->cols == 5);
  CHECK(p.find("4.bias") == nullptr);  // bias = false

  // Every tensor starts on a 64-byte boundary, in values and grads alike.
  for (const auto& e : p.entries()) {
    INFO(e.name);
    CHECK(reinterpret_cast<std::uintptr_t>(p.values() + e.offset) % 64 == 0);
    CHECK(reinterpret_cast<std::uintptr_t>(p.grads() + e.offset) % 64 == 0);
    CHECK(e.offset % (64 / sizeof(float)) == 0);
  }
  // Views are bound into the buffer in entry order.
  auto& l2 = net.net().layer<2>();
  CHECK(l2.weight().value().data() == p.values() + p.find("2.weight")->offset);
  CHECK(l2.weight().grad().data() == p.grads() + p.find("2.weight")->offset);
  // Padding stays zero, and PyTorch's Linear init bound 1/sqrt(in) holds.
  std::vector<bool> used(p.buffer_size(), false);
  for (const auto& e : p.entries())
    for (Index i = 0; i < e.size(); ++i) used[e.offset + static_cast<std::size_t>(i)] = true;
  for (std::size_t i = 0; i < p.buffer_size(); ++i)
    if (!used[i]) REQUIRE(p.values()[i] == 0.0f);
  CHECK(net.net().layer<0>().weight().value().cwiseAbs().maxCoeff() <= 1.0f / std::sqrt(3.0f));
  CHECK(l2.weight().value().cwiseAbs().maxCoeff() <= 1.0f / std::sqrt(5.0f));
}

TEST_CASE("ParameterSet: a duplicate parameter name is a ConfigError naming it") {
  CHECK_THROWS_AS(Network<Dup>(Dup::Config{}), ConfigError);
  try {
    Network<Dup> n(Dup::Config{});
  } catch (const ConfigError& e) {
    CHECK(std::string(e.what()).find("'weight'") != std::string::npos);
  }
}

TEST_CASE("Network: seeds are deterministic; copy is deep and rebinds views; move keeps views valid") {
  Network<Seq> a(seq_config(), 11), same(seq_config(), 11), other(seq_config(), 12);
  REQUIRE(a.params().buffer_size() == same.params().buffer_size());
  CHECK(std::memcmp(a.params().values(), same.params().values(), a.params().buffer_size() * sizeof(float)) == 0);
  CHECK(std::memcmp(a.params().values(), other.params().values(), a.params().buffer_size() * sizeof(float)) != 0);

  Mat<float> x(3, 4), ya, yb;
  Rng r(1);
  fill_uniform(x, r, -1, 1);
  Seq::Cache ca, cb;
  a.forward(x, ya, ca, Context::eval());

  Network<Seq> b(a);  // copy construction
  CHECK(b.params().values() != a.params().values());
  CHECK(b.net().layer<0>().weight().value().data() == b.params().values() + b.params().find("0.weight")->offset);
  CHECK(b.net().layer<4>().weight().grad().data() == b.params().grads() + b.params().find("4.weight")->offset);
  b.forward(x, yb, cb, Context::eval());
  CHECK(ya == yb);
  // Deep: changing the copy leaves the original alone (through the flat buffer and through a view).
  b.params().values()[0] += 1.0f;
  b.net().layer<2>().bias().value()(0, 0) = 42.0f;
  CHECK(a.params().values()[0] != b.params().values()[0]);
  CHECK(a.net().layer<2>().bias().value()(0, 0) != 42.0f);
  Mat<float> ya2;
  a.forward(x, ya2, ca, Context::eval());
  CHECK(ya2 == ya);

  // Copy assignment rebinds too.
  Network<Seq> c(seq_config(), 99);
  c = a;
  CHECK(c.net().layer<2>().weight().value().data() == c.params().values() + c.params().find("2.weight")->offset);
  Mat<float> yc;
  c.forward(x, yc, cb, Context::eval());
  CHECK(yc == ya);
  c.params().values()[3] = -7.0f;
  CHECK(a.params().values()[3] != -7.0f);

  // Move construction / assignment: the heap block moves with the set, so the views stay valid.
  const float* block = a.params().values();
  Network<Seq> m(std::move(a));
  CHECK(m.params().values() == block);
  CHECK(m.net().layer<0>().weight().value().data() == block + m.params().find("0.weight")->offset);
  Mat<float> ym;
  m.forward(x, ym, cb, Context::eval());
  CHECK(ym == ya);
  Network<Seq> n(seq_config(), 5);
  n = std::move(m);
  CHECK(n.params().values() == block);
  CHECK(n.net().layer<4>().weight().value().data() == block + n.params().find("4.weight")->offset);
  Mat<float> yn;
  n.forward(x, yn, cb, Context::eval());
  CHECK(yn == ya);
  // Gradients still land in the moved-to grad buffer.
  n.zero_grad();
  Mat<float> dy = Mat<float>::Ones(2, 4), dx;
  n.backward(x, yn, dy, &dx, cb, Context::eval());
  float gsum = 0;
  for (std::size_t i = 0; i < n.params().buffer_size(); ++i) gsum += std::abs(n.params().grads()[i]);
  CHECK(gsum > 0);
}

// ---------------------------------------------------------------- Layer concept

namespace concept_checks {
struct Good {
  using Scalar = float;
  struct Config {};
  struct Cache {};
  explicit Good(const Config&) {}
  Index in_features() const { return 1; }
  Index out_features() const { return 1; }
  template <class V>
  void visit_params(V&&) {}
  void init(Rng&) {}
  void forward(const Mat<float>&, Mat<float>&, Cache&, const Context&) const {}
  void backward(const Mat<float>&, const Mat<float>&, const Mat<float>&, Mat<float>*, Cache&, const Context&) {}
};
struct NoCache {
  using Scalar = float;
  struct Config {};
  explicit NoCache(const Config&) {}
  Index in_features() const { return 1; }
  Index out_features() const { return 1; }
  template <class V>
  void visit_params(V&&) {}
  void init(Rng&) {}
};
struct NoBackward : NoParameters {
  using Scalar = float;
  struct Config {};
  struct Cache {};
  explicit NoBackward(const Config&) {}
  Index in_features() const { return 1; }
  Index out_features() const { return 1; }
  void forward(const Mat<float>&, Mat<float>&, Cache&, const Context&) const {}
};
struct NonConstForward : NoParameters {  // forward must be const: threads share a layer
  using Scalar = float;
  struct Config {};
  struct Cache {};
  explicit NonConstForward(const Config&) {}
  Index in_features() const { return 1; }
  Index out_features() const { return 1; }
  void forward(const Mat<float>&, Mat<float>&, Cache&, const Context&) {}
  void backward(const Mat<float>&, const Mat<float>&, const Mat<float>&, Mat<float>*, Cache&, const Context&) {}
};
struct NoFeatures : NoParameters {
  using Scalar = float;
  struct Config {};
  struct Cache {};
  explicit NoFeatures(const Config&) {}
  void forward(const Mat<float>&, Mat<float>&, Cache&, const Context&) const {}
  void backward(const Mat<float>&, const Mat<float>&, const Mat<float>&, Mat<float>*, Cache&, const Context&) {}
};
struct NoInit {
  using Scalar = float;
  struct Config {};
  struct Cache {};
  explicit NoInit(const Config&) {}
  Index in_features() const { return 1; }
  Index out_features() const { return 1; }
  template <class V>
  void visit_params(V&&) {}
  void forward(const Mat<float>&, Mat<float>&, Cache&, const Context&) const {}
  void backward(const Mat<float>&, const Mat<float>&, const Mat<float>&, Mat<float>*, Cache&, const Context&) {}
};
struct NotFromConfig : NoParameters {
  using Scalar = float;
  struct Config {};
  struct Cache {};
  NotFromConfig() = default;
  Index in_features() const { return 1; }
  Index out_features() const { return 1; }
  void forward(const Mat<float>&, Mat<float>&, Cache&, const Context&) const {}
  void backward(const Mat<float>&, const Mat<float>&, const Mat<float>&, Mat<float>*, Cache&, const Context&) {}
};

static_assert(Layer<Good>);
static_assert(!Layer<NoCache> && !HasLayerTypes<NoCache>);
static_assert(!Layer<NoBackward> && !HasForwardBackward<NoBackward>);
static_assert(!Layer<NonConstForward> && !HasForwardBackward<NonConstForward>);
static_assert(!Layer<NoFeatures> && !HasFeatureCounts<NoFeatures>);
static_assert(!Layer<NoInit> && !HasParameters<NoInit>);
static_assert(!Layer<NotFromConfig> && HasLayerTypes<NotFromConfig> && HasForwardBackward<NotFromConfig>);
static_assert(!Layer<int> && !Layer<Mat<float>>);

// The library's own layers satisfy it; two-input / index-input modules do not (by design).
static_assert(Layer<Linear<float>> && Layer<Linear<double>>);
static_assert(Layer<Relu<float>> && Layer<LeakyRelu<float>> && Layer<Gelu<double>> && Layer<Identity<float>>);
static_assert(Layer<LayerNorm<float>> && Layer<Dropout<float>> && Layer<PositionalEmbedding<float>>);
static_assert(Layer<PatchEmbedding<float>> && Layer<MultiHeadAttention<float>> && Layer<FeedForward<float>>);
static_assert(Layer<TransformerEncoderLayer<float>> && Layer<Mlp<float>> && Layer<Seq>);
static_assert(Layer<Residual<Sequential<Linear<float>, Gelu<float>, Linear<float>>>>);
static_assert(Layer<Repeat<2, TransformerEncoderLayer<float>>> && Layer<Stack<LayerNorm<float>>>);
static_assert(!Layer<TransformerDecoderLayer<float>> && HasParameters<TransformerDecoderLayer<float>>);
static_assert(!Layer<Embedding<float>> && HasParameters<Embedding<float>>);
}  // namespace concept_checks

TEST_CASE("Layer concept: a conforming user type composes with Sequential and Network") {
  using S = Sequential<Linear<float>, concept_checks::Good>;
  static_assert(Layer<S>);
  Network<S> net(S::Config({.in = 2, .out = 1}, {}), 1);
  CHECK(net.params().entries().size() == 2);
  CHECK(net.out_features() == 1);
}

// ---------------------------------------------------------------- Embedding, concat / split

TEST_CASE("Embedding: forward picks columns, backward accumulates (finite differences)") {
  Network<Embedding<double>> net(Embedding<double>::Config{.num = 6, .dim = 4}, 3);
  auto& emb = net.net();
  CHECK(net.params().entries().size() == 1);
  CHECK(net.params().entries()[0].name == "weight");
  CHECK(net.params().entries()[0].rows == 4);  // (dim, num): PyTorch's (num, dim) row-major bytes
  CHECK(net.params().entries()[0].cols == 6);
  const std::vector<Index> idx{2, 5, 2, 0, 3};  // 2 repeats: its gradient must sum both columns
  Mat<double> y;
  emb.forward(idx, y);
  REQUIRE(y.rows() == 4);
  REQUIRE(y.cols() == 5);
  for (std::size_t j = 0; j < idx.size(); ++j) CHECK(y.col(static_cast<Index>(j)) == emb.weight().value().col(idx[j]));

  Rng r(8);
  Mat<double> gy(4, 5);
  fill_uniform(gy, r, -1, 1);
  auto loss = [&]() {
    emb.forward(idx, y);
    return (y.array() * gy.array()).sum();
  };
  net.zero_grad();
  emb.backward(idx, gy);
  const std::vector<double> g(net.params().grads(), net.params().grads() + net.params().buffer_size());
  std::string worst;
  const auto& e = net.params().entries()[0];
  const double err =
      check_probes({{"weight", net.params().values() + e.offset, g.data() + e.offset, e.size()}}, loss, 1e-6, 1000, &worst);
  INFO(worst);
  CHECK(err < 1e-8);
  // Unused rows get no gradient; the repeated index gets both columns.
  CHECK(emb.weight().grad().col(1).isZero());
  CHECK(emb.weight().grad().col(2).isApprox(gy.col(0) + gy.col(2)));
  // Accumulation: a second backward doubles the gradient.
  emb.backward(idx, gy);
  CHECK(emb.weight().grad().col(5).isApprox(2 * gy.col(1)));

  const std::vector<Index> bad{1, 6};
  CHECK_THROWS_AS(emb.forward(bad, y), ShapeError);
  const std::vector<Index> neg{-1};
  CHECK_THROWS_AS(emb.forward(neg, y), ShapeError);
}

TEST_CASE("concat_features / split_features round trip") {
  Rng r(4);
  Mat<float> a(2, 3), b(4, 3), c(1, 3), out;
  fill_uniform(a, r, -1, 1);
  fill_uniform(b, r, -1, 1);
  fill_uniform(c, r, -1, 1);
  concat_features<float>({&a, &b, &c}, out);
  REQUIRE(out.rows() == 7);
  REQUIRE(out.cols() == 3);
  CHECK(out.topRows(2) == a);
  CHECK(out.middleRows(2, 4) == b);
  CHECK(out.bottomRows(1) == c);
  Mat<float> a2, b2, c2;
  split_features<float>(out, {{&a2, 2}, {&b2, 4}, {&c2, 1}});
  CHECK(a2 == a);
  CHECK(b2 == b);
  CHECK(c2 == c);
  Mat<float> only_c;
  split_features<float>(out, {{nullptr, 2}, {nullptr, 4}, {&only_c, 1}});
  CHECK(only_c == c);

  Mat<float> wrong(2, 4);
  CHECK_THROWS_AS(concat_features<float>({&a, &wrong}, out), ShapeError);
  CHECK_THROWS_AS(split_features<float>(out, {{&a2, 2}, {&b2, 4}}), ShapeError);
}

TEST_CASE("Network: copy assignment between different shapes takes the source's layout") {
  using M = Mlp<float>;
  Network<M> small(M::Config{.in = 4, .hidden = {8}, .out = 2}, 1), big(M::Config{.in = 4, .hidden = {16, 16}, .out = 2}, 2);
  big = small;  // the layers (and their parameter views) shrink; the buffer is rebuilt
  REQUIRE(big.params().buffer_size() == small.params().buffer_size());
  CHECK(big.net().depth() == 2);
  CHECK(std::memcmp(big.params().values(), small.params().values(), small.params().buffer_size() * sizeof(float)) == 0);
  CHECK(big.net().linear(0).weight().value().data() == big.params().values() + big.params().find("0.weight")->offset);
  Mat<float> x = Mat<float>::Constant(4, 3, 0.5f), ys, yb;
  M::Cache cs, cb;
  small.forward(x, ys, cs, Context::eval());
  big.forward(x, yb, cb, Context::eval());
  CHECK(ys == yb);
  Network<M> grow(M::Config{.in = 4, .hidden = {2}, .out = 2}, 3);
  grow = big;
  CHECK(grow.params().buffer_size() == big.params().buffer_size());
  grow.forward(x, yb, cb, Context::eval());
  CHECK(ys == yb);
}
