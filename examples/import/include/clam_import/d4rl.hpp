#pragma once
// D4RL-style HDF5 (one flat file of concatenated steps): observations (N, obs_dim), actions
// (N, act_dim), rewards (N,), terminals (N,), timeouts (N,). An episode ends at a step whose
// terminal or timeout flag is set; steps after the last flag form a final episode. Only
// observations, actions and one of terminals / timeouts are required.
#include <string>

#include "hdf5_reader.hpp"
#include "imported_data.hpp"

namespace clam::import {

inline ImportedData import_d4rl(const std::string& path, const ImportOptions& opt = {}) {
  const Hdf5File f(path);
  ReadBudget budget{opt.max_bytes};
  const DatasetInfo obs = f.info("observations"), act = f.info("actions");
  if (obs.dims.size() != 2 || obs.dims[0] == 0 || obs.dims[1] == 0)
    throw DataError(f.where("observations") + ": shape " + obs.shape() + ", expected (N, obs_dim) with N, obs_dim >= 1");
  if (act.dims.size() != 2 || act.dims[1] == 0) throw DataError(f.where("actions") + ": shape " + act.shape() + ", expected (N, act_dim)");
  const std::uint64_t N = obs.dims[0];
  // A per-step vector of N entries: (N,) or (N, 1).
  auto per_step = [&](const std::string& name) {
    const DatasetInfo d = f.info(name);
    const bool ok = (d.dims.size() == 1 || (d.dims.size() == 2 && d.dims[1] == 1)) && !d.dims.empty();
    if (!ok) throw DataError(f.where(name) + ": shape " + d.shape() + ", expected (N,)");
    if (d.dims[0] != N)
      throw DataError(f.where(name) + ": " + std::to_string(d.dims[0]) + " steps, but 'observations' has " + std::to_string(N));
    return d;
  };
  if (act.dims[0] != N)
    throw DataError(f.where("actions") + ": " + std::to_string(act.dims[0]) + " steps, but 'observations' has " + std::to_string(N));
  std::vector<DatasetInfo> flags;
  for (const char* name : {"terminals", "timeouts"})
    if (f.exists(name)) flags.push_back(per_step(name));
  if (flags.empty()) throw DataError(path + ": missing datasets 'terminals' and 'timeouts' (at least one marks where episodes end)");
  const bool has_rewards = f.exists("rewards");
  const DatasetInfo rewards = has_rewards ? per_step("rewards") : DatasetInfo{};
  {  // everything the import holds at once, checked before the first allocation
    ReadBudget plan = budget;
    plan.take(N * (1 + flags.size() * Hdf5File::kFlagBytes) + (obs.count() + act.count() + (has_rewards ? N : 0)) * sizeof(float),
              path + ": " + std::to_string(N) + " steps of " + std::to_string(obs.dims[1]) + " observation and " + std::to_string(act.dims[1]) +
                  " action values");
  }
  budget.take(N, path + ": episode ends");
  std::vector<std::uint8_t> ends(N, 0);
  for (const auto& info : flags) {
    const auto flag = f.read_flags(info, budget);
    for (std::uint64_t i = 0; i < N; ++i) ends[i] |= flag[i];
  }

  ImportedData d;
  d.obs_shape = {static_cast<std::size_t>(obs.dims[1])};
  d.act_dim = static_cast<std::size_t>(act.dims[1]);
  d.observations = f.read_floats(obs, budget);
  d.actions = f.read_floats(act, budget);
  if (has_rewards) d.rewards = f.read_floats(rewards, budget);
  std::int64_t len = 0;
  for (std::uint64_t i = 0; i < N; ++i) {
    ++len;
    if (ends[i] || i + 1 == N) {
      d.episode_lengths.push_back(len);
      len = 0;
    }
  }
  d.keep_episodes(opt.max_episodes);
  return d;
}

}  // namespace clam::import
