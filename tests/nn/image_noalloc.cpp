// Inference with the image and space-time layers allocates nothing after warm-up: operator new,
// malloc and Eigen's own allocation guard are all counted (tests/support/noalloc.hpp). Covers
// Conv2d (padded chunks for the direct kernels, and the 1x1 path), MaxPool2d, the IMPALA encoder
// (flat and tokens), the space-time encoder and decoder blocks (causal), PatchUnembedding and the
// ACT policy head on CNN tokens (the image policy's whole forward pass) and on state tokens.
#include "support/noalloc.hpp"  // first: it sets up Eigen's allocation guard

#include <clam/clam.hpp>
#include <clam/core/gemm.hpp>
#include <clam/nn/act_policy_head.hpp>
#include <clam/nn/cls_tokens.hpp>
#include <clam/nn/conv2d.hpp>
#include <clam/nn/impala_encoder.hpp>
#include <clam/nn/max_pool2d.hpp>
#include <clam/nn/patch_unembedding.hpp>
#include <clam/nn/space_time_block.hpp>
#include <clam/nn/space_time_decoder_block.hpp>
#include <clam/nn/state_tokens.hpp>
#include <doctest/doctest.h>

#include <string>

using namespace clam;
using F = float;

namespace {
void report(const char* what, const noalloc::Counts& c) {
  std::printf("noalloc %-56s new %ld  malloc %ld%s  eigen %ld\n", what, c.news, c.mallocs,
              CLAM_NOALLOC_MALLOC_HOOK ? "" : " (not hooked under sanitizers)", c.eigen);
  INFO(what << " " << (noalloc::last_eigen_failure ? noalloc::last_eigen_failure : ""));
  CHECK(c.news == 0);
  CHECK(c.mallocs == 0);
  CHECK(c.eigen == 0);
}
Mat<F> random_input(Index rows, Index cols, std::uint64_t seed) {
  Rng r(seed);
  Mat<F> x(rows, cols);
  fill_uniform(x, r, 0, 1);
  return x;
}
// Warm-up forward, then `calls` guarded eval forwards; the output must not change.
// inference: Context::inference() (fixed weights, what RuntimePolicy passes) instead of eval.
template <class L>
void check_layer(const char* what, const typename L::Config& cfg, const Mat<F>& x, Index seq_len = 1, int calls = 5, bool inference = false) {
  Network<L> net(cfg, 1);
  Mat<F> y;
  typename L::Cache cache;
  const Context ctx = inference ? Context::inference(seq_len) : Context::eval(seq_len);
  net.forward(x, y, cache, ctx);
  const Mat<F> y0 = y;
  report(what, noalloc::guarded([&] {
           for (int i = 0; i < calls; ++i) net.forward(x, y, cache, ctx);
         }));
  CHECK(y == y0);
}
}  // namespace

TEST_CASE("product_into / product_add: bitwise Eigen's product, and no allocation for large products after warm-up") {
  // Shapes around Eigen's thresholds (coefficient-based below 20, GEMV for one column) and large
  // ones whose packed blocks exceed the 128 KB stack limit; operands as matrices, maps and blocks.
  // (Products of 2-8 columns with a lhs of at least 64 x 64 take the few-columns kernel: next test.
  // Products with a small lhs whose rows are whole packets take the register-tiled kernels
  // (tests/nn/conv_kernels_tests.cpp): the rows here are not, or the columns too few.)
  const Index shapes[][3] = {{3, 4, 5}, {7, 1, 30}, {1, 9, 40}, {17, 17, 32}, {513, 205, 128}, {129, 205, 511}, {2048, 9, 512}, {33, 70, 300}, {40, 5, 512}};
  for (const auto& s : shapes) {
    const Index m = s[0], n = s[1], k = s[2];
    const Mat<F> A = random_input(m + 3, k, 20), Bm = random_input(k, n, 21);
    const auto a = A.middleRows(2, m);  // a block with outer stride m + 3
    Mat<F> ref(m, n), ours(m, n), acc = random_input(m, n, 22), acc_ref = acc;
    ref.noalias() = a * Bm;
    product_into(ours, a, Bm);
    acc_ref.noalias() += a * Bm;
    product_add(acc, a, Bm);
    INFO(m << "x" << n << "x" << k);
    REQUIRE(!detail::direct_lhs_sizes<F>(m, n, k));
    CHECK(ours == ref);  // bitwise: the same kernel and blocking
    CHECK(acc == acc_ref);
    MatMap<F> view(ours.data(), m, n);
    product_into(view, a, Bm);
    CHECK(ours == ref);
    // Transposed operands (the backward products: dW = g x^T, dx = W^T g) go through the same entry point.
    const Mat<F> At = random_input(k, m, 25), Bt = random_input(n, k, 26);
    ref.noalias() = At.transpose() * Bt.transpose();
    product_into(ours, At.transpose(), Bt.transpose());
    CHECK(ours == ref);
    acc_ref.noalias() += a * Bt.transpose();
    product_add(acc, a, Bt.transpose());
    CHECK(acc == acc_ref);
  }
  const Mat<F> W = random_input(513, 128, 23), X = random_input(128, 204, 24);
  Mat<F> Y(513, 204), Yref(513, 204);
  product_into(Y, W, X);  // warm-up: sizes this thread's workspace
  const noalloc::Counts eigen_own = noalloc::guarded([&] { Yref.noalias() = W * X; });
  CHECK(eigen_own.eigen > 0);  // the control: Eigen's own product allocates its packing blocks here
  report("product_into 513x128 * 128x204", noalloc::guarded([&] {
           for (int i = 0; i < 3; ++i) product_into(Y, W, X);
         }));
  CHECK(Y == Yref);
  const Mat<F> G = random_input(513, 204, 27);
  Mat<F> dW(513, 128), dX(128, 204);
  product_into(dW, G, X.transpose());
  product_into(dX, W.transpose(), G);
  report("product_into with transposed operands (dW, dx)", noalloc::guarded([&] {
           product_into(dW, G, X.transpose());
           product_into(dX, W.transpose(), G);
         }));
  // The register-tiled kernels: W x, W^T g (its W^T copy in the workspace) and g x^T.
  const Mat<F> Ws = random_input(64, 64, 28), Xs = random_input(64, 300, 29), Gs = random_input(64, 300, 30);
  Mat<F> Ys(64, 300), dWs(64, 64), dXs(64, 300);
  REQUIRE(detail::direct_lhs_sizes<F>(64, 300, 64));
  auto small = [&] {
    product_into(Ys, Ws, Xs);
    product_add(Ys, Ws, Xs);
    product_into(dXs, Ws.transpose(), Gs);
    product_add(dWs, Gs, Xs.transpose());
  };
  small();
  report("small-lhs products (W x, W^T g, g x^T)", noalloc::guarded(small));
}

TEST_CASE("products of 2-8 columns (the few-columns kernel): the double-precision product, row tails, blocks, no allocation") {
  // m covers full register blocks, single packets and scalar tails for every packet width.
  const Index ms[] = {64, 67, 130, 515, 2048}, ks[] = {64, 100, 512};
  for (Index m : ms)
    for (Index k : ks)
      for (Index n = 2; n <= 8; ++n) {
        const Mat<F> A = random_input(m + 5, k + 1, 30), Bfull = random_input(k + 2, n, 31);
        const auto a = A.block(3, 1, m, k);  // outer stride m + 5
        const auto b = Bfull.topRows(k);     // outer stride k + 2
        REQUIRE(detail::few_columns_sizes(m, n, k));
        const Eigen::MatrixXd ref = a.cast<double>() * b.cast<double>();
        const Eigen::MatrixXd bound = a.cast<double>().cwiseAbs() * b.cast<double>().cwiseAbs();
        Mat<F> ours(m, n), acc = random_input(m, n, 32);
        const Mat<F> acc0 = acc;
        product_into(ours, a, b);
        product_add(acc, a, b);
        INFO(m << "x" << n << "x" << k);
        // The worst-case float error of a k-term sum is k u sum |a||b| (u = 2^-24); one wrong term
        // costs about sum |a||b| / k, far above it.
        const double tol = static_cast<double>(k + 1) * 6e-8;
        CHECK(((ours.cast<double>() - ref).cwiseAbs().array() <= tol * bound.array()).all());
        CHECK(((acc.cast<double>() - acc0.cast<double>() - ref).cwiseAbs().array() <= tol * (bound.array() + acc0.cast<double>().cwiseAbs().array())).all());
        Mat<F> again(m, n);
        product_into(again, a, b);
        CHECK(again == ours);  // deterministic
      }
  const Mat<F> W = random_input(2048, 512, 33), X = random_input(512, 5, 34);
  Mat<F> Y(2048, 5);
  report("product_into 2048x512 * 512x5", noalloc::guarded([&] {
           for (int i = 0; i < 3; ++i) product_into(Y, W, X);
         }));
}

TEST_CASE("Conv2d and MaxPool2d eval forward allocate nothing after warm-up") {
  check_layer<Conv2d<F>>("Conv2d 64x64x3->16 k3 p1, B 4 (4 chunks)", {64, 64, 3, 16, 3, 1, 1}, random_input(64 * 64 * 3, 4, 1));
  check_layer<Conv2d<F>>("Conv2d 8x8x32->8 k1 (pointwise)", {8, 8, 32, 8, 1, 1, 0}, random_input(8 * 8 * 32, 3, 2));
  check_layer<MaxPool2d<F>>("MaxPool2d 32x32x16 k3 s2 p1", {32, 32, 16, 3, 2, 1}, random_input(32 * 32 * 16, 2, 3));
}

TEST_CASE("ImpalaEncoder eval forward allocates nothing after warm-up (flat and tokens), batch 1 and 8") {
  ImpalaEncoder<F>::Config cfg;  // 64x64x3, channels 16, 32, 32
  check_layer<ImpalaEncoder<F>>("ImpalaEncoder 64x64x3 flat 256, batch 1", cfg, random_input(64 * 64 * 3, 1, 4), 1, 2);
  cfg.output = ImpalaEncoder<F>::Output::tokens;
  cfg.out = 0;
  check_layer<ImpalaEncoder<F>>("ImpalaEncoder 64x64x3 tokens 8x8x32, batch 8", cfg, random_input(64 * 64 * 3, 8, 5), 1, 2);
}

TEST_CASE("space-time blocks and PatchUnembedding eval forward allocate nothing after warm-up") {
  // 16 patches + CLS per frame, 3 frames, dim 128, 4 heads (the small preset), batch 4.
  const Index S = 17, T = 3, B = 4, D = 128;
  using Enc = SpaceTimeBlock<F>;
  check_layer<Enc>("SpaceTimeBlock 17 x 3 tokens, dim 128, causal", Enc::Config{D, 4, 512, S, 0.1, FfnActivation::gelu, false, true},
                   random_input(D, B * T * S, 6), T * S);
  using Dec = SpaceTimeDecoderBlock<F>;
  Network<Dec> dec(Dec::Config{D, 4, 512, S, 0.1}, 2);
  const Mat<F> x = random_input(D, B * T * S, 7), mem = random_input(D, B * T, 8);
  Context ctx = Context::eval(T * S);
  ctx.memory_seq_len = 1;
  Mat<F> y;
  Dec::Cache c;
  dec.net().forward(x, mem, y, c, ctx);
  report("SpaceTimeDecoderBlock, one latent per frame", noalloc::guarded([&] {
           for (int i = 0; i < 5; ++i) dec.net().forward(x, mem, y, c, ctx);
         }));
  check_layer<PatchUnembedding<F>>("PatchUnembedding 64x64x3 / 16, dim 128", {64, 64, 3, 16, D}, random_input(D, B * 16, 9));
  check_layer<ClsTokens<F>>("ClsTokens 16 patches + CLS per frame", {D, 16, 1}, random_input(D, B * T * 16, 12));
}

TEST_CASE("ACT policy head eval forward allocates nothing: on CNN tokens (image policy) and on state tokens") {
  using Enc = ImpalaEncoder<F>;
  using Head = ActPolicyHead<F>;
  Enc::Config e;
  e.output = Enc::Output::tokens;
  e.out = 0;
  Head::Config h;  // the head's defaults: dim 512, 8 heads, ff 2048, 3 layers, chunk 5
  h.in_dim = 32;
  h.memory_tokens = 64;
  h.grid_width = 8;
  h.out = 16;
  using ImagePolicy = Sequential<Enc, Head>;
  check_layer<ImagePolicy>("ImpalaEncoder tokens -> ActPolicyHead (dim 512), batch 1", ImagePolicy::Config(e, h),
                           random_input(64 * 64 * 3, 1, 10), 1, 3);
  check_layer<ImagePolicy>("the same, fixed weights (folded memory)", ImagePolicy::Config(e, h), random_input(64 * 64 * 3, 1, 10), 1, 3,
                           true);
  h.dim = 128;
  h.heads = 4;
  h.ff_dim = 512;
  h.layers = 2;
  h.in_dim = 64;
  h.memory_tokens = 4;
  h.grid_width = 0;
  h.memory_positions = false;
  using StatePolicy = Sequential<StateTokens<F>, Head>;
  check_layer<StatePolicy>("StateTokens(17 -> 4 x 64) -> ActPolicyHead, batch 1", StatePolicy::Config({17, 4, 64}, h), random_input(17, 1, 11),
                           1, 20);
  check_layer<StatePolicy>("the same, fixed weights (folded memory)", StatePolicy::Config({17, 4, 64}, h), random_input(17, 1, 11), 1, 20,
                           true);
}
