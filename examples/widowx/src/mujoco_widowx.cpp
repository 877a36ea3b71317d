#include "clam_widowx/mujoco_widowx.hpp"

#include <clam/robot/errors.hpp>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <stdexcept>

#include <mujoco/mujoco.h>

namespace clam::widowx {
namespace {

using G = mujoco::WidowXGeometry;

// Where the task scene's block is parked: behind the base, outside the driver's workspace box
// (x >= 0.05), so the arm moves in free space.
const Eigen::Vector3d kParkedBlock(-0.25, 0.30, G::block_half);

int require_actuator(const mjModel& m, const char* name) {
  const int id = mj_name2id(&m, mjOBJ_ACTUATOR, name);
  if (id < 0) throw std::runtime_error(std::string("MujocoWidowX: the MuJoCo arm model has no actuator '") + name + "'");
  return id;
}
int require_joint(const mjModel& m, const char* name) {
  const int id = mj_name2id(&m, mjOBJ_JOINT, name);
  if (id < 0) throw std::runtime_error(std::string("MujocoWidowX: the MuJoCo arm model has no joint '") + name + "'");
  return id;
}
double finger_from_opening(double opening) { return G::finger_min + std::clamp(opening, 0.0, 1.0) * (G::finger_max - G::finger_min); }

}  // namespace

MujocoWidowX::MujocoWidowX(MujocoWidowXConfig config) : cfg_(std::move(config)), limiter_(wx250s_limiter(cfg_.safety)) {
  if (!(cfg_.control_rate_hz > 0) || !(cfg_.home_rate_hz > 0) || !(cfg_.home_speed > 0) || !(cfg_.home_timeout_s > 0))
    throw clam::ConfigError("MujocoWidowXConfig: rates, home_speed and home_timeout_s must be positive");
  if (!limiter_.contains(Eigen::VectorXd(cfg_.home), 1e-12))
    throw clam::ConfigError("MujocoWidowXConfig: home pose " + format_values(cfg_.home) + " is outside the joint limits (with margin)");
  mujoco::WidowXConfig ec;
  ec.task = mujoco::WidowXTask::reach_block;  // the plainest scene: table + one block (parked)
  ec.terminate_on_success = false;
  env_ = std::make_unique<mujoco::WidowXEnv>(ec);
  const mjModel& m = env_->model();
  // The env binds the arm joints by the wx250s names, in kinematic order; the actuators share them.
  for (std::size_t i = 0; i < 6; ++i) {
    const int j = env_->arm_joints()[i];
    const std::string jn = mj_id2name(&m, mjOBJ_JOINT, j);
    if (jn != robot::wx250s_arm_joints[i].name)
      throw std::runtime_error("MujocoWidowX: MuJoCo arm joint " + std::to_string(i) + " is '" + jn + "', expected '" +
                               std::string(robot::wx250s_arm_joints[i].name) + "'");
    qadr_[i] = m.jnt_qposadr[j];
    dadr_[i] = m.jnt_dofadr[j];
    act_[i] = require_actuator(m, jn.c_str());
  }
  const char* fingers[2] = {"left_finger", "right_finger"};
  for (std::size_t i = 0; i < 2; ++i) {
    const int j = require_joint(m, fingers[i]);
    finger_qadr_[i] = m.jnt_qposadr[j];
    finger_dadr_[i] = m.jnt_dofadr[j];
    finger_act_[i] = require_actuator(m, fingers[i]);
  }
  env_->set_block_position(kParkedBlock);
  teleport(cfg_.start, 1.0);
  torque_ = false;  // like the driver: torque off until reset()
}

MujocoWidowX::~MujocoWidowX() = default;

double MujocoWidowX::sim_time() const { return env_->data().time; }

Pose MujocoWidowX::site_pose() const {
  Pose p;
  p.position = env_->ee_position();
  p.rotation = env_->ee_rotation();
  return p;
}

Joints6 MujocoWidowX::present() const {
  Joints6 q;
  for (std::size_t i = 0; i < 6; ++i) q[static_cast<Eigen::Index>(i)] = env_->data().qpos[qadr_[i]];
  return q;
}

ArmState MujocoWidowX::state() const {
  ArmState s;
  s.goal = goal_;
  s.present = present();
  s.target = target_;
  return s;
}

robot::Observation MujocoWidowX::observe() {
  const mjData& d = env_->data();
  robot::Observation o;
  o.joint_positions.resize(6);
  o.joint_velocities.resize(6);
  for (std::size_t i = 0; i < 6; ++i) {
    o.joint_positions[static_cast<Eigen::Index>(i)] = d.qpos[qadr_[i]];
    o.joint_velocities[static_cast<Eigen::Index>(i)] = d.qvel[dadr_[i]];
  }
  o.gripper = env_->gripper_opening();
  const Pose p = site_pose();
  o.ee_position = p.position;
  o.ee_rpy = robot::rpy_from_rotation(p.rotation);
  o.stamp = std::chrono::steady_clock::now();
  return o;
}

IkResult MujocoWidowX::solve_ik(const Pose& target, const Joints6& seed, const Joints6& lo, const Joints6& hi) const {
  // The driver's IkOptions mapped onto clam_mujoco's DLS solver (same meaning, other names).
  mujoco::IkOptions o;
  o.iterations = cfg_.ik.max_iterations;
  o.damping = cfg_.ik.damping;
  o.rotation_weight = cfg_.ik.orientation_weight;
  o.max_step = cfg_.ik.max_iteration_step;
  o.tolerance = cfg_.ik.position_tolerance;
  std::array<double, 6> q{};
  for (std::size_t i = 0; i < 6; ++i) {
    const auto k = static_cast<Eigen::Index>(i);
    q[i] = std::clamp(seed[k], lo[k], hi[k]);
  }
  const Eigen::Matrix3d rot = target.rotation;
  env_->ik().solve(env_->data().qpos, q, target.position, cfg_.ik.position_only ? nullptr : &rot, o);
  IkResult r;
  for (std::size_t i = 0; i < 6; ++i) {
    const auto k = static_cast<Eigen::Index>(i);
    r.q[k] = std::clamp(q[i], lo[k], hi[k]);  // the solver clamps to the model's ranges; ours have a margin
  }
  const Pose reached = kin_.forward(r.q);
  r.position_error = (target.position - reached.position).norm();
  r.orientation_error = cfg_.ik.position_only ? 0.0 : robot::rotation_log(target.rotation * reached.rotation.transpose()).norm();
  r.iterations = o.iterations;
  r.converged = r.position_error <= cfg_.ik.position_tolerance && r.orientation_error <= cfg_.ik.orientation_tolerance;
  return r;
}

ArmCommand MujocoWidowX::preview_action(const Action& a) const {
  return filter_action(
      a, state(), cfg_.safety, limiter_, ticks_, [this](const Joints6& q) { return kin_.forward(q); },
      [this](const Pose& t, const Joints6& seed, const Joints6& lo, const Joints6& hi) { return solve_ik(t, seed, lo, hi); });
}

void MujocoWidowX::command(const Joints6& q, double gripper, bool record) {
  if (!ticks_.contains(q))  // the filter guarantees this; a bug must not reach the actuators
    throw robot::SafetyViolation("internal: MuJoCo joint goal " + format_values(q) + " is outside the hardware limits; nothing commanded");
  mjData& d = env_->data();
  for (std::size_t i = 0; i < 6; ++i) d.ctrl[act_[i]] = q[static_cast<Eigen::Index>(i)];
  const double f = finger_from_opening(gripper);
  for (std::size_t i = 0; i < 2; ++i) d.ctrl[finger_act_[i]] = f;
  goal_ = q;
  gripper_ = std::clamp(gripper, 0.0, 1.0);
  if (record) log_.push_back({sim_time(), goal_, gripper_});
}

void MujocoWidowX::simulate(double seconds) {
  const mjModel& m = env_->model();
  mjData& d = env_->data();
  const int n = std::max(1, static_cast<int>(std::lround(seconds / m.opt.timestep)));
  for (int k = 0; k < n; ++k) {
    mj_step1(&m, &d);
    // Gravity and Coriolis compensation on the robot's own dofs (what the env's step does too):
    // the position servos then hold a pose without sagging, like the real servos' integral term.
    for (std::size_t i = 0; i < 6; ++i) d.qfrc_applied[dadr_[i]] = d.qfrc_bias[dadr_[i]];
    for (std::size_t i = 0; i < 2; ++i) d.qfrc_applied[finger_dadr_[i]] = d.qfrc_bias[finger_dadr_[i]];
    mj_step2(&m, &d);
    if (!std::isfinite(d.qpos[qadr_[0]]) || !std::isfinite(d.qacc[dadr_[0]])) {
      torque_ = false;
      throw robot::RobotFault("MujocoWidowX: the MuJoCo simulation diverged at t = " + std::to_string(d.time) + " s; torque is off");
    }
  }
  mj_forward(&m, &d);  // site poses etc. of the final state (mj_step leaves them one step behind)
}

void MujocoWidowX::apply_action(const Action& a) {
  if (!torque_) throw robot::RobotFault("MujocoWidowX: torque is off; call reset() before apply_action()");
  ArmCommand c = preview_action(a);  // throws SafetyViolation (nothing commanded) where the driver would
  command(c.goal, c.gripper);
  target_ = c.next_target;
  last_ = std::move(c);
  simulate(1.0 / cfg_.control_rate_hz);
}

void MujocoWidowX::move_to_joints(const Joints6& q_target, double speed) {
  if (!torque_) throw robot::RobotFault("MujocoWidowX: torque is off; call reset() before move_to_joints()");
  if (speed <= 0) speed = cfg_.home_speed;
  const double period = 1.0 / cfg_.home_rate_hz;
  const double step = std::min(cfg_.safety.max_joint_step, speed / cfg_.home_rate_hz);
  const Joints6 goal = Joints6(limiter_.limit(q_target));  // refuse / clamp the destination itself
  const Joints6 final_goal = ticks_.quantize(Joints6(limiter_.limit(ticks_.quantize(goal))));
  const double deadline = sim_time() + cfg_.home_timeout_s;
  const FkFunction fk = [this](const Joints6& q) { return kin_.forward(q); };
  for (;;) {
    const Joints6 p = present();
    const bool all_sent = (goal_ - final_goal).cwiseAbs().maxCoeff() <= 1.01 / robot::ticks_per_rad;
    if (all_sent && (p - goal).cwiseAbs().maxCoeff() <= cfg_.home_tolerance) return;
    if (sim_time() > deadline)
      throw robot::RobotFault("MujocoWidowX: move_to_joints did not reach " + format_values(goal) + " within " +
                              std::to_string(cfg_.home_timeout_s) + " simulated s (at " + format_values(p) + ")");
    Joints6 s = safe_joint_goal(goal, state(), cfg_.safety, limiter_, ticks_, fk, /*check_workspace=*/false);
    s = ticks_.quantize(Joints6(limiter_.step(goal_, s, step)));
    if ((s - goal_).cwiseAbs().maxCoeff() > 0) command(s, gripper_);
    target_ = kin_.forward(goal_);
    simulate(period);
  }
}

robot::Observation MujocoWidowX::reset() {
  if (!torque_) {
    // As enable_torque(): goal := present first, so that torque on moves nothing.
    const Joints6 p = present();
    if (!ticks_.contains(p))
      throw robot::SafetyViolation("MujocoWidowX: joints at " + format_values(p) + " are outside their limits");
    command(ticks_.quantize(p), env_->gripper_opening());
    torque_ = true;
  }
  move_to_joints(cfg_.home);
  command(goal_, 1.0);  // open the gripper (non-blocking on the real arm; here one home period)
  target_ = kin_.forward(goal_);
  simulate(1.0 / cfg_.home_rate_hz);
  return observe();
}

void MujocoWidowX::teleport(const Joints6& q, double opening) {
  if (!limiter_.contains(Eigen::VectorXd(q), 1e-12))
    throw clam::ConfigError("MujocoWidowX::teleport: joint angles " + format_values(q) + " are outside the joint limits (with margin)");
  const Joints6 qq = ticks_.quantize(q);
  mjData& d = env_->data();
  for (std::size_t i = 0; i < 6; ++i) {
    d.qpos[qadr_[i]] = qq[static_cast<Eigen::Index>(i)];
    d.qvel[dadr_[i]] = 0;
  }
  const double f = finger_from_opening(opening);
  for (std::size_t i = 0; i < 2; ++i) {
    d.qpos[finger_qadr_[i]] = f;
    d.qvel[finger_dadr_[i]] = 0;
  }
  mj_forward(&env_->model(), &d);
  torque_ = true;
  command(qq, opening, /*record=*/false);  // a placement, not a command: the goal log keeps commands only
  target_ = kin_.forward(qq);
  last_ = ArmCommand{};
}

}  // namespace clam::widowx
