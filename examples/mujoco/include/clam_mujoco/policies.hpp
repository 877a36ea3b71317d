#pragma once
// Behaviour policies for data generation and the project's reference policies for evaluation:
//   random      uniform actions in the bounds
//   play        task-agnostic: Ornstein-Uhlenbeck actions (locomotion); smoothly moving random
//               end-effector waypoints, some near objects, random gripper (manipulation)
//   medium      an intermediate ARS iterate (locomotion); the scripted expert with heavy noise and
//               lapses (manipulation)
//   expert      the final / best ARS policy (locomotion); a closed-loop scripted controller on
//               the observation (manipulation)
#include <cstdint>
#include <functional>
#include <memory>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include <clam/core/rng.hpp>

#include "clam_mujoco/env.hpp"

namespace clam::mujoco {

class WidowXEnv;

/// A (possibly stateful, possibly stochastic) policy. reset() starts an episode; act() must not
/// allocate. One instance per thread: policies are not thread-safe.
class Policy {
 public:
  virtual ~Policy() = default;
  virtual void reset(std::uint64_t seed) = 0;
  virtual void act(std::span<const float> obs, std::span<float> action) = 0;
};
using PolicyFactory = std::function<std::unique_ptr<Policy>()>;

/// A policy that sees the task camera's picture as well as the state, every step (image-based
/// methods; evaluate() renders in the closed loop). reset() starts an episode; act() must not
/// allocate. One instance per thread.
class ImagePolicy {
 public:
  virtual ~ImagePolicy() = default;
  virtual void reset(std::uint64_t seed) = 0;
  /// `frame`: the current state from the task's camera, FrameSize::bytes() bytes of RGB, uint8,
  /// height x width x 3, top row first (one row of frames.npy); valid during the call only.
  virtual void act(std::span<const float> state, std::span<const std::uint8_t> frame,
                   std::span<float> action) = 0;
};
using ImagePolicyFactory = std::function<std::unique_ptr<ImagePolicy>()>;

class RandomPolicy final : public Policy {
 public:
  RandomPolicy(std::span<const float> low, std::span<const float> high);
  explicit RandomPolicy(const Env& env) : RandomPolicy(env.action_low(), env.action_high()) {}
  void reset(std::uint64_t seed) override { rng_.reseed(seed); }
  void act(std::span<const float> obs, std::span<float> action) override;

 private:
  std::vector<float> low_, high_;
  Rng rng_;
};

/// Temporally correlated exploration: x += theta (mu - x) + sigma N(0,1), clipped to bounds.
class OrnsteinUhlenbeckPolicy final : public Policy {
 public:
  OrnsteinUhlenbeckPolicy(const Env& env, double theta = 0.15, double sigma = 0.25);
  void reset(std::uint64_t seed) override;
  void act(std::span<const float> obs, std::span<float> action) override;

 private:
  std::vector<float> low_, high_;
  std::vector<double> x_;
  double theta_, sigma_;
  Rng rng_;
};

/// Parameters of a linear policy on normalised observations: a = clip(W (o - mean) / std).
struct LinearPolicyParams {
  int obs_dim = 0, act_dim = 0;
  std::vector<double> weights;  ///< act_dim x obs_dim, row-major
  std::vector<double> mean, std;
};

/// The ARS policy class; optional Gaussian action noise (for data diversity).
class LinearPolicy final : public Policy {
 public:
  LinearPolicy(LinearPolicyParams params, std::span<const float> low, std::span<const float> high,
               double action_noise = 0.0);
  void reset(std::uint64_t seed) override { rng_.reseed(seed); }
  void act(std::span<const float> obs, std::span<float> action) override;
  const LinearPolicyParams& params() const noexcept { return p_; }

 private:
  LinearPolicyParams p_;
  std::vector<float> low_, high_;
  std::vector<double> inv_std_;
  double noise_;
  Rng rng_;
};

/// How a scripted manipulation controller is perturbed.
struct ScriptStyle {
  double noise = 0.1;        ///< std of Gaussian noise added to each action dimension
  double lapse_prob = 0.0;   ///< per step probability of starting a lapse (random actions)
  int lapse_steps = 8;       ///< lapse length
  double offset = 0.0;       ///< std (m) of a per-episode error in where it aims
  static ScriptStyle expert() { return {0.1, 0.0, 8, 0.0}; }
  static ScriptStyle medium() { return {0.35, 0.06, 10, 0.02}; }
};

/// The closed-loop scripted controller for a WidowX task (uses only the observation).
std::unique_ptr<Policy> make_widowx_script(const WidowXEnv& env, ScriptStyle style);

/// Task-agnostic play for the WidowX tasks: random waypoints (half of them near points of
/// interest, e.g. objects), varying speed, OU jitter, random gripper open/close.
std::unique_ptr<Policy> make_widowx_play(const WidowXEnv& env);

}  // namespace clam::mujoco
