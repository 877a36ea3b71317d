// Finite-difference gradient checks (central differences, double) for every layer and loss:
// input and parameter gradients, and that backward accumulates into parameter gradients.
#include "support/gradcheck.hpp"

#include <clam/clam.hpp>
#include <clam/nn/gradient_check.hpp>
#include <doctest/doctest.h>

#include <cstdio>

using namespace clam;
using gradcheck::check;
using gradcheck::random_input;
using gradcheck::report;
using M = Mat<double>;

TEST_CASE("gradients: Linear") {
  check<Linear<double>>("Linear", {.in = 5, .out = 4}, random_input(5, 3, 1));
  check<Linear<double>>("Linear (no bias)", {.in = 5, .out = 4, .bias = false}, random_input(5, 3, 2));
}

TEST_CASE("gradients: Linear's backward of apply() on a view (a strided token map, a block of a gradient)") {
  // The form the Transformer heads use: x and dx are Eigen expressions, not matrices; it must
  // give what the Layer backward gives on copies of them.
  Network<Linear<double>> a({.in = 3, .out = 2}, 5), b({.in = 3, .out = 2}, 5);
  const M h = random_input(3, 12, 3);  // 4 tokens of 3 samples; read token 2 of each
  const Eigen::Map<const M, 0, Eigen::OuterStride<>> tok(h.data() + 2 * 3, 3, 3, Eigen::OuterStride<>(4 * 3));
  const M x = tok, dy = random_input(2, 3, 4);
  M y, dx_layer, dh = M::Zero(3, 12);
  typename Linear<double>::Cache c;
  a.zero_grad();
  b.zero_grad();
  a.forward(x, y, c, Context::eval());
  a.backward(x, y, dy, &dx_layer, c, Context::eval());
  b.net().backward(tok, dy, Eigen::Map<M, 0, Eigen::OuterStride<>>(dh.data() + 2 * 3, 3, 3, Eigen::OuterStride<>(4 * 3)));
  CHECK(std::equal(a.params().grads(), a.params().grads() + a.params().buffer_size(), b.params().grads()));
  for (Index s = 0; s < 3; ++s) CHECK(dh.col(4 * s + 2) == dx_layer.col(s));
  CHECK(dh.col(0).isZero());
}

TEST_CASE("gradients: activations") {
  const M x = random_input(6, 4, 3, -3, 3);
  check<Relu<double>>("ReLU", {.features = 6}, x);
  check<LeakyRelu<double>>("LeakyReLU(0.2)", {.features = 6, .negative_slope = 0.2}, x);
  check<Tanh<double>>("Tanh", {.features = 6}, x);
  check<Sigmoid<double>>("Sigmoid", {.features = 6}, x);
  check<Silu<double>>("SiLU", {.features = 6}, x);
  check<Gelu<double>>("GELU (erf)", {.features = 6, .approximate = GeluApproximation::none}, x);
  check<Gelu<double>>("GELU (tanh)", {.features = 6, .approximate = GeluApproximation::tanh}, x);
  check<Identity<double>>("Identity", {.features = 6}, x);
}

TEST_CASE("gradients: LayerNorm, Dropout, PositionalEmbedding, PatchEmbedding") {
  {
    Network<LayerNorm<double>> net({.features = 7}, 1);
    Rng r(5);
    fill_uniform(net.params().value_vector(), r, 0.5, 1.5);  // non-trivial gamma / beta
    report("LayerNorm", check_layer(net, random_input(7, 5, 4)));
  }
  check<LayerNorm<double>>("LayerNorm (no affine)", {.features = 7, .eps = 1e-5, .affine = false}, random_input(7, 5, 4));
  GradCheckOptions train;
  train.training = true;
  check<Dropout<double>>("Dropout(0.3, train)", {.p = 0.3, .features = 6}, random_input(6, 5, 6), train);
  check<Dropout<double>>("Dropout(0.3, eval)", {.p = 0.3, .features = 6}, random_input(6, 5, 6));
  GradCheckOptions seq;
  seq.seq_len = 4;
  check<PositionalEmbedding<double>>("PositionalEmbedding", {.features = 5, .max_len = 6}, random_input(5, 8, 7), seq);
  check<PatchEmbedding<double>>("PatchEmbedding 8x8x3 / 4", {.height = 8, .width = 8, .channels = 3, .patch = 4, .dim = 6},
                                random_input(8 * 8 * 3, 2, 8));
}

TEST_CASE("gradients: Mlp, Sequential, Residual, Repeat, Stack") {
  check<Mlp<double>>("Mlp [8,8] LeakyReLU", {.in = 5, .hidden = {8, 8}, .out = 3, .activation = {.negative_slope = 0.2}},
                     random_input(5, 4, 9));
  check<Mlp<double, Gelu>>("Mlp [6] GELU + tanh out", {.in = 5, .hidden = {6}, .out = 3, .output = OutputActivation::tanh},
                           random_input(5, 4, 10));
  using Seq = Sequential<Linear<double>, Tanh<double>, Dropout<double>, Linear<double>>;
  GradCheckOptions train;
  train.training = true;
  check<Seq>("Sequential(Linear,Tanh,Dropout,Linear)", Seq::Config({.in = 4, .out = 6}, {}, {.p = 0.25}, {.in = 6, .out = 2}),
             random_input(4, 5, 11), train);
  using Block = Sequential<Linear<double>, Gelu<double>, Linear<double>>;
  const Block::Config block({.in = 5, .out = 7}, {}, {.in = 7, .out = 5});
  check<Residual<Block>>("Residual(Linear,GELU,Linear)", block, random_input(5, 3, 12));
  check<Repeat<3, Residual<Block>>>("Repeat<3, Residual>", {.block = block}, random_input(5, 3, 13));
  check<Stack<LayerNorm<double>>>("Stack<LayerNorm> x2", {.count = 2, .block = {.features = 5}}, random_input(5, 3, 14));
}

TEST_CASE("gradients: MultiHeadAttention (self, causal, padding, dropout)") {
  GradCheckOptions seq;
  seq.seq_len = 5;
  check<MultiHeadAttention<double>>("MHA self", {.dim = 8, .heads = 2}, random_input(8, 15, 20), seq);
  check<MultiHeadAttention<double>>("MHA causal", {.dim = 8, .heads = 2, .causal = true}, random_input(8, 15, 21), seq);
  PaddingMask pad = PaddingMask::Zero(5, 3);
  pad(4, 0) = pad(3, 0) = pad(4, 1) = 1;
  seq.key_padding = &pad;
  check<MultiHeadAttention<double>>("MHA key padding", {.dim = 8, .heads = 2}, random_input(8, 15, 22), seq);
  GradCheckOptions drop;
  drop.seq_len = 5;
  drop.training = true;
  check<MultiHeadAttention<double>>("MHA attention dropout", {.dim = 8, .heads = 2, .dropout = 0.2}, random_input(8, 15, 23), drop);
}

TEST_CASE("gradients: FeedForward and Transformer encoder layers") {
  GradCheckOptions seq;
  seq.seq_len = 4;
  check<FeedForward<double>>("FeedForward ReLU", {.dim = 6, .hidden = 10, .activation = FfnActivation::relu}, random_input(6, 8, 30));
  check<FeedForward<double>>("FeedForward GELU", {.dim = 6, .hidden = 10, .activation = FfnActivation::gelu}, random_input(6, 8, 30));
  using E = TransformerEncoderLayer<double>;
  const E::Config post{.dim = 8, .heads = 2, .ff_dim = 12, .dropout = 0.0, .activation = FfnActivation::gelu};
  check<E>("EncoderLayer post-norm", post, random_input(8, 8, 31), seq);
  check<E>("EncoderLayer pre-norm", {.dim = 8, .heads = 2, .ff_dim = 12, .dropout = 0.0, .activation = FfnActivation::relu, .norm_first = true},
           random_input(8, 8, 32), seq);
  GradCheckOptions train = seq;
  train.training = true;
  E::Config dropout = post;
  dropout.dropout = 0.1;
  check<E>("EncoderLayer post-norm, dropout", dropout, random_input(8, 8, 33), train);
  E::Config causal = post;
  causal.causal = true;
  check<E>("EncoderLayer causal", causal, random_input(8, 8, 34), seq);
}

TEST_CASE("gradients: cross-attention, Transformer decoder layers, MemoryStack") {
  {
    Network<MultiHeadAttention<double>> net({.dim = 8, .heads = 2}, 3);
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
  using D = TransformerDecoderLayer<double>;
  for (bool pre : {false, true}) {
    Network<D> net(D::Config{.dim = 8, .heads = 2, .ff_dim = 12, .dropout = 0.0, .activation = FfnActivation::gelu, .norm_first = pre,
                             .causal = true},
                   4);
    M x = random_input(8, 12, 42), mem = random_input(8, 18, 43);
    Context ctx = Context::eval(4);
    ctx.memory_seq_len = 6;
    typename D::Cache c;
    auto r = check_two_inputs(
        net.params(), x, mem, [&](M& y) { net.net().forward(x, mem, y, c, ctx); },
        [&](M& y, M& gy, M& dx, M& dmem) { net.net().backward(x, mem, y, gy, &dx, &dmem, c, ctx); });
    report(pre ? "DecoderLayer pre-norm" : "DecoderLayer post-norm", r);
  }
  for (Index count : {1, 3}) {
    using S = MemoryStack<D>;
    Network<S> net({.count = count, .block = {.dim = 8, .heads = 2, .ff_dim = 12, .dropout = 0.0, .activation = FfnActivation::gelu}}, 5);
    gradcheck::perturb_norms(net);
    M x = random_input(8, 12, 44), mem = random_input(8, 18, 45);
    Context ctx = Context::eval(4);
    ctx.memory_seq_len = 6;
    typename S::Cache c;
    auto backward = [&](M& y, M& gy, M& dx, M& dmem) {
      dmem = M::Zero(mem.rows(), mem.cols());
      net.net().backward(x, mem, y, gy, &dx, &dmem, c, ctx);
    };
    auto r = check_two_inputs(net.params(), x, mem, [&](M& y) { net.net().forward(x, mem, y, c, ctx); }, backward);
    // The memory gradient is ADDED into too: a second backward into the same matrix doubles it.
    M y, gy = random_input(8, 12, 46), dx, dm1, dm2;
    net.net().forward(x, mem, y, c, ctx);
    backward(y, gy, dx, dm1);
    net.net().backward(x, mem, y, gy, &dx, &dm1, c, ctx);
    backward(y, gy, dx, dm2);
    r.accumulate_error = std::max(r.accumulate_error, (dm1 - 2 * dm2).cwiseAbs().maxCoeff() / std::max(1.0, dm2.cwiseAbs().maxCoeff()));
    report("MemoryStack<DecoderLayer> x" + std::to_string(count), r);
    CHECK(net.params().find(std::to_string(count - 1) + ".multihead_attn.in_proj_weight") != nullptr);  // names "0.", "1.", ...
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
    std::printf("gradcheck %-44s input %.2e\n", name, e);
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
