// clam/robot/arm/wx250s_kinematics.hpp - forward kinematics, geometric Jacobian and damped-least-squares
// inverse kinematics of the WidowX 250 6-DOF arm, from the public MuJoCo model of the wx250s.
//
// Chain (base frame: z up, x forward), each joint at an offset from the previous one:
//   waist        axis z  at (0, 0, 0.072)
//   shoulder     axis y  at (0, 0, 0.03865)
//   elbow        axis y  at (0.04975, 0, 0.25)
//   forearm_roll axis x  at (0.175, 0, 0)
//   wrist_angle  axis y  at (0.075, 0, 0)
//   wrist_rotate axis x  at (0.065, 0, 0)
//   fingertip site        (0.093575, 0, 0)
// All zero: end effector at (0.458325, 0, 0.360650), gripper pointing along +x.
//
// Orientation as roll/pitch/yaw: R = Rz(yaw) * Ry(pitch) * Rx(roll) (rotations about the fixed base
// axes x, then y, then z).
#pragma once

#include <clam/robot/arm/wx250s_model.hpp>

#include <Eigen/Dense>

#include <algorithm>
#include <array>
#include <cmath>

namespace clam::robot {

using Joints6 = Eigen::Matrix<double, 6, 1>;

struct Pose {
  Eigen::Vector3d position = Eigen::Vector3d::Zero();
  Eigen::Matrix3d rotation = Eigen::Matrix3d::Identity();
};

inline Eigen::Matrix3d rotation_from_rpy(const Eigen::Vector3d& rpy) {
  return (Eigen::AngleAxisd(rpy.z(), Eigen::Vector3d::UnitZ()) * Eigen::AngleAxisd(rpy.y(), Eigen::Vector3d::UnitY()) *
          Eigen::AngleAxisd(rpy.x(), Eigen::Vector3d::UnitX()))
      .toRotationMatrix();
}

/// Inverse of rotation_from_rpy; pitch in [-pi/2, pi/2]. At pitch = +-pi/2 (gimbal lock) roll is 0.
inline Eigen::Vector3d rpy_from_rotation(const Eigen::Matrix3d& R) {
  const double sp = std::clamp(-R(2, 0), -1.0, 1.0);
  const double pitch = std::asin(sp);
  if (std::abs(sp) > 1.0 - 1e-12) {
    const double yaw = std::atan2(-R(0, 1), R(1, 1));
    return {0.0, pitch, yaw};
  }
  return {std::atan2(R(2, 1), R(2, 2)), pitch, std::atan2(R(1, 0), R(0, 0))};
}

/// Rotation vector (axis * angle) of R, angle in [0, pi].
inline Eigen::Vector3d rotation_log(const Eigen::Matrix3d& R) {
  const Eigen::AngleAxisd aa(R);
  return aa.axis() * aa.angle();
}

struct IkOptions {
  int max_iterations = 100;
  double position_tolerance = 1e-5;     // m
  double orientation_tolerance = 1e-4;  // rad
  double damping = 0.02;                // lambda of the damped least squares
  double orientation_weight = 0.2;      // m per rad: how much an orientation error counts vs position
  double max_iteration_step = 0.2;      // rad, per joint and iteration (keeps the linearization valid)
  bool position_only = false;           // ignore orientation (a 3-D task)
};

struct IkResult {
  Joints6 q = Joints6::Zero();
  double position_error = 0;     // m
  double orientation_error = 0;  // rad
  int iterations = 0;
  bool converged = false;
};

class Wx250sKinematics {
 public:
  struct Link {
    Eigen::Vector3d offset;  // from the previous joint, in the previous joint's frame
    Eigen::Vector3d axis;    // joint axis in its own frame
  };

  static constexpr double base_to_waist_z = 0.072;
  static constexpr double waist_to_shoulder_z = 0.03865;
  static constexpr double shoulder_to_elbow_x = 0.04975;
  static constexpr double shoulder_to_elbow_z = 0.25;
  static constexpr double elbow_to_forearm_roll_x = 0.175;
  static constexpr double forearm_roll_to_wrist_x = 0.075;
  static constexpr double wrist_to_wrist_rotate_x = 0.065;
  static constexpr double wrist_rotate_to_tip_x = 0.093575;

  Wx250sKinematics() {
    links_ = {{{{0, 0, base_to_waist_z}, Eigen::Vector3d::UnitZ()},
               {{0, 0, waist_to_shoulder_z}, Eigen::Vector3d::UnitY()},
               {{shoulder_to_elbow_x, 0, shoulder_to_elbow_z}, Eigen::Vector3d::UnitY()},
               {{elbow_to_forearm_roll_x, 0, 0}, Eigen::Vector3d::UnitX()},
               {{forearm_roll_to_wrist_x, 0, 0}, Eigen::Vector3d::UnitY()},
               {{wrist_to_wrist_rotate_x, 0, 0}, Eigen::Vector3d::UnitX()}}};
    tip_ = {wrist_rotate_to_tip_x, 0, 0};
    for (std::size_t i = 0; i < 6; ++i) {
      lower_[static_cast<Eigen::Index>(i)] = wx250s_arm_joints[i].lower;
      upper_[static_cast<Eigen::Index>(i)] = wx250s_arm_joints[i].upper;
    }
  }

  /// Pose of the fingertip site in the base frame.
  Pose forward(const Joints6& q) const {
    Pose p;
    chain(q, p, nullptr, nullptr);
    return p;
  }

  /// Geometric Jacobian at the fingertip, base frame: rows 0-2 linear velocity, rows 3-5 angular.
  Eigen::Matrix<double, 6, 6> jacobian(const Joints6& q) const {
    Pose tip;
    std::array<Eigen::Vector3d, 6> origins, axes;
    chain(q, tip, &origins, &axes);
    Eigen::Matrix<double, 6, 6> J;
    for (int i = 0; i < 6; ++i) {
      J.block<3, 1>(0, i) = axes[static_cast<std::size_t>(i)].cross(tip.position - origins[static_cast<std::size_t>(i)]);
      J.block<3, 1>(3, i) = axes[static_cast<std::size_t>(i)];
    }
    return J;
  }

  /// Damped-least-squares IK from `q_start`, keeping every iterate inside [lower, upper].
  /// Returns the best iterate found; `converged` tells whether it meets the tolerances.
  IkResult inverse(const Pose& target, const Joints6& q_start, const Joints6& lower, const Joints6& upper,
                   const IkOptions& opt = {}) const {
    IkResult best;
    double best_cost = std::numeric_limits<double>::infinity();
    Joints6 q = q_start.cwiseMax(lower).cwiseMin(upper);
    const double w = opt.position_only ? 0.0 : opt.orientation_weight;
    for (int it = 0; it <= opt.max_iterations; ++it) {
      const Pose p = forward(q);
      const Eigen::Vector3d ep = target.position - p.position;
      const Eigen::Vector3d er = rotation_log(target.rotation * p.rotation.transpose());
      const double pe = ep.norm(), oe = opt.position_only ? 0.0 : er.norm();
      const double cost = pe + w * oe;
      if (cost < best_cost) {
        best_cost = cost;
        best.q = q;
        best.position_error = pe;
        best.orientation_error = oe;
        best.iterations = it;
      }
      if (pe <= opt.position_tolerance && oe <= opt.orientation_tolerance) {
        best.converged = true;
        break;
      }
      if (it == opt.max_iterations) break;
      Eigen::Matrix<double, 6, 6> J = jacobian(q);
      Eigen::Matrix<double, 6, 1> e;
      e << ep, w * er;
      J.bottomRows<3>() *= w;
      const Eigen::Matrix<double, 6, 6> A =
          J * J.transpose() + opt.damping * opt.damping * Eigen::Matrix<double, 6, 6>::Identity();
      Joints6 dq = J.transpose() * A.ldlt().solve(e);
      const double m = dq.cwiseAbs().maxCoeff();
      if (!(m < std::numeric_limits<double>::infinity())) break;  // NaN guard: keep the best so far
      if (m > opt.max_iteration_step) dq *= opt.max_iteration_step / m;
      q = (q + dq).cwiseMax(lower).cwiseMin(upper);
    }
    return best;
  }

  IkResult inverse(const Pose& target, const Joints6& q_start, const IkOptions& opt = {}) const {
    return inverse(target, q_start, lower_, upper_, opt);
  }

  const Joints6& lower_limits() const noexcept { return lower_; }
  const Joints6& upper_limits() const noexcept { return upper_; }

 private:
  void chain(const Joints6& q, Pose& tip, std::array<Eigen::Vector3d, 6>* origins,
             std::array<Eigen::Vector3d, 6>* axes) const {
    Eigen::Matrix3d R = Eigen::Matrix3d::Identity();
    Eigen::Vector3d p = Eigen::Vector3d::Zero();
    for (std::size_t i = 0; i < 6; ++i) {
      p += R * links_[i].offset;
      if (origins) (*origins)[i] = p;
      if (axes) (*axes)[i] = R * links_[i].axis;
      R = R * Eigen::AngleAxisd(q[static_cast<Eigen::Index>(i)], links_[i].axis).toRotationMatrix();
    }
    tip.position = p + R * tip_;
    tip.rotation = R;
  }

  std::array<Link, 6> links_;
  Eigen::Vector3d tip_;
  Joints6 lower_, upper_;
};

}  // namespace clam::robot
