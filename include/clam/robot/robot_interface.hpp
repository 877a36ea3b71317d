// clam/robot/robot_interface.hpp - the small interface a controller drives a robot through.
//
// The WidowX driver implements it on real servos; the MuJoCo arm implements it in simulation; a
// controller written against RobotInterface runs unchanged on both. The action is a vector whose
// size and layout each robot states (action_size(), action_layout()); the WidowX and the MuJoCo
// arm take 7 numbers, BridgeData V2 convention:
//   [0..2] delta x, y, z of the end effector, metres, base frame
//   [3..5] delta roll, pitch, yaw, radians: R_target = R_delta(droll, dpitch, dyaw) * R_current,
//          with R(r, p, y) = Rz(y) Ry(p) Rx(r) about the base axes
//   [6]    gripper opening, absolute: 0 = closed, 1 = open
// Implementations refuse an action of the wrong size and apply their safety limits to every
// action; an action may be executed partially (clamped), never beyond a limit.
#pragma once

#include <Eigen/Dense>

#include <chrono>
#include <string>

namespace clam::robot {

/// One command: action_size() numbers laid out as action_layout() says.
using Action = Eigen::VectorXd;

struct Observation {
  Eigen::VectorXd joint_positions;   // rad, arm joints in kinematic order
  Eigen::VectorXd joint_velocities;  // rad/s
  double gripper = 0;                // 0 = closed .. 1 = open
  Eigen::Vector3d ee_position = Eigen::Vector3d::Zero();  // m, base frame
  Eigen::Vector3d ee_rpy = Eigen::Vector3d::Zero();       // rad, same convention as the action
  std::chrono::steady_clock::time_point stamp{};

  /// Flat vector: [joint_positions, joint_velocities, gripper, ee_position, ee_rpy].
  Eigen::VectorXd to_vector() const {
    const Eigen::Index n = joint_positions.size(), m = joint_velocities.size();
    Eigen::VectorXd v(n + m + 7);
    v << joint_positions, joint_velocities, gripper, ee_position, ee_rpy;
    return v;
  }
  /// Length of to_vector() for `dof` joints.
  static constexpr Eigen::Index vector_size(Eigen::Index dof) { return 2 * dof + 7; }
};

class RobotInterface {
 public:
  virtual ~RobotInterface() = default;

  /// Move to the home pose (blocking) and return the observation there.
  virtual Observation reset() = 0;
  /// Current state (does not move the robot).
  virtual Observation observe() = 0;
  /// Apply one action of action_size() values, non-blocking: the motion runs until the next call.
  virtual void apply_action(const Action& action) = 0;
  /// How many numbers an action has, and what they are ("dx dy dz droll dpitch dyaw gripper").
  virtual Eigen::Index action_size() const = 0;
  virtual std::string action_layout() const = 0;
  /// A short name for logs ("widowx250s", "mujoco-wx250s").
  virtual std::string name() const = 0;
};

}  // namespace clam::robot
