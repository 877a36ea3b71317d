// The run-time policy on camera frames and its chunk execution: a uint8 frame is converted inside
// bitwise as FrameStore converts training frames, act() allocates nothing in any chunk mode, the
// three chunk modes (first step, open loop, ACT's temporal ensembling) give hand-computed actions,
// the mode is stored as the checkpoint's default and changeable at run time, and hostile image
// policy checkpoints are refused by name.
#include "support/noalloc.hpp"  // first: it sets up Eigen's allocation guard

#include <clam/control/runtime_policy.hpp>
#include <clam/io/act_policy_config_io.hpp>
#include <clam/models/act_policy.hpp>
#include <clam/models/mlp_variant.hpp>
#include <doctest/doctest.h>

#include <cmath>
#include <cstring>
#include <filesystem>
#include <limits>

#include "support/checkpoint_craft.hpp"

using namespace clam;
using Net = MlpNet<float>;
using Img = ImageActPolicy<float>;
using LatentImage = RuntimePolicy<Img, Net>;
using DirectImage = RuntimePolicy<Img>;

namespace {
constexpr FrameShape kFrame{12, 16, 3};
constexpr Index kChunk = 5, kLatent = 4, kAct = 2;

std::string tmp(const char* name) { return (std::filesystem::temp_directory_path() / name).string(); }

std::vector<std::uint8_t> random_frame(std::uint64_t seed) {
  Rng r(seed);
  std::vector<std::uint8_t> f(static_cast<std::size_t>(kFrame.size()));
  for (auto& b : f) b = static_cast<std::uint8_t>(r.below(256));
  return f;
}

struct ImageParts {
  Network<Img> pol;
  Network<Net> dec;
  Normalizer<float> on, an;  // on: one entry per channel
};
ImageParts image_parts(std::uint64_t seed, bool channel_norm) {
  ImageParts p{Network<Img>(image_act_policy_config<float>(kFrame, ActPolicySizes::small(), kLatent, kChunk), seed),
               Network<Net>(mlp_config<float>(kLatent, {16}, kAct, 0.2), seed + 1), Normalizer<float>(3), {}};
  if (channel_norm) {
    Mat<float> per_channel(3, 40);
    Rng r(seed);
    fill_uniform(per_channel, r, 0.2, 0.7);
    p.on.fit(per_channel);
  }
  Mat<float> act(kAct, 30);
  Rng r(seed + 2);
  fill_normal(act, r, 0.5, 2.0);
  p.an.fit(act);
  return p;
}
LatentImage image_policy(const ImageParts& p, ChunkExecution e = ChunkExecution::first_step) {
  LatentImage::Spec s{.obs_dim = kFrame.size(), .act_dim = kAct, .latent_dim = kLatent, .chunk = kChunk, .frame = kFrame};
  LatentImage pol(s, p.on, p.an, Network<Img>(p.pol), Network<Net>(p.dec));
  pol.set_chunk_execution(e);
  return pol;
}
}  // namespace

TEST_CASE("an image policy converts the uint8 frame as FrameStore does, then runs CNN, ACT head and decoder") {
  for (bool channel_norm : {false, true}) {
    INFO("per-channel normalisation " << channel_norm);
    const ImageParts parts = image_parts(3, channel_norm);
    LatentImage p = image_policy(parts);
    CHECK(p.takes_frames());
    const auto frame = random_frame(5);
    // The training side: the frame in a FrameStore with the same channel statistics.
    FrameStore store(kFrame, frame);
    if (channel_norm)
      store.set_channel_normalization({parts.on.mean()(0), parts.on.mean()(1), parts.on.mean()(2)},
                                      {parts.on.stddev()(0), parts.on.stddev()(1), parts.on.stddev()(2)});
    Mat<float> x, plan, z, a;
    const Index id = 0;
    const SingleThreadedProducts as_act;  // the products as act() runs them (few-columns kernel included)
    store.gather_frames(std::span<const Index>(&id, 1), x);
    typename Img::Cache c;
    parts.pol.forward(x, plan, c, Context::inference());  // act()'s context (the folded ACT head)
    z = plan.topRows(kLatent);
    typename Net::Cache dc;
    parts.dec.forward(z, a, dc, Context::eval());
    parts.an.denormalize(a);
    std::vector<float> out(kAct);
    p.act(frame, out);
    CHECK(std::memcmp(out.data(), a.data(), sizeof(float) * kAct) == 0);
  }
}

TEST_CASE("image and state policies refuse the other kind of observation by name") {
  LatentImage p = image_policy(image_parts(4, false));
  std::vector<float> state(static_cast<std::size_t>(kFrame.size())), a(kAct);
  CHECK_THROWS_WITH_AS(p.act(std::span<const float>(state), std::span<float>(a)), doctest::Contains("uint8 frames"), ShapeError);
  std::vector<std::uint8_t> small(10);
  CHECK_THROWS_WITH_AS(p.act(std::span<const std::uint8_t>(small), std::span<float>(a)), doctest::Contains("10 bytes"), ShapeError);
  using State = RuntimePolicy<Net>;
  State sp({.obs_dim = 3, .act_dim = 1, .latent_dim = 1}, Normalizer<float>(3), Normalizer<float>(1),
           Network<Net>(mlp_config<float>(3, {4}, 1, 0.2), 1));
  std::vector<std::uint8_t> f(3);
  std::vector<float> a1(1);
  CHECK_FALSE(sp.takes_frames());
  CHECK_THROWS_WITH_AS(sp.act(std::span<const std::uint8_t>(f), std::span<float>(a1)), doctest::Contains("not frames"), ShapeError);
  ActionPolicy<float>& base = sp;  // through the interface too
  CHECK_THROWS_AS(base.act(std::span<const std::uint8_t>(f), std::span<float>(a1)), ShapeError);
}

TEST_CASE("image act() allocates nothing after construction, in every chunk mode") {
  const ImageParts parts = image_parts(6, true);
  for (ChunkExecution e : {ChunkExecution::first_step, ChunkExecution::open_loop, ChunkExecution::temporal_ensemble}) {
    LatentImage p = image_policy(parts, e);
    auto frame = random_frame(7);
    std::vector<float> a(kAct);
    p.act(frame, a);
    const noalloc::Counts c = noalloc::guarded([&] {
      for (int k = 0; k < 40; ++k) {
        frame[static_cast<std::size_t>(k * 7 % kFrame.size())] ^= 0x5a;
        p.act(frame, a);
        if (k == 20) p.reset();
        if (k == 30) p.set_chunk_execution(e);
      }
    });
    INFO("mode " << static_cast<int>(e));
    CHECK(c.news == 0);
    CHECK(c.mallocs == 0);
    CHECK(c.eigen == 0);
    CHECK(std::isfinite(a[0]));
  }
}

namespace {
// A direct policy whose plan is known by hand: one input o, no hidden layer, step i of the chunk
// is o + 10 i (weights 1, biases 10 i), identity normalisers.
using Direct = RuntimePolicy<Net>;
Direct linear_plan(Index chunk, ChunkExecution e, double decay) {
  Network<Net> net(mlp_config<float>(1, {}, chunk, 0.2), 1);
  auto& ps = net.params();
  for (Index i = 0; i < chunk; ++i) {
    ps.values()[ps.find("0.weight")->offset + i] = 1.0f;
    ps.values()[ps.find("0.bias")->offset + i] = 10.0f * float(i);
  }
  Direct p({.obs_dim = 1, .act_dim = 1, .latent_dim = 1, .chunk = chunk, .ensemble_decay = decay}, Normalizer<float>(1), Normalizer<float>(1),
           std::move(net));
  p.set_chunk_execution(e);
  return p;
}
float step(Direct& p, float o) {
  float a = 0;
  p.act(std::span<const float>(&o, 1), std::span<float>(&a, 1));
  return a;
}
}  // namespace

TEST_CASE("chunk execution by hand: first step, open loop, temporal ensembling (w_i = exp(-m i), w_0 the oldest), reset") {
  // Observation o_t = t. The plan made at time s predicts s + 10 i for time s + i.
  {
    Direct p = linear_plan(3, ChunkExecution::first_step, 0.01);
    for (int t = 0; t < 5; ++t) CHECK(step(p, float(t)) == doctest::Approx(t));
  }
  {
    Direct p = linear_plan(3, ChunkExecution::open_loop, 0.01);
    const float want[] = {0, 10, 20, 3, 13, 23, 6};  // plans at t = 0, 3, 6
    for (int t = 0; t < 7; ++t) CHECK(step(p, float(t)) == doctest::Approx(want[t]));
  }
  {
    // m = 0.5, k = 3. t = 0: only plan 0 -> 0. t = 1: plan 0 says 10 (oldest, w = 1), plan 1
    // says 1 (w = e^-0.5): (10 + e^-0.5) / (1 + e^-0.5) = 6.6021340. t = 2: plans 0, 1, 2 say
    // 20, 11, 2: (20 + 11 e^-0.5 + 2 e^-1) / (1 + e^-0.5 + e^-1) = 13.8814100. t = 3: plans
    // 1, 2, 3 say 21, 12, 3 (plan 0 has no step 3): 14.8814100.
    Direct p = linear_plan(3, ChunkExecution::temporal_ensemble, 0.5);
    const double want[] = {0.0, 6.6021340, 13.8814100, 14.8814100, 15.8814100};
    for (int t = 0; t < 5; ++t) {
      INFO("t = " << t);
      CHECK(step(p, float(t)) == doctest::Approx(want[t]).epsilon(1e-6));
    }
    // reset() forgets the old plans: the next action is the new plan's first step alone.
    p.reset();
    CHECK(step(p, 100.f) == doctest::Approx(100));
    CHECK(step(p, 101.f) == doctest::Approx((110 + 101 * std::exp(-0.5)) / (1 + std::exp(-0.5))).epsilon(1e-6));
    // m = 0: the plain mean of the predictions.
    Direct q = linear_plan(3, ChunkExecution::temporal_ensemble, 0.0);
    step(q, 0.f);
    step(q, 1.f);
    CHECK(step(q, 2.f) == doctest::Approx((20 + 11 + 2) / 3.0));
    // Switched at run time: the same object now executes open loop from a fresh plan.
    q.set_chunk_execution(ChunkExecution::open_loop);
    CHECK(step(q, 50.f) == doctest::Approx(50));
    CHECK(step(q, 0.f) == doctest::Approx(60));
  }
}

TEST_CASE("temporal ensembling of a latent policy averages the decoded actions of every plan") {
  const ImageParts parts = image_parts(9, false);
  LatentImage p = image_policy(parts, ChunkExecution::temporal_ensemble);
  const double m = p.spec().ensemble_decay;
  CHECK(m == 0.01);
  std::vector<std::vector<float>> decoded;  // decoded[s] = the k actions planned at time s
  std::vector<float> a(kAct);
  for (int t = 0; t < 7; ++t) {
    const auto frame = random_frame(100 + t);
    FrameStore store(kFrame, frame);
    Mat<float> x, plan, act;
    const Index id = 0;
    store.gather_frames(std::span<const Index>(&id, 1), x);
    typename Img::Cache c;
    parts.pol.forward(x, plan, c, Context::inference());  // act()'s context (the folded ACT head)
    typename Net::Cache dc;
    const Mat<float> z = Eigen::Map<const Mat<float>>(plan.data(), kLatent, kChunk);
    parts.dec.forward(z, act, dc, Context::eval());
    decoded.emplace_back(act.data(), act.data() + act.size());
    p.act(frame, a);
    const int n = std::min(t + 1, int(kChunk));
    for (Index d = 0; d < kAct; ++d) {
      double num = 0, den = 0;
      for (int j = 0; j < n; ++j) {  // plan t - j predicted step j; the oldest (j = n - 1) has weight 1
        const double w = std::exp(-m * (n - 1 - j));
        num += w * decoded[static_cast<std::size_t>(t - j)][static_cast<std::size_t>(j * kAct + d)];
        den += w;
      }
      const double want = num / den * parts.an.stddev()(d) + parts.an.mean()(d);
      INFO("t = " << t << ", action " << d);
      CHECK(a[static_cast<std::size_t>(d)] == doctest::Approx(want).epsilon(1e-5));
    }
  }
}

TEST_CASE("an image policy saves and loads bitwise, with its chunk mode as the stored default") {
  const ImageParts parts = image_parts(11, true);
  const std::string path = tmp("clam_image_policy.ckpt");
  for (ChunkExecution e : {ChunkExecution::first_step, ChunkExecution::open_loop, ChunkExecution::temporal_ensemble}) {
    LatentImage p = image_policy(parts, e);
    p.save(path);
    LatentImage q = LatentImage::load(path);
    CHECK(q.chunk_execution() == e);
    CHECK(q.spec().frame == kFrame);
    std::vector<float> a(kAct), b(kAct);
    for (int t = 0; t < 8; ++t) {
      const auto f = random_frame(200 + t);
      p.act(f, a);
      q.act(f, b);
      CHECK(std::memcmp(a.data(), b.data(), sizeof(float) * kAct) == 0);
    }
  }
  std::filesystem::remove(path);
}

TEST_CASE("hostile image policy checkpoints are refused by name before anything is built") {
  const std::string good = tmp("clam_image_policy_good.ckpt"), bad = tmp("clam_image_policy_bad.ckpt");
  image_policy(image_parts(12, false), ChunkExecution::temporal_ensemble).save(good);
  const auto base = clam_test::CraftedCheckpoint::read(good);
  auto refused = [&](const std::string& key, const std::string& value, const std::string& says) {
    auto c = base;
    c.set_meta(key, value);
    c.write(bad);
    INFO(key << " = " << value);
    try {
      (void)LatentImage::load(bad);
      FAIL("loaded");
    } catch (const CheckpointError& e) {
      const std::string msg = e.what();
      INFO(msg);
      CHECK(msg.find(bad) != std::string::npos);
      CHECK(msg.find(says) != std::string::npos);
    }
  };
  refused("frame_height", "13", "obs_dim");                       // the frame and obs_dim disagree
  refused("frame_height", "100000", "frame_height x frame_width");  // a huge frame
  refused("frame_channels", "65", "frame_channels");
  refused("frame_width", "0", "frame_width");
  refused("ensemble_decay", "-1", "ensemble_decay");
  refused("ensemble_decay", "nan", "ensemble_decay");
  refused("open_loop_chunk", "1", "both open-loop chunks and temporal ensembling");
  refused("temporal_ensemble", "yes", "temporal_ensemble");
  refused("policy.config.0.height", "1000000", "policy.config.0.height");
  {  // NaN in an encoder weight
    auto c = base;
    c.set_f32("policy.0.stages.0.conv.weight", 3, std::numeric_limits<float>::quiet_NaN());
    c.write(bad);
    CHECK_THROWS_WITH_AS(LatentImage::load(bad), doctest::Contains("policy.0.stages.0.conv.weight"), CheckpointError);
  }
  CHECK_NOTHROW(LatentImage::load(good));
  // A state policy's file is not an image policy (and the reverse) only where the networks differ:
  // the policy network type is checked by name.
  using StateLatent = RuntimePolicy<StateActPolicy<float>, Net>;
  CHECK_THROWS_AS(StateLatent::load(good), CheckpointError);
  std::filesystem::remove(good);
  std::filesystem::remove(bad);
}
