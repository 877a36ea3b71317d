// Quantizer inference allocates nothing after warm-up: operator new, malloc and Eigen's own
// allocation guard are all counted (tests/support/noalloc.hpp, self-tested in tests/core/noalloc.cpp).
#include "support/noalloc.hpp"  // first: it sets up Eigen's allocation guard

#include <clam/clam.hpp>
#include <clam/quant/fsq.hpp>
#include <clam/quant/vector_quantizer.hpp>
#include <doctest/doctest.h>

using namespace clam;

namespace {
template <class F>
void expect_no_allocation(const char* what, F&& f) {
  const noalloc::Counts c = noalloc::guarded(f);
  std::printf("noalloc %-50s new %ld  malloc %ld  eigen %ld\n", what, c.news, c.mallocs, c.eigen);
  INFO(what);
  CHECK(c.news == 0);
  CHECK(c.mallocs == 0);
  CHECK(c.eigen == 0);
}
}  // namespace

TEST_CASE("VectorQuantizer<float> and Fsq<float> inference allocate nothing after warm-up") {
  for (bool cosine : {false, true}) {
    VectorQuantizer<float>::Config cfg;
    cfg.latent_dim = 8;
    cfg.cosine = cosine;
    Network<VectorQuantizer<float>> net(cfg, 1);
    Mat<float> x(8, 32), z, dx;
    Rng r(2);
    fill_uniform(x, r, -1, 1);
    VectorQuantizer<float>::Cache c;
    net.forward(x, z, c, Context::eval());  // warm-up
    const Mat<float> z0 = z;
    expect_no_allocation(cosine ? "VectorQuantizer<float> cosine K128 d8 B32, 20 forwards"
                                : "VectorQuantizer<float> L2 K128 d8 B32, 20 forwards",
                         [&] {
                           for (int i = 0; i < 20; ++i) net.forward(x, z, c, Context::eval());
                         });
    CHECK(z == z0);
    net.backward(x, z, z, &dx, c, Context::eval());  // warm-up
    expect_no_allocation(cosine ? "VectorQuantizer<float> cosine backward, 5x" : "VectorQuantizer<float> L2 backward, 5x",
                         [&] {
                           for (int i = 0; i < 5; ++i) net.backward(x, z, z, &dx, c, Context::eval());
                         });
  }
  Fsq<float> f(Fsq<float>::Config{});
  Mat<float> x(4, 32), z;
  Rng r(3);
  fill_uniform(x, r, -2, 2);
  Fsq<float>::Cache c;
  f.forward(x, z, c, Context::eval());
  expect_no_allocation("Fsq<float> [8,5,5,5] B32, 20 forwards", [&] {
    for (int i = 0; i < 20; ++i) f.forward(x, z, c, Context::eval());
  });
}
