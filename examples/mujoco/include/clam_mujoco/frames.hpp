#pragma once
// Frames for recorded episodes: each episode is replayed from its env seed with its recorded
// actions (a trajectory is a deterministic function of both), every state is rendered from the
// task's camera, and the frames are appended to one .npy file in episode order:
// uint8 (N, height, width, 3), row t showing observation t.
//
// Rendering is the expensive part (hundreds of frames per second per core against tens of
// thousands of physics steps), so episodes are rendered in parallel, one env and one EGL
// context per thread, and written in order as they complete; at most a few episodes per
// thread are held in memory, so paper-scale sets (the cheetah's: 1.07M frames, 13 GB) stream to
// disk.
// The file is the same for any thread count.
#include <cstdint>
#include <filesystem>
#include <functional>
#include <span>

#include "clam_mujoco/env.hpp"

namespace clam::mujoco {

/// One recorded episode: where it started and what was done (actions as the env applied them).
struct RecordedEpisode {
  std::uint64_t env_seed = 0;
  std::span<const float> observations;  ///< length x obs_dim, to check the replay against
  std::span<const float> actions;       ///< length x act_dim
};

/// Write `file` (.npy, uint8, (total length, size.height, size.width, 3)). Throws
/// std::runtime_error if rendering is unavailable, a replayed observation differs from the
/// recorded one (the env is not deterministic), or the file cannot be written. `on_episode` (may
/// be empty) is called with each episode's length once its frames are written.
void write_frames_npy(const std::filesystem::path& file, std::span<const RecordedEpisode> episodes,
                      const EnvFactory& make_env, FrameSize size, int threads,
                      const std::function<void(long frames)>& on_episode = {});

}  // namespace clam::mujoco
