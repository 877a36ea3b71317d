// clam/robot/arm/joint_monitor.hpp - the joint state the driver reads, and the check it makes on
// every read while torque is on: a joint beyond its limits, or one that does not follow its goal
// (limp, blocked, pushed), is a fault naming the joint.
#pragma once

#include <clam/robot/arm/servo_limits.hpp>
#include <clam/robot/arm/wx250s_kinematics.hpp>
#include <clam/robot/arm/wx250s_model.hpp>
#include <clam/robot/safety.hpp>

#include <array>
#include <chrono>
#include <cmath>
#include <optional>
#include <string>

namespace clam::robot {

/// Raw joint state as read from the servos.
struct JointState {
  Joints6 position = Joints6::Zero();  // rad
  Joints6 velocity = Joints6::Zero();  // rad/s
  double gripper_position = 0;         // gripper servo angle, rad
  double gripper_velocity = 0;
  std::array<double, 2> shadow_position{};  // IDs 3 and 5, rad
  std::chrono::steady_clock::time_point stamp{};
};

/// Counts, per joint, the reads in a row on which it was further than max_following_error from its
/// goal; one read is a single observation, so a joint must miss its goal on several reads to fault.
class JointMonitor {
 public:
  /// The fault found on this read, if any ("joint wrist_angle (servo ID 7) is not following ...").
  std::optional<std::string> check(const JointState& js, const Joints6& goal, const ArmLimits& L, const SafetyConfig& S) {
    for (std::size_t i = 0; i < 6; ++i) {
      const auto j = static_cast<Eigen::Index>(i);
      const double q = js.position[j];
      if (q < L.lower[j] - S.limit_tolerance || q > L.upper[j] + S.limit_tolerance)
        return label(i) + " is at " + std::to_string(q) + " rad, beyond its limits [" + std::to_string(L.lower[j]) + ", " +
               std::to_string(L.upper[j]) + "] rad";
      const double err = std::abs(q - goal[j]);
      misses_[i] = err > S.max_following_error ? misses_[i] + 1 : 0;
      if (misses_[i] >= S.following_error_checks)
        return label(i) + " is not following its goal: at " + std::to_string(q) + " rad, goal " + std::to_string(goal[j]) + " rad, " +
               std::to_string(err) + " rad away for " + std::to_string(misses_[i]) + " reads in a row (max_following_error " +
               std::to_string(S.max_following_error) + "): limp, blocked or pushed";
    }
    return std::nullopt;
  }

  /// Start counting afresh (torque on, fault cleared: the goal was re-anchored at the present pose).
  void reset() noexcept { misses_.fill(0); }

  static std::string label(std::size_t joint) {
    return "joint " + std::string(wx250s_arm_joints[joint].name) + " (servo ID " + std::to_string(wx250s_arm_joints[joint].id) + ")";
  }

 private:
  std::array<int, 6> misses_{};
};

}  // namespace clam::robot
