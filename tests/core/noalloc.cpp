// Inference allocates nothing after warm-up: operator new, malloc and Eigen's own allocation
// guard are all counted (tests/support/noalloc.hpp).
#include "support/noalloc.hpp"  // first: it sets up Eigen's allocation guard

#include <clam/clam.hpp>
#include <doctest/doctest.h>

#include <string>
#include <vector>

using namespace clam;

namespace {
using noalloc::Counts;
using noalloc::guarded;
void report(const char* what, const Counts& c) {
  std::printf("noalloc %-52s new %ld  malloc %ld%s  eigen %ld\n", what, c.news, c.mallocs,
              CLAM_NOALLOC_MALLOC_HOOK ? "" : " (not hooked under sanitizers)", c.eigen);
  const std::string msg = std::string(what) + " " + (noalloc::last_eigen_failure ? noalloc::last_eigen_failure : "");
  INFO(msg);
  CHECK(c.news == 0);
  CHECK(c.mallocs == 0);
  CHECK(c.eigen == 0);
}
}  // namespace

TEST_CASE("the counters see allocations (self-test)") {
  const Counts c = guarded([] {
    auto* v = new std::vector<int>(100);
    delete v;
    Mat<float> m(50, 50);  // Eigen heap allocation: counted by the Eigen guard (and by malloc)
    m.setZero();
  });
  CHECK(c.news >= 2);
  CHECK(c.eigen >= 1);
  if (CLAM_NOALLOC_MALLOC_HOOK) CHECK(c.mallocs >= 3);
}

TEST_CASE("Mlp<float> inference at batch 1 allocates nothing after warm-up") {
  using Net = Mlp<float>;
  Network<Net> net(Net::Config{.in = 12, .hidden = {64, 64}, .out = 4, .activation = {.negative_slope = 0.2}, .output = OutputActivation::tanh}, 1);
  Mat<float> x(12, 1), y;
  Rng r(2);
  fill_uniform(x, r, -1, 1);
  Net::Cache cache;
  const Context ctx = Context::eval();
  net.forward(x, y, cache, ctx);  // warm-up: sizes the cache and the output
  const Mat<float> y0 = y;
  float acc = 0;
  report("Mlp<float> 12->[64,64]->4, batch 1, 100 forwards", guarded([&] {
           for (int i = 0; i < 100; ++i) {
             x(0, 0) = static_cast<float>(i) * 1e-3f;
             net.forward(x, y, cache, ctx);
             acc += y(0, 0);
           }
         }));
  CHECK(std::isfinite(acc));
  x(0, 0) = 99 * 1e-3f;
  Mat<float> y1;
  net.forward(x, y1, cache, ctx);
  CHECK(y1 == y);
  (void)y0;
}

TEST_CASE("Mlp<float> inference at batch 32 allocates nothing after warm-up") {
  using Net = Mlp<float>;
  Network<Net> net(Net::Config{.in = 12, .hidden = {64, 64}, .out = 4}, 1);
  Mat<float> x(12, 32), y;
  Rng r(3);
  fill_uniform(x, r, -1, 1);
  Net::Cache cache;
  net.forward(x, y, cache, Context::eval());
  report("Mlp<float> 12->[64,64]->4, batch 32, 20 forwards", guarded([&] {
           for (int i = 0; i < 20; ++i) net.forward(x, y, cache, Context::eval());
         }));
}

TEST_CASE("TransformerEncoderLayer<float> inference allocates nothing after warm-up") {
  for (bool norm_first : {false, true}) {
    using E = TransformerEncoderLayer<float>;
    E::Config cfg{32, 4, 64, 0.1, FfnActivation::gelu, norm_first};
    Network<E> net(cfg, 5);
    const Index L = 8, B = 2;
    Mat<float> x(32, B * L), y;
    Rng r(4);
    fill_uniform(x, r, -1, 1);
    E::Cache cache;
    Context ctx = Context::eval(L);
    PaddingMask pad = PaddingMask::Zero(L, B);
    pad(L - 1, 1) = 1;
    ctx.key_padding = &pad;
    net.forward(x, y, cache, ctx);  // warm-up
    const Mat<float> y0 = y;
    report(norm_first ? "TransformerEncoderLayer<float> pre-norm d32 h4 L8 B2, 20x"
                      : "TransformerEncoderLayer<float> post-norm d32 h4 L8 B2, 20x",
           guarded([&] {
             for (int i = 0; i < 20; ++i) net.forward(x, y, cache, ctx);
           }));
    CHECK(y == y0);
  }
}

TEST_CASE("Transformer encoder stack and single-token decoding allocate nothing after warm-up") {
  using S = Stack<TransformerEncoderLayer<float>>;
  S::Config cfg{.count = 2, .block = {.dim = 16, .heads = 2, .ff_dim = 32, .dropout = 0.0, .activation = FfnActivation::relu, .norm_first = true, .causal = true}};
  Network<S> net(cfg, 6);
  Mat<float> x(16, 6), y;
  Rng r(5);
  fill_uniform(x, r, -1, 1);
  S::Cache cache;
  net.forward(x, y, cache, Context::eval(6));
  report("Stack<2 x causal pre-norm encoder> d16 L6 B1, 20x", guarded([&] {
           for (int i = 0; i < 20; ++i) net.forward(x, y, cache, Context::eval(6));
         }));
}

TEST_CASE("TransformerDecoderLayer<float> inference (cross-attention) allocates nothing after warm-up") {
  using D = TransformerDecoderLayer<float>;
  Network<D> net(D::Config{.dim = 32, .heads = 4, .ff_dim = 64, .dropout = 0.1, .activation = FfnActivation::gelu}, 7);
  const Index L = 4, S = 6, B = 2;
  Mat<float> x(32, B * L), mem(32, B * S), y;
  Rng r(6);
  fill_uniform(x, r, -1, 1);
  fill_uniform(mem, r, -1, 1);
  D::Cache cache;
  Context ctx = Context::eval(L);
  ctx.memory_seq_len = S;
  net.forward(x, mem, y, cache, ctx);
  report("TransformerDecoderLayer<float> d32 h4 L4 S6 B2, 20x", guarded([&] {
           for (int i = 0; i < 20; ++i) net.forward(x, mem, y, cache, ctx);
         }));
}

TEST_CASE("a training step (forward + backward, dropout) allocates nothing after warm-up") {
  using E = TransformerEncoderLayer<float>;
  Network<E> net(E::Config{.dim = 32, .heads = 4, .ff_dim = 64, .dropout = 0.1, .activation = FfnActivation::gelu, .norm_first = false}, 8);
  const Index L = 8, B = 2;
  Mat<float> x(32, B * L), y, dy, dx;
  Rng r(7), drop(8);
  fill_uniform(x, r, -1, 1);
  dy = Mat<float>::Ones(32, B * L);
  E::Cache cache;
  const Context ctx = Context::train(drop, L);
  for (int i = 0; i < 2; ++i) {
    net.forward(x, y, cache, ctx);
    net.backward(x, y, dy, &dx, cache, ctx);
  }
  report("TransformerEncoderLayer<float> train step d32 h4 L8 B2, 10x", guarded([&] {
           for (int i = 0; i < 10; ++i) {
             net.zero_grad();
             net.forward(x, y, cache, ctx);
             net.backward(x, y, dy, &dx, cache, ctx);
           }
         }));
  using M = Mlp<float>;
  Network<M> mlp(M::Config{.in = 12, .hidden = {64, 64}, .out = 4}, 1);
  Mat<float> mx(12, 16), my, mdy = Mat<float>::Ones(4, 16), mdx;
  fill_uniform(mx, r, -1, 1);
  M::Cache mc;
  mlp.forward(mx, my, mc, Context::eval());
  mlp.backward(mx, my, mdy, &mdx, mc, Context::eval());
  report("Mlp<float> train step 12->[64,64]->4 batch 16, 10x", guarded([&] {
           for (int i = 0; i < 10; ++i) {
             mlp.zero_grad();
             mlp.forward(mx, my, mc, Context::eval());
             mlp.backward(mx, my, mdy, &mdx, mc, Context::eval());
           }
         }));
}
