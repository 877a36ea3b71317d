// clam_widowx/mujoco_widowx.hpp - the MuJoCo WidowX-250-like arm of clam_mujoco behind
// robot::RobotInterface, so a controller written for the real driver runs on it unchanged.
//
// Same conventions as clam/robot/arm/widowx.hpp:
//   - action: [dx dy dz] m, [droll dpitch dyaw] rad applied as R_target <- R(droll, dpitch, dyaw) R_target,
//     gripper opening 0..1 (absolute); the Cartesian target is kept between commands like the
//     driver's (so a step cut by a limit is finished later), not re-read from the measured pose;
//   - observation: Observation{q(6), qd(6), gripper, ee xyz, ee rpy}, to_vector() 19 values;
//   - safety: every action goes through the driver's own pipeline (clam/robot/arm/command_filter.hpp: size limits,
//     workspace box, joint limits with margin, tracking and step bounds, tick quantisation) with the
//     same SafetyConfig defaults.
// Differences from the real arm (see docs/widowx.md, "The MuJoCo backend"):
//   - IK is clam_mujoco's damped least squares on MuJoCo's site Jacobian (the driver uses its own
//     DLS on the same kinematic chain; both solve the full 6-D pose). The MuJoCo model's chain is
//     the driver's wx250s chain (tests check FK agreement), so the same goal gives the same pose.
//   - servos are MuJoCo position actuators with gravity compensation, not a time-based profile;
//   - the gripper is two slide fingers with a position actuator (opening = finger travel), not the
//     PWM-driven XL430 with a calibrated angle range;
//   - lock-step time: each apply_action() advances the physics by one control period
//     (1 / control_rate_hz) before returning, so motion per command matches the real arm at that
//     rate while the wall clock is set by the caller's RateLoop.
// Not thread-safe (unlike the driver, it has no monitor thread): use it from one thread.
#pragma once

#include <clam/robot/arm/command_filter.hpp>
#include <clam/robot/arm/wx250s_kinematics.hpp>
#include <clam/robot/robot_interface.hpp>
#include <clam/robot/safety.hpp>

#include "clam_mujoco/widowx.hpp"

#include <array>
#include <memory>
#include <string>
#include <vector>

namespace clam::widowx {

// The driver's pipeline and types (clam/robot/arm/command_filter.hpp), used here as they are.
using robot::Action;
using robot::ArmCommand;
using robot::ArmState;
using robot::FkFunction;
using robot::IkResult;
using robot::JointLimiter;
using robot::Joints6;
using robot::Pose;
using robot::SafetyConfig;
using robot::TickLimits;
using robot::bounded_lead;
using robot::filter_action;
using robot::format_values;
using robot::safe_joint_goal;
using robot::wx250s_limiter;

struct MujocoWidowXConfig {
  double control_rate_hz = 5.0;  // simulated seconds per apply_action() = 1 / rate
  Joints6 home = Joints6::Zero();  // reset() target, as WidowXConfig::home
  Joints6 start = Joints6::Zero();  // where the simulated arm is at construction (at rest)
  double home_speed = 0.6;          // rad/s, joint-space moves (reset, move_to_joints)
  double home_rate_hz = 20.0;
  double home_tolerance = 0.02;  // rad
  double home_timeout_s = 20.0;  // simulated seconds
  SafetyConfig safety{};
  robot::IkOptions ik{};  // the driver's IK options, mapped onto clam_mujoco's DLS solver
};

/// One joint goal as commanded to the simulated actuators (for checks, like SimServoBus::goal_log).
struct MujocoGoalRecord {
  double sim_time = 0;  // s
  Joints6 q = Joints6::Zero();
  double gripper = 1.0;  // opening commanded, 0..1
};

class MujocoWidowX final : public robot::RobotInterface {
 public:
  explicit MujocoWidowX(MujocoWidowXConfig config = {});
  ~MujocoWidowX() override;
  MujocoWidowX(const MujocoWidowX&) = delete;
  MujocoWidowX& operator=(const MujocoWidowX&) = delete;

  // ---- RobotInterface ----
  /// "Torque on" (goal := present), streamed joint-space move to the home pose, gripper open.
  robot::Observation reset() override;
  robot::Observation observe() override;
  /// Filter the action like the driver, command the joint goal, simulate one control period.
  void apply_action(const Action& action) override;
  Eigen::Index action_size() const override { return robot::wx250s_action_size; }
  std::string action_layout() const override { return robot::wx250s_action_layout; }
  std::string name() const override { return "mujoco-wx250s"; }

  // ---- like the driver ----
  /// What apply_action(a) would command now, without commanding or simulating anything (dry run).
  ArmCommand preview_action(const Action& action) const;
  /// Blocking joint-space move (simulated), each goal through the safety filter.
  void move_to_joints(const Joints6& q, double speed = -1.0);
  /// Like the driver, the arm starts with torque off: apply_action() refuses until reset() (or
  /// teleport()); nothing is simulated while torque is off.
  void disable_torque() { torque_ = false; }
  bool torque_enabled() const noexcept { return torque_; }
  Joints6 last_goal() const noexcept { return goal_; }
  Pose target_pose() const noexcept { return target_; }
  const ArmCommand& last_command() const noexcept { return last_; }
  const JointLimiter& limiter() const noexcept { return limiter_; }
  const robot::Wx250sKinematics& kinematics() const noexcept { return kin_; }
  const MujocoWidowXConfig& config() const noexcept { return cfg_; }

  // ---- simulation only ----
  /// Put the arm at rest at joint angles q (inside the limits, else std::invalid_argument) with
  /// the gripper at `opening`, torque on, goal := q. For data collection from varied start states.
  void teleport(const Joints6& q, double opening = 1.0);
  const std::vector<MujocoGoalRecord>& goal_log() const noexcept { return log_; }
  void clear_goal_log() { log_.clear(); }
  double sim_time() const;
  /// Pose of the MuJoCo ee site (the simulator's own forward kinematics).
  Pose site_pose() const;
  mujoco::WidowXEnv& env() noexcept { return *env_; }

 private:
  ArmState state() const;
  Joints6 present() const;
  IkResult solve_ik(const Pose& target, const Joints6& seed, const Joints6& lo, const Joints6& hi) const;
  void command(const Joints6& q, double gripper, bool record = true);
  void simulate(double seconds);

  MujocoWidowXConfig cfg_;
  std::unique_ptr<mujoco::WidowXEnv> env_;
  robot::Wx250sKinematics kin_;
  JointLimiter limiter_;
  TickLimits ticks_;
  std::array<int, 6> qadr_{}, dadr_{}, act_{};
  std::array<int, 2> finger_qadr_{}, finger_dadr_{}, finger_act_{};
  Joints6 goal_ = Joints6::Zero();
  Pose target_;
  double gripper_ = 1.0;
  bool torque_ = false;
  ArmCommand last_;
  std::vector<MujocoGoalRecord> log_;
};

}  // namespace clam::widowx
