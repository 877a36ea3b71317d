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

#ifdef _OPENMP
#include <omp.h>
#endif

#include <benchmark/benchmark.h>

#include <clam/clam.hpp>
#include <clam/control/runtime_policy.hpp>
#include <clam/data/trajectory_dataset.hpp>
#include <clam/models/mlp_variant.hpp>
#include <clam/models/st_vivit_variant.hpp>
#include <clam/nn/conv2d.hpp>
#include <clam/nn/space_time_block.hpp>
#include <clam/train/stage1_trainer.hpp>

#ifdef EIGEN_USE_BLAS
extern "C" void openblas_set_num_threads(int);
#endif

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

using namespace clam;
using F = float;

namespace {

constexpr Index OBS = 17, ACT = 6, LAT = 16, B = 128;

#if defined(_OPENMP) || defined(EIGEN_USE_BLAS)
constexpr int kMaxThreads = 2;
#else
constexpr int kMaxThreads = 1;
#endif

void set_threads(int n) {
#ifdef EIGEN_USE_BLAS
  openblas_set_num_threads(n);
  Eigen::setNbThreads(1);  // OpenBLAS threads the products; Eigen must not split them again
#ifdef _OPENMP
  omp_set_num_threads(n);  // the library's own OpenMP loops, if any
#endif
#elif defined(_OPENMP)
  omp_set_num_threads(n);
  Eigen::setNbThreads(n);
#else
  (void)n;
#endif
}

Mat<F> randn(Index r, Index c, std::uint64_t seed) {
  Mat<F> m(r, c);
  Rng rng(seed);
  fill_normal(m, rng, 0.0, 1.0);
  return m;
}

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

// ------------------------------------------------------------------ cases
// Each case is a struct: the constructor makes the model and the data (not timed), operator()
// is one timed call. A case object is made once per process and reused for every thread count
// and every run Google Benchmark makes of it (warm-up again after a thread-count change).
struct MatmulCase {
  static constexpr int div = 1;
  Mat<F> A = randn(1024, 1024, 1), Bm = randn(1024, 1024, 2), C = Mat<F>(1024, 1024);
  void operator()() { C.noalias() = A * Bm; }
  static double flops() { return 2.0 * 1024 * 1024 * 1024; }
};

struct LinearFwdCase {
  static constexpr int div = 1;
  using L = Linear<F>;
  Network<L> net{L::Config{1024, 1024}, 1};
  Mat<F> x = randn(1024, B, 2), y;
  L::Cache c;
  void operator()() { net.forward(x, y, c, Context::eval()); }
  static double flops() { return 2.0 * 1024 * 1024 * B; }
};

// fwd+bwd of a single-input layer: gradients reset (zeroed: clam's backward accumulates), forward
// in training mode, backward from a fixed upstream gradient into all parameters and the input.
template <class Net>
struct FwdBwdCase {
  static constexpr int div = 1;
  Network<Net> net;
  Mat<F> x, y, dx, gy;
  Rng rng{7};
  Context ctx;
  typename Net::Cache c;
  FwdBwdCase(const typename Net::Config& cfg, Index rows, Index cols, Index seq_len = 1)
      : net(cfg, 1), x(randn(rows, cols, 2)), ctx(Context::train(rng, seq_len)) {
    net.forward(x, y, c, ctx);
    gy = randn(y.rows(), y.cols(), 3);
  }
  void operator()() {
    net.zero_grad();
    net.forward(x, y, c, ctx);
    net.backward(x, y, gy, &dx, c, ctx);
  }
};
struct LinearFwdBwdCase : FwdBwdCase<Linear<F>> {
  LinearFwdBwdCase() : FwdBwdCase(Linear<F>::Config{1024, 1024}, 1024, B) {}
  static double flops() { return 3 * 2.0 * 1024 * 1024 * B; }
};
struct LayerNormCase : FwdBwdCase<LayerNorm<F>> {
  LayerNormCase() : FwdBwdCase(LayerNorm<F>::Config{1024}, 1024, B) {}
};
struct LayerNorm256Case : FwdBwdCase<LayerNorm<F>> {
  LayerNorm256Case() : FwdBwdCase(LayerNorm<F>::Config{256}, 256, B * 16) {}
};
template <Index L>
struct MhaCase : FwdBwdCase<MultiHeadAttention<F>> {
  MhaCase() : FwdBwdCase(MultiHeadAttention<F>::Config{256, 4, false, 0.0}, 256, 8 * L, L) {}
};

// Conv2d 3x3, stride 1, padding 1, 16 -> 32 channels on 32x32 NHWC images, batch 32 (the entry of
// an IMPALA encoder's second stage on 64x64 frames).
struct Conv2dCase : FwdBwdCase<Conv2d<F>> {
  Conv2dCase() : FwdBwdCase(Conv2d<F>::Config{32, 32, 16, 32, 3, 1, 1}, 32 * 32 * 16, 32) {}
  static double flops() { return 3 * 2.0 * 32 * 1024 * 32 * 144; }
};
// One space-time block (spatial, temporal attention, feed-forward; post-norm, GELU, dropout 0):
// 16 windows x 3 frames x (16 patches + CLS) tokens.
template <Index Dim, Index Ff>
struct SpaceTimeBlockCase : FwdBwdCase<SpaceTimeBlock<F>> {
  SpaceTimeBlockCase() : FwdBwdCase(SpaceTimeBlock<F>::Config{Dim, 4, Ff, 17, 0.0, FfnActivation::gelu}, Dim, 16 * 3 * 17, 3 * 17) {}
};

struct EncoderLayerCase {
  static constexpr int div = 1;
  using E = TransformerEncoderLayer<F>;
  static E::Config config() {
    E::Config cfg;
    cfg.dim = 256;
    cfg.heads = 4;
    cfg.ff_dim = 2048;
    cfg.dropout = 0.1;
    cfg.activation = FfnActivation::gelu;
    cfg.norm_first = false;
    return cfg;
  }
  Network<E> net{config(), 1};
  AdamW<F> opt{{1e-4, 0.9, 0.999, 1e-8, 0.01}};
  Mat<F> x = randn(256, 8 * 16, 2), target = randn(256, 8 * 16, 3), y, g;
  Rng rng{5};
  Context ctx = Context::train(rng, 16);
  E::Cache c;
  void operator()() {
    net.zero_grad();
    net.forward(x, y, c, ctx);
    MseLoss::forward_backward<F>(y, target, &g);
    net.backward(x, y, g, nullptr, c, ctx);
    opt.step(net.params());
  }
};

MlpSizes paper_sizes() {
  MlpSizes s;  // defaults are the paper's: IDM/FDM [1024, 1024], decoder 512 + [1024 x 3], policy 512 + [1024 x 2]
  s.obs_dim = OBS;
  s.act_dim = ACT;
  s.context = 1;  // H = 1: windows [o_{t-1}, o_t, o_{t+1}] (51 rows), FDM input [o_{t-1}, o_t, z] (50 rows)
  s.latent_dim = LAT;
  s.tanh_actions = true;
  return s;
}

// Full MLP-CLAM stage-1 training, Stage1Trainer::train_step() at paper sizes. One sample = a pair
// of steps (plain recon step, then recon + decoder step, K = 2); the figure is the pair / 2.
struct MlpClamCase {
  static constexpr int div = 2;
  using Lam = MlpLatentActionModel<F>;
  Lam lam{mlp_clam_config<F>(paper_sizes()), 1};
  TrajectoryDataset<F> unl{{OBS}, 0}, lab{{OBS}, ACT};
  std::unique_ptr<Stage1Trainer<Lam>> tr;
  MlpClamCase() {
    Rng r(11);  // 20 episodes x 500 frames, random observations, actions in [-1, 1]
    for (int e = 0; e < 20; ++e) {
      Mat<F> o(OBS, 500), a(ACT, 500);
      fill_normal(o, r, 0, 1);
      fill_uniform(a, r, -1, 1);
      unl.add_episode(o);
      fill_normal(o, r, 0, 1);
      lab.add_episode(o, &a);
    }
    Stage1Trainer<Lam>::Config tc;
    tc.batch_size = tc.decoder_batch_size = B;
    tc.decoder_every = 2;
    tc.clip = 1.0;
    tc.joint = true;
    tc.log.quiet = true;
    tr = std::make_unique<Stage1Trainer<Lam>>(lam, unl, lab, tc);
  }
  void operator()() {
    tr->train_step();  // odd step: reconstruction only
    tr->train_step();  // even step: reconstruction + action decoder in the same LAM update
  }
};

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

struct LatentPolicyCase {
  static constexpr int div = 1;
  using P = MlpNet<F>;
  Network<P> net{mlp_policy_config<F>(paper_sizes(), LAT), 1};
  AdamW<F> opt{{3e-4, 0.9, 0.999, 1e-8, 1e-3}};
  Mat<F> o = randn(OBS, B, 2), z = randn(LAT, B, 3), y, g;
  Rng rng{5};
  Context ctx = Context::train(rng);
  P::Cache c;
  // The body of SupervisedTrainer::fit's loop (clip 0), on a fixed batch.
  void operator()() {
    net.zero_grad();
    net.forward(o, y, c, ctx);
    MseLoss::forward_backward<F>(y, z, &g);
    net.backward(o, y, g, nullptr, c, ctx);
    opt.step(net.params());
  }
};

// act() at batch 1 through RuntimePolicy: normalise -> latent policy -> decoder (tanh) -> action.
template <bool Paper>
struct ActCase {
  static constexpr int div = 1;
  using P = MlpNet<F>;
  using RP = RuntimePolicy<P, P>;
  static MlpSizes sizes() {
    MlpSizes v = Paper ? paper_sizes() : MlpSizes::controller(OBS, ACT);
    v.context = 1;
    v.latent_dim = LAT;
    v.tanh_actions = true;
    return v;
  }
  static RP make() {
    const MlpSizes s = sizes();
    Normalizer<F> on(OBS);
    Mat<F> data = randn(OBS, 1000, 4);
    data.array() = data.array() * 2.0f + 0.5f;
    on.fit(data);
    RP::Spec spec;
    spec.obs_dim = OBS;
    spec.act_dim = ACT;
    spec.latent_dim = LAT;
    spec.normalize_actions = false;  // tanh-bounded actions: the PyTorch case returns dec(z)
    return RP(spec, on, Normalizer<F>(ACT), Network<P>(mlp_policy_config<F>(s, LAT), 1),
              Network<P>(mlp_clam_config<F>(s).decoder, 2));
  }
  RP rp = make();
  Mat<F> obs = randn(OBS, 1, 5);
  std::vector<F> a = std::vector<F>(ACT);
  F sink = 0;
  void operator()() {
    rp.act(std::span<const F>(obs.data(), OBS), std::span<F>(a.data(), ACT));
    sink += a[0];
  }
};

template <class C>
constexpr bool is_act = false;
template <bool P>
constexpr bool is_act<ActCase<P>> = true;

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
