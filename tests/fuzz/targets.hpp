#pragma once
// Fuzz targets: one input in, and the only allowed outcomes are success (with the result's
// invariants holding) or the loader's named error (CheckpointError, DataError). Anything else
// (another exception, a crash, a sanitizer report) escapes to the caller: the doctest harnesses
// report it as a failure, a libFuzzer build as a crash.
#include <clam/control/runtime_policy.hpp>
#include <clam/data/npy.hpp>
#include <clam/data/trajectory_dataset.hpp>
#include <clam/models/mlp_variant.hpp>

#include <cmath>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

#include "fuzz/mutator.hpp"

namespace clam_fuzz {

struct UnexpectedOutcome : std::logic_error {
  using std::logic_error::logic_error;
};

using Net = clam::MlpNet<float>;
using LatentPolicy = clam::RuntimePolicy<Net, Net>;
using DirectPolicy = clam::RuntimePolicy<Net>;

// A loaded policy acts, finitely at the mean observation (what load() promises), and without
// crashing anywhere else.
template <class Policy>
bool try_policy(const clam::Checkpoint& ck) {
  std::optional<Policy> p;
  try {
    p.emplace(Policy::load(ck));
  } catch (const clam::CheckpointError&) {
    return false;
  }
  const auto& mean = p->obs_normalizer().mean();
  std::vector<float> o(mean.data(), mean.data() + mean.size()), a(static_cast<std::size_t>(p->act_dim()));
  p->act(o, a);
  for (float v : a)
    if (!std::isfinite(v)) throw UnexpectedOutcome("a loaded policy acted non-finite at the mean observation");
  for (int k = 0; k < 3; ++k) {
    for (std::size_t i = 0; i < o.size(); ++i) o[i] = float((int(i) % 5 - 2) * (k + 1));
    p->act(o, a);
  }
  return true;
}

// Any bytes as a run-time policy checkpoint; returns how many of the two policy types loaded.
inline int policy_checkpoint_target(const Bytes& bytes) {
  clam::Checkpoint ck;
  try {
    ck = clam::Checkpoint::parse(bytes, "fuzz.ckpt");
  } catch (const clam::CheckpointError&) {
    return 0;
  }
  return int(try_policy<LatentPolicy>(ck)) + int(try_policy<DirectPolicy>(ck));
}

// Any bytes as a .npy file (written to `path`), read as floats and as integers.
inline bool npy_target(const Bytes& bytes, const std::string& path) {
  write_file(path, bytes);
  bool ok = false;
  clam::NpyHeader h;
  auto check = [&](std::size_t n) {
    if (n != h.numel() || n * h.word_size > bytes.size()) throw UnexpectedOutcome("read " + std::to_string(n) + " values, inconsistent with the header");
    ok = true;
  };
  try {
    check(clam::read_npy_float<float>(path, h).size());
  } catch (const clam::DataError&) {
  }
  try {
    check(clam::read_npy_int(path, h).size());
  } catch (const clam::DataError&) {
  }
  return ok;
}

// A data set directory whose files were just written: loads, or a DataError.
inline bool dataset_target(const std::string& dir) {
  try {
    const auto d = clam::TrajectoryDataset<float>::load(dir, clam::ActionsOnLoad::optional);
    clam::Index total = 0;
    for (clam::Index e = 0; e < d.num_episodes(); ++e) total += d.episode_length(e);
    const bool observations_ok = d.is_image() ? d.frames().size() == d.size() : d.observations().allFinite();
    if (total != d.size() || !observations_ok || (d.has_actions() && d.actions().cols() != d.size()))
      throw UnexpectedOutcome("a loaded data set breaks its invariants");
    return true;
  } catch (const clam::DataError&) {
    return false;
  }
}

}  // namespace clam_fuzz
