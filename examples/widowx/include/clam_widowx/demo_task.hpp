// clam_widowx/demo_task.hpp - the demo task of clam-widowx-demo-policy and the controllers that
// collect its data, written against robot::Observation / robot::Action only (so they would run on
// the real arm unchanged):
//   - PlayController: task-agnostic play, smooth motion toward random end-effector targets
//     (position, orientation, gripper) - the unlabelled and labelled data;
//   - ReachExpert: a scripted reach to one fixed target point - the expert data.
// Every action stays inside the driver's per-command limits, so the recorded action is the one
// executed (nothing clamped away).
#pragma once

#include <clam/robot/robot_interface.hpp>
#include <clam/robot/safety.hpp>
#include <clam/robot/arm/wx250s_kinematics.hpp>

#include <Eigen/Geometry>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <random>
#include <stdexcept>

namespace clam::widowx::demo {

using robot::Action;
using robot::Joints6;
using robot::Observation;

/// The controller's default home: end effector at about (0.309, 0, 0.247) m, gripper pitched 0.8 rad
/// down, clear of the table and away from the wrist singularity (all zero = arm stretched out).
inline Joints6 home_pose() {
  Joints6 q;
  q << 0.0, -0.4, 0.4, 0.0, 0.8, 0.0;
  return q;
}

/// The reach target of the demo task (base frame, m) and the success radius around it.
inline Eigen::Vector3d reach_target() { return {0.32, 0.12, 0.14}; }
inline constexpr double reach_radius = 0.025;

/// The "pitched down, facing outward" orientation family of the demo: yaw toward the point, the
/// pitch growing as the point gets lower so that wrist_angle stays near 0.8 rad, clear of the
/// wrist singularity (wrist_angle 0: forearm_roll and wrist_rotate aligned, where small
/// Cartesian steps need large joint steps), plus offsets.
inline Eigen::Matrix3d outward_orientation(const Eigen::Vector3d& p, double dyaw = 0, double dpitch = 0, double droll = 0) {
  const double pitch = 1.1 - 2.0 * (p.z() - 0.14) + dpitch;
  return (Eigen::AngleAxisd(std::atan2(p.y(), p.x()) + dyaw, Eigen::Vector3d::UnitZ()) * Eigen::AngleAxisd(pitch, Eigen::Vector3d::UnitY()) *
          Eigen::AngleAxisd(droll, Eigen::Vector3d::UnitX()))
      .toRotationMatrix();
}

/// Orientation the expert settles to at the target.
inline Eigen::Matrix3d reach_orientation() { return outward_orientation(reach_target()); }

/// Rotation action (droll, dpitch, dyaw; R_target = R(d) R_current) turning `current` a fraction
/// `gain` of the way toward `goal`, at most `max_angle` rad.
inline Eigen::Vector3d rotate_toward(const Eigen::Matrix3d& current, const Eigen::Matrix3d& goal, double gain, double max_angle) {
  const Eigen::AngleAxisd err(goal * current.transpose());
  const double angle = std::min(gain * err.angle(), max_angle);
  if (angle < 1e-9) return Eigen::Vector3d::Zero();
  return robot::rpy_from_rotation(Eigen::AngleAxisd(angle, err.axis()).toRotationMatrix());
}

inline Eigen::Vector3d limit_norm(Eigen::Vector3d v, double max_norm) {
  const double n = v.norm();
  return n > max_norm ? Eigen::Vector3d(v * (max_norm / n)) : v;
}

/// A random start pose: end effector somewhere over the table, oriented around
/// outward_orientation(), solved by IK from home (so the wrist stays on the home branch,
/// away from its singularity). Used for the start states of data and evaluation episodes.
inline Joints6 random_start(std::mt19937_64& rng, const robot::Wx250sKinematics& kin, const robot::JointLimiter& limits) {
  auto u = [&](double lo, double hi) { return std::uniform_real_distribution<double>(lo, hi)(rng); };
  for (int tries = 0; tries < 1000; ++tries) {
    robot::Pose p;
    p.position = {u(0.20, 0.40), u(-0.18, 0.18), u(0.10, 0.30)};
    p.rotation = outward_orientation(p.position, u(-0.15, 0.15), u(-0.15, 0.15), u(-0.15, 0.15));
    const robot::IkResult r = kin.inverse(p, home_pose(), Joints6(limits.lower()), Joints6(limits.upper()));
    if (r.converged) return r.q;
  }
  throw std::runtime_error("random_start: no reachable start pose found");
}

/// Proportional reach to reach_target() with the gripper open; saturates at max_step m per tick.
struct ReachExpert {
  double gain = 0.5, max_step = 0.025;          // m per tick at 5 Hz: at most 12.5 cm/s
  double rotation_gain = 0.4, max_rotation = 0.08;

  Action act(const Observation& o) const {
    Action a(robot::wx250s_action_size);
    a.head<3>() = limit_norm(gain * (reach_target() - o.ee_position), max_step);
    a.segment<3>(3) = rotate_toward(robot::rotation_from_rpy(o.ee_rpy), reach_orientation(), rotation_gain, max_rotation);
    a[6] = 1.0;
    return a;
  }
};

/// Task-agnostic play: holds a random end-effector target (position in a box over the table,
/// orientation around outward_orientation(), gripper opening) for a random
/// number of ticks, moves toward it with a random gain, plus low-pass noise; then draws another.
class PlayController {
 public:
  explicit PlayController(std::uint64_t seed) : rng_(seed) {}

  Action act(const Observation& o) {
    if (left_ <= 0) draw();
    --left_;
    for (int i = 0; i < 3; ++i) noise_[i] = 0.7 * noise_[i] + 0.3 * normal_(rng_) * 0.004;
    Action a(robot::wx250s_action_size);
    a.head<3>() = limit_norm(gain_ * (target_ - o.ee_position) + noise_, max_step);
    a.segment<3>(3) = rotate_toward(robot::rotation_from_rpy(o.ee_rpy), orientation_, 0.3, max_rotation);
    a[6] = gripper_;
    return a;
  }

  // Per tick, well inside the driver's 5 cm / 0.3 rad: larger Cartesian steps often need more than
  // the 0.1 rad joint step bound, and a command cut by it no longer matches its recorded action.
  static constexpr double max_step = 0.02;       // m
  static constexpr double max_rotation = 0.05;   // rad

 private:
  double uniform(double lo, double hi) { return std::uniform_real_distribution<double>(lo, hi)(rng_); }
  void draw() {
    target_ = {uniform(0.18, 0.42), uniform(-0.22, 0.22), uniform(0.06, 0.30)};
    orientation_ = outward_orientation(target_, uniform(-0.2, 0.2), uniform(-0.2, 0.2), uniform(-0.2, 0.2));
    gain_ = uniform(0.25, 0.8);
    if (uniform(0, 1) < 0.3) gripper_ = uniform(0, 1) < 0.5 ? 0.0 : 1.0;
    left_ = static_cast<int>(uniform(4, 13));
  }

  std::mt19937_64 rng_;
  std::normal_distribution<double> normal_{0.0, 1.0};
  Eigen::Vector3d target_ = Eigen::Vector3d::Zero(), noise_ = Eigen::Vector3d::Zero();
  Eigen::Matrix3d orientation_ = Eigen::Matrix3d::Identity();
  double gain_ = 0.5, gripper_ = 1.0;
  int left_ = 0;
};

}  // namespace clam::widowx::demo
