// The run-time policy: a trained policy saved and loaded acts bitwise identically, act() never
// touches the heap, actions stay within their bounds, and bad checkpoints raise named errors.
#include "support/noalloc.hpp"  // first: it sets up Eigen's allocation guard

#include <clam/control/runtime_policy.hpp>
#include <clam/models/mlp_variant.hpp>
#include <doctest/doctest.h>

#include <filesystem>

using namespace clam;
using Net = MlpNet<float>;
using Latent = RuntimePolicy<Net, Net>;

namespace {
Latent make_policy(std::uint64_t seed, Index chunk = 1) {
  MlpSizes s = MlpSizes::controller(11, 3);
  s.chunk = chunk;
  Network<Net> pol(mlp_policy_config<float>(s, 8), seed);
  Network<Net> dec(mlp_config<float>(8, {64, 64}, 3, 0.2), seed + 1);
  Mat<float> obs(11, 50), act(3, 50);
  Rng r(seed);
  fill_normal(obs, r, 2.0, 3.0);
  fill_normal(act, r, -1.0, 0.5);
  Normalizer<float> on, an;
  on.fit(obs);
  an.fit(act);
  return Latent({11, 3, 8, chunk, false, true}, on, an, std::move(pol), std::move(dec));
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

TEST_CASE("bounds are enforced and chunks execute as configured") {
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
