// clam/robot/arm/widowx_config.hpp - the WidowX driver's configuration (bus, rates, profiles, home,
// safety, gripper, monitor) and the checks it must pass before any servo is touched.
#pragma once

#include <clam/core/error.hpp>
#include <clam/robot/arm/servo_limits.hpp>
#include <clam/robot/arm/wx250s_kinematics.hpp>
#include <clam/robot/arm/wx250s_model.hpp>
#include <clam/robot/protocol/bus.hpp>
#include <clam/robot/protocol/control_table.hpp>
#include <clam/robot/safety.hpp>

#include <Eigen/Dense>

#include <chrono>
#include <cstdint>
#include <string>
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

/// The configuration's own consistency, before any servo is asked (ConfigError naming the field and
/// value): gripper calibration and PWM, rates, the joint monitor's thresholds, and a home pose inside
/// the model's limits with margin (the servos' own limits are checked again at start-up).
inline void validate_widowx_config(const WidowXConfig& cfg) {
  const auto& g = cfg.gripper;
  if (!(g.closed_rad < g.open_rad))
    throw clam::ConfigError("GripperConfig: closed_rad (" + std::to_string(g.closed_rad) + ") must be below open_rad (" +
                            std::to_string(g.open_rad) + ")");
  if (g.pwm <= 0 || g.pwm > 885) throw clam::ConfigError("GripperConfig: pwm must be in 1..885, got " + std::to_string(g.pwm));
  if (!(g.current_ma >= 0)) throw clam::ConfigError("GripperConfig: current_ma must be >= 0, got " + std::to_string(g.current_ma));
  if (!(cfg.home_rate_hz > 0) || !(cfg.home_speed > 0) || !(cfg.control_rate_hz > 0))
    throw clam::ConfigError("WidowXConfig: control_rate_hz (" + std::to_string(cfg.control_rate_hz) + "), home_rate_hz (" +
                            std::to_string(cfg.home_rate_hz) + ") and home_speed (" + std::to_string(cfg.home_speed) + ") must be positive");
  const auto& S = cfg.safety;
  if (!(S.max_following_error > S.max_tracking_error) || S.following_error_checks < 1 || !(S.limit_tolerance >= 0))
    throw clam::ConfigError("SafetyConfig: max_following_error (" + std::to_string(S.max_following_error) + ") must exceed max_tracking_error (" +
                            std::to_string(S.max_tracking_error) + "), following_error_checks (" + std::to_string(S.following_error_checks) +
                            ") must be >= 1 and limit_tolerance (" + std::to_string(S.limit_tolerance) + ") >= 0");
  const JointLimiter model = make_joint_limiter(wx250s_model_limits(), S, cfg.control_rate_hz);
  for (Eigen::Index j = 0; j < 6; ++j)
    if (!(cfg.home[j] >= model.lower()[j] && cfg.home[j] <= model.upper()[j]))
      throw clam::ConfigError("WidowXConfig: home pose: " + std::string(wx250s_arm_joints[static_cast<std::size_t>(j)].name) + " = " +
                              std::to_string(cfg.home[j]) + " rad is outside its limits [" + std::to_string(model.lower()[j]) + ", " +
                              std::to_string(model.upper()[j]) + "] (with margin)");
}

}  // namespace clam::robot
