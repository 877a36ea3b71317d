// clam/robot/widowx.hpp - the WidowX 250 6-DOF (wx250s) driver.
//
// Turns 7-D actions (delta xyz, delta rpy, gripper) into joint goals with damped-least-squares IK
// and sends them over a Dynamixel bus, with the safety rules of safety.hpp enforced here, on every
// goal, whoever asked for it:
//   - every goal goes through one choke point (safe_arm_goal_locked -> send_arm_goal_locked):
//     joint limits (clamp or refuse), tracking bound, max step per command, workspace box,
//     and a last tick-level check, so nothing outside the limits is ever written;
//   - shadow servos (IDs 3 and 5) are never sent goals: they follow IDs 2 and 4 through their
//     Secondary ID;
//   - the limits are the model's intersected with every servo's own limit registers (read at connect);
//   - every joint is checked on every state read (beyond its limits, not following its goal) and
//     every command reads Torque Enable of all servos first: a fault stops everything (torque off);
//   - a monitor thread runs the watchdog, watches for SIGINT/SIGTERM, polls the joints, Torque
//     Enable and Hardware Error Status, and stops the PWM gripper at its limits;
//   - torque off is one broadcast Sync Write first, verified afterwards; the destructor turns it off.
//
// Thread-safety: all public member functions may be called from any thread; bus access is
// serialized by one mutex shared with the monitor thread.
#pragma once

#include <clam/robot/control_table.hpp>
#include <clam/robot/dynamixel_bus.hpp>
#include <clam/robot/errors.hpp>
#include <clam/robot/robot_interface.hpp>
#include <clam/robot/safety.hpp>
#include <clam/robot/serial_port.hpp>
#include <clam/robot/transport.hpp>
#include <clam/robot/wx250s_kinematics.hpp>
#include <clam/robot/wx250s_model.hpp>

#include <Eigen/Dense>

#include <algorithm>
#include <array>
#include <atomic>
#include <chrono>
#include <cmath>
#include <condition_variable>
#include <cstdint>
#include <limits>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <vector>

namespace clam::robot {

enum class GripperMode {
  pwm,                     // Interbotix default: push with a fixed PWM, stopped at the limits by the driver
  current_based_position,  // position goal with a current limit (XM430 only: the XL430 has no current sensing)
  position,                // plain position goal
};

struct GripperConfig {
  GripperMode mode = GripperMode::pwm;
  /// Gripper servo angles (rad) at fully closed and fully open fingers. These are per-arm
  /// calibration values, not published facts: read them on your arm (torque off, move the fingers
  /// by hand, observe().joint state) and set them. The defaults are conservative placeholders.
  double closed_rad = -0.35;
  double open_rad = 1.25;
  /// |Goal PWM| while the gripper moves in PWM mode (the PWM limit of an XL430 is 885 = 100 %).
  int pwm = 300;
  /// Within this of the target angle the PWM gripper stops pushing (rad).
  double deadband_rad = 0.05;
  /// Closer than this to the target, push with a third of `pwm` (less overshoot).
  double slow_zone_rad = 0.15;
  /// Goal Current in current-based position mode (mA); 0 = the servo's own Current Limit.
  double current_ma = 0;
};

/// Time-based profile (Drive Mode bit 2): each goal is reached in `velocity` ms with ramps of
/// `acceleration` ms. Interbotix's default is 2000/300 ms for single moves; streaming goals at
/// 5 Hz needs a profile near the control period, or the arm only ever covers a fraction of a step.
struct TimeProfile {
  std::chrono::milliseconds velocity{400};
  std::chrono::milliseconds acceleration{100};
};

struct WidowXConfig {
  BusOptions bus{};
  double control_rate_hz = 5.0;
  TimeProfile control_profile{};
  Joints6 home = Joints6::Zero();
  double home_speed = 0.6;  // rad/s, joint-space moves (reset, move_to_joints)
  double home_rate_hz = 20.0;
  double home_tolerance = 0.02;  // rad
  std::chrono::milliseconds home_timeout{20'000};
  SafetyConfig safety{};
  GripperConfig gripper{};
  IkOptions ik{};
  bool start_monitor = true;
  std::chrono::milliseconds monitor_period{20};
  std::chrono::milliseconds health_period{100};  // joints, Torque Enable and Hardware Error Status of every servo
  /// The monitor faults (torque off, best effort) when no health poll has succeeded for this long:
  /// a servo unplugged, the bus gone. Shorter gaps (a noisy line, a USB stall) are ridden out.
  std::chrono::milliseconds communication_timeout{500};
  bool check_shadows = true;                       // compare shadow and primary positions on every read
  std::vector<std::uint16_t> accepted_models{model::xm430_w350, model::xl430_w250};
  bool reboot_on_hardware_error = false;           // at start-up: reboot a servo with a latched error
  std::chrono::milliseconds reboot_wait{500};      // a servo ignores the bus while it boots
  bool torque_off_on_destruction = true;
  std::chrono::milliseconds max_state_age{100};    // older readings are refreshed before a command
};

/// The limit registers of one servo, read at connect. Addresses from the ROBOTIS e-Manual, XM430 /
/// XL430 control table (EEPROM area): Current Limit 38 (2 B, 2.69 mA units, XM430 only: the XL430
/// has no current sensing), Velocity Limit 44 (4 B, 0.229 rpm units), Max Position Limit 48 and Min
/// Position Limit 52 (4 B, ticks; used in position mode, where Goal Position outside them is
/// refused with a Data Limit Error), PWM Limit 36 (2 B, 885 = 100 %).
struct ServoLimitRegisters {
  std::uint8_t id = 0;
  std::int32_t min_position = 0, max_position = 4095;  // ticks
  std::uint32_t velocity_limit = 0;                     // 0.229 rpm units
  std::uint32_t pwm_limit = 885;
  std::optional<std::uint32_t> current_limit;           // 2.69 mA units; none on an XL430
};

/// Velocity Limit units (0.229 rpm) -> rad/s.
inline constexpr double velocity_units_to_rad_s(double units) noexcept { return units * 0.229 * 2.0 * pi / 60.0; }
inline constexpr double current_unit_ma = 2.69;  // Current Limit / Goal Current unit (XM430)

/// The limits the driver enforces: the wx250s model's (wx250s_model.hpp) and the configuration's,
/// intersected with every servo's own registers (a shadow's too: it checks the same goal value).
struct ArmLimits {
  Joints6 lower = Joints6::Zero(), upper = Joints6::Zero();  // rad, before SafetyConfig::joint_margin
  std::array<std::int32_t, 6> tick_lo{}, tick_hi{};          // what a Goal Position may be
  Joints6 max_velocity = Joints6::Constant(std::numeric_limits<double>::infinity());  // rad/s
  int gripper_pwm = 0;                                        // |Goal PWM| of the PWM gripper
  std::optional<std::uint32_t> gripper_current;               // Goal Current units (current-based mode)
  /// One line per limit a servo made narrower than the model's ("elbow upper 1.0002 rad (Max
  /// Position Limit of servo ID 4)").
  std::vector<std::string> narrowed;
};

/// Raw joint state as read from the servos.
struct JointState {
  Joints6 position = Joints6::Zero();  // rad
  Joints6 velocity = Joints6::Zero();  // rad/s
  double gripper_position = 0;         // gripper servo angle, rad
  double gripper_velocity = 0;
  std::array<double, 2> shadow_position{};  // IDs 3 and 5, rad
  std::chrono::steady_clock::time_point stamp{};
};

class WidowX final : public RobotInterface {
 public:
  using clock = std::chrono::steady_clock;

  /// Drive the arm over any transport (the real SerialPort, or the simulator's pty through one).
  explicit WidowX(std::unique_ptr<Transport> transport, WidowXConfig config = {})
      : cfg_(std::move(config)), transport_(std::move(transport)), bus_(*transport_, cfg_.bus),
        watchdog_(cfg_.safety.watchdog_timeout) {
    set_limits(model_limits());  // the model's until the servos' own registers are read
    validate_config();
    {
      std::lock_guard lk(bus_m_);
      configure_locked();
    }
    if (cfg_.start_monitor) monitor_ = std::thread([this] { monitor_loop(); });
  }

  /// Open the U2D2 at `device` (1 Mbps).
  explicit WidowX(const std::string& device, WidowXConfig config = {})
      : WidowX(std::make_unique<SerialPort>(SerialPortOptions{device, 1'000'000}), std::move(config)) {}

  WidowX(const WidowX&) = delete;
  WidowX& operator=(const WidowX&) = delete;

  ~WidowX() override {
    stop_monitor();
    if (!cfg_.torque_off_on_destruction) return;
    std::lock_guard lk(bus_m_);
    disable_torque_best_effort_locked();
  }

  // ---- RobotInterface ----------------------------------------------------------------------------

  std::string name() const override { return "widowx250s"; }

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
    if (!a.allFinite()) throw SafetyViolation("action " + format_vector(a) + " contains NaN or infinity; nothing sent");
    check_tick_locked();
    watchdog_.kick();
    const SafetyConfig& S = cfg_.safety;

    Eigen::Vector3d dp = a.head<3>(), dr = a.segment<3>(3);
    limit_norm(dp, S.max_action_translation, "translation", "m");
    limit_norm(dr, S.max_action_rotation, "rotation", "rad");

    Pose target;
    target.position = target_pose_.position + dp;
    target.rotation = rotation_from_rpy(dr) * target_pose_.rotation;
    if (!S.workspace.contains(target.position)) {
      if (S.workspace_policy == LimitPolicy::refuse)
        throw SafetyViolation("target " + S.workspace.describe(target.position) + " (policy: refuse; nothing sent)");
      target.position = S.workspace.clamp(target.position);
    }
    last_ik_ = kin_.inverse(target, q_goal_, Joints6(limiter_.lower()), Joints6(limiter_.upper()), cfg_.ik);
    if (S.workspace_policy == LimitPolicy::refuse && !last_ik_.converged &&
        (last_ik_.position_error > 0.005 || last_ik_.orientation_error > 0.05))
      throw SafetyViolation("target pose is not reachable inside the joint limits (IK residual " +
                            std::to_string(last_ik_.position_error) + " m, " + std::to_string(last_ik_.orientation_error) +
                            " rad; policy: refuse; nothing sent)");
    const Joints6 q = safe_arm_goal_locked(last_ik_.q, /*check_workspace=*/true);
    send_arm_goal_locked(q);
    // Keep the target (so a step cut short by the step limit is finished next time) but never let
    // it lead the goal sent by more than one maximal action: no wind-up toward an unreachable pose.
    target_pose_ = bounded_lead(target, kin_.forward(q));
    set_gripper_locked(a[6]);
    check_alerts_locked();
  }

  // ---- joint-level API ---------------------------------------------------------------------------

  /// One joint-space command through the safety filter (limits, tracking bound, max step).
  void command_joints(const Joints6& q) {
    std::lock_guard lk(bus_m_);
    throw_if_stopping_or_faulted_locked();
    if (!torque_) throw RobotFault("WidowX: torque is off; call enable_torque() before command_joints()");
    check_tick_locked();
    watchdog_.kick();
    const Joints6 s = safe_arm_goal_locked(q, /*check_workspace=*/false);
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
      goal = Joints6(limiter_.limit(q_target));                  // refuse / clamp the destination itself
      final_goal = quantize(Joints6(limiter_.limit(quantize(goal))));  // the last goal actually sent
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
            why += " " + std::string(wx250s_arm_joints[static_cast<std::size_t>(i)].name) + " " + std::to_string(js.position[i]) + "/" + std::to_string(goal[i]);
          enter_fault_locked(FaultAction::hold_position, why);
          throw RobotFault("WidowX: " + why);
        }
        Joints6 s = safe_arm_goal_locked(goal, false);
        s = quantize(Joints6(limiter_.step(q_goal_, s, step)));  // the per-joint (servo velocity) bounds apply too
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
  void enable_torque() {
    std::lock_guard lk(bus_m_);
    throw_if_stopping_or_faulted_locked();
    enable_torque_locked();
  }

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
    following_count_.fill(0);
    const JointState js = read_state_locked();
    q_goal_ = js.position;
    if (torque_) send_arm_goal_locked(clamp_to_ticks(js.position));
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
    configure_ram_locked();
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
  /// The limits in force: the model's intersected with the servos' own registers (read at connect).
  const ArmLimits& limits() const noexcept { return limits_; }
  const std::vector<ServoLimitRegisters>& servo_limits() const noexcept { return servo_limits_; }
  /// Why the last best-effort torque off (on a fault, at destruction) did not complete; empty if it did.
  std::string last_torque_off_error() const {
    std::lock_guard lk(bus_m_);
    return last_torque_off_error_;
  }

  /// Gripper servo angle -> opening in [0, 1].
  double gripper_opening(double angle) const {
    return std::clamp((angle - cfg_.gripper.closed_rad) / (cfg_.gripper.open_rad - cfg_.gripper.closed_rad), 0.0, 1.0);
  }
  /// Approximate finger position (m from the centre, per finger): linear between the 15 and 37 mm
  /// stops over the calibrated angle range.
  double finger_position(double angle) const {
    return wx250s_finger_min_m + gripper_opening(angle) * (wx250s_finger_max_m - wx250s_finger_min_m);
  }

 private:
  static constexpr std::array<std::uint8_t, 6> arm_ids_ = {1, 2, 4, 6, 7, 8};
  static constexpr std::array<std::uint8_t, 7> commanded_ids_ = {1, 2, 4, 6, 7, 8, 9};
  static constexpr std::array<std::uint8_t, 2> shadow_ids_ = {3, 5};
  static constexpr std::array<std::uint8_t, 2> shadow_primary_ = {2, 4};
  static constexpr std::array<Eigen::Index, 2> shadow_joint_ = {1, 2};
  static constexpr std::uint8_t gripper_id_ = wx250s_gripper_joint.id;

  /// The model's limits (wx250s_model.hpp; ticks: no margin, inside 0..4095 of position mode) and
  /// the configured gripper PWM, before any servo is asked.
  ArmLimits model_limits() const {
    ArmLimits L;
    for (std::size_t i = 0; i < 6; ++i) {
      const auto j = static_cast<Eigen::Index>(i);
      L.lower[j] = wx250s_arm_joints[i].lower;
      L.upper[j] = wx250s_arm_joints[i].upper;
      L.tick_lo[i] = std::max<std::int32_t>(0, static_cast<std::int32_t>(std::ceil(L.lower[j] * ticks_per_rad)) + tick_center);
      L.tick_hi[i] = std::min<std::int32_t>(4095, static_cast<std::int32_t>(std::floor(L.upper[j] * ticks_per_rad)) + tick_center);
    }
    L.gripper_pwm = cfg_.gripper.pwm;
    return L;
  }

  /// Install limits: the joint limiter (with margin), and per-joint step bounds so that no joint is
  /// asked to move faster than its servo's Velocity Limit allows between two commands.
  void set_limits(ArmLimits L) {
    std::vector<std::string> names;
    for (const auto& j : wx250s_arm_joints) names.emplace_back(j.name);
    JointLimiter lim(names, L.lower, L.upper, cfg_.safety.joint_margin, cfg_.safety.max_joint_step, cfg_.safety.joint_policy);
    Eigen::VectorXd bounds = Eigen::VectorXd::Constant(6, cfg_.safety.max_joint_step);
    for (Eigen::Index j = 0; j < 6; ++j)
      if (std::isfinite(L.max_velocity[j])) bounds[j] = std::min(bounds[j], L.max_velocity[j] / std::max(cfg_.control_rate_hz, cfg_.home_rate_hz));
    lim.set_step_bounds(bounds);
    limiter_ = std::move(lim);
    limits_ = std::move(L);
  }

  void validate_config() const {
    const auto& g = cfg_.gripper;
    if (!(g.closed_rad < g.open_rad))
      throw std::invalid_argument("GripperConfig: closed_rad (" + std::to_string(g.closed_rad) + ") must be below open_rad (" +
                                  std::to_string(g.open_rad) + ")");
    if (g.pwm <= 0 || g.pwm > 885) throw std::invalid_argument("GripperConfig: pwm must be in 1..885, got " + std::to_string(g.pwm));
    if (!(cfg_.home_rate_hz > 0) || !(cfg_.home_speed > 0) || !(cfg_.control_rate_hz > 0))
      throw std::invalid_argument("WidowXConfig: rates and home_speed must be positive");
    if (!limiter_.contains(Eigen::VectorXd(cfg_.home), 1e-12))
      throw std::invalid_argument("WidowXConfig: home pose " + format_vector(cfg_.home) + " is outside the joint limits (with margin)");
    const auto& S = cfg_.safety;
    if (!(S.max_following_error > S.max_tracking_error) || S.following_error_checks < 1 || !(S.limit_tolerance >= 0))
      throw std::invalid_argument("SafetyConfig: max_following_error (" + std::to_string(S.max_following_error) +
                                  ") must exceed max_tracking_error (" + std::to_string(S.max_tracking_error) +
                                  "), following_error_checks must be >= 1 and limit_tolerance >= 0");
    if (!(g.current_ma >= 0)) throw std::invalid_argument("GripperConfig: current_ma must be >= 0, got " + std::to_string(g.current_ma));
  }

  /// Read every servo's limit registers and intersect them with the model's: a servo configured
  /// narrower is never sent a goal it would refuse. Refuses servos that leave no room to move.
  void read_servo_limits_locked(const std::string& dev) {
    servo_limits_.clear();
    for (const PingInfo& p : servos_) {
      ServoLimitRegisters r;
      r.id = p.id;
      r.min_position = static_cast<std::int32_t>(bus_.read(p.id, reg::min_position_limit));
      r.max_position = static_cast<std::int32_t>(bus_.read(p.id, reg::max_position_limit));
      r.velocity_limit = bus_.read(p.id, reg::velocity_limit);
      r.pwm_limit = bus_.read(p.id, reg::pwm_limit);
      if (p.model_number != model::xl430_w250) r.current_limit = bus_.read(p.id, reg::current_limit);
      if (r.velocity_limit == 0)
        throw ServoConfigError("WidowX on " + dev + ": servo ID " + std::to_string(p.id) + " (" + wx250s_servo_name(p.id) +
                               ") has Velocity Limit 0: it cannot move; set it (address 44) with torque off");
      servo_limits_.push_back(r);
    }
    auto regs = [&](std::uint8_t id) -> const ServoLimitRegisters& {
      for (const auto& r : servo_limits_)
        if (r.id == id) return r;
      throw ServoConfigError("WidowX on " + dev + ": no limit registers read for servo ID " + std::to_string(id));
    };
    ArmLimits L = model_limits();
    for (std::size_t i = 0; i < 6; ++i) {
      const auto j = static_cast<Eigen::Index>(i);
      const JointSpec& spec = wx250s_arm_joints[i];
      for (int sid : {static_cast<int>(spec.id), spec.shadow_id}) {
        if (sid < 0) continue;
        const auto id = static_cast<std::uint8_t>(sid);
        const ServoLimitRegisters& r = regs(id);
        const std::string who = " of servo ID " + std::to_string(id) + " (" + wx250s_servo_name(id) + ")";
        // Narrower only where the servo refuses a tick the model allows (a +-pi joint's model range
        // already ends at tick 0 / 4095, the factory limits).
        if (r.min_position > L.tick_lo[i]) {
          L.tick_lo[i] = r.min_position;
          L.lower[j] = ticks_to_rad(r.min_position);
          L.narrowed.push_back(std::string(spec.name) + " lower " + std::to_string(L.lower[j]) + " rad (Min Position Limit" + who + ")");
        }
        if (r.max_position < L.tick_hi[i]) {
          L.tick_hi[i] = r.max_position;
          L.upper[j] = ticks_to_rad(r.max_position);
          L.narrowed.push_back(std::string(spec.name) + " upper " + std::to_string(L.upper[j]) + " rad (Max Position Limit" + who + ")");
        }
        const double v = velocity_units_to_rad_s(r.velocity_limit);
        if (v < L.max_velocity[j]) L.max_velocity[j] = v;
        if (!(L.upper[j] - L.lower[j] > 2 * cfg_.safety.joint_margin) || L.tick_lo[i] > L.tick_hi[i])
          throw ServoConfigError("WidowX on " + dev + ": joint " + std::string(spec.name) + " has no room to move: the model allows [" +
                                 std::to_string(spec.lower) + ", " + std::to_string(spec.upper) + "] rad, the position limits" + who +
                                 " are [" + std::to_string(r.min_position) + ", " + std::to_string(r.max_position) + "] ticks, margin " +
                                 std::to_string(cfg_.safety.joint_margin) + " rad");
      }
    }
    const ServoLimitRegisters& g = regs(gripper_id_);
    if (cfg_.gripper.mode == GripperMode::pwm && static_cast<std::uint32_t>(L.gripper_pwm) > g.pwm_limit) {
      L.gripper_pwm = static_cast<int>(g.pwm_limit);
      L.narrowed.push_back("gripper PWM " + std::to_string(g.pwm_limit) + " (PWM Limit of servo ID 9)");
      if (L.gripper_pwm == 0)
        throw ServoConfigError("WidowX on " + dev + ": servo ID 9 (gripper) has PWM Limit 0: the PWM gripper cannot move");
    }
    if (g.current_limit) {
      const double want = cfg_.gripper.current_ma > 0 ? cfg_.gripper.current_ma / current_unit_ma : static_cast<double>(*g.current_limit);
      L.gripper_current = static_cast<std::uint32_t>(std::min<double>(std::floor(want), *g.current_limit));
    }
    set_limits(std::move(L));
    if (!limiter_.contains(Eigen::VectorXd(cfg_.home), 1e-12))
      throw ServoConfigError("WidowX on " + dev + ": home pose " + format_vector(cfg_.home) + " is outside the joint limits read from the servos " +
                             "(lower " + format_vector(limiter_.lower()) + ", upper " + format_vector(limiter_.upper()) + " rad with margin)");
  }

  // ---- start-up ----------------------------------------------------------------------------------

  void configure_locked() {
    const std::string dev = transport_->name();
    // 1. Every servo answers, with a model we know.
    for (std::uint8_t id : wx250s_all_ids) {
      PingInfo info;
      try {
        info = bus_.ping(id);
      } catch (const ProtocolError& e) {
        throw ServoConfigError("WidowX on " + dev + ": servo ID " + std::to_string(id) + " (" + wx250s_servo_name(id) +
                               ") did not answer Ping: " + e.what());
      }
      if (std::find(cfg_.accepted_models.begin(), cfg_.accepted_models.end(), info.model_number) == cfg_.accepted_models.end()) {
        std::string accepted;
        for (std::uint16_t m : cfg_.accepted_models) accepted += (accepted.empty() ? "" : ", ") + std::string(model::name(m)) + " (" + std::to_string(m) + ")";
        throw ServoConfigError("WidowX on " + dev + ": servo ID " + std::to_string(id) + " (" + wx250s_servo_name(id) +
                               ") is model number " + std::to_string(info.model_number) + " (" + model::name(info.model_number) +
                               "), expected one of: " + accepted);
      }
      servos_.push_back(info);
    }
    // 2. No latched hardware error.
    for (std::uint8_t id : wx250s_all_ids) {
      const auto err = static_cast<std::uint8_t>(bus_.read(id, reg::hardware_error_status));
      if (err == 0) continue;
      if (!cfg_.reboot_on_hardware_error)
        throw ServoConfigError("WidowX on " + dev + ": servo ID " + std::to_string(id) + " (" + wx250s_servo_name(id) +
                               ") reports Hardware Error Status " + detail::hex_byte(err) + " (" + describe_hardware_error(err) +
                               "); fix the cause and reboot it (or set reboot_on_hardware_error)");
      bus_.reboot(id);
      std::this_thread::sleep_for(cfg_.reboot_wait);
    }
    bus_.clear_alerts();
    // 3. Torque off everywhere: EEPROM (modes) can only be written with torque off.
    for (std::uint8_t id : wx250s_all_ids) bus_.write(id, reg::torque_enable, 0);
    torque_ = false;
    // 4. The shadows really are shadows: Secondary ID = primary, opposite direction.
    for (std::size_t k = 0; k < 2; ++k) {
      const std::uint8_t s = shadow_ids_[k], p = shadow_primary_[k];
      const auto sec = bus_.read(s, reg::secondary_id);
      if (sec != p)
        throw ServoConfigError("WidowX on " + dev + ": servo ID " + std::to_string(s) + " (" + wx250s_servo_name(s) +
                               ") has Secondary ID " + std::to_string(sec) + ", expected " + std::to_string(p) +
                               ": it would not follow its primary and the two would fight");
    }
    // 5. The servos' own limit registers, intersected with the model's.
    read_servo_limits_locked(dev);
    // 6. Operating modes. A write to a primary also reaches its shadow through the Secondary ID.
    const std::uint8_t gripper_mode = cfg_.gripper.mode == GripperMode::pwm
                                          ? static_cast<std::uint8_t>(OperatingMode::pwm)
                                          : cfg_.gripper.mode == GripperMode::current_based_position
                                                ? static_cast<std::uint8_t>(OperatingMode::current_based_position)
                                                : static_cast<std::uint8_t>(OperatingMode::position);
    for (std::uint8_t id : commanded_ids_) {
      const std::uint8_t want = id == gripper_id_ ? gripper_mode : static_cast<std::uint8_t>(OperatingMode::position);
      if (bus_.read(id, reg::operating_mode) == want) continue;
      try {
        bus_.write(id, reg::operating_mode, want);
      } catch (const ServoError& e) {
        throw ServoConfigError("WidowX on " + dev + ": servo ID " + std::to_string(id) + " (" + wx250s_servo_name(id) +
                               ") refused Operating Mode " + std::to_string(want) + " (" + operating_mode_name(want) + "): " + e.what());
      }
    }
    for (std::size_t k = 0; k < 2; ++k) {
      const auto sm = bus_.read(shadow_ids_[k], reg::operating_mode), pm = bus_.read(shadow_primary_[k], reg::operating_mode);
      if (sm != pm)
        throw ServoConfigError("WidowX on " + dev + ": shadow servo ID " + std::to_string(shadow_ids_[k]) + " is in Operating Mode " +
                               std::to_string(sm) + " but its primary is in " + std::to_string(pm));
    }
    // 7. Time-based profiles (Drive Mode bit 2), keeping each servo's direction bit. Writing a
    //    primary's Drive Mode overwrites its shadow's too (Secondary ID), reverse bit included:
    //    restore the shadow's own value right after, then verify the pair still runs opposite.
    std::array<std::uint8_t, 2> shadow_dm{};
    for (std::size_t k = 0; k < 2; ++k) shadow_dm[k] = static_cast<std::uint8_t>(bus_.read(shadow_ids_[k], reg::drive_mode));
    for (std::uint8_t id : commanded_ids_) {
      const auto dm = static_cast<std::uint8_t>(bus_.read(id, reg::drive_mode));
      const auto want = static_cast<std::uint8_t>(dm | drive_mode_bit::time_based);
      if (dm == want) continue;
      bus_.write(id, reg::drive_mode, want);
      for (std::size_t k = 0; k < 2; ++k)
        if (shadow_primary_[k] == id)
          bus_.write(shadow_ids_[k], reg::drive_mode, static_cast<std::uint8_t>(shadow_dm[k] | drive_mode_bit::time_based));
    }
    for (std::size_t k = 0; k < 2; ++k) {
      const auto sdm = bus_.read(shadow_ids_[k], reg::drive_mode), pdm = bus_.read(shadow_primary_[k], reg::drive_mode);
      if (((sdm ^ pdm) & drive_mode_bit::reverse) == 0)
        throw ServoConfigError("WidowX on " + dev + ": shadow servo ID " + std::to_string(shadow_ids_[k]) + " and its primary ID " +
                               std::to_string(shadow_primary_[k]) + " turn the same way (Drive Mode " + detail::hex_byte(static_cast<std::uint8_t>(sdm)) +
                               " vs " + detail::hex_byte(static_cast<std::uint8_t>(pdm)) + "); the shadow must be reversed");
      if (!(sdm & drive_mode_bit::time_based) || !(pdm & drive_mode_bit::time_based))
        throw ServoConfigError("WidowX on " + dev + ": time-based profile not set on servo ID " + std::to_string(shadow_ids_[k]) +
                               " or " + std::to_string(shadow_primary_[k]));
    }
    configure_ram_locked();
    const JointState js = read_state_locked();
    q_goal_ = js.position;
    target_pose_ = kin_.forward(q_goal_);
    check_alerts_locked();
  }

  /// RAM settings (lost on reboot): profiles, gripper PWM off.
  void configure_ram_locked() {
    for (std::uint8_t id : commanded_ids_) {  // unicast with status: we know each servo took it
      bus_.write(id, reg::profile_velocity, static_cast<std::uint32_t>(cfg_.control_profile.velocity.count()));
      bus_.write(id, reg::profile_acceleration, static_cast<std::uint32_t>(cfg_.control_profile.acceleration.count()));
    }
    if (cfg_.gripper.mode == GripperMode::pwm) bus_.write(gripper_id_, reg::goal_pwm, 0);
    gripper_pwm_ = 0;
  }

  // ---- state -------------------------------------------------------------------------------------

  JointState read_state_locked() {
    // Present Velocity (128) and Present Position (132) in one Sync Read of every servo.
    const auto raw = bus_.sync_read(reg::present_velocity.address, 8, wx250s_all_ids);
    JointState js;
    js.stamp = clock::now();
    auto vel = [&](std::size_t k) {
      return sign_extend(get_le(std::span(raw[k]).first(4)), 4) * 0.229 * 2.0 * pi / 60.0;
    };
    auto pos = [&](std::size_t k) { return ticks_to_rad(static_cast<std::int32_t>(get_le(std::span(raw[k]).subspan(4, 4)))); };
    auto index_of = [&](std::uint8_t id) {
      return static_cast<std::size_t>(std::find(wx250s_all_ids.begin(), wx250s_all_ids.end(), id) - wx250s_all_ids.begin());
    };
    for (std::size_t j = 0; j < 6; ++j) {
      js.position[static_cast<Eigen::Index>(j)] = pos(index_of(arm_ids_[j]));
      js.velocity[static_cast<Eigen::Index>(j)] = vel(index_of(arm_ids_[j]));
    }
    js.gripper_position = pos(index_of(gripper_id_));
    js.gripper_velocity = vel(index_of(gripper_id_));
    for (std::size_t k = 0; k < 2; ++k) js.shadow_position[k] = pos(index_of(shadow_ids_[k]));
    state_ = js;
    last_comm_ok_ = js.stamp;
    check_joints_locked(js);
    if (cfg_.check_shadows) {
      for (std::size_t k = 0; k < 2; ++k) {
        const double d = std::abs(js.shadow_position[k] - js.position[shadow_joint_[k]]);
        if (d > cfg_.safety.shadow_tolerance && !faulted_)
          enter_fault_locked(cfg_.safety.on_hardware_error,
                             "shadow servo ID " + std::to_string(shadow_ids_[k]) + " (" + wx250s_servo_name(shadow_ids_[k]) + ") reads " +
                                 std::to_string(js.shadow_position[k]) + " rad but its primary ID " + std::to_string(shadow_primary_[k]) +
                                 " reads " + std::to_string(js.position[shadow_joint_[k]]) + " rad");
      }
    }
    return js;
  }

  const JointState& fresh_state_locked() {
    if (clock::now() - state_.stamp > cfg_.max_state_age) read_state_locked();
    return state_;
  }

  // ---- joint health: every joint, every tick -----------------------------------------------------

  std::string joint_label(std::size_t j) const {
    return "joint " + std::string(wx250s_arm_joints[j].name) + " (servo ID " + std::to_string(wx250s_arm_joints[j].id) + ")";
  }

  /// On every state read while torque is on: a joint beyond its limits, or not following its goal
  /// (further from it than max_following_error for following_error_checks reads in a row: limp,
  /// blocked or pushed), is a fault.
  void check_joints_locked(const JointState& js) {
    if (!torque_ || faulted_) return;
    const SafetyConfig& S = cfg_.safety;
    for (std::size_t i = 0; i < 6; ++i) {
      const auto j = static_cast<Eigen::Index>(i);
      const double q = js.position[j];
      if (q < limits_.lower[j] - S.limit_tolerance || q > limits_.upper[j] + S.limit_tolerance) {
        enter_fault_locked(S.on_joint_fault, joint_label(i) + " is at " + std::to_string(q) + " rad, beyond its limits [" +
                                                 std::to_string(limits_.lower[j]) + ", " + std::to_string(limits_.upper[j]) + "] rad");
        return;
      }
      const double err = std::abs(q - q_goal_[j]);
      following_count_[i] = err > S.max_following_error ? following_count_[i] + 1 : 0;
      if (following_count_[i] >= S.following_error_checks) {
        enter_fault_locked(S.on_joint_fault, joint_label(i) + " is not following its goal: at " + std::to_string(q) + " rad, goal " +
                                                 std::to_string(q_goal_[j]) + " rad, " + std::to_string(err) + " rad away for " +
                                                 std::to_string(following_count_[i]) + " reads in a row (max_following_error " +
                                                 std::to_string(S.max_following_error) + "): limp, blocked or pushed");
        return;
      }
    }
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
    o.gripper = gripper_opening(js.gripper_position);
    const Pose p = kin_.forward(js.position);
    o.ee_position = p.position;
    o.ee_rpy = rpy_from_rotation(p.rotation);
    o.stamp = js.stamp;
    return o;
  }

  // ---- the safety choke point --------------------------------------------------------------------

  /// Every arm goal passes here: limits (clamp/refuse), tracking bound, max step, workspace.
  Joints6 safe_arm_goal_locked(const Joints6& proposed, bool check_workspace) {
    const SafetyConfig& S = cfg_.safety;
    Joints6 q = Joints6(limiter_.limit(proposed));  // NaN / out of limits handled (clamp or throw)
    const JointState& js = fresh_state_locked();
    for (Eigen::Index j = 0; j < 6; ++j) {
      // A joint already further from its goal than a goal may lead is being pushed (or is limp):
      // its goal stays put, neither following the push nor moving away; the joint monitor faults.
      if (std::abs(q_goal_[j] - js.position[j]) > S.max_tracking_error) q[j] = q_goal_[j];
      else q[j] = std::clamp(q[j], js.position[j] - S.max_tracking_error, js.position[j] + S.max_tracking_error);
    }
    q = q.cwiseMax(Joints6(limiter_.lower())).cwiseMin(Joints6(limiter_.upper()));
    q = quantize(Joints6(limiter_.step(q_goal_, q)));  // checks below see exactly what is sent
    if (!check_workspace) return q;
    const double v0 = S.workspace.violation(kin_.forward(q_goal_).position);
    auto ok = [&](const Joints6& x) { return S.workspace.violation(kin_.forward(x).position) <= v0 + 1e-9; };
    if (ok(q)) return q;
    if (S.workspace_policy == LimitPolicy::refuse)
      throw SafetyViolation("joint goal would put the " + S.workspace.describe(kin_.forward(q).position) + " (policy: refuse; nothing sent)");
    double lo = 0.0, hi = 1.0;  // largest fraction of the step whose (quantized) goal stays inside
    for (int i = 0; i < 30; ++i) {
      const double mid = 0.5 * (lo + hi);
      (ok(quantize(Joints6(q_goal_ + mid * (q - q_goal_)))) ? lo : hi) = mid;
    }
    const Joints6 out = quantize(Joints6(q_goal_ + lo * (q - q_goal_)));
    return ok(out) ? out : q_goal_;
  }

  /// Write an arm goal (already filtered). Checks the ticks once more against the hardware limits.
  void send_arm_goal_locked(const Joints6& q) {
    std::vector<std::pair<std::uint8_t, std::int32_t>> goals;
    goals.reserve(6);
    for (std::size_t j = 0; j < 6; ++j) {
      const std::int32_t t = rad_to_ticks(q[static_cast<Eigen::Index>(j)]);
      if (t < limits_.tick_lo[j] || t > limits_.tick_hi[j])  // cannot happen after the filter: a driver bug, refuse loudly
        throw SafetyViolation("internal: goal of " + std::to_string(t) + " ticks for joint " + std::string(wx250s_arm_joints[j].name) +
                              " is outside [" + std::to_string(limits_.tick_lo[j]) + ", " + std::to_string(limits_.tick_hi[j]) + "]; nothing sent");
      goals.emplace_back(arm_ids_[j], t);
    }
    bus_.sync_write(reg::goal_position, goals);
    q_goal_ = q;
  }

  Pose bounded_lead(const Pose& target, const Pose& reached) const {
    Pose t = target;
    const Eigen::Vector3d dp = target.position - reached.position;
    if (dp.norm() > cfg_.safety.max_action_translation) t.position = reached.position + dp * (cfg_.safety.max_action_translation / dp.norm());
    const Eigen::Vector3d dr = rotation_log(target.rotation * reached.rotation.transpose());
    if (dr.norm() > cfg_.safety.max_action_rotation)
      t.rotation = Eigen::AngleAxisd(cfg_.safety.max_action_rotation, dr.normalized()).toRotationMatrix() * reached.rotation;
    return t;
  }

  /// Round to the servo's tick resolution (what the servo will actually be sent), never rounding
  /// past the hardware limits.
  Joints6 quantize(const Joints6& q) const {
    Joints6 out;
    for (std::size_t j = 0; j < 6; ++j)
      out[static_cast<Eigen::Index>(j)] = ticks_to_rad(std::clamp(rad_to_ticks(q[static_cast<Eigen::Index>(j)]), limits_.tick_lo[j], limits_.tick_hi[j]));
    return out;
  }

  Joints6 clamp_to_ticks(const Joints6& q) const {
    Joints6 out;
    for (std::size_t j = 0; j < 6; ++j)
      out[static_cast<Eigen::Index>(j)] = ticks_to_rad(std::clamp(rad_to_ticks(q[static_cast<Eigen::Index>(j)]), limits_.tick_lo[j], limits_.tick_hi[j]));
    return out;
  }

  // ---- gripper -----------------------------------------------------------------------------------

  /// Bang-bang PWM toward the target with hysteresis: a push stops once the target is reached or
  /// crossed (never reversed by the monitor, which would oscillate when the loop runs late), never
  /// continues past a limit, and slows down near the target to limit the overshoot.
  int gripper_pwm_for(double present, int current) const {
    const auto& g = cfg_.gripper;
    const double target = g.closed_rad + gripper_target_ * (g.open_rad - g.closed_rad);
    const double err = target - present;
    if (current > 0 && err <= g.deadband_rad) return 0;
    if (current < 0 && err >= -g.deadband_rad) return 0;
    if (std::abs(err) <= g.deadband_rad) return 0;
    if (err > 0 && present >= g.open_rad) return 0;    // never push past the open limit
    if (err < 0 && present <= g.closed_rad) return 0;  // nor past the closed one
    const int pwm = limits_.gripper_pwm;  // the configured PWM, at most the servo's PWM Limit
    const int magnitude = std::abs(err) < g.slow_zone_rad ? std::max(1, pwm / 3) : pwm;
    return err > 0 ? magnitude : -magnitude;
  }

  void set_gripper_locked(double opening) {
    if (!std::isfinite(opening)) throw SafetyViolation("gripper command " + std::to_string(opening) + " is not finite; nothing sent");
    const double previous_target = gripper_target_;
    gripper_target_ = std::clamp(opening, 0.0, 1.0);
    const auto& g = cfg_.gripper;
    if (g.mode == GripperMode::pwm) {
      // A new target starts a new push (possibly reversing); the same target continues the current one.
      const int current = gripper_target_ == previous_target ? gripper_pwm_ : 0;
      const int pwm = gripper_pwm_for(fresh_state_locked().gripper_position, current);
      if (pwm != gripper_pwm_) {
        bus_.write(gripper_id_, reg::goal_pwm, static_cast<std::uint32_t>(pwm));
        gripper_pwm_ = pwm;
      }
    } else {
      const double angle = std::clamp(g.closed_rad + gripper_target_ * (g.open_rad - g.closed_rad), g.closed_rad, g.open_rad);
      if (g.mode == GripperMode::current_based_position && limits_.gripper_current && !gripper_current_sent_) {
        bus_.write(gripper_id_, reg::goal_current, *limits_.gripper_current);  // at most the servo's Current Limit
        gripper_current_sent_ = true;
      }
      bus_.write(gripper_id_, reg::goal_position, static_cast<std::uint32_t>(rad_to_ticks(angle)));
    }
  }

  // ---- torque ------------------------------------------------------------------------------------

  void enable_torque_locked() {
    const JointState js = read_state_locked();
    check_alerts_locked();
    throw_if_faulted_locked();
    for (std::size_t j = 0; j < 6; ++j) {
      const std::int32_t t = rad_to_ticks(js.position[static_cast<Eigen::Index>(j)]);
      if (t < limits_.tick_lo[j] || t > limits_.tick_hi[j])
        throw SafetyViolation("joint " + std::string(wx250s_arm_joints[j].name) + " is at " + std::to_string(js.position[static_cast<Eigen::Index>(j)]) +
                              " rad, outside its limits [" + std::to_string(limits_.lower[static_cast<Eigen::Index>(j)]) + ", " +
                              std::to_string(limits_.upper[static_cast<Eigen::Index>(j)]) + "]: move it inside by hand before enabling torque");
    }
    // Goal := present, so that torque on moves nothing.
    send_arm_goal_locked(js.position);
    if (cfg_.gripper.mode == GripperMode::pwm) {
      bus_.write(gripper_id_, reg::goal_pwm, 0);
      gripper_pwm_ = 0;
    } else {
      bus_.write(gripper_id_, reg::goal_position, static_cast<std::uint32_t>(rad_to_ticks(js.gripper_position)));
    }
    gripper_target_ = gripper_opening(js.gripper_position);
    std::vector<std::pair<std::uint8_t, std::int32_t>> on;
    for (std::uint8_t id : commanded_ids_) on.emplace_back(id, 1);  // the shadows follow via Secondary ID
    bus_.sync_write(reg::torque_enable, on);
    const auto t = bus_.sync_read(reg::torque_enable.address, 1, wx250s_all_ids);
    for (std::size_t i = 0; i < t.size(); ++i) {
      if (t[i][0] == 1) continue;
      disable_torque_best_effort_locked();
      throw ServoConfigError("WidowX: servo ID " + std::to_string(wx250s_all_ids[i]) + " (" + wx250s_servo_name(wx250s_all_ids[i]) +
                             ") did not enable torque (Torque Enable reads " + std::to_string(t[i][0]) + "); torque is off on all servos");
    }
    torque_ = true;
    following_count_.fill(0);
    gripper_current_sent_ = false;
    target_pose_ = kin_.forward(q_goal_);
  }

  /// Torque off: first one broadcast Sync Write to every servo (shadows too: off is always safe),
  /// before anything that waits for a reply, so a silent or garbled servo cannot delay it; then
  /// the PWM gripper's stop (also a Sync Write), then verification, resending to servos still on.
  /// TorqueOffError if the broadcast could not be sent, or some servo could not be verified.
  void disable_torque_locked() {
    std::vector<std::pair<std::uint8_t, std::int32_t>> off;
    for (std::uint8_t id : wx250s_all_ids) off.emplace_back(id, 0);
    try {
      bus_.sync_write(reg::torque_enable, off);
    } catch (const std::exception& e) {
      throw TorqueOffError(false, {wx250s_all_ids.begin(), wx250s_all_ids.end()}, std::string("WidowX: torque off could not be sent: ") + e.what());
    }
    torque_ = false;
    watchdog_.disarm();
    if (cfg_.gripper.mode == GripperMode::pwm) {
      const std::pair<std::uint8_t, std::int32_t> stop[] = {{gripper_id_, 0}};
      bus_.sync_write(reg::goal_pwm, stop);
      gripper_pwm_ = 0;
    }
    std::vector<std::uint8_t> silent, on;
    std::string why_silent;
    std::vector<std::uint8_t> check(wx250s_all_ids.begin(), wx250s_all_ids.end());
    for (int round = 0; round < 3 && !check.empty(); ++round) {
      if (round > 0) bus_.sync_write(reg::torque_enable, off);
      on.clear();
      for (const auto& [id, value] : read_torque_enable_locked(check, why_silent)) {
        if (!value) silent.push_back(id);  // no answer (after the bus's retries): not asked again
        else if (*value != 0) on.push_back(id);
      }
      check = on;
    }
    if (silent.empty() && on.empty()) return;
    auto list = [](const std::vector<std::uint8_t>& ids) {
      std::string out;
      for (std::uint8_t id : ids) out += (out.empty() ? "" : ", ") + ("servo ID " + std::to_string(id) + " (" + wx250s_servo_name(id) + ")");
      return out;
    };
    std::string what = "WidowX: torque off was sent to every servo (broadcast Sync Write), but";
    if (!silent.empty()) what += " could not be verified on " + list(silent) + " (" + why_silent + ")";
    if (!on.empty()) what += std::string(silent.empty() ? "" : ", and") + " " + list(on) + " still read Torque Enable = 1 after 3 broadcasts";
    std::vector<std::uint8_t> ids = silent;
    ids.insert(ids.end(), on.begin(), on.end());
    throw TorqueOffError(true, ids, what);
  }

  /// Torque Enable of each servo: one Sync Read, or, when that fails, one Read per servo so that a
  /// single silent servo does not hide the others. No value where a servo did not answer.
  std::vector<std::pair<std::uint8_t, std::optional<std::uint32_t>>> read_torque_enable_locked(const std::vector<std::uint8_t>& ids,
                                                                                              std::string& why_silent) {
    std::vector<std::pair<std::uint8_t, std::optional<std::uint32_t>>> out;
    try {
      const auto t = bus_.sync_read(reg::torque_enable.address, 1, ids);
      for (std::size_t k = 0; k < ids.size(); ++k) out.emplace_back(ids[k], t[k][0]);
      return out;
    } catch (const ProtocolError&) {
    }
    for (std::uint8_t id : ids) {
      try {
        out.emplace_back(id, bus_.read(id, reg::torque_enable));
      } catch (const ProtocolError& e) {
        if (why_silent.empty()) why_silent = e.what();
        out.emplace_back(id, std::nullopt);
      }
    }
    return out;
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
    send_arm_goal_locked(clamp_to_ticks(js.position));
    if (cfg_.gripper.mode == GripperMode::pwm) {
      bus_.write(gripper_id_, reg::goal_pwm, 0);
      gripper_pwm_ = 0;
    } else {
      bus_.write(gripper_id_, reg::goal_position, static_cast<std::uint32_t>(rad_to_ticks(js.gripper_position)));
    }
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

  // ---- monitor thread ----------------------------------------------------------------------------

  void monitor_loop() {
    auto last_health = clock::now();
    std::unique_lock stop_lk(stop_m_);
    while (!stop_) {
      stop_cv_.wait_for(stop_lk, cfg_.monitor_period, [&] { return stop_; });
      if (stop_) break;
      stop_lk.unlock();
      {
        std::lock_guard lk(bus_m_);
        try {
          handle_shutdown_locked();
          if (watchdog_.expired()) {
            watchdog_.disarm();
            enter_fault_locked(cfg_.safety.on_watchdog,
                               "watchdog: no command for more than " +
                                   std::to_string(std::chrono::duration_cast<std::chrono::milliseconds>(watchdog_.timeout()).count()) + " ms");
          }
          if (torque_ && cfg_.gripper.mode == GripperMode::pwm && gripper_pwm_ != 0) {
            const double present = ticks_to_rad(bus_.read_signed(gripper_id_, reg::present_position));
            const int pwm = gripper_pwm_for(present, gripper_pwm_);
            if (pwm != gripper_pwm_) {
              bus_.write(gripper_id_, reg::goal_pwm, static_cast<std::uint32_t>(pwm));
              gripper_pwm_ = pwm;
            }
          }
          if (clock::now() - last_health >= cfg_.health_period) {
            last_health = clock::now();
            health_poll_locked();
          }
          check_alerts_locked();
        } catch (const std::exception& e) {
          // A noisy line or a short stall is ridden out; silence longer than communication_timeout
          // is not, nor is a failed port or a servo refusing an instruction.
          const auto silent_for = clock::now() - last_comm_ok_;
          if (faulted_) {
          } else if (!is_transient_bus_error(e)) {
            enter_fault_locked(cfg_.safety.on_hardware_error, std::string("monitor: ") + e.what());
          } else if (silent_for > cfg_.communication_timeout) {
            enter_fault_locked(cfg_.safety.on_hardware_error,
                               "lost communication with the servos for " +
                                   std::to_string(std::chrono::duration_cast<std::chrono::milliseconds>(silent_for).count()) + " ms: " + e.what());
          }
        }
      }
      stop_lk.lock();
    }
  }

  /// The monitor's periodic check, commands or not: every joint and Torque Enable while torque is
  /// on (a limp or pushed joint is noticed between commands too), Hardware Error Status always.
  void health_poll_locked() {
    if (torque_ && !faulted_) {
      read_state_locked();
      check_torque_locked();
    }
    const auto errs = bus_.sync_read(reg::hardware_error_status.address, 1, wx250s_all_ids);
    last_comm_ok_ = clock::now();  // every servo answered
    for (std::size_t i = 0; i < errs.size(); ++i)
      if (errs[i][0] != 0 && !faulted_)
        enter_fault_locked(cfg_.safety.on_hardware_error, "hardware error on servo ID " + std::to_string(wx250s_all_ids[i]) + " (" +
                                                              wx250s_servo_name(wx250s_all_ids[i]) + "): " + describe_hardware_error(errs[i][0]) +
                                                              " (" + detail::hex_byte(errs[i][0]) + ")");
  }

  void stop_monitor() {
    {
      std::lock_guard lk(stop_m_);
      stop_ = true;
    }
    stop_cv_.notify_all();
    if (monitor_.joinable()) monitor_.join();
  }

  // ---- helpers -----------------------------------------------------------------------------------

  void limit_norm(Eigen::Vector3d& v, double max_norm, const char* what, const char* unit) const {
    const double n = v.norm();
    if (n <= max_norm) return;
    if (cfg_.safety.workspace_policy == LimitPolicy::refuse)
      throw SafetyViolation(std::string("action ") + what + " of " + std::to_string(n) + " " + unit + " exceeds the limit of " +
                            std::to_string(max_norm) + " " + unit + " per command (policy: refuse; nothing sent)");
    v *= max_norm / n;
  }

  template <class V>
  static std::string format_vector(const V& v) {
    std::string s = "[";
    for (Eigen::Index i = 0; i < v.size(); ++i) s += (i ? ", " : "") + std::to_string(v[i]);
    return s + "]";
  }

  WidowXConfig cfg_;
  std::unique_ptr<Transport> transport_;
  DynamixelBus bus_;
  Wx250sKinematics kin_;
  JointLimiter limiter_;
  ArmLimits limits_;
  Watchdog watchdog_;

  mutable std::mutex bus_m_;  // guards everything below and every bus access
  std::vector<PingInfo> servos_;
  bool torque_ = false;
  bool faulted_ = false;
  bool shutdown_handled_ = false;
  std::string fault_reason_;
  std::string last_torque_off_error_;
  std::vector<ServoLimitRegisters> servo_limits_;
  std::array<int, 6> following_count_{};
  clock::time_point last_comm_ok_ = clock::now();
  bool gripper_current_sent_ = false;
  Joints6 q_goal_ = Joints6::Zero();
  Pose target_pose_;
  IkResult last_ik_;
  JointState state_;
  double gripper_target_ = 1.0;
  int gripper_pwm_ = 0;

  std::mutex stop_m_;
  std::condition_variable stop_cv_;
  bool stop_ = false;
  std::thread monitor_;
};

}  // namespace clam::robot
