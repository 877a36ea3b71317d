// Outputs and gradients of the image and space-time layers against PyTorch (fixtures from
// tests/fixtures/gen_image_fixtures.py in tests/fixtures/torch_images/): Conv2d (stride 2 with
// padding; even kernel without bias), MaxPool2d, a small IMPALA encoder, PatchUnembedding, the
// space-time encoder block (post-norm; pre-norm with a causal temporal mask), the space-time
// decoder block (causal, cross-attention to two memory tokens per sample), the ACT policy head, and
// the composed run-time image policy (RuntimePolicy<ImageActPolicy, MlpNet>::act on uint8 frames, in
// float, within 1e-4 of PyTorch's float64).
// The layers in double, tolerance 1e-10 relative to the tensor's largest magnitude.
//
// Layouts: images are saved NHWC (B, H, W, C), tokens (B, T, S, D), which are our (H*W*C, B) and
// (D, B*T*S) matrices byte for byte; conv weights are PyTorch's (Cout, Cin, k, k) and are
// reordered into Conv2d's (Cout, k*k*Cin) (tests/support/torch_fixtures.hpp).
#include "support/torch_fixtures.hpp"

#include <clam/control/runtime_policy.hpp>
#include <clam/models/act_policy.hpp>
#include <clam/models/mlp_variant.hpp>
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

namespace {
// A double network's values into a float network of the same configuration, by name.
template <class From, class To>
void copy_cast(const ParameterSet<From>& src, ParameterSet<To>& dst) {
  REQUIRE(src.entries().size() == dst.entries().size());
  for (const auto& e : src.entries()) {
    const auto* d = dst.find(e.name);
    REQUIRE(d);
    REQUIRE(d->size() == e.size());
    for (Index i = 0; i < e.size(); ++i) dst.values()[d->offset + static_cast<std::size_t>(i)] = To(src.values()[e.offset + static_cast<std::size_t>(i)]);
  }
}
}  // namespace

// The run-time image policy of a latent method as a controller calls it, in float: uint8 frame ->
// u / 255 -> per-channel normalisation -> IMPALA tokens -> ACT head (a chunk of 3 latents) -> MLP
// decoder -> de-normalised action, against the same composition in PyTorch (float64).
TEST_CASE("PyTorch reference: the composed image policy a = decoder(ACT policy(uint8 frame)), float act()") {
  const std::string c = "image_policy";
  constexpr FrameShape frame{8, 8, 3};
  constexpr Index k = 3, latent = 4, act = 2;
  ActPolicySizes s;
  s.chunk = k;
  s.dim = 8;
  s.heads = 2;
  s.ff_dim = 16;
  s.layers = 1;
  s.dropout = 0.0;
  s.causal = true;
  s.encoder_channels = {4, 4};
  s.encoder_blocks = 1;
  s.token_dim = 0;
  using Pol = ImageActPolicy<float>;
  using Dec = MlpNet<float>;
  Network<ImageActPolicy<double>> pol_d(image_act_policy_config<double>(frame, s, latent, k), 0);
  Network<MlpNet<double>> dec_d(mlp_config<double>(latent, {6, 6}, act, 0.2), 0);
  g_fx.load_state("image_policy_net", pol_d.params(), {});
  g_fx.load_state("image_policy_decoder", dec_d.params(), {});
  Network<Pol> pol(image_act_policy_config<float>(frame, s, latent, k), 0);
  Network<Dec> dec(mlp_config<float>(latent, {6, 6}, act, 0.2), 0);
  copy_cast(pol_d.params(), pol.params());
  copy_cast(dec_d.params(), dec.params());
  auto vec = [&](const char* name, Index n) { return Vec<float>(g_fx.load_cols(c, name, n).col(0).cast<float>()); };
  const Normalizer<float> on(vec("obs_mean", 3), vec("obs_std", 3)), an(vec("act_mean", act), vec("act_std", act));
  using RP = RuntimePolicy<Pol, Dec>;
  const RP::Spec spec{.obs_dim = frame.size(), .act_dim = act, .latent_dim = latent, .chunk = k, .frame = frame};
  RP first(spec, on, an, Network<Pol>(pol), Network<Dec>(dec));
  RP open(spec, on, an, std::move(pol), std::move(dec));
  open.set_chunk_execution(ChunkExecution::open_loop);
  const M frames = g_fx.load_flat(c, "frames", frame.size()), want = g_fx.load_flat(c, "actions", act);  // want: column b*k + step
  REQUIRE(frames.cols() == 3);
  REQUIRE(want.cols() == 3 * k);
  double worst = 0;
  std::vector<std::uint8_t> bytes(static_cast<std::size_t>(frame.size()));
  std::vector<float> a(static_cast<std::size_t>(act));
  for (Index b = 0; b < frames.cols(); ++b) {
    for (Index i = 0; i < frame.size(); ++i) bytes[static_cast<std::size_t>(i)] = static_cast<std::uint8_t>(frames(i, b));
    first.act(bytes, a);  // re-plans every call: the chunk's first step
    for (Index j = 0; j < act; ++j) worst = std::max(worst, std::abs(double(a[static_cast<std::size_t>(j)]) - want(j, b * k)));
    open.reset();
    for (Index step = 0; step < k; ++step) {  // one plan, its k steps in order
      open.act(bytes, a);
      for (Index j = 0; j < act; ++j) worst = std::max(worst, std::abs(double(a[static_cast<std::size_t>(j)]) - want(j, b * k + step)));
    }
  }
  std::printf("torch composed image policy (float act() vs float64 PyTorch): max abs diff %.2e over %lld actions\n", worst,
              (long long)want.size());
  CHECK(worst < 1e-4);
}

TEST_CASE("worst difference against PyTorch (image layers)") {
  std::printf("torch image reference: worst relative error %.2e, max abs diff %.2e (tolerance %.0e)\n", g_fx.worst_rel(), g_fx.worst_abs(),
              kTol);
  CHECK(g_fx.worst_rel() < kTol);
}
