// Finite-difference gradient checks (central differences, double) for every layer and loss:
// input and parameter gradients, and that backward accumulates into parameter gradients.
#include <clam/clam.hpp>
#include <clam/nn/gradient_check.hpp>
#include <doctest/doctest.h>

#include <cstdio>

using namespace clam;
using M = Mat<double>;

namespace {
M random_input(Index rows, Index cols, std::uint64_t seed, double lo = -1, double hi = 1) {
  Rng r(seed);
  M x(rows, cols);
  fill_uniform(x, r, lo, hi);
  return x;
}
// Every check prints its error so the test log is the table the issue asks for.
void report(const char* name, const GradCheckResult& r) {
  std::printf("gradcheck %-34s input %.2e  params %.2e  accumulate %.2e\n", name, r.input_error, r.param_error, r.accumulate_error);
  INFO(name << ": " << r.worst);
  CHECK(r.input_error < 1e-6);
  CHECK(r.param_error < 1e-6);
  CHECK(r.accumulate_error < 1e-12);
}
template <class L>
void check(const char* name, const typename L::Config& cfg, const M& x, GradCheckOptions opt = {}) {
  Network<L> net(cfg, 7);
  report(name, check_layer(net, x, opt));
}
}  // namespace

TEST_CASE("gradients: Linear") {
  check<Linear<double>>("Linear", {5, 4}, random_input(5, 3, 1));
  check<Linear<double>>("Linear (no bias)", {5, 4, false}, random_input(5, 3, 2));
}

TEST_CASE("gradients: activations") {
  const M x = random_input(6, 4, 3, -3, 3);
  check<Relu<double>>("ReLU", {6}, x);
  check<LeakyRelu<double>>("LeakyReLU(0.2)", {6, 0.2}, x);
  check<Tanh<double>>("Tanh", {6}, x);
  check<Sigmoid<double>>("Sigmoid", {6}, x);
  check<Silu<double>>("SiLU", {6}, x);
  check<Gelu<double>>("GELU (erf)", {6, GeluApproximation::none}, x);
  check<Gelu<double>>("GELU (tanh)", {6, GeluApproximation::tanh}, x);
  check<Identity<double>>("Identity", {6}, x);
}

TEST_CASE("gradients: LayerNorm, Dropout, PositionalEmbedding, PatchEmbedding") {
  {
    Network<LayerNorm<double>> net({7}, 1);
    Rng r(5);
    fill_uniform(net.params().value_vector(), r, 0.5, 1.5);  // non-trivial gamma / beta
    report("LayerNorm", check_layer(net, random_input(7, 5, 4)));
  }
  check<LayerNorm<double>>("LayerNorm (no affine)", {7, 1e-5, false}, random_input(7, 5, 4));
  GradCheckOptions train;
  train.training = true;
  check<Dropout<double>>("Dropout(0.3, train)", {0.3, 6}, random_input(6, 5, 6), train);
  check<Dropout<double>>("Dropout(0.3, eval)", {0.3, 6}, random_input(6, 5, 6));
  GradCheckOptions seq;
  seq.seq_len = 4;
  check<PositionalEmbedding<double>>("PositionalEmbedding", {5, 6}, random_input(5, 8, 7), seq);
  check<PatchEmbedding<double>>("PatchEmbedding 8x8x3 / 4", {8, 8, 3, 4, 6}, random_input(8 * 8 * 3, 2, 8));
}

TEST_CASE("gradients: Mlp, Sequential, Residual, Repeat, Stack") {
  check<Mlp<double>>("Mlp [8,8] LeakyReLU", {5, {8, 8}, 3, {0, 0.2}}, random_input(5, 4, 9));
  check<Mlp<double, Gelu>>("Mlp [6] GELU + tanh out", {5, {6}, 3, {}, OutputActivation::tanh}, random_input(5, 4, 10));
  using Seq = Sequential<Linear<double>, Tanh<double>, Dropout<double>, Linear<double>>;
  GradCheckOptions train;
  train.training = true;
  check<Seq>("Sequential(Linear,Tanh,Dropout,Linear)", Seq::Config({4, 6}, {}, {0.25}, {6, 2}), random_input(4, 5, 11), train);
  using Block = Sequential<Linear<double>, Gelu<double>, Linear<double>>;
  check<Residual<Block>>("Residual(Linear,GELU,Linear)", Block::Config({5, 7}, {}, {7, 5}), random_input(5, 3, 12));
  check<Repeat<3, Residual<Block>>>("Repeat<3, Residual>", {Block::Config({5, 7}, {}, {7, 5})}, random_input(5, 3, 13));
  check<Stack<LayerNorm<double>>>("Stack<LayerNorm> x2", {2, {5}}, random_input(5, 3, 14));
}

TEST_CASE("gradients: MultiHeadAttention (self, causal, padding, dropout)") {
  GradCheckOptions seq;
  seq.seq_len = 5;
  check<MultiHeadAttention<double>>("MHA self", {8, 2}, random_input(8, 15, 20), seq);
  check<MultiHeadAttention<double>>("MHA causal", {8, 2, true}, random_input(8, 15, 21), seq);
  PaddingMask pad = PaddingMask::Zero(5, 3);
  pad(4, 0) = pad(3, 0) = pad(4, 1) = 1;
  seq.key_padding = &pad;
  check<MultiHeadAttention<double>>("MHA key padding", {8, 2}, random_input(8, 15, 22), seq);
  GradCheckOptions drop;
  drop.seq_len = 5;
  drop.training = true;
  check<MultiHeadAttention<double>>("MHA attention dropout", {8, 2, false, 0.2}, random_input(8, 15, 23), drop);
}

TEST_CASE("gradients: FeedForward and Transformer encoder layers") {
  GradCheckOptions seq;
  seq.seq_len = 4;
  check<FeedForward<double>>("FeedForward ReLU", {6, 10, FfnActivation::relu}, random_input(6, 8, 30));
  check<FeedForward<double>>("FeedForward GELU", {6, 10, FfnActivation::gelu}, random_input(6, 8, 30));
  using E = TransformerEncoderLayer<double>;
  check<E>("EncoderLayer post-norm", {8, 2, 12, 0.0, FfnActivation::gelu, false}, random_input(8, 8, 31), seq);
  check<E>("EncoderLayer pre-norm", {8, 2, 12, 0.0, FfnActivation::relu, true}, random_input(8, 8, 32), seq);
  GradCheckOptions train = seq;
  train.training = true;
  check<E>("EncoderLayer post-norm, dropout", {8, 2, 12, 0.1, FfnActivation::gelu, false}, random_input(8, 8, 33), train);
  check<E>("EncoderLayer causal", {8, 2, 12, 0.0, FfnActivation::gelu, false, true}, random_input(8, 8, 34), seq);
}


TEST_CASE("gradients: cross-attention and Transformer decoder layers") {
  {
    Network<MultiHeadAttention<double>> net({8, 2}, 3);
    M x = random_input(8, 12, 40), mem = random_input(8, 18, 41);
    Context ctx = Context::eval(4);
    ctx.memory_seq_len = 6;
    PaddingMask pad = PaddingMask::Zero(6, 3);
    pad(5, 1) = 1;
    ctx.memory_padding = &pad;
    typename MultiHeadAttention<double>::Cache c;
    auto r = check_two_inputs(
        net.params(), x, mem, [&](M& y) { net.net().forward_cross(x, mem, y, c, ctx); },
        [&](M&, M& gy, M& dx, M& dmem) { net.net().backward_cross(x, mem, gy, &dx, &dmem, c, ctx); });
    report("MHA cross (memory padding)", r);
  }
  for (bool pre : {false, true}) {
    using D = TransformerDecoderLayer<double>;
    Network<D> net(D::Config{8, 2, 12, 0.0, FfnActivation::gelu, pre, true}, 4);
    M x = random_input(8, 12, 42), mem = random_input(8, 18, 43);
    Context ctx = Context::eval(4);
    ctx.memory_seq_len = 6;
    typename D::Cache c;
    auto r = check_two_inputs(
        net.params(), x, mem, [&](M& y) { net.net().forward(x, mem, y, c, ctx); },
        [&](M& y, M& gy, M& dx, M& dmem) { net.net().backward(x, mem, y, gy, &dx, &dmem, c, ctx); });
    report(pre ? "DecoderLayer pre-norm" : "DecoderLayer post-norm", r);
  }
}

TEST_CASE("gradients: losses") {
  M p = random_input(4, 5, 50), t = random_input(4, 5, 51);
  auto check_loss = [&](const char* name, auto&& value_and_grad) {
    M g;
    value_and_grad(&g);
    const M g0 = g;
    std::string worst;
    const double e = check_probes({{name, p.data(), g0.data(), p.size()}}, [&]() { return value_and_grad(nullptr); }, 1e-6, 100, &worst);
    std::printf("gradcheck %-34s input %.2e\n", name, e);
    INFO(worst);
    CHECK(e < 1e-7);
  };
  check_loss("MseLoss", [&](M* g) { return MseLoss::forward_backward<double>(p, t, g); });
  M mask = M::Zero(1, 5);
  mask(0, 1) = mask(0, 3) = 1;
  check_loss("MseLoss (column mask)", [&](M* g) { return MseLoss::forward_backward<double>(p, t, g, 1.0, &mask); });
  check_loss("CosineLoss", [&](M* g) { return CosineLoss::forward_backward<double>(p, t, g); });
  const std::vector<Index> targets{0, 3, 1, 2, 2};
  check_loss("CrossEntropyLoss", [&](M* g) { return CrossEntropyLoss::forward_backward<double>(p, targets, g); });
}
