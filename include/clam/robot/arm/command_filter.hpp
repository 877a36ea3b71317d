// clam/robot/arm/command_filter.hpp - the WidowX driver's safety pipeline as a pure function of the
// arm state: one action (or joint goal) in, the joint goal to send out, stage by stage
// (docs/widowx.md, "Safety model"): finite values, per-command translation / rotation size,
// workspace box, IK inside the joint limits, joint limits with margin, tracking bound (a pushed joint
// keeps its goal), step bound, workspace again on the tick-quantised goal, tick limits.
//
// The driver (widowx.hpp) sends what this computes; the same function previews a command without
// sending it (WidowX::preview_action, the controller's --dry-run), and gives the MuJoCo arm of the
// examples exactly the driver's limits.
#pragma once

#include <clam/robot/arm/servo_limits.hpp>
#include <clam/robot/arm/wx250s_kinematics.hpp>
#include <clam/robot/arm/wx250s_model.hpp>
#include <clam/robot/errors.hpp>
#include <clam/robot/robot_interface.hpp>
#include <clam/robot/safety.hpp>

#include <Eigen/Dense>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <functional>
#include <string>
#include <vector>

namespace clam::robot {

/// The joint limiter of the wx250s model's limits and a SafetyConfig (no servo registers read).
inline JointLimiter wx250s_limiter(const SafetyConfig& s) { return make_joint_limiter(wx250s_model_limits(), s, 1.0); }

/// The last line of defence in ticks: the limits themselves (no margin), inside the 0..4095 range
/// of position mode; by default the model's.
struct TickLimits {
  std::array<std::int32_t, 6> lo{}, hi{};
  TickLimits() : TickLimits(wx250s_model_limits()) {}
  /// The limits a driver enforces (the model's intersected with its servos' registers).
  explicit TickLimits(const ArmLimits& a) : lo(a.tick_lo), hi(a.tick_hi) {}
  /// Round to the servo resolution, never past the tick limits (what a servo is actually sent).
  Joints6 quantize(const Joints6& q) const {
    Joints6 out;
    for (std::size_t j = 0; j < 6; ++j) {
      const auto i = static_cast<Eigen::Index>(j);
      out[i] = ticks_to_rad(std::clamp(rad_to_ticks(q[i]), lo[j], hi[j]));
    }
    return out;
  }
  bool contains(const Joints6& q) const {
    for (std::size_t j = 0; j < 6; ++j) {
      const std::int32_t t = rad_to_ticks(q[static_cast<Eigen::Index>(j)]);
      if (t < lo[j] || t > hi[j]) return false;
    }
    return true;
  }
};

/// What the filter starts from: the last goal sent, the measured joints, the kept Cartesian target.
struct ArmState {
  Joints6 goal = Joints6::Zero();
  Joints6 present = Joints6::Zero();
  Pose target;
};

using FkFunction = std::function<Pose(const Joints6&)>;
/// IK toward `target` from `seed`, every iterate inside [lower, upper].
using IkFunction = std::function<IkResult(const Pose& target, const Joints6& seed, const Joints6& lower, const Joints6& upper)>;

/// Everything one apply_action() would do, stage by stage.
struct ArmCommand {
  Action requested = Action::Zero(wx250s_action_size);
  Eigen::Vector3d translation = Eigen::Vector3d::Zero();  // after the per-command size limit (m)
  Eigen::Vector3d rotation = Eigen::Vector3d::Zero();     // droll, dpitch, dyaw after the size limit (rad)
  double gripper = 1.0;                                   // 0..1 after clamping
  Pose target;                                            // Cartesian target after the workspace clamp
  IkResult ik;
  Joints6 goal = Joints6::Zero();                         // the joint goal that is (or would be) sent
  Pose next_target;                                       // the target kept for the next command
  // Which limits acted on this command (for logs; none of them is an error under the clamp policy).
  bool translation_limited = false, rotation_limited = false, workspace_clamped = false, ik_inexact = false;
  bool joint_limited = false, tracking_limited = false, step_limited = false, workspace_cut = false;

  /// "none" or a comma-separated list such as "translation,step".
  std::string limits() const {
    std::string s;
    auto add = [&](bool b, const char* n) {
      if (b) s += (s.empty() ? "" : ",") + std::string(n);
    };
    add(translation_limited, "translation");
    add(rotation_limited, "rotation");
    add(workspace_clamped, "workspace");
    add(ik_inexact, "ik-residual");
    add(joint_limited, "joint-limit");
    add(tracking_limited, "tracking");
    add(step_limited, "step");
    add(workspace_cut, "workspace-step");
    return s.empty() ? "none" : s;
  }
};

template <class V>
std::string format_values(const V& v, const char* fmt = "%.4f") {
  std::string s = "[";
  char buf[64];
  for (Eigen::Index i = 0; i < v.size(); ++i) {
    std::snprintf(buf, sizeof buf, fmt, static_cast<double>(v[i]));
    s += (i ? ", " : "") + std::string(buf);
  }
  return s + "]";
}

namespace detail {
inline void limit_norm(Eigen::Vector3d& v, double max_norm, LimitPolicy policy, const char* what, const char* unit, bool& limited) {
  const double n = v.norm();
  if (n <= max_norm) return;
  if (policy == LimitPolicy::refuse)
    throw SafetyViolation(std::string("action ") + what + " of " + std::to_string(n) + " " + unit + " exceeds the limit of " +
                                 std::to_string(max_norm) + " " + unit + " per command (policy: refuse; nothing sent)");
  v *= max_norm / n;
  limited = true;
}
}  // namespace detail

/// The driver's choke point (safe_arm_goal_locked): joint limits, tracking bound, step bound,
/// quantisation, and optionally the workspace on the quantised goal.
inline Joints6 safe_joint_goal(const Joints6& proposed, const ArmState& s, const SafetyConfig& S, const JointLimiter& L,
                               const TickLimits& T, const FkFunction& fk, bool check_workspace, ArmCommand* info = nullptr) {
  Joints6 q = Joints6(L.limit(proposed));  // NaN refused; out of limits clamped or refused by policy
  if (info && (q - proposed).cwiseAbs().maxCoeff() > 0) info->joint_limited = true;
  Joints6 tracked = q;
  for (Eigen::Index j = 0; j < 6; ++j) {  // a joint further from its goal than a goal may lead (pushed) keeps its goal
    if (std::abs(s.goal[j] - s.present[j]) > S.max_tracking_error) tracked[j] = s.goal[j];
    else tracked[j] = std::clamp(q[j], s.present[j] - S.max_tracking_error, s.present[j] + S.max_tracking_error);
  }
  if (info && (tracked - q).cwiseAbs().maxCoeff() > 0) info->tracking_limited = true;
  q = tracked.cwiseMax(Joints6(L.lower())).cwiseMin(Joints6(L.upper()));
  const Joints6 stepped = Joints6(L.step(s.goal, q));
  if (info && (stepped - q).cwiseAbs().maxCoeff() > 1e-12) info->step_limited = true;
  q = T.quantize(stepped);  // the checks below see exactly what is sent
  if (!check_workspace) return q;
  const double v0 = S.workspace.violation(fk(s.goal).position);
  auto ok = [&](const Joints6& x) { return S.workspace.violation(fk(x).position) <= v0 + 1e-9; };
  if (ok(q)) return q;
  if (S.workspace_policy == LimitPolicy::refuse)
    throw SafetyViolation("joint goal would put the " + S.workspace.describe(fk(q).position) + " (policy: refuse; nothing sent)");
  if (info) info->workspace_cut = true;
  double lo = 0.0, hi = 1.0;  // largest fraction of the step whose (quantised) goal stays inside
  for (int i = 0; i < 30; ++i) {
    const double mid = 0.5 * (lo + hi);
    (ok(T.quantize(Joints6(s.goal + mid * (q - s.goal)))) ? lo : hi) = mid;
  }
  const Joints6 out = T.quantize(Joints6(s.goal + lo * (q - s.goal)));
  return ok(out) ? out : s.goal;
}

/// The kept target never leads the goal sent by more than one maximal action (no wind-up).
inline Pose bounded_lead(const Pose& target, const Pose& reached, const SafetyConfig& S) {
  Pose t = target;
  const Eigen::Vector3d dp = target.position - reached.position;
  if (dp.norm() > S.max_action_translation) t.position = reached.position + dp * (S.max_action_translation / dp.norm());
  const Eigen::Vector3d dr = rotation_log(target.rotation * reached.rotation.transpose());
  if (dr.norm() > S.max_action_rotation)
    t.rotation = Eigen::AngleAxisd(S.max_action_rotation, dr.normalized()).toRotationMatrix() * reached.rotation;
  return t;
}

/// An action must have the arm's 7 values, all finite (SafetyViolation, nothing sent).
inline void check_action(const Action& a) {
  if (a.size() != wx250s_action_size)
    throw SafetyViolation("action has " + std::to_string(a.size()) + " values, the WidowX takes " + std::to_string(wx250s_action_size) + " [" +
                          wx250s_action_layout + "]; nothing sent");
  if (!a.allFinite()) throw SafetyViolation("action " + format_values(a) + " contains NaN or infinity; nothing sent");
}

/// One 7-D action through the whole pipeline. Throws SafetyViolation where the driver would
/// (wrong size or NaN always; out-of-limit values under the refuse policy), with nothing sent.
inline ArmCommand filter_action(const Action& a, const ArmState& s, const SafetyConfig& S, const JointLimiter& L, const TickLimits& T,
                                const FkFunction& fk, const IkFunction& ik) {
  check_action(a);
  ArmCommand c;
  c.requested = a;
  c.translation = a.head<3>();
  c.rotation = a.segment<3>(3);
  detail::limit_norm(c.translation, S.max_action_translation, S.workspace_policy, "translation", "m", c.translation_limited);
  detail::limit_norm(c.rotation, S.max_action_rotation, S.workspace_policy, "rotation", "rad", c.rotation_limited);

  c.target.position = s.target.position + c.translation;
  c.target.rotation = rotation_from_rpy(c.rotation) * s.target.rotation;
  if (!S.workspace.contains(c.target.position)) {
    if (S.workspace_policy == LimitPolicy::refuse)
      throw SafetyViolation("target " + S.workspace.describe(c.target.position) + " (policy: refuse; nothing sent)");
    c.target.position = S.workspace.clamp(c.target.position);
    c.workspace_clamped = true;
  }
  c.ik = ik(c.target, s.goal, Joints6(L.lower()), Joints6(L.upper()));
  c.ik_inexact = !c.ik.converged && (c.ik.position_error > 0.005 || c.ik.orientation_error > 0.05);
  if (S.workspace_policy == LimitPolicy::refuse && c.ik_inexact)
    throw SafetyViolation("target pose is not reachable inside the joint limits (IK residual " + std::to_string(c.ik.position_error) +
                                 " m, " + std::to_string(c.ik.orientation_error) + " rad; policy: refuse; nothing sent)");
  c.goal = safe_joint_goal(c.ik.q, s, S, L, T, fk, /*check_workspace=*/true, &c);
  if (!T.contains(c.goal))  // cannot happen after the filter; refuse loudly like the driver
    throw SafetyViolation("internal: joint goal " + format_values(c.goal) + " is outside the hardware tick limits; nothing sent");
  c.next_target = bounded_lead(c.target, fk(c.goal), S);
  c.gripper = std::clamp(a[6], 0.0, 1.0);
  return c;
}

}  // namespace clam::robot
