// ST-ViViT-CLAM inference allocates nothing after warm-up: the IDM's eval forward (and a whole
// encode: IDM + quantizer, and the FDM's prediction) at the paper's sizes and the small preset,
// counting operator new, malloc and Eigen's own allocation guard (tests/support/noalloc.hpp).
#include "support/noalloc.hpp"  // first: it sets up Eigen's allocation guard

#include <clam/models/st_vivit_variant.hpp>
#include <doctest/doctest.h>

using namespace clam;
using F = float;

namespace {
void report(const char* what, const noalloc::Counts& c) {
  std::printf("noalloc %-58s new %ld  malloc %ld%s  eigen %ld\n", what, c.news, c.mallocs,
              CLAM_NOALLOC_MALLOC_HOOK ? "" : " (not hooked under sanitizers)", c.eigen);
  INFO(what << " " << (noalloc::last_eigen_failure ? noalloc::last_eigen_failure : ""));
  CHECK(c.news == 0);
  CHECK(c.mallocs == 0);
  CHECK(c.eigen == 0);
}
void check_sizes(const char* name, const StVivitSizes& s, Index batch) {
  using Lam = StVivitLatentActionModel<F>;
  Lam lam(st_vivit_clam_config<F>(s), 1);
  Mat<F> w(lam.window_rows(), batch), z;
  Rng r(2);
  fill_uniform(w, r, 0, 1);
  Lam::Cache c;
  StVivitIdm<F>::Cache ic;
  const Context ev = Context::eval();
  lam.idm().forward(w, z, ic, ev);  // warm-up
  lam.encode(w, c, ev);
  lam.predict_next(w, c, ev);
  const Mat<F> z0 = z, o0 = c.o_hat;
  report((std::string(name) + ": IDM forward").c_str(), noalloc::guarded([&] {
           for (int i = 0; i < 3; ++i) lam.idm().forward(w, z, ic, ev);
         }));
  report((std::string(name) + ": encode + FDM prediction").c_str(), noalloc::guarded([&] {
           for (int i = 0; i < 2; ++i) {
             lam.encode(w, c, ev);
             lam.predict_next(w, c, ev);
           }
         }));
  CHECK(z == z0);
  CHECK(c.o_hat == o0);
}
}  // namespace

TEST_CASE("ST-ViViT IDM and FDM eval forwards allocate nothing after warm-up") {
  check_sizes("small preset 64x64x3, batch 4", StVivitSizes::small({64, 64, 3}, 4), 4);
  check_sizes("paper sizes 64x64x3, batch 1", StVivitSizes::paper({64, 64, 3}, 4), 1);
}
