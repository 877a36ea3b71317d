// Image act() at batch 1 (issue 12): a 64x64x3 uint8 camera frame in, an action out, through
// RuntimePolicy<ImageActPolicy>: u / 255 -> IMPALA encoder (16, 32, 32 channels, two residual
// blocks per stage; 8x8 tokens of 32 channels) -> ACT head (2-D sinusoidal memory positions,
// 5 learned queries, 3 causal decoder layers of width 512, 8 heads, feed-forward 2048) -> the
// first of 5 actions of 6 values. The same model in PyTorch: bench/pytorch/bench_image_act.py;
// both are run and compared by scripts/bench-image-act. Kept apart from bench_clam.cpp until the
// image cases there (branch vivit) have landed.
#include <benchmark/benchmark.h>

#include <clam/control/runtime_policy.hpp>
#include <clam/io/act_policy_config_io.hpp>
#include <clam/models/act_policy.hpp>

#include <cstdint>
#include <vector>

using namespace clam;
using F = float;
using P = ImageActPolicy<F>;
using RP = RuntimePolicy<P>;

namespace {
constexpr FrameShape kFrame{64, 64, 3};
constexpr Index kAct = 6, kChunk = 5;

RP make_policy() {
  RP::Spec s;
  s.obs_dim = kFrame.size();
  s.act_dim = kAct;
  s.latent_dim = kAct;
  s.chunk = kChunk;
  s.normalize_actions = false;
  s.frame = kFrame;
  return RP(s, Normalizer<F>(3), Normalizer<F>(kAct), Network<P>(image_act_policy_config<F>(kFrame, ActPolicySizes{}, kAct, kChunk), 1));
}

void act_image_64(benchmark::State& st) {
  Eigen::setNbThreads(static_cast<int>(st.range(0)));
  static RP rp = make_policy();
  std::vector<std::uint8_t> frame(static_cast<std::size_t>(kFrame.size()));
  Rng r(3);
  for (auto& b : frame) b = static_cast<std::uint8_t>(r.below(256));
  std::vector<F> a(kAct);
  for (int k = 0; k < 20; ++k) rp.act(std::span<const std::uint8_t>(frame), std::span<F>(a));  // warm-up
  for (auto _ : st) {
    rp.act(std::span<const std::uint8_t>(frame), std::span<F>(a));
    benchmark::DoNotOptimize(a.data());
    frame[static_cast<std::size_t>(st.iterations() % kFrame.size())] ^= 1;  // a new frame every call
  }
}
}  // namespace

BENCHMARK(act_image_64)->ArgName("threads")->Arg(1)->Arg(2)->UseRealTime()->Unit(benchmark::kMicrosecond);
BENCHMARK_MAIN();
