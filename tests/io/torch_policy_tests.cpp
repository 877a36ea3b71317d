// clam's act() against PyTorch on policies converted by scripts/torch_to_clam.py. Each case
// directory under tests/fixtures/torch_policy/ (committed; made by
// tests/fixtures/gen_torch_policy.py) or under $CLAM_TORCH_POLICY_DIR (a fresh run with PyTorch and
// the paper's sizes, tests/cli/torch_convert.sh) holds the converted policy (policy.ckpt, or
// policy.safetensors read through checkpoint_from_safetensors), observations.npy and PyTorch's
// torch_actions.npy. act() on every observation must match PyTorch within 1e-5.
#include <clam/control/runtime_policy.hpp>
#include <clam/data/npy.hpp>
#include <clam/io/safetensors.hpp>
#include <clam/io/torch_layout.hpp>
#include <clam/models/mlp_variant.hpp>
#include <doctest/doctest.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <set>
#include <string>

#include "support/temp_dir.hpp"
#include "support/test_data_dir.hpp"

using namespace clam;
namespace fs = std::filesystem;

namespace {
using Policy = RuntimePolicy<MlpNet<float>, MlpNet<float>>;

// The largest |clam - PyTorch| over every action of the case in `dir`.
double max_difference(const fs::path& dir) {
  test::TempDir tmp("clam_torch_policy");
  std::string ckpt = (dir / "policy.ckpt").string();
  if (!fs::exists(ckpt)) {
    ckpt = tmp.file("policy.ckpt");
    checkpoint_from_safetensors(SafeTensorsFile::read((dir / "policy.safetensors").string())).write(ckpt);
  }
  Policy policy = Policy::load(ckpt);
  NpyHeader oh, ah;
  const auto obs = read_npy_float<float>((dir / "observations.npy").string(), oh);
  const auto ref = read_npy_float<float>((dir / "torch_actions.npy").string(), ah);
  REQUIRE(oh.shape.size() == 2);
  REQUIRE(ah.shape.size() == 2);
  REQUIRE(oh.shape[0] == ah.shape[0]);
  REQUIRE(static_cast<Index>(oh.shape[1]) == policy.obs_dim());
  REQUIRE(static_cast<Index>(ah.shape[1]) == policy.act_dim());
  const std::size_t n = oh.shape[0], od = oh.shape[1], ad = ah.shape[1];
  std::vector<float> action(ad);
  double worst = 0;
  for (std::size_t i = 0; i < n; ++i) {
    policy.act(std::span<const float>(obs.data() + i * od, od), action);
    for (std::size_t j = 0; j < ad; ++j) worst = std::max(worst, std::abs(double(action[j]) - double(ref[i * ad + j])));
  }
  return worst;
}
}  // namespace

TEST_CASE("converted PyTorch policies: clam's act() matches PyTorch within 1e-5") {
  const char* env = std::getenv("CLAM_TORCH_POLICY_DIR");
  const fs::path root = env && *env ? fs::path(env) : fs::path(CLAM_TEST_DATA_DIR) / "torch_policy";
  INFO("cases under " << root.string());
  REQUIRE(fs::is_directory(root));
  std::set<std::string> seen;
  for (const auto& entry : fs::directory_iterator(root)) {
    if (!entry.is_directory() || !fs::exists(entry.path() / "observations.npy")) continue;
    const std::string name = entry.path().filename().string();
    INFO("case " << name);
    const double d = max_difference(entry.path());
    std::printf("torch policy %-22s (%s) max |clam - PyTorch| = %.3g\n", name.c_str(), root.string().c_str(), d);
    CHECK(d < 1e-5);
    seen.insert(name);
  }
  // Both layouts: the reference code's (embedding folded into the first Linear) and clam's own.
  CHECK(seen.count("reference") == 1);
  CHECK(seen.count("embedding_activation") == 1);
}
