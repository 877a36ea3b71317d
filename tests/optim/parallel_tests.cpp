// The OpenMP paths of the training sweeps (core/parallel.hpp): built twice, as test_parallel
// (no OpenMP: the serial paths) and, where the compiler has OpenMP, test_parallel_omp. Element-wise
// sweeps (AdamW, clipping's scaling, zero_grad) must give bitwise the serial result at every thread
// count; the gradient norm's threaded sum must not depend on the thread count; a whole training
// run must be bitwise reproducible at a fixed thread count.
#include <clam/clam.hpp>
#include <clam/data/linear_system.hpp>
#include <clam/models/mlp_variant.hpp>
#include <clam/train/stage1_trainer.hpp>
#include <doctest/doctest.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <vector>

#ifdef _OPENMP
#include <omp.h>
#endif

using namespace clam;

namespace {
// Sets the OpenMP thread count for the scope (no-op without OpenMP).
struct Threads {
  explicit Threads(int n) {
#ifdef _OPENMP
    old = omp_get_max_threads();
    omp_set_num_threads(n);
#else
    (void)n;
#endif
  }
  ~Threads() {
#ifdef _OPENMP
    omp_set_num_threads(old);
#endif
  }
  int old = 1;
};
constexpr int kThreadCounts[] = {1, 2, 3, 4};

// Large enough to be split (parallel::kMinParallelElements), with three parameter groups.
Network<Mlp<float>> big_net(std::uint64_t seed) {
  Network<Mlp<float>> n(Mlp<float>::Config{300, {700}, 301, {0, 0.2}}, seed);
  Rng r(seed + 1);
  auto g = n.params().grad_vector();
  fill_normal(g, r, 0.0, 1.0);
  return n;
}
bool same(const float* a, const float* b, std::size_t n) { return std::memcmp(a, b, n * sizeof(float)) == 0; }
}  // namespace

TEST_CASE("threaded AdamW, gradient scaling and zero_grad are bitwise the serial sweeps") {
  REQUIRE(big_net(1).params().buffer_size() >= parallel::kMinParallelElements);
  std::vector<float> ref_values, ref_grads;
  for (int t : kThreadCounts) {
    Threads th(t);
    auto n = big_net(1);
    AdamW<float> opt({1e-3, 0.9, 0.999, 1e-8, 0.01});
    opt.add_group({"2.", 3e-4, 0.0});
    for (int s = 0; s < 3; ++s) {
      clip_grad_norm(0.5f, n.params());
      opt.step(n.params(), 0.9);
      step_scaled(opt, n.params(), 1.0, 0.75f);
    }
    const auto& p = n.params();
    if (ref_values.empty()) {
      ref_values.assign(p.values(), p.values() + p.buffer_size());
      ref_grads.assign(p.grads(), p.grads() + p.buffer_size());
    } else {
      INFO("threads " << t);
      CHECK(same(ref_values.data(), p.values(), p.buffer_size()));
      CHECK(same(ref_grads.data(), p.grads(), p.buffer_size()));
    }
    n.zero_grad();
    CHECK(std::all_of(p.grads(), p.grads() + p.buffer_size(), [](float g) { return g == 0.0f; }));
  }
}

TEST_CASE("the gradient norm is the same at every thread count above one, and close to the serial sum") {
  auto n = big_net(2);
  double serial = 0;
  detail::add_sum_squares(n.params().grads(), n.params().buffer_size(), serial);
  float threaded = -1;
  for (int t : kThreadCounts) {
    Threads th(t);
    const float norm = grad_norm(n.params());
    CHECK(std::abs(double(norm) - std::sqrt(serial)) <= 1e-6 * std::sqrt(serial));
    if (parallel::threads_for(n.params().buffer_size()) == 1) {
      CHECK(norm == float(std::sqrt(serial)));  // one thread: exactly the serial order
    } else if (threaded < 0) {
      threaded = norm;
    } else {
      CHECK(norm == threaded);
    }
  }
}

TEST_CASE("a stage-1 run is bitwise reproducible at a fixed thread count") {
  LinearSystem sys;
  const auto unl = sys.episodes(8, 30, 5, false);
  const auto lab = sys.episodes(4, 30, 6, true);
  using Lam = MlpLatentActionModel<float>;
  MlpSizes s;
  s.obs_dim = sys.obs_dim;
  s.act_dim = sys.act_dim;
  s.latent_dim = 8;
  s.idm_hidden = s.fdm_hidden = {512};  // IDM + FDM above the parallel threshold
  s.decoder_embedding = 64;
  s.decoder_hidden = {64};
  Stage1Trainer<Lam>::Config tc;
  tc.steps = 4;
  tc.batch_size = tc.decoder_batch_size = 32;
  tc.clip = 0.1;
  tc.log.quiet = true;
  for (int t : {1, 2}) {
    Threads th(t);
    Lam a(mlp_clam_config<float>(s), 1), b(mlp_clam_config<float>(s), 1);
    Stage1Trainer<Lam> ta(a, unl, lab, tc), tb(b, unl, lab, tc);
    ta.run();
    tb.run();
    INFO("threads " << t);
    CHECK(same(a.idm().params().values(), b.idm().params().values(), a.idm().params().buffer_size()));
    CHECK(same(a.decoder().params().values(), b.decoder().params().values(), a.decoder().params().buffer_size()));
  }
}
