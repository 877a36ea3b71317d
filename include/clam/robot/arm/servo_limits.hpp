// clam/robot/arm/servo_limits.hpp - the limits the WidowX driver enforces: the wx250s model's
// (wx250s_model.hpp) intersected with every servo's own limit registers, read at connect, so that a
// servo configured narrower than the model is never sent a goal it would refuse.
//
// Register addresses and units: ROBOTIS e-Manual, X-series (XM430 / XL430) control table, EEPROM
// area: PWM Limit 36 (2 B, 885 = 100 %), Current Limit 38 (2 B, 2.69 mA units; XM430 only, the XL430
// has no current sensing), Velocity Limit 44 (4 B, 0.229 rpm units), Max Position Limit 48 and Min
// Position Limit 52 (4 B, ticks; used in position mode, where a Goal Position outside them is
// refused with a Data Limit Error).
#pragma once

#include <clam/robot/arm/wx250s_kinematics.hpp>
#include <clam/robot/arm/wx250s_model.hpp>
#include <clam/robot/errors.hpp>
#include <clam/robot/protocol/bus.hpp>
#include <clam/robot/protocol/control_table.hpp>
#include <clam/robot/safety.hpp>

#include <Eigen/Dense>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <limits>
#include <optional>
#include <string>
#include <vector>

namespace clam::robot {

/// The limit registers of one servo, as read at connect.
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

/// The limits in force on the arm.
struct ArmLimits {
  Joints6 lower = Joints6::Zero(), upper = Joints6::Zero();  // rad, before SafetyConfig::joint_margin
  std::array<std::int32_t, 6> tick_lo{}, tick_hi{};          // what a Goal Position may be
  Joints6 max_velocity = Joints6::Constant(std::numeric_limits<double>::infinity());  // rad/s
  int gripper_pwm = 0;                                        // |Goal PWM| of the PWM gripper
  std::optional<std::uint32_t> gripper_current;               // Goal Current units (current-based mode)
  /// One line per limit a servo made narrower than the model's ("elbow upper 1.000155 rad (Max
  /// Position Limit of servo ID 4 (elbow))").
  std::vector<std::string> narrowed;
};

/// The model's limits: the joint ranges of wx250s_model.hpp; in ticks the same ranges (no margin)
/// inside the 0..4095 of position mode; the gripper pushing with `gripper_pwm`.
inline ArmLimits wx250s_model_limits(int gripper_pwm = 300) {
  ArmLimits L;
  for (std::size_t i = 0; i < 6; ++i) {
    const auto j = static_cast<Eigen::Index>(i);
    L.lower[j] = wx250s_arm_joints[i].lower;
    L.upper[j] = wx250s_arm_joints[i].upper;
    L.tick_lo[i] = std::max<std::int32_t>(0, static_cast<std::int32_t>(std::ceil(L.lower[j] * ticks_per_rad)) + tick_center);
    L.tick_hi[i] = std::min<std::int32_t>(4095, static_cast<std::int32_t>(std::floor(L.upper[j] * ticks_per_rad)) + tick_center);
  }
  L.gripper_pwm = gripper_pwm;
  return L;
}

/// The joint limiter for these limits: the configured margin, policy and step bound, and per joint
/// no larger a step than its servo's Velocity Limit covers in one period at `command_rate_hz`.
inline JointLimiter make_joint_limiter(const ArmLimits& L, const SafetyConfig& S, double command_rate_hz) {
  std::vector<std::string> names;
  for (const auto& j : wx250s_arm_joints) names.emplace_back(j.name);
  JointLimiter lim(names, L.lower, L.upper, S.joint_margin, S.max_joint_step, S.joint_policy);
  Eigen::VectorXd bounds = Eigen::VectorXd::Constant(6, S.max_joint_step);
  for (Eigen::Index j = 0; j < 6; ++j)
    if (std::isfinite(L.max_velocity[j])) bounds[j] = std::min(bounds[j], L.max_velocity[j] / command_rate_hz);
  lim.set_step_bounds(bounds);
  return lim;
}

/// Read the limit registers of each servo found at start-up (`servos`: Ping answers, for the model).
inline std::vector<ServoLimitRegisters> read_servo_limits(DynamixelBus& bus, const std::vector<PingInfo>& servos, const std::string& dev) {
  std::vector<ServoLimitRegisters> out;
  for (const PingInfo& p : servos) {
    ServoLimitRegisters r;
    r.id = p.id;
    r.min_position = static_cast<std::int32_t>(bus.read(p.id, reg::min_position_limit));
    r.max_position = static_cast<std::int32_t>(bus.read(p.id, reg::max_position_limit));
    r.velocity_limit = bus.read(p.id, reg::velocity_limit);
    r.pwm_limit = bus.read(p.id, reg::pwm_limit);
    if (p.model_number != model::xl430_w250) r.current_limit = bus.read(p.id, reg::current_limit);
    if (r.velocity_limit == 0)
      throw ServoConfigError("WidowX on " + dev + ": servo ID " + std::to_string(p.id) + " (" + wx250s_servo_name(p.id) +
                             ") has Velocity Limit 0: it cannot move; set it (address 44) with torque off");
    out.push_back(r);
  }
  return out;
}

/// The model's limits intersected with the servos' registers (a shadow's too: it checks the same
/// Goal Position value as its primary). `gripper_current_ma` > 0 asks for that Goal Current in
/// current-based position mode, else the servo's Current Limit. ServoConfigError where a joint is
/// left no room to move.
inline ArmLimits intersect_servo_limits(ArmLimits L, const std::vector<ServoLimitRegisters>& regs, double joint_margin, bool pwm_gripper,
                                        double gripper_current_ma, const std::string& dev) {
  auto find = [&](std::uint8_t id) -> const ServoLimitRegisters& {
    for (const auto& r : regs)
      if (r.id == id) return r;
    throw ServoConfigError("WidowX on " + dev + ": no limit registers read for servo ID " + std::to_string(id));
  };
  for (std::size_t i = 0; i < 6; ++i) {
    const auto j = static_cast<Eigen::Index>(i);
    const JointSpec& spec = wx250s_arm_joints[i];
    for (int sid : {static_cast<int>(spec.id), spec.shadow_id}) {
      if (sid < 0) continue;
      const auto id = static_cast<std::uint8_t>(sid);
      const ServoLimitRegisters& r = find(id);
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
      L.max_velocity[j] = std::min(L.max_velocity[j], velocity_units_to_rad_s(r.velocity_limit));
      if (!(L.upper[j] - L.lower[j] > 2 * joint_margin) || L.tick_lo[i] > L.tick_hi[i])
        throw ServoConfigError("WidowX on " + dev + ": joint " + std::string(spec.name) + " has no room to move: the model allows [" +
                               std::to_string(spec.lower) + ", " + std::to_string(spec.upper) + "] rad, the position limits" + who +
                               " are [" + std::to_string(r.min_position) + ", " + std::to_string(r.max_position) + "] ticks, margin " +
                               std::to_string(joint_margin) + " rad");
    }
  }
  const ServoLimitRegisters& g = find(wx250s_gripper_joint.id);
  if (pwm_gripper && static_cast<std::uint32_t>(L.gripper_pwm) > g.pwm_limit) {
    if (g.pwm_limit == 0) throw ServoConfigError("WidowX on " + dev + ": servo ID 9 (gripper) has PWM Limit 0: the PWM gripper cannot move");
    L.gripper_pwm = static_cast<int>(g.pwm_limit);
    L.narrowed.push_back("gripper PWM " + std::to_string(g.pwm_limit) + " (PWM Limit of servo ID 9 (gripper))");
  }
  if (g.current_limit) {
    const double want = gripper_current_ma > 0 ? gripper_current_ma / current_unit_ma : static_cast<double>(*g.current_limit);
    L.gripper_current = static_cast<std::uint32_t>(std::min<double>(std::floor(want), *g.current_limit));
  }
  return L;
}

}  // namespace clam::robot
