#pragma once
// Policy evaluation: n rollouts, one env (and one policy instance) per worker thread; state
// policies, or image policies that also get the task camera's frame each step.
// Rollout i always uses env seed mix_seed(seed, 2i) and policy seed mix_seed(seed, 2i+1), so
// the result is the same for any thread count.
#include <cstdint>
#include <functional>
#include <span>
#include <string>
#include <vector>

#include "clam_mujoco/env.hpp"
#include "clam_mujoco/policies.hpp"

namespace clam::mujoco {

/// Stateless policy callback: observation -> action. Called concurrently from several threads
/// unless evaluate() is given threads = 1.
using PolicyFn = std::function<void(std::span<const float> obs, std::span<float> action)>;

struct EvalResult {
  std::vector<double> returns;
  std::vector<std::uint8_t> successes;  ///< 1 if the success test held at any step
  std::vector<int> lengths;
  double mean_return() const;
  double std_return() const;
  double success_rate() const;
  double mean_length() const;
};

/// Reference returns of the project's own random and expert policies (stored with the data).
struct ReferenceScores {
  Scoring scoring = Scoring::normalized_return;
  double random_return = 0.0, expert_return = 1.0;
  double random_success = 0.0, expert_success = 1.0;
  /// (R - R_random) / (R_expert - R_random); throws if the references coincide.
  double normalize(double ret) const;
  /// The task's headline score: normalised return, or success rate for manipulation.
  double score(const EvalResult& r) const;
};

/// Evaluate a policy made per worker thread by `make_policy` (for stateful policies).
EvalResult evaluate(const EnvFactory& make_env, const PolicyFactory& make_policy, int n_rollouts,
                    std::uint64_t seed, int threads = 0);

/// Evaluate a policy callback (must be thread-safe unless threads = 1).
EvalResult evaluate(const EnvFactory& make_env, const PolicyFn& policy, int n_rollouts,
                    std::uint64_t seed, int threads = 0);

/// Evaluate an image policy: every step the env renders the current state from the task's
/// camera at `frames` (as in frames.npy) and the policy gets that frame with the state. Same
/// seeds as the state-only evaluate(), so a policy that ignores the frame scores the same.
EvalResult evaluate(const EnvFactory& make_env, const ImagePolicyFactory& make_policy, FrameSize frames,
                    int n_rollouts, std::uint64_t seed, int threads = 0);

/// Run one episode; returns {return, success, length}. Used by evaluate() and the data generator.
struct EpisodeStats {
  double ret = 0.0;
  bool success = false;
  int length = 0;
};
EpisodeStats run_episode(Env& env, Policy& policy, std::uint64_t env_seed, std::uint64_t policy_seed,
                         std::vector<float>* observations = nullptr,
                         std::vector<float>* actions = nullptr, std::vector<float>* rewards = nullptr);
/// One episode of an image policy, rendering `frames` every step.
EpisodeStats run_episode(Env& env, ImagePolicy& policy, FrameSize frames, std::uint64_t env_seed,
                         std::uint64_t policy_seed);

}  // namespace clam::mujoco
