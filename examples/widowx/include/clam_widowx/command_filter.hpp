// clam_widowx/command_filter.hpp - the WidowX driver's safety pipeline as a pure function of the
// arm state, so that
//   - a command can be previewed (--dry-run: "what would be sent") without writing to the servos,
//   - the MuJoCo arm (mujoco_widowx.hpp) applies exactly the same limits as the real driver.
//
// It mirrors WidowX::apply_action() and WidowX::move_to_joints() of clam/robot/widowx.hpp stage by
// stage (docs/widowx.md, "Safety model"): finite values, per-command translation / rotation size,
// workspace box, IK inside the joint limits, joint limits with margin, tracking bound, step bound,
// workspace again on the tick-quantised goal, hardware tick limits. The driver keeps its copy
// private; examples/widowx/tests/test_preview_sim.cpp checks that the preview computed here equals
// the goal the driver then really sends, so the two cannot drift apart unnoticed.
#pragma once

#include <clam/robot/errors.hpp>
#include <clam/robot/robot_interface.hpp>
#include <clam/robot/safety.hpp>
#include <clam/robot/widowx.hpp>
#include <clam/robot/wx250s_kinematics.hpp>
#include <clam/robot/wx250s_model.hpp>

#include <Eigen/Dense>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <functional>
#include <string>
#include <vector>

namespace clam::widowx {

using robot::Action;
using robot::IkResult;
using robot::Joints6;
using robot::JointLimiter;
using robot::LimitPolicy;
using robot::Pose;
using robot::SafetyConfig;

/// The joint limiter the driver builds from the wx250s limits and a SafetyConfig.
inline JointLimiter wx250s_limiter(const SafetyConfig& s) {
  std::vector<std::string> names;
  Eigen::VectorXd lo(6), hi(6);
  for (std::size_t i = 0; i < 6; ++i) {
    names.emplace_back(robot::wx250s_arm_joints[i].name);
    lo[static_cast<Eigen::Index>(i)] = robot::wx250s_arm_joints[i].lower;
    hi[static_cast<Eigen::Index>(i)] = robot::wx250s_arm_joints[i].upper;
  }
  return JointLimiter(names, lo, hi, s.joint_margin, s.max_joint_step, s.joint_policy);
}

/// The last line of defence in ticks: the hardware limits themselves and the 0..4095 range of
/// position mode (as in the WidowX constructor).
struct TickLimits {
  std::array<std::int32_t, 6> lo{}, hi{};
  TickLimits() {
    for (std::size_t i = 0; i < 6; ++i) {
      const auto& j = robot::wx250s_arm_joints[i];
      lo[i] = std::max<std::int32_t>(0, static_cast<std::int32_t>(std::ceil(j.lower * robot::ticks_per_rad)) + robot::tick_center);
      hi[i] = std::min<std::int32_t>(4095, static_cast<std::int32_t>(std::floor(j.upper * robot::ticks_per_rad)) + robot::tick_center);
    }
  }
  /// The limits a driver enforces (the model's intersected with its servos' registers).
  explicit TickLimits(const robot::ArmLimits& a) : lo(a.tick_lo), hi(a.tick_hi) {}
  /// Round to the servo resolution, never past the tick limits (what a servo is actually sent).
  Joints6 quantize(const Joints6& q) const {
    Joints6 out;
    for (std::size_t j = 0; j < 6; ++j) {
      const auto i = static_cast<Eigen::Index>(j);
      out[i] = robot::ticks_to_rad(std::clamp(robot::rad_to_ticks(q[i]), lo[j], hi[j]));
    }
    return out;
  }
  bool contains(const Joints6& q) const {
    for (std::size_t j = 0; j < 6; ++j) {
      const std::int32_t t = robot::rad_to_ticks(q[static_cast<Eigen::Index>(j)]);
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
  Action requested = Action::Zero();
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
    throw robot::SafetyViolation(std::string("action ") + what + " of " + std::to_string(n) + " " + unit + " exceeds the limit of " +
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
    throw robot::SafetyViolation("joint goal would put the " + S.workspace.describe(fk(q).position) + " (policy: refuse; nothing sent)");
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
  const Eigen::Vector3d dr = robot::rotation_log(target.rotation * reached.rotation.transpose());
  if (dr.norm() > S.max_action_rotation)
    t.rotation = Eigen::AngleAxisd(S.max_action_rotation, dr.normalized()).toRotationMatrix() * reached.rotation;
  return t;
}

/// One 7-D action through the whole pipeline. Throws SafetyViolation where the driver would
/// (NaN always; out-of-limit values under the refuse policy), with nothing sent.
inline ArmCommand filter_action(const Action& a, const ArmState& s, const SafetyConfig& S, const JointLimiter& L, const TickLimits& T,
                                const FkFunction& fk, const IkFunction& ik) {
  if (!a.allFinite())
    throw robot::SafetyViolation("action " + format_values(a) + " contains NaN or infinity; nothing sent");
  ArmCommand c;
  c.requested = a;
  c.translation = a.head<3>();
  c.rotation = a.segment<3>(3);
  detail::limit_norm(c.translation, S.max_action_translation, S.workspace_policy, "translation", "m", c.translation_limited);
  detail::limit_norm(c.rotation, S.max_action_rotation, S.workspace_policy, "rotation", "rad", c.rotation_limited);

  c.target.position = s.target.position + c.translation;
  c.target.rotation = robot::rotation_from_rpy(c.rotation) * s.target.rotation;
  if (!S.workspace.contains(c.target.position)) {
    if (S.workspace_policy == LimitPolicy::refuse)
      throw robot::SafetyViolation("target " + S.workspace.describe(c.target.position) + " (policy: refuse; nothing sent)");
    c.target.position = S.workspace.clamp(c.target.position);
    c.workspace_clamped = true;
  }
  c.ik = ik(c.target, s.goal, Joints6(L.lower()), Joints6(L.upper()));
  c.ik_inexact = !c.ik.converged && (c.ik.position_error > 0.005 || c.ik.orientation_error > 0.05);
  if (S.workspace_policy == LimitPolicy::refuse && c.ik_inexact)
    throw robot::SafetyViolation("target pose is not reachable inside the joint limits (IK residual " + std::to_string(c.ik.position_error) +
                                 " m, " + std::to_string(c.ik.orientation_error) + " rad; policy: refuse; nothing sent)");
  c.goal = safe_joint_goal(c.ik.q, s, S, L, T, fk, /*check_workspace=*/true, &c);
  if (!T.contains(c.goal))  // cannot happen after the filter; refuse loudly like the driver
    throw robot::SafetyViolation("internal: joint goal " + format_values(c.goal) + " is outside the hardware tick limits; nothing sent");
  c.next_target = bounded_lead(c.target, fk(c.goal), S);
  c.gripper = std::clamp(a[6], 0.0, 1.0);
  return c;
}

/// Dry-run preview on the real driver: what WidowX::apply_action(a) would send now. Reads the
/// joints (a bus read, no write) and uses the driver's own limiter, kinematics and IK options.
inline ArmCommand preview_action(robot::WidowX& arm, const Action& a) {
  ArmState s;
  s.goal = arm.last_goal();
  s.present = arm.read_joints().position;
  s.target = arm.target_pose();
  const auto& kin = arm.kinematics();
  const auto& ik_opt = arm.config().ik;
  const TickLimits ticks(arm.limits());
  return filter_action(
      a, s, arm.config().safety, arm.limiter(), ticks, [&](const Joints6& q) { return kin.forward(q); },
      [&](const Pose& t, const Joints6& seed, const Joints6& lo, const Joints6& hi) { return kin.inverse(t, seed, lo, hi, ik_opt); });
}

}  // namespace clam::widowx
