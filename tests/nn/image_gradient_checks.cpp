// Finite-difference gradient checks (central differences, double) for the image and space-time
// layers: input and parameter gradients, and that backward accumulates into parameter gradients.
// Each check prints a "gradcheck" line, so the test log is the table of errors.
#include "support/gradcheck.hpp"

#include <clam/clam.hpp>
#include <clam/nn/act_policy_head.hpp>
#include <clam/nn/cls_tokens.hpp>
#include <clam/nn/conv2d.hpp>
#include <clam/nn/conv_residual_block.hpp>
#include <clam/nn/gradient_check.hpp>
#include <clam/nn/impala_encoder.hpp>
#include <clam/nn/max_pool2d.hpp>
#include <clam/nn/patch_unembedding.hpp>
#include <clam/nn/sinusoidal_embedding.hpp>
#include <clam/nn/space_time_attention.hpp>
#include <clam/nn/space_time_block.hpp>
#include <clam/nn/space_time_decoder_block.hpp>
#include <clam/nn/state_tokens.hpp>
#include <doctest/doctest.h>

#include <cstdio>

using namespace clam;
using M = Mat<double>;

using gradcheck::check;
using gradcheck::random_input;
using gradcheck::randomise;
using gradcheck::report;

TEST_CASE("gradients: Conv2d (padding, stride, even kernel, no bias, 1x1, several chunks)") {
  using C = Conv2d<double>;
  check<C>("Conv2d 5x6x2->3 k3 s1 p1", {5, 6, 2, 3, 3, 1, 1}, random_input(5 * 6 * 2, 3, 1));
  check<C>("Conv2d 7x7x3->4 k3 s2 p1", {7, 7, 3, 4, 3, 2, 1}, random_input(7 * 7 * 3, 2, 2));
  check<C>("Conv2d 8x6x2->3 k4 s2 p0, no bias", {8, 6, 2, 3, 4, 2, 0, false}, random_input(8 * 6 * 2, 2, 3));
  check<C>("Conv2d 6x5x3->2 k5 s1 p2", {6, 5, 3, 2, 5, 1, 2}, random_input(6 * 5 * 3, 2, 4));
  check<C>("Conv2d 4x4x5->3 k1 (pointwise)", {4, 4, 5, 3, 1, 1, 0}, random_input(4 * 4 * 5, 3, 5));
  check<C>("Conv2d 4x4x5->3 k1 s2 (strided 1x1)", {4, 4, 5, 3, 1, 2, 0}, random_input(4 * 4 * 5, 3, 6));
  // 32x32 outputs: 4 images per 4096-pixel chunk, so 5 images take two chunks.
  static_assert(Conv2d<double>::kChunkColumns == 4096);
  check<C>("Conv2d 32x32x1->2 k3 p1, B 5 (2 chunks)", {32, 32, 1, 2, 3, 1, 1}, random_input(32 * 32, 5, 7));
}

TEST_CASE("gradients: MaxPool2d, ConvResidualBlock, ImpalaEncoder") {
  check<MaxPool2d<double>>("MaxPool2d 7x7x2 k3 s2 p1", {7, 7, 2, 3, 2, 1}, random_input(7 * 7 * 2, 3, 10));
  check<MaxPool2d<double>>("MaxPool2d 6x4x3 k2 s2 p0", {6, 4, 3, 2, 2, 0}, random_input(6 * 4 * 3, 2, 11));
  check<ConvResidualBlock<double>>("ConvResidualBlock 5x5x3", {5, 5, 3}, random_input(5 * 5 * 3, 2, 12));
  using E = ImpalaEncoder<double>;
  E::Config flat;
  flat.height = flat.width = 12;
  flat.channels = 3;
  flat.stage_channels = {4, 5};
  flat.blocks = 1;
  flat.out = 6;
  check<E>("ImpalaEncoder 12x12x3 [4,5] flat 6", flat, random_input(12 * 12 * 3, 2, 13, 0, 1));
  E::Config tok = flat;
  tok.output = E::Output::tokens;
  tok.out = 0;
  check<E>("ImpalaEncoder 12x12x3 [4,5] tokens (3x3x5)", tok, random_input(12 * 12 * 3, 2, 14, 0, 1));
  tok.out = 6;
  tok.blocks = 2;
  check<E>("ImpalaEncoder tokens, proj 6, 2 blocks", tok, random_input(12 * 12 * 3, 2, 15, 0, 1));
}

TEST_CASE("gradients: PatchUnembedding, SinusoidalPositionalEmbedding, StateTokens, ClsTokens") {
  check<PatchUnembedding<double>>("PatchUnembedding 8x8x3 / 4, dim 6", {8, 8, 3, 4, 6}, random_input(6, 2 * 4, 20));
  GradCheckOptions seq;
  seq.seq_len = 6;
  check<SinusoidalPositionalEmbedding<double>>("SinusoidalPositionalEmbedding 1-D", {8, 10}, random_input(8, 12, 21), seq);
  check<SinusoidalPositionalEmbedding<double>>("SinusoidalPositionalEmbedding 2-D", {8, 6, 3}, random_input(8, 12, 22), seq);
  check<StateTokens<double>>("StateTokens 5 -> 3 x 4", {5, 3, 4}, random_input(5, 3, 23));
  check<ClsTokens<double>>("ClsTokens 4 per group + 2", {6, 4, 2}, random_input(6, 3 * 4, 24), {}, true);
}

TEST_CASE("gradients: space-time attention and blocks") {
  // B 2 samples x T 3 frames x S 3 tokens per frame.
  GradCheckOptions seq;
  seq.seq_len = 9;
  using A = SpaceTimeAttention<double>;
  check<A>("SpaceTimeAttention post-norm", {8, 2, 3, 0.0}, random_input(8, 18, 30), seq, true);
  check<A>("SpaceTimeAttention causal", {8, 2, 3, 0.0, false, true}, random_input(8, 18, 31), seq, true);
  using S = SpaceTimeBlock<double>;
  check<S>("SpaceTimeBlock post-norm GELU", {8, 2, 12, 3, 0.0, FfnActivation::gelu}, random_input(8, 18, 32), seq, true);
  check<S>("SpaceTimeBlock pre-norm ReLU", {8, 2, 12, 3, 0.0, FfnActivation::relu, true}, random_input(8, 18, 33), seq, true);
  check<S>("SpaceTimeBlock causal", {8, 2, 12, 3, 0.0, FfnActivation::gelu, false, true}, random_input(8, 18, 34), seq, true);
  GradCheckOptions train = seq;
  train.training = true;
  check<S>("SpaceTimeBlock dropout 0.2 (train)", {8, 2, 12, 3, 0.2, FfnActivation::gelu}, random_input(8, 18, 35), train, true);
}

TEST_CASE("gradients: SpaceTimeDecoderBlock (memory per sample, per frame; pre-norm; dropout)") {
  using D = SpaceTimeDecoderBlock<double>;
  struct Case {
    const char* name;
    D::Config cfg;
    Index memory_groups, memory_len;
    bool training;
  };
  const Case cases[] = {
      {"SpaceTimeDecoderBlock post-norm, memory per sample", {8, 2, 12, 3, 0.0}, 2, 2, false},
      {"SpaceTimeDecoderBlock post-norm, memory per frame", {8, 2, 12, 3, 0.0}, 6, 1, false},
      {"SpaceTimeDecoderBlock pre-norm, not causal", {8, 2, 12, 3, 0.0, FfnActivation::relu, true, false}, 2, 3, false},
      {"SpaceTimeDecoderBlock dropout 0.2 (train)", {8, 2, 12, 3, 0.2}, 6, 1, true},
  };
  for (const Case& k : cases) {
    Network<D> net(k.cfg, 4);
    randomise(net, 5);
    M x = random_input(8, 18, 40), mem = random_input(8, k.memory_groups * k.memory_len, 41);
    D::Cache c;
    Rng rng(6);
    auto ctx_for = [&] {
      rng = Rng(6);  // the same dropout masks at every evaluation
      Context ctx = k.training ? Context::train(rng, 9) : Context::eval(9);
      ctx.memory_seq_len = k.memory_len;
      return ctx;
    };
    auto r = check_two_inputs(
        net.params(), x, mem, [&](M& y) { net.net().forward(x, mem, y, c, ctx_for()); },
        [&](M& y, M& gy, M& dx, M& dmem) { net.net().backward(x, mem, y, gy, &dx, &dmem, c, ctx_for()); });
    report(k.name, r);
  }
}

TEST_CASE("gradients: ActPolicyHead (grid memory, 1-D memory, no memory positions)") {
  using H = ActPolicyHead<double>;
  H::Config cfg;
  cfg.in_dim = 5;
  cfg.memory_tokens = 4;
  cfg.grid_width = 2;
  cfg.chunk = 3;
  cfg.out = 2;
  cfg.dim = 8;
  cfg.heads = 2;
  cfg.ff_dim = 12;
  cfg.layers = 2;
  cfg.dropout = 0.0;
  check<H>("ActPolicyHead 2x2 grid memory, 2 layers", cfg, random_input(5, 3 * 4, 50), {}, true);
  cfg.grid_width = 0;
  cfg.causal = false;
  check<H>("ActPolicyHead 1-D memory, not causal", cfg, random_input(5, 3 * 4, 51), {}, true);
  cfg.memory_positions = false;
  cfg.layers = 1;
  cfg.dropout = 0.2;
  GradCheckOptions train;
  train.training = true;
  check<H>("ActPolicyHead no positions, dropout (train)", cfg, random_input(5, 3 * 4, 52), train, true);
}
