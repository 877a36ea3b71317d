// Transformer IDM / FDM inference allocates nothing after warm-up (and the LAM's encode /
// predict_next / decode on top of them): operator new, malloc and Eigen's own allocation guard
// are counted (tests/support/noalloc.hpp). Its own executable, because it replaces operator new.
#include "support/noalloc.hpp"  // first: it sets up Eigen's allocation guard

#include <clam/models/transformer_variant.hpp>
#include <doctest/doctest.h>

#include <string>

using namespace clam;

namespace {
using noalloc::guarded;
void report(const char* what, const noalloc::Counts& c) {
  std::printf("noalloc %-56s new %ld  malloc %ld  eigen %ld\n", what, c.news, c.mallocs, c.eigen);
  INFO(what);
  CHECK(c.news == 0);
  CHECK(c.mallocs == 0);
  CHECK(c.eigen == 0);
}
}  // namespace

TEST_CASE("Transformer IDM, FDM and LAM inference allocate nothing after warm-up") {
  for (Index batch : {1, 32}) {
    TransformerSizes s = TransformerSizes::small(8, 3);
    s.dropout = 0.1;  // eval: the identity, and still no allocation
    TransformerLatentActionModel<float> lam(transformer_clam_config<float>(s), 1);
    Mat<float> w(lam.window_rows(), batch), a;
    Rng r(2);
    fill_uniform(w, r, -1, 1);
    typename TransformerLatentActionModel<float>::Cache c;
    const Context ctx = Context::eval();
    lam.encode(w, c, ctx);  // warm-up
    lam.predict_next(w, c, ctx);
    lam.decode(c.z, a, c, ctx);
    const Mat<float> z0 = c.z, o0 = c.o_hat;
    const std::string what = "TransformerLatentActionModel encode + predict_next, batch " + std::to_string(batch);
    report(what.c_str(), guarded([&] {
             for (int i = 0; i < 10; ++i) {
               lam.encode(w, c, ctx);
               lam.predict_next(w, c, ctx);
               lam.decode(c.z, a, c, ctx);
             }
           }));
    CHECK(c.z == z0);
    CHECK(c.o_hat == o0);
  }
}
