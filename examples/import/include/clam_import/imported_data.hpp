#pragma once
// What an importer produces: episodes in the project's .npy layout (docs/data-format.md), ready
// to be written to a data set directory that TrajectoryDataset::load and clam-train read.
#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

#include <clam/core/error.hpp>
#include <clam/data/npy.hpp>

namespace clam::import {

struct ImportOptions {
  std::uint64_t max_bytes = std::uint64_t(8) << 30;  // memory the import may allocate for data
  std::int64_t max_episodes = 0;                      // keep the first N episodes (0: all)
};

struct ImportedData {
  std::vector<std::size_t> obs_shape;  // {obs_dim} for state vectors, {H, W, C} for frames
  std::vector<float> observations;     // (N, obs_dim) C order, for state vectors
  std::vector<std::uint8_t> frames;    // (N, H, W, C) C order, for images
  std::size_t act_dim = 0;
  std::vector<float> actions;          // (N, act_dim)
  std::vector<float> rewards;          // (N,) or empty
  std::vector<std::int64_t> episode_lengths;

  bool is_image() const { return obs_shape.size() == 3; }
  std::size_t obs_size() const {
    std::size_t n = 1;
    for (auto d : obs_shape) n *= d;
    return n;
  }
  std::size_t size() const {
    std::size_t n = 0;
    for (auto l : episode_lengths) n += static_cast<std::size_t>(l);
    return n;
  }

  // Drops every episode after the first `n` (n <= 0 keeps all).
  void keep_episodes(std::int64_t n) {
    if (n <= 0 || static_cast<std::size_t>(n) >= episode_lengths.size()) return;
    episode_lengths.resize(static_cast<std::size_t>(n));
    const std::size_t N = size();
    if (is_image())
      frames.resize(N * obs_size());
    else
      observations.resize(N * obs_size());
    actions.resize(N * act_dim);
    if (!rewards.empty()) rewards.resize(N);
  }

  // observations.npy, actions.npy, episode_lengths.npy and (when present) rewards.npy in `dir`;
  // a rewards.npy left from an earlier import into `dir` is removed.
  void write(const std::string& dir) const {
    const std::size_t N = size();
    if (N == 0 || episode_lengths.empty()) throw DataError(dir + ": nothing to write (no episodes)");
    std::filesystem::create_directories(dir);
    std::vector<std::size_t> shape{N};
    shape.insert(shape.end(), obs_shape.begin(), obs_shape.end());
    if (is_image())
      write_npy(dir + "/observations.npy", frames.data(), shape);
    else
      write_npy(dir + "/observations.npy", observations.data(), shape);
    write_npy(dir + "/actions.npy", actions.data(), {N, act_dim});
    write_npy(dir + "/episode_lengths.npy", episode_lengths.data(), {episode_lengths.size()});
    if (!rewards.empty())
      write_npy(dir + "/rewards.npy", rewards.data(), {N});
    else
      std::filesystem::remove(dir + "/rewards.npy");
  }

  std::string summary() const {
    std::string shape;
    for (auto d : obs_shape) shape += (shape.empty() ? "" : " x ") + std::to_string(d);
    return std::to_string(episode_lengths.size()) + " episodes, " + std::to_string(size()) + " steps, observations " + shape +
           (is_image() ? " uint8 frames" : " float32") + ", actions " + std::to_string(act_dim) + (rewards.empty() ? "" : ", rewards");
  }
};

}  // namespace clam::import
