// clam/robot/arm/widowx_servos.hpp - the servo side of the WidowX driver (widowx.hpp builds the
// commands on it, widowx_monitor.hpp its monitor thread): start-up, the joint state and the checks
// made on every read, torque on and off, faults and their reactions.
//
// Everything here runs under one mutex (bus_m_), shared by the commands and the monitor thread;
// the *_locked members expect it held.
#pragma once

#include <clam/robot/arm/command_filter.hpp>
#include <clam/robot/arm/gripper.hpp>
#include <clam/robot/arm/joint_monitor.hpp>
#include <clam/robot/arm/servo_limits.hpp>
#include <clam/robot/arm/startup.hpp>
#include <clam/robot/arm/torque.hpp>
#include <clam/robot/arm/widowx_config.hpp>
#include <clam/robot/arm/wx250s_kinematics.hpp>
#include <clam/robot/arm/wx250s_model.hpp>
#include <clam/robot/errors.hpp>
#include <clam/robot/protocol/bus.hpp>
#include <clam/robot/protocol/control_table.hpp>
#include <clam/robot/protocol/transport.hpp>
#include <clam/robot/safety.hpp>

#include <Eigen/Dense>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

namespace clam::robot {

/// Not used on its own: WidowX (widowx.hpp) is the driver.
class WidowXServos {
 public:
  using clock = std::chrono::steady_clock;

  /// Start up the arm on any transport (the real SerialPort, or the simulator's pty through one).
  explicit WidowXServos(std::unique_ptr<Transport> transport, WidowXConfig config = {})
      : cfg_(std::move(config)), transport_(std::move(transport)), bus_(*transport_, cfg_.bus), gripper_(cfg_.gripper),
        watchdog_(cfg_.safety.watchdog_timeout) {
    validate_widowx_config(cfg_);
    set_limits(wx250s_model_limits(cfg_.gripper.pwm));  // the model's until the servos' registers are read
    {
      std::lock_guard lk(bus_m_);
      start_up_locked();
    }
  }

  WidowXServos(const WidowXServos&) = delete;
  WidowXServos& operator=(const WidowXServos&) = delete;

  /// Torque off (unless torque_off_on_destruction is false).
  ~WidowXServos() {
    if (!cfg_.torque_off_on_destruction) return;
    std::lock_guard lk(bus_m_);
    disable_torque_best_effort_locked();
  }


  void enable_torque() {
    std::lock_guard lk(bus_m_);
    throw_if_stopping_or_faulted_locked();
    enable_torque_locked();
  }

  /// Torque off on every servo (torque.hpp); TorqueOffError if it could not be sent or verified.
  void disable_torque() {
    std::lock_guard lk(bus_m_);
    disable_torque_locked();
  }

  JointState read_joints() {
    std::lock_guard lk(bus_m_);
    JointState js = read_state_locked();
    check_alerts_locked();
    return js;
  }

  /// Hold position now (goal := present), without entering the fault state.
  void hold_position() {
    std::lock_guard lk(bus_m_);
    throw_if_stopping_locked();
    hold_locked();
  }

  // ---- faults ------------------------------------------------------------------------------------

  bool faulted() const {
    std::lock_guard lk(bus_m_);
    return faulted_;
  }
  std::string fault_reason() const {
    std::lock_guard lk(bus_m_);
    return fault_reason_;
  }

  /// Leave the fault state once its cause is gone (no latched hardware error, no shutdown request).
  /// Torque stays as it is; goals re-anchor at the present position.
  void clear_fault() {
    std::lock_guard lk(bus_m_);
    if (ShutdownSignalGuard::requested())
      throw RobotFault("WidowX: cannot clear the fault, a shutdown signal (" + std::to_string(ShutdownSignalGuard::signal()) + ") was received");
    const auto errs = bus_.sync_read(reg::hardware_error_status.address, 1, wx250s_all_ids);
    for (std::size_t i = 0; i < errs.size(); ++i)
      if (errs[i][0] != 0)
        throw RobotFault("WidowX: cannot clear the fault, servo ID " + std::to_string(wx250s_all_ids[i]) + " (" +
                         wx250s_servo_name(wx250s_all_ids[i]) + ") still reports " + describe_hardware_error(errs[i][0]) +
                         "; call reboot_servo(" + std::to_string(wx250s_all_ids[i]) + ") first");
    bus_.clear_alerts();
    faulted_ = false;
    fault_reason_.clear();
    joints_.reset();
    const JointState js = read_state_locked();
    q_goal_ = js.position;
    if (torque_) send_arm_goal_locked(ticks_.quantize(js.position));
    target_pose_ = kin_.forward(q_goal_);
  }

  /// Reboot one servo (clears its latched hardware error). Torque is off on the whole arm afterwards
  /// and the RAM settings (profiles) are written again; call enable_torque()/reset() to continue.
  void reboot_servo(std::uint8_t id) {
    std::lock_guard lk(bus_m_);
    disable_torque_best_effort_locked();
    bus_.reboot(id);
    std::this_thread::sleep_for(cfg_.reboot_wait);
    bus_.clear_alerts();
    disable_torque_locked();
    configure_wx250s_ram(bus_, cfg_);
    gripper_pwm_ = 0;
  }

  // ---- information -------------------------------------------------------------------------------

  const std::vector<PingInfo>& servos() const noexcept { return servos_; }
  bool torque_enabled() const {
    std::lock_guard lk(bus_m_);
    return torque_;
  }
  Joints6 last_goal() const {
    std::lock_guard lk(bus_m_);
    return q_goal_;
  }
  Pose target_pose() const {
    std::lock_guard lk(bus_m_);
    return target_pose_;
  }
  IkResult last_ik() const {
    std::lock_guard lk(bus_m_);
    return last_ik_;
  }
  BusStats bus_stats() const {
    std::lock_guard lk(bus_m_);
    return bus_.stats();
  }
  const Wx250sKinematics& kinematics() const noexcept { return kin_; }
  const JointLimiter& limiter() const noexcept { return limiter_; }
  const WidowXConfig& config() const noexcept { return cfg_; }
  /// The limits in force: the model's intersected with the servos' own registers (read at start-up).
  const ArmLimits& limits() const noexcept { return limits_; }
  const std::vector<ServoLimitRegisters>& servo_limits() const noexcept { return servo_limits_; }
  /// Why the last best-effort torque off (on a fault, at destruction) did not complete; empty if it did.
  std::string last_torque_off_error() const {
    std::lock_guard lk(bus_m_);
    return last_torque_off_error_;
  }

  /// Gripper servo angle -> opening in [0, 1].
  double gripper_opening(double angle) const { return gripper_.opening(angle); }
  /// Approximate finger position (m from the centre, per finger).
  double finger_position(double angle) const { return gripper_.finger_position(angle); }

 protected:
  static constexpr std::uint8_t gripper_id_ = wx250s_gripper_joint.id;

  // ---- limits and start-up -----------------------------------------------------------------------

  /// The joint limiter (margin, per-joint step bounds for the faster of the two command rates) and
  /// the tick limits for these limits.
  void set_limits(ArmLimits L) {
    limiter_ = make_joint_limiter(L, cfg_.safety, std::max(cfg_.control_rate_hz, cfg_.home_rate_hz));
    ticks_ = TickLimits(L);
    limits_ = std::move(L);
  }

  void start_up_locked() {
    const std::string dev = transport_->name();
    Wx250sChain chain = configure_wx250s(bus_, cfg_, dev);
    servos_ = std::move(chain.servos);
    servo_limits_ = std::move(chain.limits);
    set_limits(intersect_servo_limits(wx250s_model_limits(cfg_.gripper.pwm), servo_limits_, cfg_.safety.joint_margin,
                                      cfg_.gripper.mode == GripperMode::pwm, cfg_.gripper.current_ma, dev));
    if (!limiter_.contains(Eigen::VectorXd(cfg_.home), 1e-12))
      throw ServoConfigError("WidowX on " + dev + ": home pose " + format_values(cfg_.home) + " is outside the joint limits read from the servos " +
                             "(lower " + format_values(limiter_.lower()) + ", upper " + format_values(limiter_.upper()) + " rad with margin)");
    torque_ = false;
    gripper_pwm_ = 0;
    const JointState js = read_state_locked();
    q_goal_ = js.position;
    target_pose_ = kin_.forward(q_goal_);
    check_alerts_locked();
  }

  // ---- state -------------------------------------------------------------------------------------

  JointState read_state_locked() {
    // Present Velocity (128) and Present Position (132) in one Sync Read of every servo.
    const auto raw = bus_.sync_read(reg::present_velocity.address, 8, wx250s_all_ids);
    JointState js;
    js.stamp = clock::now();
    auto index_of = [&](std::uint8_t id) {
      return static_cast<std::size_t>(std::find(wx250s_all_ids.begin(), wx250s_all_ids.end(), id) - wx250s_all_ids.begin());
    };
    auto vel = [&](std::uint8_t id) { return sign_extend(get_le(std::span(raw[index_of(id)]).first(4)), 4) * 0.229 * 2.0 * pi / 60.0; };
    auto pos = [&](std::uint8_t id) { return ticks_to_rad(static_cast<std::int32_t>(get_le(std::span(raw[index_of(id)]).subspan(4, 4)))); };
    for (std::size_t j = 0; j < 6; ++j) {
      js.position[static_cast<Eigen::Index>(j)] = pos(wx250s_arm_ids[j]);
      js.velocity[static_cast<Eigen::Index>(j)] = vel(wx250s_arm_ids[j]);
    }
    js.gripper_position = pos(gripper_id_);
    js.gripper_velocity = vel(gripper_id_);
    for (std::size_t k = 0; k < 2; ++k) js.shadow_position[k] = pos(wx250s_shadow_ids[k]);
    state_ = js;
    last_comm_ok_ = js.stamp;
    // Every joint, on every read while torque is on: beyond its limits, or not following its goal.
    if (torque_ && !faulted_)
      if (const auto fault = joints_.check(js, q_goal_, limits_, cfg_.safety)) enter_fault_locked(cfg_.safety.on_joint_fault, *fault);
    if (cfg_.check_shadows) {
      for (std::size_t k = 0; k < 2; ++k) {
        const auto j = wx250s_shadow_joints[k];
        const double d = std::abs(js.shadow_position[k] - js.position[j]);
        if (d > cfg_.safety.shadow_tolerance && !faulted_)
          enter_fault_locked(cfg_.safety.on_hardware_error, "shadow servo ID " + std::to_string(wx250s_shadow_ids[k]) + " (" +
                                                                wx250s_servo_name(wx250s_shadow_ids[k]) + ") reads " +
                                                                std::to_string(js.shadow_position[k]) + " rad but its primary ID " +
                                                                std::to_string(wx250s_shadow_primaries[k]) + " reads " +
                                                                std::to_string(js.position[j]) + " rad");
      }
    }
    return js;
  }

  const JointState& fresh_state_locked() {
    if (clock::now() - state_.stamp > cfg_.max_state_age) read_state_locked();
    return state_;
  }

  /// Torque Enable of every servo; a servo found off while the driver has torque on is a fault (it
  /// shut itself down, or lost power). The replies' alert bits flag hardware errors on the way.
  void check_torque_locked() {
    if (!torque_ || faulted_) return;
    const auto t = bus_.sync_read(reg::torque_enable.address, 1, wx250s_all_ids);
    check_alerts_locked();  // a hardware error that turned a servo off is reported as such
    if (faulted_) return;
    for (std::size_t k = 0; k < t.size(); ++k)
      if (t[k][0] != 1) {
        const std::uint8_t id = wx250s_all_ids[k];
        enter_fault_locked(cfg_.safety.on_joint_fault, "servo ID " + std::to_string(id) + " (" + wx250s_servo_name(id) +
                                                           ") has torque off (Torque Enable reads " + std::to_string(t[k][0]) +
                                                           ") although the driver turned it on");
        return;
      }
  }

  /// The health check of every command, before anything is sent: the joints (on a state read at
  /// most max_state_age old), Torque Enable and hardware errors of every servo. A fault found here
  /// is thrown (RobotFault): nothing is sent.
  void check_tick_locked() {
    fresh_state_locked();
    check_torque_locked();
    check_alerts_locked();
    throw_if_faulted_locked();
  }

  Observation observe_locked() {
    const JointState js = read_state_locked();
    check_alerts_locked();
    Observation o;
    o.joint_positions = js.position;
    o.joint_velocities = js.velocity;
    o.gripper = gripper_.opening(js.gripper_position);
    const Pose p = kin_.forward(js.position);
    o.ee_position = p.position;
    o.ee_rpy = rpy_from_rotation(p.rotation);
    o.stamp = js.stamp;
    return o;
  }

  /// Write an arm goal (already filtered). Checks the ticks once more against the limits.
  void send_arm_goal_locked(const Joints6& q) {
    std::vector<std::pair<std::uint8_t, std::int32_t>> goals;
    goals.reserve(6);
    for (std::size_t j = 0; j < 6; ++j) {
      const std::int32_t t = rad_to_ticks(q[static_cast<Eigen::Index>(j)]);
      if (t < ticks_.lo[j] || t > ticks_.hi[j])  // cannot happen after the filter: a driver bug, refuse loudly
        throw SafetyViolation("internal: goal of " + std::to_string(t) + " ticks for joint " + std::string(wx250s_arm_joints[j].name) +
                              " is outside [" + std::to_string(ticks_.lo[j]) + ", " + std::to_string(ticks_.hi[j]) + "]; nothing sent");
      goals.emplace_back(wx250s_arm_ids[j], t);
    }
    bus_.sync_write(reg::goal_position, goals);
    q_goal_ = q;
  }

  // ---- gripper -----------------------------------------------------------------------------------

  /// Goal PWM 0 (PWM gripper) or goal := present (position modes): the gripper stops where it is.
  void stop_gripper_locked(double present) {
    if (cfg_.gripper.mode == GripperMode::pwm) {
      bus_.write(gripper_id_, reg::goal_pwm, 0);
      gripper_pwm_ = 0;
    } else {
      bus_.write(gripper_id_, reg::goal_position, static_cast<std::uint32_t>(rad_to_ticks(present)));
    }
  }

  // ---- torque ------------------------------------------------------------------------------------

  void enable_torque_locked() {
    const JointState js = read_state_locked();
    check_alerts_locked();
    throw_if_faulted_locked();
    for (std::size_t j = 0; j < 6; ++j) {
      const auto i = static_cast<Eigen::Index>(j);
      const std::int32_t t = rad_to_ticks(js.position[i]);
      if (t < ticks_.lo[j] || t > ticks_.hi[j])
        throw SafetyViolation("joint " + std::string(wx250s_arm_joints[j].name) + " is at " + std::to_string(js.position[i]) +
                              " rad, outside its limits [" + std::to_string(limits_.lower[i]) + ", " + std::to_string(limits_.upper[i]) +
                              "]: move it inside by hand before enabling torque");
    }
    // Goal := present, so that torque on moves nothing.
    send_arm_goal_locked(js.position);
    stop_gripper_locked(js.gripper_position);
    gripper_target_ = gripper_.opening(js.gripper_position);
    std::vector<std::pair<std::uint8_t, std::int32_t>> on;
    for (std::uint8_t id : wx250s_commanded_ids) on.emplace_back(id, 1);  // the shadows follow via Secondary ID
    bus_.sync_write(reg::torque_enable, on);
    const auto t = bus_.sync_read(reg::torque_enable.address, 1, wx250s_all_ids);
    for (std::size_t i = 0; i < t.size(); ++i) {
      if (t[i][0] == 1) continue;
      disable_torque_best_effort_locked();
      throw ServoConfigError("WidowX: servo ID " + std::to_string(wx250s_all_ids[i]) + " (" + wx250s_servo_name(wx250s_all_ids[i]) +
                             ") did not enable torque (Torque Enable reads " + std::to_string(t[i][0]) + "); torque is off on all servos");
    }
    torque_ = true;
    joints_.reset();
    gripper_current_sent_ = false;
    target_pose_ = kin_.forward(q_goal_);
  }

  /// The broadcast first (nothing that waits for a reply before it), then verification.
  void disable_torque_locked() {
    send_torque_off(bus_, cfg_.gripper.mode == GripperMode::pwm);
    torque_ = false;
    gripper_pwm_ = 0;
    watchdog_.disarm();
    verify_torque_off(bus_);
  }

  /// Never throws: used on fault and shutdown paths where the bus may be the thing that failed. The
  /// broadcast goes out whatever the replies; why verification failed is kept for the caller.
  void disable_torque_best_effort_locked() noexcept {
    try {
      disable_torque_locked();
      last_torque_off_error_.clear();
    } catch (const std::exception& e) {
      try {
        last_torque_off_error_ = e.what();
      } catch (...) {
      }
    } catch (...) {
    }
    torque_ = false;
    watchdog_.disarm();
  }

  void hold_locked() {
    if (!torque_) return;
    const JointState js = read_state_locked();
    send_arm_goal_locked(ticks_.quantize(js.position));
    stop_gripper_locked(js.gripper_position);
    target_pose_ = kin_.forward(q_goal_);
  }

  // ---- faults ------------------------------------------------------------------------------------

  void throw_if_faulted_locked() const {
    if (faulted_) throw RobotFault("WidowX is in a fault state: " + fault_reason_ + " (clear_fault() once the cause is fixed)");
  }

  /// A shutdown signal turns torque off (or holds, by on_shutdown_signal) once, whoever sees it
  /// first: the monitor thread or a command.
  void handle_shutdown_locked() {
    if (!ShutdownSignalGuard::requested() || shutdown_handled_) return;
    shutdown_handled_ = true;
    enter_fault_locked(cfg_.safety.on_shutdown_signal, "shutdown signal " + std::to_string(ShutdownSignalGuard::signal()) + " received");
  }

  /// After a stop signal no goal is sent, even if the monitor thread has not seen it yet.
  void throw_if_stopping_locked() {
    if (!ShutdownSignalGuard::requested()) return;
    handle_shutdown_locked();
    throw RobotFault("WidowX: shutdown signal " + std::to_string(ShutdownSignalGuard::signal()) + " received; nothing sent");
  }

  void throw_if_stopping_or_faulted_locked() {
    throw_if_stopping_locked();
    throw_if_faulted_locked();
  }

  /// Enter the fault state and make the arm safe. Never throws.
  void enter_fault_locked(FaultAction action, const std::string& reason) noexcept {
    try {
      if (!faulted_) fault_reason_ = reason;
      else if (fault_reason_.find(reason) == std::string::npos) fault_reason_ += "; then: " + reason;
    } catch (...) {
    }
    faulted_ = true;
    watchdog_.disarm();
    if (action == FaultAction::hold_position) {
      try {
        hold_locked();
        return;
      } catch (...) {
        // could not hold (bus trouble): fall through to torque off
      }
    }
    disable_torque_best_effort_locked();
  }

  /// Servo status packets carried the alert bit: find out which error and react.
  void check_alerts_locked() {
    if (bus_.alerted_ids().empty()) return;
    const std::vector<std::uint8_t> ids = bus_.alerted_ids();
    bus_.clear_alerts();
    std::string reason;
    for (std::uint8_t id : ids) {
      std::string what = "alert bit set";
      try {
        const auto bits = static_cast<std::uint8_t>(bus_.read(id, reg::hardware_error_status));
        what = describe_hardware_error(bits) + " (" + detail::hex_byte(bits) + ")";
      } catch (const std::exception& e) {
        what += " (Hardware Error Status unreadable: " + std::string(e.what()) + ")";
      }
      if (!reason.empty()) reason += "; ";
      reason += "hardware error on servo ID " + std::to_string(id) + " (" + wx250s_servo_name(id) + "): " + what;
    }
    bus_.clear_alerts();
    enter_fault_locked(cfg_.safety.on_hardware_error, reason);
  }

  WidowXConfig cfg_;
  std::unique_ptr<Transport> transport_;
  DynamixelBus bus_;
  Wx250sKinematics kin_;
  GripperControl gripper_;
  JointLimiter limiter_;
  TickLimits ticks_;
  ArmLimits limits_;
  Watchdog watchdog_;

  mutable std::mutex bus_m_;  // guards everything below and every bus access
  std::vector<PingInfo> servos_;
  std::vector<ServoLimitRegisters> servo_limits_;
  JointMonitor joints_;
  bool torque_ = false;
  bool faulted_ = false;
  bool shutdown_handled_ = false;
  std::string fault_reason_;
  std::string last_torque_off_error_;
  clock::time_point last_comm_ok_ = clock::now();  // the last bus exchange every servo answered
  Joints6 q_goal_ = Joints6::Zero();
  Pose target_pose_;
  IkResult last_ik_;
  JointState state_;
  double gripper_target_ = 1.0;
  int gripper_pwm_ = 0;
  bool gripper_current_sent_ = false;
};

}  // namespace clam::robot
