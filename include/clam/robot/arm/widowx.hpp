// clam/robot/arm/widowx.hpp - the WidowX 250 6-DOF (wx250s) driver.
//
// Turns 7-D actions (delta xyz, delta rpy, gripper) into joint goals and sends them over a
// Dynamixel bus, with the safety rules enforced here, on every goal, whoever asked for it:
//   - every goal goes through one pipeline (command_filter.hpp): joint limits (clamp or refuse),
//     tracking bound, max step per command, workspace box, and a last tick-level check, so nothing
//     outside the limits is ever written;
//   - the limits are the model's intersected with every servo's own limit registers, read at
//     start-up (startup.hpp, servo_limits.hpp);
//   - every joint is checked on every state read (joint_monitor.hpp) and every command reads Torque
//     Enable of all servos first: a fault stops everything (torque off) and is thrown;
//   - shadow servos (IDs 3 and 5) are never sent goals: they follow IDs 2 and 4 through their
//     Secondary ID;
//   - a monitor thread (widowx_monitor.hpp) runs the watchdog, acts on SIGINT/SIGTERM, polls the
//     joints, Torque Enable and Hardware Error Status, and stops the PWM gripper (gripper.hpp);
//   - torque off is one broadcast Sync Write first, verified afterwards (torque.hpp); the destructor
//     turns it off.
//
// Thread-safety: all public member functions may be called from any thread; bus access is
// serialized by one mutex shared with the monitor thread.
#pragma once

#include <clam/robot/arm/command_filter.hpp>
#include <clam/robot/arm/widowx_config.hpp>
#include <clam/robot/arm/widowx_monitor.hpp>
#include <clam/robot/arm/widowx_servos.hpp>
#include <clam/robot/arm/wx250s_kinematics.hpp>
#include <clam/robot/arm/wx250s_model.hpp>
#include <clam/robot/errors.hpp>
#include <clam/robot/protocol/serial_port.hpp>
#include <clam/robot/protocol/transport.hpp>
#include <clam/robot/robot_interface.hpp>

#include <Eigen/Dense>

#include <algorithm>
#include <chrono>
#include <memory>
#include <mutex>
#include <string>
#include <thread>

namespace clam::robot {

/// The driver: the RobotInterface (reset / observe / apply_action) and the joint-space commands,
/// each through the safety pipeline, on the servo side (WidowXServos) watched by its monitor thread.
class WidowX final : public RobotInterface, public WidowXMonitored {
 public:
  /// Drive the arm over any transport (the real SerialPort, or the simulator's pty through one).
  explicit WidowX(std::unique_ptr<Transport> transport, WidowXConfig config = {}) : WidowXMonitored(std::move(transport), std::move(config)) {}

  /// Open the U2D2 at `device` (1 Mbps).
  explicit WidowX(const std::string& device, WidowXConfig config = {})
      : WidowX(std::make_unique<SerialPort>(SerialPortOptions{device, 1'000'000}), std::move(config)) {}

  // ---- RobotInterface ----------------------------------------------------------------------------

  std::string name() const override { return "widowx250s"; }
  Eigen::Index action_size() const override { return wx250s_action_size; }
  std::string action_layout() const override { return wx250s_action_layout; }

  /// Torque on (if off), stream a joint-space move to the home pose, open the gripper. The watchdog
  /// is disarmed at the end: it re-arms with the first apply_action().
  Observation reset() override {
    {
      std::lock_guard lk(bus_m_);
      throw_if_stopping_or_faulted_locked();
      if (!torque_) enable_torque_locked();
    }
    move_to_joints(cfg_.home);
    set_gripper(1.0);
    std::lock_guard lk(bus_m_);
    watchdog_.disarm();
    target_pose_ = kin_.forward(q_goal_);
    return observe_locked();
  }

  Observation observe() override {
    std::lock_guard lk(bus_m_);
    return observe_locked();
  }

  void apply_action(const Action& a) override {
    std::lock_guard lk(bus_m_);
    throw_if_stopping_or_faulted_locked();
    if (!torque_) throw RobotFault("WidowX: torque is off; call reset() or enable_torque() before apply_action()");
    check_action(a);
    check_tick_locked();
    watchdog_.kick();
    const ArmCommand c = filter_locked(a);
    last_ik_ = c.ik;
    send_arm_goal_locked(c.goal);
    // The target is kept (a step cut short by the step limit is finished next time) but never leads
    // the goal sent by more than one maximal action: no wind-up toward an unreachable pose.
    target_pose_ = c.next_target;
    set_gripper_locked(a[6]);
    check_alerts_locked();
  }

  /// What apply_action(a) would send now, stage by stage (a dry run): reads the joints, writes nothing.
  ArmCommand preview_action(const Action& a) {
    std::lock_guard lk(bus_m_);
    read_state_locked();
    check_alerts_locked();
    return filter_locked(a);
  }

  // ---- joint-level API ---------------------------------------------------------------------------

  /// One joint-space command through the safety filter (limits, tracking bound, max step).
  void command_joints(const Joints6& q) {
    std::lock_guard lk(bus_m_);
    throw_if_stopping_or_faulted_locked();
    if (!torque_) throw RobotFault("WidowX: torque is off; call enable_torque() before command_joints()");
    check_tick_locked();
    watchdog_.kick();
    const Joints6 s = safe_goal_locked(q);
    send_arm_goal_locked(s);
    target_pose_ = kin_.forward(s);
    check_alerts_locked();
  }

  /// Blocking joint-space move: goals streamed at home_rate_hz, at most home_speed, each one through
  /// the safety filter. On time-out the driver holds position, enters the fault state and throws.
  void move_to_joints(const Joints6& q_target, double speed = -1.0) {
    if (speed <= 0) speed = cfg_.home_speed;
    const auto period = std::chrono::duration_cast<clock::duration>(std::chrono::duration<double>(1.0 / cfg_.home_rate_hz));
    const double step = std::min(cfg_.safety.max_joint_step, speed / cfg_.home_rate_hz);
    const auto deadline = clock::now() + cfg_.home_timeout;
    Joints6 goal, final_goal;
    {
      std::lock_guard lk(bus_m_);
      throw_if_stopping_or_faulted_locked();
      if (!torque_) throw RobotFault("WidowX: torque is off; call enable_torque() before move_to_joints()");
      goal = Joints6(limiter_.limit(q_target));                              // refuse / clamp the destination itself
      final_goal = ticks_.quantize(Joints6(limiter_.limit(ticks_.quantize(goal))));  // the last goal actually sent
    }
    auto next = clock::now();
    for (;;) {
      {
        std::lock_guard lk(bus_m_);
        throw_if_stopping_or_faulted_locked();
        watchdog_.kick();
        read_state_locked();
        check_tick_locked();
        const JointState& js = state_;
        const bool all_sent = (q_goal_ - final_goal).cwiseAbs().maxCoeff() <= 1.01 / ticks_per_rad;
        if (all_sent && (js.position - goal).cwiseAbs().maxCoeff() <= cfg_.home_tolerance) return;
        if (clock::now() > deadline) {
          std::string why = "move_to_joints did not reach its goal within " + std::to_string(cfg_.home_timeout.count()) + " ms:";
          for (Eigen::Index i = 0; i < 6; ++i)
            why += " " + std::string(wx250s_arm_joints[static_cast<std::size_t>(i)].name) + " " + std::to_string(js.position[i]) + "/" +
                   std::to_string(goal[i]);
          enter_fault_locked(FaultAction::hold_position, why);
          throw RobotFault("WidowX: " + why);
        }
        // The streamed step bound on top of the filter's (and the per-joint servo velocity bounds).
        const Joints6 s = ticks_.quantize(Joints6(limiter_.step(q_goal_, safe_goal_locked(goal), step)));
        if ((s - q_goal_).cwiseAbs().maxCoeff() > 0) send_arm_goal_locked(s);
        target_pose_ = kin_.forward(q_goal_);
      }
      next += period;
      std::this_thread::sleep_until(next);
    }
  }

  /// Gripper opening, absolute: 0 = closed, 1 = open (clamped to [0, 1]; NaN refused).
  void set_gripper(double opening) {
    std::lock_guard lk(bus_m_);
    throw_if_stopping_or_faulted_locked();
    if (!torque_) throw RobotFault("WidowX: torque is off; call enable_torque() before set_gripper()");
    set_gripper_locked(opening);
    check_alerts_locked();
  }

  /// Goal := present position on every joint, then torque on (nothing moves). SafetyViolation if a
  /// joint is outside its limits: move it by hand first.
 private:
  // ---- goals: the safety pipeline (command_filter.hpp) --------------------------------------------

  ArmState arm_state_locked() const { return ArmState{q_goal_, state_.position, target_pose_}; }

  ArmCommand filter_locked(const Action& a) const {
    return filter_action(
        a, arm_state_locked(), cfg_.safety, limiter_, ticks_, [this](const Joints6& q) { return kin_.forward(q); },
        [this](const Pose& t, const Joints6& seed, const Joints6& lo, const Joints6& hi) { return kin_.inverse(t, seed, lo, hi, cfg_.ik); });
  }

  /// A joint goal through the pipeline (limits, tracking bound, step bound, ticks; no workspace).
  Joints6 safe_goal_locked(const Joints6& proposed) const {
    return safe_joint_goal(proposed, arm_state_locked(), cfg_.safety, limiter_, ticks_, [this](const Joints6& q) { return kin_.forward(q); },
                           /*check_workspace=*/false);
  }


  void set_gripper_locked(double opening) {
    if (!std::isfinite(opening)) throw SafetyViolation("gripper command " + std::to_string(opening) + " is not finite; nothing sent");
    const double previous_target = gripper_target_;
    gripper_target_ = std::clamp(opening, 0.0, 1.0);
    const auto& g = cfg_.gripper;
    if (g.mode == GripperMode::pwm) {
      // A new target starts a new push (possibly reversing); the same target continues the current one.
      const int current = gripper_target_ == previous_target ? gripper_pwm_ : 0;
      const int pwm = gripper_.pwm_for(gripper_target_, fresh_state_locked().gripper_position, current, limits_.gripper_pwm);
      if (pwm != gripper_pwm_) {
        bus_.write(gripper_id_, reg::goal_pwm, static_cast<std::uint32_t>(pwm));
        gripper_pwm_ = pwm;
      }
      return;
    }
    if (g.mode == GripperMode::current_based_position && limits_.gripper_current && !gripper_current_sent_) {
      bus_.write(gripper_id_, reg::goal_current, *limits_.gripper_current);  // at most the servo's Current Limit
      gripper_current_sent_ = true;
    }
    bus_.write(gripper_id_, reg::goal_position, static_cast<std::uint32_t>(rad_to_ticks(gripper_.angle(gripper_target_))));
  }
};

}  // namespace clam::robot
