// The OpenMP paths of the training sweeps (core/parallel.hpp): built twice, as test_parallel
// (no OpenMP: the serial paths) and, where the compiler has OpenMP, test_parallel_omp. Element-wise
// sweeps (AdamW, clipping's scaling, zero_grad) must give bitwise the serial result at every thread
// count; the gradient norm's threaded sum must not depend on the thread count; a whole training
// run must be bitwise reproducible at a fixed thread count; a data-parallel stage-1 step
// (Stage1Trainer::Config::threads) must give the one-thread losses and gradients to float rounding.
#include <clam/clam.hpp>
#include <clam/data/linear_system.hpp>
#include <clam/models/mlp_variant.hpp>
#include <clam/quant/vector_quantizer.hpp>
#include <clam/train/stage1_trainer.hpp>
#include <clam/train/supervised.hpp>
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

namespace {
struct Stage1Setup {
  LinearSystem sys;
  TrajectoryDataset<float> unl = sys.episodes(8, 30, 5, false), lab = sys.episodes(4, 30, 6, true);
  MlpSizes sizes() const {
    MlpSizes s;
    s.obs_dim = sys.obs_dim;
    s.act_dim = sys.act_dim;
    s.latent_dim = 8;
    s.idm_hidden = s.fdm_hidden = {256};
    s.decoder_embedding = 64;
    s.decoder_hidden = {64};
    return s;
  }
  template <class Lam>
  typename Stage1Trainer<Lam>::Config config(int threads) const {
    typename Stage1Trainer<Lam>::Config tc;
    tc.batch_size = 40;  // not a multiple of the thread count: parts of 20 / 13-14 columns
    tc.decoder_batch_size = 27;
    tc.log.quiet = true;
    tc.threads = threads;
    return tc;
  }
};
std::vector<float> all_grads(MlpLatentActionModel<float>& m) {
  std::vector<float> g;
  for (auto* p : {&m.idm().params(), &m.fdm().params(), &m.decoder().params()}) g.insert(g.end(), p->grads(), p->grads() + p->buffer_size());
  return g;
}
double rel_diff(const std::vector<float>& a, const std::vector<float>& b) {
  double d = 0, n = 0;
  for (std::size_t i = 0; i < a.size(); ++i) {
    d += (double(a[i]) - b[i]) * (double(a[i]) - b[i]);
    n += double(b[i]) * b[i];
  }
  return std::sqrt(d / n);
}
}  // namespace

TEST_CASE("a data-parallel stage-1 step gives the one-thread losses and gradients to float rounding") {
  using Lam = MlpLatentActionModel<float>;
  const Stage1Setup st;
  // Steps 1, 3: reconstruction only; steps 2, 4 (K = 2): with the joint decoder pass. The gradient
  // buffers hold the unclipped gradients of the last step. From step 2 on the replicas start from
  // the gradients zeroed as they were summed (steps 3-4: after a decoder step too).
  for (int threads : {2, 3}) {
    Lam many(mlp_clam_config<float>(st.sizes()), 3);
    Stage1Trainer<Lam> tm(many, st.unl, st.lab, st.config<Lam>(threads));
    Lam ref(mlp_clam_config<float>(st.sizes()), 3);
    Stage1Trainer<Lam> tr(ref, st.unl, st.lab, st.config<Lam>(1));
    for (int step = 1; step <= 4; ++step) {
      INFO("threads " << threads << ", step " << step);
      tr.train_step();
      tm.train_step();
      CHECK(tr.last_step_threads() == 1);
#ifdef _OPENMP
      CHECK(tm.last_step_threads() == threads);
#else
      CHECK(tm.last_step_threads() == 1);  // without OpenMP every step runs on one thread
#endif
      CHECK(rel_diff(all_grads(many), all_grads(ref)) < 1e-5);
      CHECK(std::abs(tm.stats().recon - tr.stats().recon) <= 1e-5 * std::abs(tr.stats().recon));
      if (step % 2 == 0) CHECK(std::abs(tm.stats().action - tr.stats().action) <= 1e-5 * std::abs(tr.stats().action));
    }
    // The update made from those gradients: the same parameters to rounding.
    const auto& pm = many.idm().params();
    const auto& pr = ref.idm().params();
    double d = 0, n = 0;
    for (std::size_t i = 0; i < pm.buffer_size(); ++i) {
      d += std::pow(double(pm.values()[i]) - pr.values()[i], 2);
      n += std::pow(double(pr.values()[i]), 2);
    }
    CHECK(std::sqrt(d / n) < 1e-5);
  }
}

TEST_CASE("stage 1 with a VQ quantizer (a codebook updated from the whole batch) stays on one thread") {
  using Lam = MlpLatentActionModel<float, VectorQuantizer>;
  const Stage1Setup st;
  typename VectorQuantizer<float>::Config qc;
  qc.latent_dim = 8;
  qc.codebook_size = 16;
  Lam a(mlp_lam_config<float, VectorQuantizer>(st.sizes(), qc), 1), b(mlp_lam_config<float, VectorQuantizer>(st.sizes(), qc), 1);
  Stage1Trainer<Lam> ta(a, st.unl, st.lab, st.config<Lam>(1)), tb(b, st.unl, st.lab, st.config<Lam>(2));
  for (int i = 0; i < 3; ++i) {
    ta.train_step();
    tb.train_step();
  }
  CHECK(tb.last_step_threads() == 1);
  CHECK(same(a.idm().params().values(), b.idm().params().values(), a.idm().params().buffer_size()));
}

TEST_CASE("Stage1Trainer refuses a negative thread count by name") {
  using Lam = MlpLatentActionModel<float>;
  const Stage1Setup st;
  Lam m(mlp_clam_config<float>(st.sizes()), 1);
  CHECK_THROWS_WITH_AS(Stage1Trainer<Lam>(m, st.unl, st.lab, st.config<Lam>(-1)), doctest::Contains("threads must be >= 0"), ConfigError);
}

TEST_CASE("a data-parallel supervised update gives the one-thread loss and gradients to float rounding") {
  using Net = MlpNet<float>;
  const auto cfg = mlp_config<float>(20, {256, 256}, 7, 0.2);
  Rng r(9);
  Mat<float> x(20, 45), y(7, 45);  // 45 columns: parts of 22-23 / 15
  fill_normal(x, r, 0.0, 1.0);
  fill_normal(y, r, 0.0, 1.0);
  for (int threads : {2, 3}) {
    INFO("threads " << threads);
    Network<Net> a(cfg, 4), b(cfg, 4);
    SupervisedTrainer<Net>::Config tc;
    tc.clip = 0.5;
    tc.log.quiet = true;
    tc.threads = 1;
    SupervisedTrainer<Net> ta(a, tc);
    tc.threads = threads;
    SupervisedTrainer<Net> tb(b, tc);
    Rng ra(1), rb(1);
    const double la = ta.step(x, y, nullptr, 1.0, ra), lb = tb.step(x, y, nullptr, 1.0, rb);
    CHECK(ta.last_step_threads() == 1);
#ifdef _OPENMP
    CHECK(tb.last_step_threads() == threads);
#else
    CHECK(tb.last_step_threads() == 1);
#endif
    CHECK(std::abs(la - lb) <= 1e-6 * std::abs(la));
    const std::vector<float> ga(a.params().grads(), a.params().grads() + a.params().buffer_size()),
        gb(b.params().grads(), b.params().grads() + b.params().buffer_size());
    CHECK(rel_diff(gb, ga) < 1e-5);
    // A second update: the replicas start from the gradients zeroed as they were summed.
    const double la2 = ta.step(x, y, nullptr, 1.0, ra), lb2 = tb.step(x, y, nullptr, 1.0, rb);
    CHECK(std::abs(la2 - lb2) <= 1e-5 * std::abs(la2));
    const std::vector<float> ga2(a.params().grads(), a.params().grads() + a.params().buffer_size()),
        gb2(b.params().grads(), b.params().grads() + b.params().buffer_size());
    CHECK(rel_diff(gb2, ga2) < 1e-5);
    // A masked batch (the mask normalises over the whole batch) stays on one thread.
    const Mat<float> mask = Mat<float>::Ones(7, 45);
    tb.step(x, y, &mask, 1.0, rb);
    CHECK(tb.last_step_threads() == 1);
  }
}
