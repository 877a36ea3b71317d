#pragma once
// robomimic / LIBERO-style HDF5: one group per demonstration, data/demo_<i>/obs/<key> (T, ...) and
// data/demo_<i>/actions (T, act_dim), optionally data/demo_<i>/rewards (T,). Demonstrations are
// taken in numeric order (demo_2 before demo_10). The observation is the chosen keys concatenated
// in the order given: state keys (T,) or (T, d) floating point; or exactly one image key
// (T, H, W, C) uint8, which becomes uint8 frames (the .npy layout holds either state vectors or
// frames, not both).
#include <algorithm>
#include <string>
#include <vector>

#include "hdf5_reader.hpp"
#include "imported_data.hpp"

namespace clam::import {

inline ImportedData import_robomimic(const std::string& path, const std::vector<std::string>& keys, const ImportOptions& opt = {}) {
  const Hdf5File f(path);
  ReadBudget budget{opt.max_bytes};
  if (keys.empty()) throw DataError(path + ": no observation keys given (--obs-keys K1,K2,...)");
  for (std::size_t i = 0; i < keys.size(); ++i)
    for (std::size_t j = 0; j < i; ++j)
      if (keys[i] == keys[j]) throw DataError(path + ": observation key '" + keys[i] + "' given twice");
  if (!f.is_group("data")) throw DataError(path + ": missing group 'data' (robomimic files hold data/demo_<i>/...)");

  // demo_<digits>, by number.
  std::vector<std::pair<std::uint64_t, std::string>> demos;
  for (const auto& name : f.children("data")) {
    if (name.size() <= 5 || name.rfind("demo_", 0) != 0 || name.size() > 5 + 18) continue;
    const std::string digits = name.substr(5);
    if (!std::all_of(digits.begin(), digits.end(), [](char c) { return c >= '0' && c <= '9'; })) continue;
    demos.emplace_back(std::stoull(digits), name);
  }
  if (demos.empty()) throw DataError(path + ": group 'data' holds no demo_<i> groups");
  std::sort(demos.begin(), demos.end());
  if (opt.max_episodes > 0 && demos.size() > static_cast<std::size_t>(opt.max_episodes)) demos.resize(static_cast<std::size_t>(opt.max_episodes));

  // First pass: shapes and dtypes of every dataset, checked before anything is read.
  struct Demo {
    std::string name;
    std::vector<DatasetInfo> obs;
    DatasetInfo actions;
    bool has_rewards = false;
    DatasetInfo rewards;
  };
  std::vector<Demo> plan;
  std::vector<std::vector<std::uint64_t>> key_shape(keys.size());  // per key: trailing dims
  auto per_step = [](const std::vector<std::uint64_t>& trailing) {
    std::string s = "(T";
    for (auto v : trailing) s += ", " + std::to_string(v);
    return s + ")";
  };
  bool image = false;
  for (const auto& [num, name] : demos) {
    Demo dm{name, {}, {}, false, {}};
    const std::string g = "data/" + name;
    dm.actions = f.info(g + "/actions");
    if (dm.actions.dims.size() != 2 || dm.actions.dims[0] == 0 || dm.actions.dims[1] == 0)
      throw DataError(f.where(dm.actions.path) + ": shape " + dm.actions.shape() + ", expected (T, act_dim) with T >= 1");
    const std::uint64_t T = dm.actions.dims[0];
    for (std::size_t k = 0; k < keys.size(); ++k) {
      DatasetInfo o = f.info(g + "/obs/" + keys[k]);
      if (o.dims.empty() || o.dims[0] != T)
        throw DataError(f.where(o.path) + ": " + (o.dims.empty() ? std::string("a scalar") : std::to_string(o.dims[0]) + " steps") +
                        ", but '" + dm.actions.path + "' has " + std::to_string(T));
      const std::vector<std::uint64_t> trailing(o.dims.begin() + 1, o.dims.end());
      const bool is_image = trailing.size() == 3;
      if (trailing.size() == 2 || trailing.size() > 3)
        throw DataError(f.where(o.path) + ": shape " + o.shape() + ", expected (T,) or (T, d) state or (T, H, W, C) uint8 frames");
      if (is_image && (o.kind != ElementKind::integer || o.element_size != 1 || o.is_signed))
        throw DataError(f.where(o.path) + ": image key with dtype " + o.dtype() + ", expected uint8");
      if (!is_image && o.kind != ElementKind::floating)
        throw DataError(f.where(o.path) + ": has dtype " + o.dtype() + ", expected floating point for a state key");
      if (plan.empty()) {
        key_shape[k] = trailing;
        image = image || is_image;
      } else if (trailing != key_shape[k]) {
        throw DataError(f.where(o.path) + ": shape " + per_step(trailing) + " differs from the first demonstration's " + per_step(key_shape[k]));
      }
      dm.obs.push_back(std::move(o));
    }
    if (f.exists(g + "/rewards")) {
      dm.rewards = f.info(g + "/rewards");
      if (dm.rewards.dims.size() != 1 || dm.rewards.dims[0] != T)
        throw DataError(f.where(dm.rewards.path) + ": shape " + dm.rewards.shape() + ", expected (" + std::to_string(T) + ",)");
      dm.has_rewards = true;
    }
    if (!plan.empty() && dm.actions.dims[1] != plan[0].actions.dims[1])
      throw DataError(f.where(dm.actions.path) + ": " + std::to_string(dm.actions.dims[1]) + " action dimensions, the first demonstration has " +
                      std::to_string(plan[0].actions.dims[1]));
    if (!plan.empty() && dm.has_rewards != plan[0].has_rewards)
      throw DataError(path + ": '" + g + "/rewards' " + (dm.has_rewards ? "exists" : "is missing") + ", unlike in the first demonstration");
    plan.push_back(std::move(dm));
  }
  if (image && keys.size() != 1)
    throw DataError(path + ": an image key cannot be concatenated with other keys (the .npy layout holds either state vectors or frames); "
                    "import the image key on its own");

  ImportedData d;
  d.act_dim = static_cast<std::size_t>(plan[0].actions.dims[1]);
  {  // the result's size, checked before the first allocation
    std::uint64_t steps = 0, obs_bytes = 0;
    for (const auto& dm : plan) {
      steps += dm.actions.dims[0];
      for (const auto& o : dm.obs) obs_bytes += o.count() * (image ? 1 : sizeof(float));
    }
    ReadBudget check = budget;
    check.take(obs_bytes + steps * (d.act_dim + (plan[0].has_rewards ? 1 : 0)) * sizeof(float),
               path + ": " + std::to_string(plan.size()) + " demonstrations of " + std::to_string(steps) + " steps");
    if (image)  // reserved, so appending demonstrations never copies
      d.frames.reserve(obs_bytes);
    else
      d.observations.reserve(obs_bytes / sizeof(float));
    d.actions.reserve(steps * d.act_dim);
    if (plan[0].has_rewards) d.rewards.reserve(steps);
  }
  if (image) {
    d.obs_shape.assign(key_shape[0].begin(), key_shape[0].end());
  } else {
    std::size_t width = 0;
    for (const auto& s : key_shape) width += s.empty() ? 1 : static_cast<std::size_t>(s[0]);
    d.obs_shape = {width};
  }
  const std::size_t row = d.obs_size();
  for (const auto& dm : plan) {
    const std::size_t T = static_cast<std::size_t>(dm.actions.dims[0]), t0 = d.size();
    if (image) {
      const auto frames = f.read_uint8(dm.obs[0], budget);
      d.frames.insert(d.frames.end(), frames.begin(), frames.end());
    } else {
      budget.take(T * row * sizeof(float), f.where(dm.obs[0].path) + " and the other keys, concatenated");
      d.observations.resize((t0 + T) * row);
      std::size_t col = 0;
      for (const auto& o : dm.obs) {  // interleave each key's columns into the concatenated rows
        const auto v = f.read_floats(o, budget);
        const std::size_t w = v.size() / T;
        for (std::size_t t = 0; t < T; ++t) std::copy_n(v.data() + t * w, w, d.observations.data() + (t0 + t) * row + col);
        col += w;
        budget.left += v.size() * sizeof(float);  // freed again
      }
    }
    const auto a = f.read_floats(dm.actions, budget);
    d.actions.insert(d.actions.end(), a.begin(), a.end());
    if (dm.has_rewards) {
      const auto r = f.read_floats(dm.rewards, budget);
      d.rewards.insert(d.rewards.end(), r.begin(), r.end());
    }
    d.episode_lengths.push_back(static_cast<std::int64_t>(T));
  }
  return d;
}

}  // namespace clam::import
