#pragma once
// Generation and caching of the experiment's three data regimes per task (paper, data-split
// table): unlabeled/ (large, mixed quality), labeled/ (small, play / random / medium, no
// expert), expert/ (small, expert only). Layout per docs/data-format.md:
//
//   <root>/<task>/meta.txt                   key = value: config hash, dims, reference scores
//   <root>/<task>/{unlabeled,labeled,expert}/{observations,episode_lengths,actions,rewards}.npy
//   <root>/<task>/{unlabeled,labeled,expert}/frames.npy   only with DataConfig::frames: uint8
//                                            (N, H, W, 3), row t = observation t seen by the camera
//   <root>/<task>/ars.txt                    locomotion only: the cached ARS training run
//
// meta.txt is written last; a missing meta.txt, another version or config hash, or a missing
// .npy file make the directory stale and it is regenerated. Every episode has its own seed, so
// the files are identical for any thread count.
#include <cstdint>
#include <filesystem>
#include <iosfwd>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include "clam_mujoco/ars.hpp"
#include "clam_mujoco/evaluate.hpp"
#include "clam_mujoco/tasks.hpp"

namespace clam::mujoco {

// Version history: 1 first release; 2 random numbers from clam::Rng (other streams than
// clam_mujoco's former generator, so every data set changed), optional frames.npy.
inline constexpr int kDataFormatVersion = 2;
inline constexpr const char* kRegimes[] = {"unlabeled", "labeled", "expert"};

/// Fractions of episodes per behaviour (normalised when used).
struct BehaviourMix {
  double random = 0, play = 0, medium = 0, expert = 0;
  double of(Behaviour b) const;
};

struct DataConfig {
  int unlabeled_episodes = 200;
  int labeled_episodes = 50;
  int expert_episodes = 20;
  BehaviourMix unlabeled_mix{0.10, 0.20, 0.35, 0.35};
  BehaviourMix labeled_mix{0.30, 0.40, 0.30, 0.0};  ///< no expert: the paper's regime (the expertise ablation adds some)
  int locomotion_steps = 250;   ///< episode length of hopper / halfcheetah
  int manipulation_steps = 0;   ///< 0: task default (100; place-in-bin 150)
  int reference_rollouts = 50;  ///< rollouts per behaviour for the reference scores
  ArsConfig hopper_ars = default_ars("hopper");
  ArsConfig halfcheetah_ars = default_ars("halfcheetah");
  std::uint64_t seed = 20250101;
  int threads = 0;  ///< 0 = all cores; never changes the data
  /// Also write frames.npy beside the states: every observation rendered from the task's camera
  /// (docs/experiments.md, Rendering), uint8 RGB of this size. Unset (the default at both
  /// scales): states only, so the state experiment does not pay for rendering.
  std::optional<FrameSize> frames;

  /// Small scale (same as DataConfig{}): all six tasks in about 2-3 minutes on 2 cores.
  static DataConfig defaults() { return DataConfig{}; }
  /// ARS settings of the default scale (published V2-t hyper-parameters, horizon 250).
  static ArsConfig default_ars(std::string_view task);
  /// The paper's data-split table: 1000 / 50 / 20 trajectories, 1000-step locomotion episodes.
  static DataConfig paper();

  TaskOptions task_options() const;
  const ArsConfig& ars_for(std::string_view task) const;
  /// Canonical description of everything that changes the data for `task` (threads excluded);
  /// its hash is the staleness key.
  std::string describe(std::string_view task) const;
  /// Throws std::invalid_argument naming the bad field.
  void validate() const;
};

struct BehaviourStats {
  int episodes = 0;
  long transitions = 0;
  double mean_return = 0.0;
  double success_rate = 0.0;
};

struct RegimeSummary {
  int episodes = 0;
  long transitions = 0;
  std::map<std::string, BehaviourStats> by_behaviour;
};

struct TaskData {
  std::filesystem::path dir;
  std::string task;
  int obs_dim = 0, act_dim = 0, max_episode_steps = 0;
  ReferenceScores reference;                          ///< random / expert, for normalisation
  std::map<std::string, BehaviourStats> behaviours;   ///< reference rollouts of each behaviour
  std::map<std::string, RegimeSummary> regimes;       ///< unlabeled / labeled / expert
  std::string expert_description;
  std::string config_hash;
  std::optional<FrameSize> frames;  ///< size of each regime's frames.npy; unset: states only
  double generation_seconds = 0.0;
  bool regenerated = false;
};

/// Return the task's data under root/<task>, (re)generating it if missing or stale.
/// Progress goes to `log` (may be null).
TaskData ensure_task_data(std::string_view task, const std::filesystem::path& root,
                          const DataConfig& cfg, std::ostream* log);

/// Read root/<task>/meta.txt. Returns nullopt if missing or not matching `cfg` (stale).
/// Throws std::runtime_error naming the file and field if it is malformed.
std::optional<TaskData> load_task_data(std::string_view task, const std::filesystem::path& root,
                                       const DataConfig& cfg);

/// Read a meta.txt without a staleness check (for tools that only need reference scores).
TaskData read_task_meta(const std::filesystem::path& task_dir);

/// Hex FNV-1a hash of DataConfig::describe(task).
std::string config_hash(const DataConfig& cfg, std::string_view task);

}  // namespace clam::mujoco
