// The run-time policy: a trained policy saved and loaded acts bitwise identically, act() never
// touches the heap, actions stay within their bounds, and bad checkpoints raise named errors.
#include "support/noalloc.hpp"  // first: it sets up Eigen's allocation guard

#include <clam/control/runtime_policy.hpp>
#include <clam/models/mlp_variant.hpp>
#include <doctest/doctest.h>

#include <cmath>
#include <filesystem>
#include <limits>

#include "support/checkpoint_craft.hpp"

using namespace clam;
using Net = MlpNet<float>;
using Latent = RuntimePolicy<Net, Net>;

namespace {
// The parts of a latent run-time policy, kept so a test can compute what act() must return.
// width 0: controller-sized networks (256 wide); the crafted-file tests load hundreds of files
// and use narrow ones.
struct Parts {
  Network<Net> pol, dec;
  Normalizer<float> on, an;
};
Parts make_parts(std::uint64_t seed, Index chunk, Index width = 0) {
  MlpSizes s = MlpSizes::controller(11, 3);
  s.chunk = chunk;
  if (width) {
    s.policy_hidden = {width, width};
    s.policy_embedding = width;
  }
  Parts p{Network<Net>(mlp_policy_config<float>(s, 8), seed),
          Network<Net>(mlp_config<float>(8, {width ? width : 64, width ? width : 64}, 3, 0.2), seed + 1), {}, {}};
  Mat<float> obs(11, 50), act(3, 50);
  Rng r(seed);
  fill_normal(obs, r, 2.0, 3.0);
  fill_normal(act, r, -1.0, 0.5);
  p.on.fit(obs);
  p.an.fit(act);
  return p;
}
Latent make_policy(std::uint64_t seed, Index chunk = 1, Index width = 0, bool open_loop = false) {
  Parts p = make_parts(seed, chunk, width);
  return Latent({.obs_dim = 11, .act_dim = 3, .latent_dim = 8, .chunk = chunk, .open_loop_chunk = open_loop, .normalize_actions = true}, p.on,
                p.an, std::move(p.pol), std::move(p.dec));
}
// What act() must give for step k of the chunk planned from observation o: a = denorm(dec(pi(norm(o))[k])).
std::vector<float> expected(const Parts& p, const std::vector<float>& o, Index k) {
  Mat<float> x = Eigen::Map<const Mat<float>>(o.data(), 11, 1), plan, z, a;
  p.on.normalize(x);
  typename Net::Cache c;
  p.pol.forward(x, plan, c, Context::eval());
  z = plan.middleRows(k * 8, 8);
  p.dec.forward(z, a, c, Context::eval());
  p.an.denormalize(a);
  return std::vector<float>(a.data(), a.data() + 3);
}
std::string tmp(const char* name) { return (std::filesystem::temp_directory_path() / name).string(); }
}  // namespace

TEST_CASE("save and load give bitwise-identical actions") {
  auto p = make_policy(3);
  const std::string path = tmp("clam_runtime_policy.ckpt");
  p.save(path);
  auto q = Latent::load(path);
  Rng r(1);
  std::vector<float> o(11), a(3), b(3);
  for (int k = 0; k < 100; ++k) {
    for (auto& v : o) v = float(r.normal(1, 4));
    p.act(o, a);
    q.act(o, b);
    CHECK(std::memcmp(a.data(), b.data(), sizeof(float) * 3) == 0);
  }
  std::filesystem::remove(path);
}

TEST_CASE("act() allocates nothing after construction") {
  for (Index chunk : {1, 4}) {
    auto p = make_policy(4, chunk);
    std::vector<float> o(11, 0.5f), a(3);
    p.act(o, a);
    const noalloc::Counts c = noalloc::guarded([&] {
      for (int k = 0; k < 1000; ++k) {
        o[k % 11] += 0.01f;
        p.act(o, a);
      }
    });
    INFO("chunk " << chunk);
    CHECK(c.news == 0);
    CHECK(c.mallocs == 0);
    CHECK(c.eigen == 0);
  }
}

TEST_CASE("chunks execute as configured: open loop runs the whole plan, first-step-only re-plans, reset drops the plan") {
  const Index chunk = 3;
  const Parts parts = make_parts(8, chunk);
  Rng r(3);
  std::vector<std::vector<float>> obs(8, std::vector<float>(11));
  for (auto& o : obs)
    for (auto& v : o) v = float(r.normal(1, 3));
  std::vector<float> a(3);
  auto near = [](const std::vector<float>& x, const std::vector<float>& y) {
    for (std::size_t i = 0; i < x.size(); ++i)
      if (std::abs(x[i] - y[i]) > 1e-5f * (1 + std::abs(y[i]))) return false;
    return true;
  };
  {  // Open loop: steps 0, 1, 2 of the plan from obs[0] (later observations are not looked at), then a new plan.
    auto p = make_policy(8, chunk, 0, true);
    for (int t = 0; t < 7; ++t) {
      INFO("open loop, call " << t);
      p.act(obs[t], a);
      CHECK(near(a, expected(parts, obs[t - t % chunk], t % chunk)));
    }
    // reset() drops the rest of the plan: the next call plans from its own observation.
    p.reset();
    p.act(obs[7], a);
    CHECK(near(a, expected(parts, obs[7], 0)));
  }
  {  // First step only: every call plans from its observation and executes step 0.
    auto p = make_policy(8, chunk, 0, false);
    for (int t = 0; t < 5; ++t) {
      INFO("first step only, call " << t);
      p.act(obs[t], a);
      CHECK(near(a, expected(parts, obs[t], 0)));
      CHECK_FALSE(near(a, expected(parts, obs[t], 1)));  // the steps of a plan differ, so the check can tell them apart
    }
  }
}

TEST_CASE("bounds are enforced") {
  auto p = make_policy(5);
  Vec<float> lo = Vec<float>::Constant(3, -0.1f), hi = Vec<float>::Constant(3, 0.1f);
  p.set_action_bounds(lo, hi);
  std::vector<float> o(11), a(3);
  Rng r(2);
  for (int k = 0; k < 200; ++k) {
    for (auto& v : o) v = float(r.normal(0, 10));
    p.act(o, a);
    for (float v : a) CHECK((v >= -0.1f && v <= 0.1f));
  }
  CHECK_THROWS_AS(p.set_action_bounds(hi, lo), ConfigError);
  std::vector<float> wrong(10);
  CHECK_THROWS_AS(p.act(wrong, a), ShapeError);
}

TEST_CASE("a corrupted or mismatched policy checkpoint raises CheckpointError") {
  auto p = make_policy(6);
  const std::string path = tmp("clam_runtime_policy_bad.ckpt");
  p.save(path);
  // A direct policy type cannot load a latent policy checkpoint.
  CHECK_THROWS_WITH_AS(RuntimePolicy<Net>::load(path), doctest::Contains("decoder"), CheckpointError);
  std::filesystem::resize_file(path, std::filesystem::file_size(path) - 1);
  CHECK_THROWS_AS(Latent::load(path), CheckpointError);
  CHECK_THROWS_AS(Latent::load(tmp("clam_no_such_policy.ckpt")), CheckpointError);
  std::filesystem::remove(path);
}

// ---------------------------------------------------------------- crafted (hostile) checkpoints
// Files rewritten with tests/support/checkpoint_craft.hpp, checksum recomputed: the loader's own
// checks must refuse them with CheckpointError naming the file (and the key or tensor), before it
// builds or allocates anything sized by them.

namespace {
// Loads `crafted` as a latent policy; it must fail with CheckpointError containing every needle.
void expect_refused(const clam_test::CraftedCheckpoint& crafted, const std::string& path, std::initializer_list<std::string> needles) {
  crafted.write(path);
  try {
    (void)Latent::load(path);
    FAIL("loaded");
  } catch (const CheckpointError& e) {
    const std::string msg = e.what();
    for (const auto& n : needles) {
      INFO("message: " << msg << "  expected to contain: " << n);
      CHECK(msg.find(n) != std::string::npos);
    }
  }
}
}  // namespace

TEST_CASE("crafted sizes in the metadata (huge, overflowing, zero, negative, not numbers) raise CheckpointError naming the key") {
  auto p = make_policy(7, 1, 16);
  const std::string good = tmp("clam_runtime_policy_craft_good.ckpt"), bad = tmp("clam_runtime_policy_craft.ckpt");
  p.save(good);
  const auto base = clam_test::CraftedCheckpoint::read(good);
  const std::vector<std::string> size_keys = {"policy.config.in", "obs_dim", "act_dim", "latent_dim", "chunk", "policy.config.out",
                                              "decoder.config.in", "decoder.config.out"};
  const std::vector<std::string> hostile = {"9223372036854775807", "-9223372036854775808", "18446744073709551616", "4294967296",
                                            "16777217", "0", "-1", "", "1e3", "12abc", "nan", " 8"};
  for (const auto& key : size_keys) {
    REQUIRE(base.has_meta(key));
    for (const auto& v : hostile) {
      auto c = base;
      c.set_meta(key, v);
      INFO(key << " = '" << v << "'");
      expect_refused(c, bad, {bad, key});
    }
  }
  for (const std::string key : {"policy.config.hidden", "decoder.config.hidden"})
    for (const std::string v : {"64,9223372036854775807", "4294967296,4294967296", "16777217", "64,-1", "64,x", "64,,64", ","}) {
      auto c = base;
      c.set_meta(key, v);
      INFO(key << " = '" << v << "'");
      expect_refused(c, bad, {bad, key});
    }
  // Consistent-looking sizes that disagree with the stored tensors: refused naming a tensor, before
  // a network of that size exists.
  for (const std::string v : {"12", "16777216"}) {
    auto c = base;
    c.set_meta("policy.config.in", v);
    c.set_meta("obs_dim", v);
    INFO("in = obs_dim = " << v);
    expect_refused(c, bad, {bad, "tensor"});
  }
  for (const std::string key : {"policy.config.hidden", "decoder.config.hidden"}) {  // 2^48 weights if built
    auto c = base;
    c.set_meta(key, "16777216,16777216");
    expect_refused(c, bad, {bad, "tensor"});
  }
  for (const std::string key : {"open_loop_chunk", "normalize_actions", "has_decoder"}) {
    auto c = base;
    c.set_meta(key, "2");
    expect_refused(c, bad, {bad, key});
  }
  CHECK_NOTHROW(Latent::load(good));  // the starting file is fine
  std::filesystem::remove(good);
  std::filesystem::remove(bad);
}

TEST_CASE("NaN or Inf in weights, normalisers, bounds or numeric config values is refused naming the tensor or key") {
  auto p = make_policy(8, 1, 16);
  p.set_action_bounds(Vec<float>::Constant(3, -2.f), Vec<float>::Constant(3, 2.f));
  const std::string good = tmp("clam_runtime_policy_nan_good.ckpt"), bad = tmp("clam_runtime_policy_nan.ckpt");
  p.save(good);
  const auto base = clam_test::CraftedCheckpoint::read(good);
  for (const std::string key : {"policy.config.negative_slope", "decoder.config.negative_slope"})
    for (const std::string v : {"nan", "inf", "-inf", "1e999", "0.2x", ""}) {
      auto c = base;
      c.set_meta(key, v);
      INFO(key << " = '" << v << "'");
      expect_refused(c, bad, {bad, key});
    }
  std::vector<std::string> float_tensors;
  for (const auto& t : base.tensors)
    if (t.dtype == 1 && !t.data.empty()) float_tensors.push_back(t.name);
  REQUIRE(float_tensors.size() >= 8);  // weights and biases of both networks, normalisers, bounds
  for (const auto& name : float_tensors)
    for (float v : {std::numeric_limits<float>::quiet_NaN(), std::numeric_limits<float>::infinity(), -std::numeric_limits<float>::infinity()}) {
      auto c = base;
      const std::size_t n = c.tensor(name).data.size() / 4;
      c.set_f32(name, n / 2, v);
      INFO(name << "[" << n / 2 << "] = " << v);
      expect_refused(c, bad, {bad, "'" + name + "'"});
    }
  std::filesystem::remove(good);
  std::filesystem::remove(bad);
}

TEST_CASE("a policy checkpoint that loads never acts NaN: random weight changes (NaN, Inf, large) load and act finitely, or are refused") {
  auto p = make_policy(9, 2, 16);
  const std::string good = tmp("clam_runtime_policy_fin_good.ckpt"), bad = tmp("clam_runtime_policy_fin.ckpt");
  p.save(good);
  const auto base = clam_test::CraftedCheckpoint::read(good);
  std::vector<std::string> float_tensors;
  for (const auto& t : base.tensors)
    if (t.dtype == 1 && !t.data.empty()) float_tensors.push_back(t.name);
  Rng r(11);
  int loaded = 0, refused = 0;
  std::vector<float> o(11), a(3);
  for (int iter = 0; iter < 60; ++iter) {
    auto c = base;
    for (int k = 0; k < 4; ++k) {
      const auto& name = float_tensors[r.below(float_tensors.size())];
      const std::size_t n = c.tensor(name).data.size() / 4;
      const float big[] = {std::numeric_limits<float>::quiet_NaN(), std::numeric_limits<float>::infinity(),
                           -std::numeric_limits<float>::infinity(), 1e4f, -1e4f, 1e-30f, 0.0f, -0.0f};
      c.set_f32(name, r.below(n), big[r.below(std::size(big))]);
    }
    c.write(bad);
    try {
      auto q = Latent::load(bad);
      ++loaded;
      for (int t = 0; t < 20; ++t) {
        for (auto& v : o) v = float(r.normal(0, 3));
        q.act(o, a);
        for (float v : a) REQUIRE(std::isfinite(v));
      }
    } catch (const CheckpointError& e) {
      ++refused;
      CHECK(std::string(e.what()).find(bad) != std::string::npos);
    }
  }
  MESSAGE(loaded << " loaded, " << refused << " refused");
  CHECK(loaded > 0);
  CHECK(refused > 0);
  std::filesystem::remove(good);
  std::filesystem::remove(bad);
}
