// clam/robot/arm/gripper.hpp - the wx250s gripper: its calibrated angle range mapped onto an
// opening (0 closed .. 1 open) and the finger travel, and the PWM gripper's bang-bang push.
#pragma once

#include <clam/robot/arm/widowx_config.hpp>
#include <clam/robot/arm/wx250s_model.hpp>

#include <algorithm>
#include <cmath>

namespace clam::robot {

class GripperControl {
 public:
  explicit GripperControl(const GripperConfig& g) : g_(g) {}

  /// Gripper servo angle -> opening in [0, 1].
  double opening(double angle) const { return std::clamp((angle - g_.closed_rad) / (g_.open_rad - g_.closed_rad), 0.0, 1.0); }
  /// Opening in [0, 1] -> servo angle, never outside the calibrated range.
  double angle(double opening) const {
    return std::clamp(g_.closed_rad + opening * (g_.open_rad - g_.closed_rad), g_.closed_rad, g_.open_rad);
  }
  /// Approximate finger position (m from the centre, per finger): linear between the 15 and 37 mm
  /// stops over the calibrated angle range.
  double finger_position(double angle) const {
    return wx250s_finger_min_m + opening(angle) * (wx250s_finger_max_m - wx250s_finger_min_m);
  }

  /// Goal PWM toward `target_opening` from the `present` angle, pushing with at most `pwm`, given
  /// the push under way (`current`). Bang-bang with hysteresis: a push stops once the target is
  /// reached or crossed (never reversed here, which would oscillate when the loop runs late), never
  /// continues past a calibrated limit, and slows to a third near the target to limit the overshoot.
  int pwm_for(double target_opening, double present, int current, int pwm) const {
    const double err = angle(target_opening) - present;
    if (current > 0 && err <= g_.deadband_rad) return 0;
    if (current < 0 && err >= -g_.deadband_rad) return 0;
    if (std::abs(err) <= g_.deadband_rad) return 0;
    if (err > 0 && present >= g_.open_rad) return 0;    // never push past the open limit
    if (err < 0 && present <= g_.closed_rad) return 0;  // nor past the closed one
    const int magnitude = std::abs(err) < g_.slow_zone_rad ? std::max(1, pwm / 3) : pwm;
    return err > 0 ? magnitude : -magnitude;
  }

 private:
  GripperConfig g_;
};

}  // namespace clam::robot
