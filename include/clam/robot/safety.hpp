// clam/robot/safety.hpp - the safety rules the WidowX driver enforces on everything it sends:
// joint limits, a workspace box, a maximum joint step per command, a watchdog, and a SIGINT/SIGTERM
// helper so that a stopped program leaves the arm with torque off.
//
// The rules live in the driver, not in the controller: a controller bug (NaN, a huge delta, a hang)
// must not reach the servos.
#pragma once

#include <clam/robot/errors.hpp>

#include <Eigen/Dense>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cerrno>
#include <csignal>
#include <cstdio>
#include <string>
#include <string_view>
#include <vector>

namespace clam::robot {

/// What to do with a goal outside a limit.
enum class LimitPolicy {
  clamp,   // send the nearest goal inside the limit
  refuse,  // throw SafetyViolation and send nothing
};

/// What the driver does when the watchdog expires or a servo reports a hardware error.
enum class FaultAction {
  hold_position,   // goal := present position on every joint, torque stays on
  disable_torque,  // all servos limp (the arm falls under gravity: only where that is safe)
};

/// Axis-aligned box (base frame) for the end effector, plus a minimum distance from the waist
/// axis so the gripper never reaches into the base.
struct WorkspaceLimits {
  Eigen::Vector3d min{0.05, -0.45, 0.03};
  Eigen::Vector3d max{0.55, 0.45, 0.65};
  double min_radius = 0.10;  // m, horizontal distance from the z axis

  bool contains(const Eigen::Vector3d& p, double tolerance = 0.0) const {
    if (!p.allFinite()) return false;
    for (int i = 0; i < 3; ++i)
      if (p[i] < min[i] - tolerance || p[i] > max[i] + tolerance) return false;
    return std::hypot(p.x(), p.y()) >= min_radius - tolerance;
  }

  /// Nearest point inside (box clamp, then pushed out of the minimum radius).
  Eigen::Vector3d clamp(const Eigen::Vector3d& p) const {
    Eigen::Vector3d q = p.cwiseMax(min).cwiseMin(max);
    const double r = std::hypot(q.x(), q.y());
    if (r < min_radius) {
      // Push radially; straight ahead (+x) if exactly on the axis.
      const double cx = r > 1e-9 ? q.x() / r : 1.0, cy = r > 1e-9 ? q.y() / r : 0.0;
      q.x() = cx * min_radius;
      q.y() = cy * min_radius;
      q = q.cwiseMax(min).cwiseMin(max);
    }
    return q;
  }

  /// How far outside (sum over the violated constraints, m); 0 inside.
  double violation(const Eigen::Vector3d& p) const {
    double v = 0;
    for (int i = 0; i < 3; ++i) v += std::max(0.0, min[i] - p[i]) + std::max(0.0, p[i] - max[i]);
    return v + std::max(0.0, min_radius - std::hypot(p.x(), p.y()));
  }

  std::string describe(const Eigen::Vector3d& p) const {
    char buf[256];
    std::snprintf(buf, sizeof buf,
                  "end effector (%.4f, %.4f, %.4f) m is outside the workspace x [%.3f, %.3f] y [%.3f, %.3f] "
                  "z [%.3f, %.3f], radius >= %.3f",
                  p.x(), p.y(), p.z(), min.x(), max.x(), min.y(), max.y(), min.z(), max.z(), min_radius);
    return buf;
  }
};

/// The safety configuration of a driver.
struct SafetyConfig {
  LimitPolicy joint_policy = LimitPolicy::clamp;
  LimitPolicy workspace_policy = LimitPolicy::clamp;
  /// Goals stay this far inside the joint limits (rad).
  double joint_margin = 0.02;
  /// Largest change of any joint goal between two consecutive commands (rad). At 5 Hz, 0.1 rad is
  /// 0.5 rad/s; joint-space moves (reset) are streamed in steps of this size too.
  double max_joint_step = 0.10;
  /// A goal never leads the measured position by more than this (rad): a blocked joint does not
  /// wind up a large goal that it would jump to once free.
  double max_tracking_error = 0.35;
  /// Largest Cartesian action accepted per command; larger ones are scaled down (clamp) or refused.
  double max_action_translation = 0.05;  // m
  double max_action_rotation = 0.30;     // rad
  WorkspaceLimits workspace;
  /// apply_action() must be called at least this often once motion started, or the driver holds.
  std::chrono::milliseconds watchdog_timeout{1000};
  FaultAction on_watchdog = FaultAction::hold_position;
  FaultAction on_hardware_error = FaultAction::disable_torque;
  FaultAction on_shutdown_signal = FaultAction::disable_torque;
  /// Shadow servo and its primary must agree within this (rad), else hardware error handling.
  double shadow_tolerance = 0.10;
  /// While torque is on, every joint is checked on every state read (each command and the monitor's
  /// health poll): a joint further than this from its goal for `following_error_checks` reads in a
  /// row is not following (limp, blocked, pushed). Above max_tracking_error, which bounds how far a
  /// goal may lead.
  double max_following_error = 0.45;  // rad
  int following_error_checks = 3;
  /// A joint measured beyond its limits by more than this (rad) is a fault.
  double limit_tolerance = 0.05;
  /// Reaction to a joint fault (beyond limits, not following, torque found off).
  FaultAction on_joint_fault = FaultAction::disable_torque;
};

/// Joint limits with names, a safety margin, and a per-command step bound.
class JointLimiter {
 public:
  JointLimiter() = default;
  JointLimiter(std::vector<std::string> names, Eigen::VectorXd lower, Eigen::VectorXd upper, double margin,
               double max_step, LimitPolicy policy)
      : names_(std::move(names)), lower_(lower.array() + margin), upper_(upper.array() - margin),
        max_step_(max_step), step_bounds_(Eigen::VectorXd::Constant(lower.size(), max_step)), policy_(policy) {
    if (lower_.size() != upper_.size() || static_cast<std::size_t>(lower_.size()) != names_.size())
      throw clam::ConfigError("JointLimiter: names, lower and upper limits differ in size");
    for (Eigen::Index i = 0; i < lower_.size(); ++i)
      if (!(lower_[i] < upper_[i]))
        throw clam::ConfigError("JointLimiter: joint " + names_[static_cast<std::size_t>(i)] + " has no room between limits " +
                                    std::to_string(lower_[i]) + " and " + std::to_string(upper_[i]) +
                                    " rad after a margin of " + std::to_string(margin));
    if (!(max_step > 0)) throw clam::ConfigError("JointLimiter: max_step must be > 0, got " + std::to_string(max_step));
  }

  /// True if every joint is inside the (margin-shrunk) limits, with `tolerance` to spare.
  bool contains(const Eigen::VectorXd& q, double tolerance = 0.0) const {
    if (q.size() != lower_.size() || !q.allFinite()) return false;
    return ((q.array() >= lower_.array() - tolerance) && (q.array() <= upper_.array() + tolerance)).all();
  }

  /// Apply the limits to a proposed goal: NaN/inf and wrong sizes are always refused; a joint
  /// outside its limit is clamped or refused by policy.
  Eigen::VectorXd limit(const Eigen::VectorXd& proposed) const {
    check_shape(proposed);
    Eigen::VectorXd q = proposed;
    for (Eigen::Index i = 0; i < q.size(); ++i) {
      if (q[i] >= lower_[i] && q[i] <= upper_[i]) continue;
      if (policy_ == LimitPolicy::refuse)
        throw SafetyViolation("goal for joint " + names_[static_cast<std::size_t>(i)] + " = " + std::to_string(q[i]) +
                              " rad is outside its limits [" + std::to_string(lower_[i]) + ", " +
                              std::to_string(upper_[i]) + "] (policy: refuse; nothing sent)");
      q[i] = std::clamp(q[i], lower_[i], upper_[i]);
    }
    return q;
  }

  /// Move from `previous` toward `goal` by at most max_step on any joint, scaling all joints alike
  /// so the direction of motion is kept.
  Eigen::VectorXd step(const Eigen::VectorXd& previous, const Eigen::VectorXd& goal) const {
    return step(previous, goal, max_step_);
  }
  /// Same with a smaller bound (streamed moves); never larger than any joint's step bound.
  Eigen::VectorXd step(const Eigen::VectorXd& previous, const Eigen::VectorXd& goal, double bound) const {
    check_shape(previous);
    check_shape(goal);
    const Eigen::VectorXd d = goal - previous;
    double scale = 1.0;  // the largest fraction of the move that keeps every joint within its bound
    for (Eigen::Index i = 0; i < d.size(); ++i) {
      const double b = std::min(bound, step_bounds_[i]);
      if (std::abs(d[i]) > b) scale = std::min(scale, b / std::abs(d[i]));
    }
    if (scale >= 1.0) return goal;
    return previous + d * scale;
  }

  /// Per-joint step bounds (rad per command), each capped at max_step(): a joint whose servo is
  /// slower gets a smaller one. The joints still move together, scaled by the tightest bound.
  void set_step_bounds(const Eigen::VectorXd& bounds) {
    if (bounds.size() != lower_.size())
      throw clam::ConfigError("JointLimiter: " + std::to_string(bounds.size()) + " step bounds for " + std::to_string(lower_.size()) + " joints");
    for (Eigen::Index i = 0; i < bounds.size(); ++i)
      if (!(bounds[i] > 0))
        throw clam::ConfigError("JointLimiter: step bound of joint " + names_[static_cast<std::size_t>(i)] + " must be > 0, got " +
                                    std::to_string(bounds[i]));
    step_bounds_ = bounds.cwiseMin(max_step_);
  }
  const Eigen::VectorXd& step_bounds() const noexcept { return step_bounds_; }

  /// limit() then step(): the goal to send this command.
  Eigen::VectorXd filter(const Eigen::VectorXd& previous, const Eigen::VectorXd& proposed) const {
    return step(previous, limit(proposed));
  }

  const Eigen::VectorXd& lower() const noexcept { return lower_; }
  const Eigen::VectorXd& upper() const noexcept { return upper_; }
  double max_step() const noexcept { return max_step_; }
  LimitPolicy policy() const noexcept { return policy_; }
  const std::vector<std::string>& names() const noexcept { return names_; }

 private:
  void check_shape(const Eigen::VectorXd& q) const {
    if (q.size() != lower_.size())
      throw SafetyViolation("joint goal has " + std::to_string(q.size()) + " values, the arm has " +
                            std::to_string(lower_.size()) + " joints");
    for (Eigen::Index i = 0; i < q.size(); ++i)
      if (!std::isfinite(q[i]))
        throw SafetyViolation("goal for joint " + names_[static_cast<std::size_t>(i)] + " is not a finite number (" +
                              std::to_string(q[i]) + "); nothing sent");
  }

  std::vector<std::string> names_;
  Eigen::VectorXd lower_, upper_;
  double max_step_ = 0.1;
  Eigen::VectorXd step_bounds_;
  LimitPolicy policy_ = LimitPolicy::clamp;
};

/// Expires when kick() has not been called for `timeout`. Disarmed until the first kick.
class Watchdog {
 public:
  using clock = std::chrono::steady_clock;
  explicit Watchdog(clock::duration timeout = std::chrono::seconds(1)) : timeout_(timeout) {}

  void kick(clock::time_point now = clock::now()) noexcept {
    last_.store(now.time_since_epoch().count(), std::memory_order_release);
    armed_.store(true, std::memory_order_release);
  }
  void disarm() noexcept { armed_.store(false, std::memory_order_release); }
  bool armed() const noexcept { return armed_.load(std::memory_order_acquire); }
  bool expired(clock::time_point now = clock::now()) const noexcept {
    if (!armed()) return false;
    const clock::time_point last{clock::duration(last_.load(std::memory_order_acquire))};
    return now - last > timeout_;
  }
  clock::duration timeout() const noexcept { return timeout_; }

 private:
  clock::duration timeout_;
  std::atomic<clock::rep> last_{0};
  std::atomic<bool> armed_{false};
};

/// Installs SIGINT/SIGTERM handlers that only record the signal (all a handler may safely do);
/// the driver's monitor thread sees it and turns torque off even if the main loop is stuck.
/// SA_RESETHAND: a second Ctrl-C gets the default action and kills the program.
/// Restores the previous handlers when destroyed. One guard at a time per process.
class ShutdownSignalGuard {
 public:
  ShutdownSignalGuard() {
    signal_number().store(0);
    struct sigaction sa {};
    sa.sa_handler = &ShutdownSignalGuard::handler;
    sigemptyset(&sa.sa_mask);
    sa.sa_flags = SA_RESETHAND;
    if (::sigaction(SIGINT, &sa, &old_int_) != 0 || ::sigaction(SIGTERM, &sa, &old_term_) != 0)
      throw clam::Error("ShutdownSignalGuard: sigaction failed: " + std::error_code(errno, std::generic_category()).message());
  }
  ShutdownSignalGuard(const ShutdownSignalGuard&) = delete;
  ShutdownSignalGuard& operator=(const ShutdownSignalGuard&) = delete;
  ~ShutdownSignalGuard() {
    ::sigaction(SIGINT, &old_int_, nullptr);
    ::sigaction(SIGTERM, &old_term_, nullptr);
  }

  /// Whether SIGINT/SIGTERM arrived (any guard, process-wide).
  static bool requested() noexcept { return signal_number().load() != 0; }
  /// The signal received, 0 if none.
  static int signal() noexcept { return signal_number().load(); }
  /// Ask for shutdown from code (same path as a signal; used by tests and by "stop" buttons).
  static void request(int sig = SIGTERM) noexcept { signal_number().store(sig); }
  static void clear() noexcept { signal_number().store(0); }

 private:
  static std::atomic<int>& signal_number() noexcept {
    static std::atomic<int> s{0};
    static_assert(std::atomic<int>::is_always_lock_free, "signal flag must be lock-free");
    return s;
  }
  static void handler(int sig) { signal_number().store(sig); }

  struct sigaction old_int_ {};
  struct sigaction old_term_ {};
};

}  // namespace clam::robot
