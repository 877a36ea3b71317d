// Built with OpenMP (tests/control/CMakeLists.txt), where Eigen threads its large products: image
// act() still allocates nothing and gives the single-threaded actions bitwise, because act() runs
// its products on the calling thread (SingleThreadedProducts, core/gemm.hpp). The negative control
// shows that the same build's plain Eigen product of an IMPALA convolution's shape does allocate
// on two threads, so the first check can fail.
#include "support/noalloc.hpp"  // first: it sets up Eigen's allocation guard

#include <clam/control/runtime_policy.hpp>
#include <clam/models/act_policy.hpp>
#include <clam/models/mlp_variant.hpp>
#include <doctest/doctest.h>

#include <cstring>

#ifndef _OPENMP
#error "image_policy_threads.cpp is meant to be compiled with OpenMP"
#endif

using namespace clam;
using Net = MlpNet<float>;
using Img = ImageActPolicy<float>;
using LatentImage = RuntimePolicy<Img, Net>;

namespace {
constexpr FrameShape kFrame{64, 64, 3};  // the camera size: its convolutions are large enough to thread
constexpr Index kChunk = 5, kLatent = 4, kAct = 2;

LatentImage make_policy(ChunkExecution e) {
  ActPolicySizes sizes = ActPolicySizes::small();
  sizes.encoder_channels = {16, 32, 32};  // the default IMPALA stages
  LatentImage::Spec s{.obs_dim = kFrame.size(), .act_dim = kAct, .latent_dim = kLatent, .chunk = kChunk, .frame = kFrame};
  LatentImage p(s, Normalizer<float>(3), Normalizer<float>(kAct), Network<Img>(image_act_policy_config<float>(kFrame, sizes, kLatent, kChunk), 11),
                Network<Net>(mlp_config<float>(kLatent, {16}, kAct, 0.2), 12));
  p.set_chunk_execution(e);
  return p;
}

std::vector<std::uint8_t> frame_of(std::uint64_t seed) {
  Rng r(seed);
  std::vector<std::uint8_t> f(static_cast<std::size_t>(kFrame.size()));
  for (auto& b : f) b = static_cast<std::uint8_t>(r.below(256));
  return f;
}

// The actions of 12 calls on a changing frame, Eigen allowed `threads` threads.
std::vector<float> run(ChunkExecution e, int threads, noalloc::Counts* counts) {
  Eigen::setNbThreads(threads);
  LatentImage p = make_policy(e);
  auto frame = frame_of(5);
  std::vector<float> a(kAct), all;
  p.act(frame, a);  // the first call sizes the workspace
  all.insert(all.end(), a.begin(), a.end());
  auto calls = [&] {
    for (int k = 0; k < 12; ++k) {
      frame[static_cast<std::size_t>(k * 331 % kFrame.size())] ^= 0x5a;
      p.act(frame, a);
      all.insert(all.end(), a.begin(), a.end());
    }
  };
  all.reserve(all.size() + 12 * kAct);
  if (counts)
    *counts = noalloc::guarded(calls);
  else
    calls();
  Eigen::setNbThreads(1);
  return all;
}
}  // namespace

TEST_CASE("negative control: in this OpenMP build a plain Eigen product of a convolution's shape allocates on two threads") {
  Eigen::setNbThreads(2);
  REQUIRE(Eigen::nbThreads() == 2);
  Mat<float> w = Mat<float>::Ones(16, 144), cols = Mat<float>::Ones(144, 4096), y(16, 4096);
  const noalloc::Counts c = noalloc::guarded([&] { y.noalias() = w * cols; });
  Eigen::setNbThreads(1);
  CHECK(c.news + c.mallocs + c.eigen > 0);
  CHECK(y(3, 100) == 144.0f);
}

TEST_CASE("image act() allocates nothing with Eigen on two threads, and gives the one-thread actions bitwise") {
  for (ChunkExecution e : {ChunkExecution::first_step, ChunkExecution::temporal_ensemble}) {
    INFO("mode " << static_cast<int>(e));
    noalloc::Counts c;
    const std::vector<float> two = run(e, 2, &c);
    CHECK(c.news == 0);
    CHECK(c.mallocs == 0);
    CHECK(c.eigen == 0);
    const std::vector<float> one = run(e, 1, nullptr);
    REQUIRE(one.size() == two.size());
    CHECK(std::memcmp(one.data(), two.data(), sizeof(float) * one.size()) == 0);
  }
}

TEST_CASE("SingleThreadedProducts nests and restores the state it found") {
  CHECK_FALSE(SingleThreadedProducts::active());
  {
    const SingleThreadedProducts outer;
    CHECK(SingleThreadedProducts::active());
    {
      const SingleThreadedProducts inner;
      CHECK(SingleThreadedProducts::active());
    }
    CHECK(SingleThreadedProducts::active());
  }
  CHECK_FALSE(SingleThreadedProducts::active());
}
