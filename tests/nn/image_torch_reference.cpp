// Outputs and gradients of the image and space-time layers against PyTorch (fixtures from
// tests/fixtures/gen_image_fixtures.py in tests/fixtures/torch_images/): Conv2d (stride 2 with
// padding; even kernel without bias), MaxPool2d, a small IMPALA encoder, PatchUnembedding, the
// space-time encoder block (post-norm; pre-norm with a causal temporal mask), the space-time
// decoder block (causal, cross-attention to two memory tokens per sample) and the ACT policy head.
// Everything in double; tolerance 1e-10 relative to the tensor's largest magnitude.
//
// Layouts: images are saved NHWC (B, H, W, C), tokens (B, T, S, D), which are our (H*W*C, B) and
// (D, B*T*S) matrices byte for byte; conv weights are PyTorch's (Cout, Cin, k, k) and are
// reordered into Conv2d's (Cout, k*k*Cin) (tests/support/torch_fixtures.hpp).
#include "support/torch_fixtures.hpp"

#include <clam/nn/act_policy_head.hpp>
#include <clam/nn/conv2d.hpp>
#include <clam/nn/impala_encoder.hpp>
#include <clam/nn/max_pool2d.hpp>
#include <clam/nn/patch_unembedding.hpp>
#include <clam/nn/space_time_block.hpp>
#include <clam/nn/space_time_decoder_block.hpp>

#include <cstdio>
#include <set>
#include <string>

using namespace clam;
using M = Mat<double>;

namespace {
constexpr double kTol = 1e-10;
torchfx::Fixtures g_fx("torch_images");
const std::set<std::string> kNotParams{"x", "memory", "y", "gy"};

// A one-input layer: load the parameters, forward, compare y; backward with the fixture's gy,
// compare dL/dx and every parameter gradient. `in` / `out` are the rows of x and y.
template <class L>
void layer_case(const std::string& c, const typename L::Config& cfg, Index in, Index out, const Context& ctx) {
  Network<L> net(cfg, 0);
  g_fx.load_state(c, net.params(), kNotParams);
  const M x = g_fx.load_flat(c, "x", in);
  M y, dx;
  typename L::Cache cache;
  net.forward(x, y, cache, ctx);
  g_fx.expect_close(c + " y", y, g_fx.load_flat(c, "y", out), kTol);
  net.zero_grad();
  net.backward(x, y, g_fx.load_flat(c, "gy", out), &dx, cache, ctx);
  g_fx.expect_close(c + " dx", dx, g_fx.load_flat(c, "grad_x", in), kTol);
  g_fx.expect_param_grads(c, net.params(), kTol);
}
}  // namespace

TEST_CASE("PyTorch reference: Conv2d and MaxPool2d (NHWC)") {
  // 7x6x3 -> 4 channels, k3 s2 p1: 4x3 output
  layer_case<Conv2d<double>>("conv_k3s2p1", {7, 6, 3, 4, 3, 2, 1}, 7 * 6 * 3, 4 * 3 * 4, Context::eval());
  // 6x5x2 -> 3 channels, k4 s1 p0, no bias: 3x2 output
  layer_case<Conv2d<double>>("conv_k4_nobias", {6, 5, 2, 3, 4, 1, 0, false}, 6 * 5 * 2, 3 * 2 * 3, Context::eval());
  layer_case<MaxPool2d<double>>("maxpool_k3s2p1", {7, 7, 3, 3, 2, 1}, 7 * 7 * 3, 4 * 4 * 3, Context::eval());
}

TEST_CASE("PyTorch reference: IMPALA encoder (two stages, one residual block each, flat head)") {
  ImpalaEncoder<double>::Config cfg;
  cfg.height = cfg.width = 8;
  cfg.channels = 3;
  cfg.stage_channels = {4, 4};
  cfg.blocks = 1;
  cfg.out = 5;
  layer_case<ImpalaEncoder<double>>("impala_flat", cfg, 8 * 8 * 3, 5, Context::eval());
}

TEST_CASE("PyTorch reference: PatchUnembedding (8x12x2 image, patch 4)") {
  layer_case<PatchUnembedding<double>>("patch_unembed", {8, 12, 2, 4, 5}, 5, 8 * 12 * 2, Context::eval());
}

TEST_CASE("PyTorch reference: SpaceTimeBlock post-norm, and pre-norm with a causal temporal mask") {
  using S = SpaceTimeBlock<double>;
  const Context ctx = Context::eval(3 * 3);  // T 3 frames x S 3 tokens
  layer_case<S>("st_enc_post", {8, 2, 16, 3, 0.0, FfnActivation::gelu, false, false}, 8, 8, ctx);
  layer_case<S>("st_enc_pre_causal", {8, 2, 16, 3, 0.0, FfnActivation::relu, true, true}, 8, 8, ctx);
  // Training mode with dropout 0 is the same computation.
  Rng rng(1);
  layer_case<S>("st_enc_post", {8, 2, 16, 3, 0.0, FfnActivation::gelu, false, false}, 8, 8, Context::train(rng, 9));
}

TEST_CASE("PyTorch reference: SpaceTimeDecoderBlock (causal, two memory tokens per sample)") {
  using D = SpaceTimeDecoderBlock<double>;
  const std::string c = "st_dec_causal";
  Network<D> net(D::Config{8, 2, 16, 3, 0.0, FfnActivation::gelu, false, true}, 0);
  g_fx.load_state(c, net.params(), kNotParams);
  const M x = g_fx.load_flat(c, "x", 8), mem = g_fx.load_flat(c, "memory", 8);
  REQUIRE(mem.cols() == 4);
  Context ctx = Context::eval(9);
  ctx.memory_seq_len = 2;
  D::Cache cache;
  M y, dx, dmem;
  net.net().forward(x, mem, y, cache, ctx);
  g_fx.expect_close(c + " y", y, g_fx.load_flat(c, "y", 8), kTol);
  net.zero_grad();
  net.net().backward(x, mem, y, g_fx.load_flat(c, "gy", 8), &dx, &dmem, cache, ctx);
  g_fx.expect_close(c + " dx", dx, g_fx.load_flat(c, "grad_x", 8), kTol);
  g_fx.expect_close(c + " dmemory", dmem, g_fx.load_flat(c, "grad_memory", 8), kTol);
  g_fx.expect_param_grads(c, net.params(), kTol);
}

TEST_CASE("PyTorch reference: ActPolicyHead (2x3 grid memory, chunk 4, causal)") {
  ActPolicyHead<double>::Config cfg;
  cfg.in_dim = 5;
  cfg.memory_tokens = 6;
  cfg.grid_width = 3;
  cfg.chunk = 4;
  cfg.out = 3;
  cfg.dim = 8;
  cfg.heads = 2;
  cfg.ff_dim = 16;
  cfg.layers = 1;
  cfg.dropout = 0.0;
  layer_case<ActPolicyHead<double>>("act_head", cfg, 5, 4 * 3, Context::eval());
}

TEST_CASE("worst difference against PyTorch (image layers)") {
  std::printf("torch image reference: worst relative error %.2e, max abs diff %.2e (tolerance %.0e)\n", g_fx.worst_rel(), g_fx.worst_abs(),
              kTol);
  CHECK(g_fx.worst_rel() < kTol);
}
