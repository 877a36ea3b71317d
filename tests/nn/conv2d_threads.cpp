// Built with OpenMP (tests/nn/CMakeLists.txt): Conv2d spreads its chunks of images over the
// threads, and its outputs and gradients are bitwise those of one thread (per-chunk gradient
// partials summed in chunk order), including a batch whose last chunk is short.
#include <clam/core/rng.hpp>
#include <clam/core/network.hpp>
#include <clam/core/parallel.hpp>
#include <clam/nn/conv2d.hpp>
#include <doctest/doctest.h>
#include <omp.h>

using namespace clam;

namespace {
struct Result {
  Mat<float> y, dx, dw, db;
};
Result run(const Conv2d<float>::Config& cfg, Index B, int threads) {
  omp_set_num_threads(threads);
  REQUIRE(parallel::workers_for(4) == threads);  // the chunks really go to `threads` threads
  Network<Conv2d<float>> conv(cfg, 3);
  Rng r(4);
  Mat<float> x(conv.in_features(), B), dy(conv.out_features(), B);
  fill_uniform(x, r, -1.0, 1.0);
  fill_uniform(dy, r, -1.0, 1.0);
  Conv2d<float>::Cache c;
  Result out;
  conv.forward(x, out.y, c, Context::train(r));
  conv.zero_grad();
  conv.backward(x, out.y, dy, &out.dx, c, Context::train(r));
  out.dw = conv.net().weight().grad();
  out.db = conv.net().bias().grad();
  omp_set_num_threads(1);
  return out;
}
}  // namespace

TEST_CASE("Conv2d on two OpenMP threads: the one-thread outputs and gradients, bitwise") {
  // Chunks hold 4096 output pixels: 4 images of 32x32 (9 images: 3 chunks, the last short), 1 of
  // 64x64, 64 of 8x8 (130 images: 3 chunks).
  const struct {
    Conv2d<float>::Config cfg;
    Index batch;
  } cases[] = {{{32, 32, 16, 32, 3, 1, 1}, 9}, {{32, 32, 16, 32, 3, 1, 1}, 32}, {{64, 64, 3, 16, 3, 1, 1}, 5}, {{16, 16, 8, 8, 3, 2, 1}, 130}};
  for (const auto& [cfg, B] : cases) {
    INFO(cfg.height << "x" << cfg.width << "x" << cfg.in_channels << " -> " << cfg.out_channels << ", stride " << cfg.stride << ", B " << B);
    const Result one = run(cfg, B, 1), two = run(cfg, B, 2);
    CHECK(two.y == one.y);
    CHECK(two.dx == one.dx);
    CHECK(two.dw == one.dw);
    CHECK(two.db == one.db);
    CHECK(one.dw.norm() > 0);
  }
}
