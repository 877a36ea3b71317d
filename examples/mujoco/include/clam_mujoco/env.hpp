#pragma once
// The environment interface shared by the data generator, the evaluator and run-time policies.
#include <cstdint>
#include <functional>
#include <memory>
#include <span>
#include <string>
#include <string_view>
#include <vector>

namespace clam::mujoco {

/// Outcome of one control step.
struct StepResult {
  double reward = 0.0;
  bool terminated = false;  ///< the task ended (fell over, or succeeded when the task stops on success)
  bool truncated = false;   ///< the time limit max_episode_steps() was reached
  bool success = false;     ///< the task's success test holds in the new state (manipulation)
  bool done() const noexcept { return terminated || truncated; }
};

/// Size of a rendered RGB frame (uint8, height x width x 3).
struct FrameSize {
  int width = 64, height = 64;
  std::size_t bytes() const noexcept {
    return static_cast<std::size_t>(width) * static_cast<std::size_t>(height) * 3;
  }
  bool operator==(const FrameSize&) const = default;
};

/// How a task is scored in evaluation.
enum class Scoring { normalized_return, success_rate };

/// A continuous-control episodic environment.
///
/// Contract: after reset(seed) the whole trajectory is a deterministic function of the seed and
/// the actions (bitwise, on one machine and build). Actions outside [action_low, action_high]
/// are clipped. step() after an episode has ended throws std::logic_error.
class Env {
 public:
  virtual ~Env() = default;

  virtual std::string_view name() const = 0;
  virtual int obs_dim() const = 0;
  virtual int act_dim() const = 0;
  virtual std::span<const float> action_low() const = 0;
  virtual std::span<const float> action_high() const = 0;
  virtual int max_episode_steps() const = 0;
  virtual Scoring scoring() const = 0;

  virtual void reset(std::uint64_t seed) = 0;
  virtual StepResult step(std::span<const float> action) = 0;
  /// Write the current observation into out (out.size() must equal obs_dim()).
  virtual void observation(std::span<float> out) const = 0;
  /// Steps taken since the last reset.
  virtual int elapsed_steps() const = 0;

  /// Render the current state from the task's camera into `out`: width * height * 3 bytes,
  /// RGB, top row first (uint8 HWC, the layout of frames.npy). Throws std::runtime_error when
  /// rendering is unavailable (e.g. no EGL), naming the reason.
  virtual void render(int width, int height, std::span<std::uint8_t> out) = 0;
  /// The same into a fresh vector (allocates; not for inner loops).
  std::vector<std::uint8_t> render(int width, int height) {
    std::vector<std::uint8_t> rgb(static_cast<std::size_t>(width < 0 ? 0 : width) *
                                  static_cast<std::size_t>(height < 0 ? 0 : height) * 3);
    render(width, height, rgb);
    return rgb;
  }

  /// Convenience: the observation as a fresh vector (allocates; not for inner loops).
  std::vector<float> observe() const {
    std::vector<float> o(static_cast<std::size_t>(obs_dim()));
    observation(o);
    return o;
  }
};

/// Creates a fresh, independent environment; called once per worker thread.
using EnvFactory = std::function<std::unique_ptr<Env>()>;

}  // namespace clam::mujoco
