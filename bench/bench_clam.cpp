// clam's speed benchmarks: the cases of bench/CASES.md (same names, shapes and semantics as
// bench/pytorch/bench_torch.py), run through clam's real layers, networks, optimizers, trainers
// and run-time policy. float32, CPU.
//
// Every case is registered as `<case>/threads:N`. The figure to read is the counter `median_us`
// (median wall time of one call, as the PyTorch side reports); `p99_us` and, for the act_* cases,
// `allocs_per_call` (heap allocations inside act(), counted by replacing operator new AND malloc in
// this binary) are counters too. The Google Benchmark "Time" column is the mean of the same
// manually timed calls.
//
// Threads: in a build without OpenMP Eigen is single-threaded and only threads:1 is registered.
// With OpenMP (the *_omp executable) N sets Eigen::setNbThreads / omp_set_num_threads. With
// EIGEN_USE_BLAS (the *_blas executable) the large products run in OpenBLAS and N sets
// openblas_set_num_threads (Eigen's own GEMM threading is then set to 1).
//
//   bench_clam --benchmark_filter=act_ --benchmark_min_time=3
#include <algorithm>
#include <atomic>
#include <cerrno>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <memory>
#include <new>
#include <vector>

#include <benchmark/benchmark.h>

#include "cases.hpp"
#include <clam/models/st_vivit_variant.hpp>

// ------------------------------------------------------------------ allocation counting
// Counting is switched on only around the act() calls of the act_* cases. Eigen allocates with
// std::malloc, so malloc is interposed too (glibc: __libc_malloc), not only operator new.
namespace benchalloc {
std::atomic<bool> counting{false};
std::atomic<long> count{0};
inline void hit() {
  if (counting.load(std::memory_order_relaxed)) count.fetch_add(1, std::memory_order_relaxed);
}
}  // namespace benchalloc

extern "C" {
void* __libc_malloc(std::size_t);
void* __libc_calloc(std::size_t, std::size_t);
void* __libc_realloc(void*, std::size_t);
void* __libc_memalign(std::size_t, std::size_t);
void __libc_free(void*);
void* malloc(std::size_t n) noexcept {
  benchalloc::hit();
  return __libc_malloc(n);
}
void* calloc(std::size_t n, std::size_t s) noexcept {
  benchalloc::hit();
  return __libc_calloc(n, s);
}
void* realloc(void* p, std::size_t n) noexcept {
  benchalloc::hit();
  return __libc_realloc(p, n);
}
void* aligned_alloc(std::size_t a, std::size_t n) noexcept {
  benchalloc::hit();
  return __libc_memalign(a, n);
}
int posix_memalign(void** out, std::size_t a, std::size_t n) noexcept {
  benchalloc::hit();
  void* p = __libc_memalign(a, n);
  if (!p) return ENOMEM;
  *out = p;
  return 0;
}
void free(void* p) noexcept { __libc_free(p); }
}

namespace {
void* counted_new(std::size_t n) {
  benchalloc::hit();
  if (void* p = __libc_malloc(n ? n : 1)) return p;
  throw std::bad_alloc();
}
void* counted_new_aligned(std::size_t n, std::align_val_t al) {
  benchalloc::hit();
  const std::size_t a = std::max(static_cast<std::size_t>(al), sizeof(void*));
  if (void* p = __libc_memalign(a, n ? n : a)) return p;
  throw std::bad_alloc();
}
}  // namespace
void* operator new(std::size_t n) { return counted_new(n); }
void* operator new[](std::size_t n) { return counted_new(n); }
void* operator new(std::size_t n, const std::nothrow_t&) noexcept {
  benchalloc::hit();
  return __libc_malloc(n ? n : 1);
}
void* operator new[](std::size_t n, const std::nothrow_t&) noexcept {
  benchalloc::hit();
  return __libc_malloc(n ? n : 1);
}
void* operator new(std::size_t n, std::align_val_t a) { return counted_new_aligned(n, a); }
void* operator new[](std::size_t n, std::align_val_t a) { return counted_new_aligned(n, a); }
void operator delete(void* p) noexcept { __libc_free(p); }
void operator delete[](void* p) noexcept { __libc_free(p); }
void operator delete(void* p, std::size_t) noexcept { __libc_free(p); }
void operator delete[](void* p, std::size_t) noexcept { __libc_free(p); }
void operator delete(void* p, std::align_val_t) noexcept { __libc_free(p); }
void operator delete[](void* p, std::align_val_t) noexcept { __libc_free(p); }
void operator delete(void* p, std::size_t, std::align_val_t) noexcept { __libc_free(p); }
void operator delete[](void* p, std::size_t, std::align_val_t) noexcept { __libc_free(p); }

using namespace clam_bench;

namespace {

double percentile(std::vector<double>& s, double q) {
  std::sort(s.begin(), s.end());
  const std::size_t i = static_cast<std::size_t>(q * static_cast<double>(s.size() - 1) + 0.5);
  return s[std::min(i, s.size() - 1)];
}

using Clock = std::chrono::steady_clock;

// Times `call` once per benchmark iteration (manual time), `div` = calls of the case per sample
// (2 for the MLP-CLAM pair). Counters: median_us, p99_us.
template <class Call>
void timed(benchmark::State& st, Call&& call, int div = 1, long* allocs = nullptr) {
  std::vector<double> s;
  s.reserve(1 << 16);
  long a0 = 0;
  if (allocs) {
    benchalloc::count = 0;
    a0 = benchalloc::count.load();
  }
  for (auto _ : st) {
    if (allocs) benchalloc::counting.store(true, std::memory_order_relaxed);
    const auto t0 = Clock::now();
    call();
    const auto t1 = Clock::now();
    if (allocs) benchalloc::counting.store(false, std::memory_order_relaxed);
    const double us = std::chrono::duration<double, std::micro>(t1 - t0).count() / div;
    st.SetIterationTime(us * 1e-6);
    s.push_back(us);
  }
  if (allocs) *allocs = benchalloc::count.load() - a0;
  if (s.empty()) return;
  st.counters["median_us"] = percentile(s, 0.5);
  st.counters["p99_us"] = percentile(s, 0.99);
  st.counters["max_us"] = s.back();
}

// Warm-up: a few calls, and at least `seconds` of them (caches sized, pages touched, clocks up).
template <class Call>
void warm(Call&& call, int min_calls = 3, double seconds = 0.3) {
  const auto end = Clock::now() + std::chrono::duration<double>(seconds);
  for (int n = 0; n < min_calls || Clock::now() < end; ++n) call();
}

// ST-ViViT-CLAM stage-1 training, Stage1Trainer::train_step() on 64x64x3 frames (uint8 in the
// data sets, converted when each batch is gathered), context 1 (windows of 3 frames), 4-D tanh
// actions, beta = kImageDecoderLossWeight. One sample = a pair of steps (plain, then with the
// joint decoder update), as mlp_clam_train_step; the figure is the pair / 2.
template <bool Paper>
struct VivitClamCase {
  static constexpr int div = 2;
  static constexpr Index kAct = 4, kBatch = Paper ? 16 : 32;
  using Lam = StVivitLatentActionModel<F>;
  static StVivitSizes sizes() {
    StVivitSizes s = Paper ? StVivitSizes::paper({64, 64, 3}, kAct) : StVivitSizes::small({64, 64, 3}, kAct);
    s.shared.tanh_actions = true;
    return s;
  }
  Lam lam{st_vivit_clam_config<F>(sizes()), 1};
  TrajectoryDataset<F> unl{{64, 64, 3}, 0}, lab{{64, 64, 3}, kAct};
  std::unique_ptr<Stage1Trainer<Lam>> tr;
  VivitClamCase() {
    Rng r(12);  // 8 episodes x 50 frames of random pixels per set, actions in [-1, 1]
    for (int e = 0; e < 8; ++e) {
      FrameMat f(64 * 64 * 3, 50);
      Mat<F> a(kAct, 50);
      for (Index i = 0; i < f.size(); ++i) f.data()[i] = static_cast<std::uint8_t>(r.below(256));
      unl.add_episode_frames(f);
      for (Index i = 0; i < f.size(); ++i) f.data()[i] = static_cast<std::uint8_t>(r.below(256));
      fill_uniform(a, r, -1, 1);
      lab.add_episode_frames(f, &a);
    }
    typename Stage1Trainer<Lam>::Config tc;
    tc.batch_size = tc.decoder_batch_size = kBatch;
    tc.decoder_every = 2;
    tc.beta = kImageDecoderLossWeight;
    tc.log.quiet = true;
    tr = std::make_unique<Stage1Trainer<Lam>>(lam, unl, lab, tc);
  }
  void operator()() {
    tr->train_step();
    tr->train_step();
  }
};

template <class C>
constexpr bool is_act = false;
template <bool P>
constexpr bool is_act<ActCase<P>> = true;
template <>
constexpr bool is_act<ImageActCase> = true;

template <class Case>
void run_case(benchmark::State& st) {
  const int threads = static_cast<int>(st.range(0));
  set_threads(threads);
  static std::unique_ptr<Case> c;
  static int warmed = 0;
  if (!c) c = std::make_unique<Case>();
  if (warmed != threads) {
    if constexpr (is_act<Case>)
      warm(*c, 100, 0.3);
    else
      warm(*c, 3, Case::div == 2 ? 1.0 : 0.3);
    warmed = threads;
  }
  if constexpr (is_act<Case>) {
    long allocs = 0;
    timed(st, *c, Case::div, &allocs);
    benchmark::DoNotOptimize(c->sink);
    st.counters["allocs_per_call"] = static_cast<double>(allocs) / static_cast<double>(st.iterations());
  } else {
    timed(st, *c, Case::div);
  }
  if constexpr (requires { Case::flops(); })
    if (st.counters.count("median_us")) st.counters["gflops"] = Case::flops() / (st.counters["median_us"] * 1e3);
}

template <class Case>
void reg(const char* name) {
  auto* b = benchmark::RegisterBenchmark(name, run_case<Case>);
  b->ArgName("threads")->UseManualTime()->Unit(benchmark::kMicrosecond);
  for (int t = 1; t <= kMaxThreads; ++t) b->Arg(t);
}

}  // namespace

int main(int argc, char** argv) {
  reg<MatmulCase>("matmul_1024");
  reg<LinearFwdCase>("linear_fwd");
  reg<LinearFwdBwdCase>("linear_fwd_bwd");
  reg<LayerNormCase>("layernorm_fwd_bwd");
  reg<LayerNorm256Case>("layernorm_d256_fwd_bwd");
  reg<MhaCase<16>>("mha_fwd_bwd_L16");
  reg<MhaCase<64>>("mha_fwd_bwd_L64");
  reg<Conv2dCase>("conv2d_fwd_bwd");
  reg<SpaceTimeBlockCase<128, 512>>("st_block_fwd_bwd_small");
  reg<SpaceTimeBlockCase<256, 2048>>("st_block_fwd_bwd_paper");
  reg<EncoderLayerCase>("encoder_layer_train_step");
  reg<MlpClamCase>("mlp_clam_train_step");
  reg<VivitClamCase<false>>("vivit_clam_train_step_small");
  reg<VivitClamCase<true>>("vivit_clam_train_step_paper");
  reg<LatentPolicyCase>("latent_policy_train_step");
  reg<ActCase<true>>("act_paper");
  reg<ActCase<false>>("act_controller");
  reg<ImageActCase>("act_image_64");
  benchmark::Initialize(&argc, argv);
  if (benchmark::ReportUnrecognizedArguments(argc, argv)) return 1;
  benchmark::AddCustomContext("clam_build",
#ifdef EIGEN_USE_BLAS
                              "eigen+openblas"
#elif defined(_OPENMP)
                              "eigen+openmp"
#else
                              "eigen"
#endif
  );
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}
