#pragma once
// The cases of bench/CASES.md as clam code: each is a struct whose constructor makes the model and
// the data (not timed) and whose operator() is one timed call. Shared by bench_clam.cpp (the
// Google Benchmark timings against PyTorch) and bench_phases.cpp (the per-phase breakdown).
#include <cstdint>
#include <memory>
#include <vector>

#ifdef _OPENMP
#include <omp.h>
#endif

#include <clam/clam.hpp>
#include <clam/control/runtime_policy.hpp>
#include <clam/data/trajectory_dataset.hpp>
#include <clam/io/act_policy_config_io.hpp>
#include <clam/models/act_policy.hpp>
#include <clam/models/mlp_variant.hpp>
#include <clam/nn/conv2d.hpp>
#include <clam/nn/space_time_block.hpp>
#include <clam/train/stage1_trainer.hpp>
#include <clam/train/supervised.hpp>

#ifdef EIGEN_USE_BLAS
extern "C" void openblas_set_num_threads(int);
#endif

namespace clam_bench {

using namespace clam;
using F = float;

constexpr Index OBS = 17, ACT = 6, LAT = 16, B = 128;

#if defined(_OPENMP) || defined(EIGEN_USE_BLAS)
constexpr int kMaxThreads = 2;
#else
constexpr int kMaxThreads = 1;
#endif

inline void set_threads(int n) {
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

inline Mat<F> randn(Index r, Index c, std::uint64_t seed) {
  Mat<F> m(r, c);
  Rng rng(seed);
  fill_normal(m, rng, 0.0, 1.0);
  return m;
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

inline MlpSizes paper_sizes() {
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

struct LatentPolicyCase {
  static constexpr int div = 1;
  using P = MlpNet<F>;
  static SupervisedTrainer<P>::Config config() {
    SupervisedTrainer<P>::Config c;
    c.optim = {3e-4, 0.9, 0.999, 1e-8, 1e-3};
    c.clip = 0;
    c.log.quiet = true;
    return c;
  }
  Network<P> net{mlp_policy_config<F>(paper_sizes(), LAT), 1};
  SupervisedTrainer<P> tr{net, config()};
  Mat<F> o = randn(OBS, B, 2), z = randn(LAT, B, 3);
  Rng rng{5};
  // SupervisedTrainer::step, the body of fit's loop (clip 0; data-parallel in OpenMP builds), on a fixed batch.
  void operator()() { tr.step(o, z, nullptr, 1.0, rng); }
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

// act() on a camera frame (bench/CASES.md, act_image_64): a 64x64x3 uint8 frame in, an action out,
// through RuntimePolicy<ImageActPolicy> at its defaults: u / 255 -> IMPALA encoder (16, 32, 32
// channels; 8x8 tokens of 32) -> ACT head (5 learned queries, 3 decoder layers of width 512, 8
// heads, feed-forward 2048) -> the first of 5 actions of 6 values. One pixel changes per call, so
// every call sees a new frame.
struct ImageActCase {
  static constexpr int div = 1;
  static constexpr FrameShape kFrame{64, 64, 3};
  static constexpr Index kChunk = 5;
  using RP = RuntimePolicy<ImageActPolicy<F>>;
  static RP make() {
    RP::Spec s;
    s.obs_dim = kFrame.size();
    s.act_dim = ACT;
    s.latent_dim = ACT;
    s.chunk = kChunk;
    s.normalize_actions = false;
    s.frame = kFrame;
    return RP(s, Normalizer<F>(3), Normalizer<F>(ACT), Network<ImageActPolicy<F>>(image_act_policy_config<F>(kFrame, ActPolicySizes{}, ACT, kChunk), 1));
  }
  static std::vector<std::uint8_t> make_frame() {
    std::vector<std::uint8_t> f(static_cast<std::size_t>(kFrame.size()));
    Rng r(3);
    for (auto& b : f) b = static_cast<std::uint8_t>(r.below(256));
    return f;
  }
  RP rp = make();
  std::vector<std::uint8_t> frame = make_frame();
  std::vector<F> a = std::vector<F>(ACT);
  std::size_t tick = 0;
  F sink = 0;
  void operator()() {
    rp.act(std::span<const std::uint8_t>(frame), std::span<F>(a));
    sink += a[0];
    frame[tick++ % frame.size()] ^= 1;
  }
};

}  // namespace clam_bench
