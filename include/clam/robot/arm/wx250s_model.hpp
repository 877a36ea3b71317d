// clam/robot/arm/wx250s_model.hpp - the fixed facts of the WidowX 250 6-DOF (wx250s): joints, servo IDs,
// joint limits and the tick <-> radian conversion.
#pragma once

#include <clam/robot/errors.hpp>
#include <clam/robot/protocol/control_table.hpp>

#include <array>
#include <cmath>
#include <cstdint>
#include <limits>
#include <stdexcept>
#include <string>
#include <string_view>

namespace clam::robot {

inline constexpr double pi = 3.14159265358979323846;

struct JointSpec {
  std::string_view name;
  std::uint8_t id;     // the servo that is commanded
  int shadow_id;       // second servo on the same joint (Secondary ID = id, reversed); -1 if none
  double lower;        // rad
  double upper;        // rad
};

/// Arm joints in kinematic order, then the gripper. Limits from the wx250s description.
inline constexpr std::array<JointSpec, 6> wx250s_arm_joints = {{
    {"waist", 1, -1, -pi, pi},
    {"shoulder", 2, 3, -1.885, 1.990},
    {"elbow", 4, 5, -2.148, 1.604},
    {"forearm_roll", 6, -1, -pi, pi},
    {"wrist_angle", 7, -1, -1.746, 2.146},
    {"wrist_rotate", 8, -1, -pi, pi},
}};
inline constexpr JointSpec wx250s_gripper_joint = {"gripper", 9, -1, -pi, pi};
inline constexpr std::size_t wx250s_arm_dof = wx250s_arm_joints.size();

/// Fingers travel 15..37 mm each (per finger, from the gripper centre).
inline constexpr double wx250s_finger_min_m = 0.015;
inline constexpr double wx250s_finger_max_m = 0.037;

/// The arm's action (RobotInterface): 7 numbers, BridgeData V2 convention (robot_interface.hpp).
inline constexpr long wx250s_action_size = 7;
inline constexpr const char* wx250s_action_layout = "dx dy dz droll dpitch dyaw gripper";

/// Every servo ID on the arm: the 7 commanded ones and the 2 shadows.
inline constexpr std::array<std::uint8_t, 9> wx250s_all_ids = {1, 2, 3, 4, 5, 6, 7, 8, 9};
/// The servos that are sent goals: the six arm joints' in kinematic order, then the gripper.
inline constexpr std::array<std::uint8_t, 6> wx250s_arm_ids = {1, 2, 4, 6, 7, 8};
inline constexpr std::array<std::uint8_t, 7> wx250s_commanded_ids = {1, 2, 4, 6, 7, 8, 9};
/// The shadows, their primaries (their Secondary ID) and the arm joint they share.
inline constexpr std::array<std::uint8_t, 2> wx250s_shadow_ids = {3, 5};
inline constexpr std::array<std::uint8_t, 2> wx250s_shadow_primaries = {2, 4};
inline constexpr std::array<long, 2> wx250s_shadow_joints = {1, 2};

/// rad = (tick - 2048) * 2 pi / 4096
inline constexpr double ticks_to_rad(std::int32_t ticks) noexcept {
  return static_cast<double>(ticks - tick_center) / ticks_per_rad;
}

/// Nearest tick for an angle. std::domain_error for NaN/inf or an angle beyond +-1000 turns (which
/// would overflow the 32-bit register) - such a value must never reach a servo.
inline std::int32_t rad_to_ticks(double rad) {
  if (!std::isfinite(rad) || std::abs(rad) > 1000.0 * 2.0 * pi)
    throw SafetyViolation("joint angle " + std::to_string(rad) + " rad cannot be converted to servo ticks; nothing sent");
  return static_cast<std::int32_t>(std::lround(rad * ticks_per_rad)) + tick_center;
}

/// Name of the joint driven by a servo ID ("shoulder_shadow" for ID 3), for messages.
inline std::string wx250s_servo_name(std::uint8_t id) {
  for (const auto& j : wx250s_arm_joints) {
    if (j.id == id) return std::string(j.name);
    if (j.shadow_id == id) return std::string(j.name) + "_shadow";
  }
  if (id == wx250s_gripper_joint.id) return std::string(wx250s_gripper_joint.name);
  return "servo " + std::to_string(id);
}

}  // namespace clam::robot
