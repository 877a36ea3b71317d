#include "clam_mujoco/widowx.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>

#include <Eigen/Geometry>

#include <clam/core/rng.hpp>

#include "clam_mujoco/seeds.hpp"

namespace clam::mujoco {
namespace {

constexpr const char* kArmJoints[6] = {"waist",        "shoulder",    "elbow",
                                       "forearm_roll", "wrist_angle", "wrist_rotate"};
using G = WidowXGeometry;

const char* task_names[] = {"reach-block", "push-button", "close-microwave", "place-in-bin"};

Eigen::Vector3d vec3(const mjtNum* p) { return {p[0], p[1], p[2]}; }

}  // namespace

std::string_view to_string(WidowXTask t) { return task_names[static_cast<int>(t)]; }

std::vector<WidowXTask> all_widowx_tasks() {
  return {WidowXTask::reach_block, WidowXTask::push_button, WidowXTask::close_microwave,
          WidowXTask::place_in_bin};
}

WidowXTask widowx_task_from_string(std::string_view name) {
  for (WidowXTask t : all_widowx_tasks())
    if (to_string(t) == name) return t;
  throw std::invalid_argument("clam::mujoco: unknown WidowX task '" + std::string(name) +
                              "' (valid: reach-block, push-button, close-microwave, place-in-bin)");
}

Eigen::Vector3d Workspace::clamp(const Eigen::Vector3d& p) const {
  Eigen::Vector3d q = p.cwiseMax(lo).cwiseMin(hi);
  const double dz = q.z() + wrist_above_site - shoulder_z;
  const double r_max = std::sqrt(std::max(reach * reach - dz * dz, 0.0));
  const double r = std::hypot(q.x(), q.y());
  if (r > r_max && r > 0) {
    q.x() *= r_max / r;
    q.y() *= r_max / r;
  }
  return q;
}

WidowXEnv::WidowXEnv(WidowXConfig cfg)
    : WidowXEnv(load_model_from_string(widowx_mjcf(cfg.task),
                                       "widowx-" + std::string(to_string(cfg.task)) + ".xml"),
                "widowx-" + std::string(to_string(cfg.task)) + ".xml", cfg) {}

WidowXEnv::WidowXEnv(const std::filesystem::path& mjcf, WidowXConfig cfg)
    : WidowXEnv(load_model_from_file(mjcf), mjcf.string(), cfg) {}

WidowXEnv::WidowXEnv(ModelPtr model, std::string source, WidowXConfig cfg)
    : MjEnv(std::move(model), std::move(source), cfg.substeps, cfg.max_episode_steps), cfg_(cfg) {
  if (cfg_.max_delta_pos <= 0 || cfg_.max_delta_rot <= 0)
    throw std::invalid_argument("clam::mujoco: WidowXConfig max_delta_pos / max_delta_rot must be > 0");
  if (model_->opt.integrator == mjINT_RK4)
    throw std::runtime_error("clam::mujoco: model '" + source_ +
                             "': WidowX env needs the Euler or implicit integrator "
                             "(gravity compensation is applied between mj_step1 and mj_step2)");
  bind();
  // The task camera: over the shoulder (built-in scenes), else a user model's "front", else free.
  for (const char* cam : {"shoulder", "front"})
    if (camera_.empty() && mj_name2id(model_.get(), mjOBJ_CAMERA, cam) >= 0) camera_ = cam;
  reset(0);
}

void WidowXEnv::bind() {
  for (int i = 0; i < 6; ++i) {
    arm_joints_[i] = joint_id(kArmJoints[i]);
    arm_qadr_[i] = model_->jnt_qposadr[arm_joints_[i]];
    arm_dadr_[i] = model_->jnt_dofadr[arm_joints_[i]];
    arm_act_[i] = actuator_id(kArmJoints[i]);
  }
  const char* fingers[2] = {"left_finger", "right_finger"};
  for (int i = 0; i < 2; ++i) {
    finger_qadr_[i] = qpos_adr(fingers[i]);
    finger_dadr_[i] = dof_adr(fingers[i]);
    finger_act_[i] = actuator_id(fingers[i]);
  }
  ee_site_ = site_id("ee");
  ik_ = std::make_unique<DlsIk>(*model_, arm_joints_, ee_site_);

  const int base = obs_task();
  interest_.clear();
  switch (cfg_.task) {
    case WidowXTask::reach_block:
      block_body_ = body_id("block");
      obs_dim_ = base + 3;
      interest_ = {base};
      break;
    case WidowXTask::push_button:
      fixture_body_ = body_id("button_base");
      button_cap_body_ = body_id("button_cap");
      button_qadr_ = qpos_adr("button");
      obs_dim_ = base + 3;
      interest_ = {base};
      break;
    case WidowXTask::close_microwave:
      fixture_body_ = body_id("cabinet");
      door_body_ = body_id("door");
      door_qadr_ = qpos_adr("door");
      obs_dim_ = base + 7;
      interest_ = {base + 4};
      break;
    case WidowXTask::place_in_bin:
      block_body_ = body_id("block");
      fixture_body_ = body_id("bin");
      obs_dim_ = base + 6;
      interest_ = {base, base + 3};
      break;
  }
  if (block_body_ >= 0) {
    const int j = model_->body_jntadr[block_body_];
    if (j < 0 || model_->jnt_type[j] != mjJNT_FREE)
      throw std::runtime_error("clam::mujoco: model '" + source_ + "': body 'block' needs a free joint");
    block_qadr_ = model_->jnt_qposadr[j];
    block_dadr_ = model_->jnt_dofadr[j];
  }

  const int nact = cfg_.rotation_actions ? 7 : 4;
  low_.assign(nact, -1.0f);
  high_.assign(nact, 1.0f);
  act_buf_.resize(nact);
  q_buf_.resize(6);

  // A ready pose with the gripper pointing down above the table; resets start from it.
  mj_resetData(model_.get(), data_.get());
  std::array<double, 6> q{0.0, 0.2, 0.3, 0.0, 1.07, 0.0};
  const Eigen::Vector3d p(0.28, 0.0, 0.22);
  const Eigen::Matrix3d r = down_rotation(p);
  IkOptions o = cfg_.ik;
  o.iterations = 200;
  o.tolerance = 1e-9;
  const IkResult res = ik_->solve(data_->qpos, q, p, &r, o);
  if (res.position_error > 1e-3)
    throw std::runtime_error("clam::mujoco: model '" + source_ +
                             "': cannot reach the ready pose (IK error " +
                             std::to_string(res.position_error) + " m)");
  ready_q_ = q;
}

Eigen::Matrix3d WidowXEnv::down_rotation(const Eigen::Vector3d& pos) {
  // Site x-axis (approach direction) points down; yaw follows the arm so the wrist stays
  // near its neutral configuration.
  const double yaw = std::atan2(pos.y(), pos.x());
  return (Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ()) *
          Eigen::AngleAxisd(M_PI / 2, Eigen::Vector3d::UnitY()))
      .toRotationMatrix();
}

Eigen::Vector3d WidowXEnv::ee_position() const { return vec3(data_->site_xpos + 3 * ee_site_); }

Eigen::Matrix3d WidowXEnv::ee_rotation() const {
  Eigen::Matrix3d r;
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) r(i, j) = data_->site_xmat[9 * ee_site_ + 3 * i + j];
  return r;
}

double WidowXEnv::gripper_opening() const {
  const double q = 0.5 * (data_->qpos[finger_qadr_[0]] + data_->qpos[finger_qadr_[1]]);
  return std::clamp((q - G::finger_min) / (G::finger_max - G::finger_min), 0.0, 1.0);
}

Eigen::Vector3d WidowXEnv::block_position() const {
  if (block_qadr_ < 0) throw std::logic_error("task '" + std::string(name()) + "' has no block");
  return vec3(data_->qpos + block_qadr_);
}
Eigen::Vector3d WidowXEnv::bin_position() const {
  if (cfg_.task != WidowXTask::place_in_bin) throw std::logic_error("task has no bin");
  return vec3(data_->xpos + 3 * fixture_body_);
}
Eigen::Vector3d WidowXEnv::hinge_position() const {
  if (door_body_ < 0) throw std::logic_error("task has no door");
  return vec3(data_->xpos + 3 * door_body_);
}
Eigen::Vector3d WidowXEnv::button_top() const {
  if (button_cap_body_ < 0) throw std::logic_error("task has no button");
  Eigen::Vector3d p = vec3(data_->xpos + 3 * button_cap_body_);
  p.z() += 0.01;  // cap half height
  return p;
}
double WidowXEnv::door_angle() const {
  if (door_qadr_ < 0) throw std::logic_error("task has no door");
  return data_->qpos[door_qadr_];
}
double WidowXEnv::button_depth() const {
  if (button_qadr_ < 0) throw std::logic_error("task has no button");
  return -data_->qpos[button_qadr_];
}

bool WidowXEnv::success() const {
  switch (cfg_.task) {
    case WidowXTask::reach_block: {
      const Eigen::Vector3d goal = block_position() + Eigen::Vector3d(0, 0, G::reach_height);
      return (ee_position() - goal).norm() < G::reach_radius;
    }
    case WidowXTask::push_button: return button_depth() >= G::button_pressed;
    case WidowXTask::close_microwave: return door_angle() < G::door_closed_angle;
    case WidowXTask::place_in_bin: {
      const Eigen::Vector3d b = block_position(), c = bin_position();
      return std::abs(b.x() - c.x()) < G::bin_success_half &&
             std::abs(b.y() - c.y()) < G::bin_success_half && b.z() < G::bin_success_z &&
             b.z() > 0.0;
    }
  }
  return false;
}

void WidowXEnv::forward() { mj_forward(model_.get(), data_.get()); }

void WidowXEnv::set_block_position(const Eigen::Vector3d& c, double yaw) {
  if (block_qadr_ < 0) throw std::logic_error("task '" + std::string(name()) + "' has no block");
  mjtNum* q = data_->qpos + block_qadr_;
  q[0] = c.x();
  q[1] = c.y();
  q[2] = c.z();
  q[3] = std::cos(yaw / 2);
  q[4] = 0;
  q[5] = 0;
  q[6] = std::sin(yaw / 2);
  for (int i = 0; i < 6; ++i) data_->qvel[block_dadr_ + i] = 0;
  forward();
}

void WidowXEnv::set_button_depth(double depth) {
  if (button_qadr_ < 0) throw std::logic_error("task has no button");
  data_->qpos[button_qadr_] = -std::clamp(depth, 0.0, G::button_travel);
  forward();
}

void WidowXEnv::set_door_angle(double angle) {
  if (door_qadr_ < 0) throw std::logic_error("task has no door");
  data_->qpos[door_qadr_] = std::clamp(angle, 0.0, 1.7);
  forward();
}

void WidowXEnv::set_fixture_position(const Eigen::Vector2d& xy) {
  if (fixture_body_ < 0) throw std::logic_error("task '" + std::string(name()) + "' has no fixture");
  // Fixtures are welded to the world; move them by editing the (per-env) model.
  model_->body_pos[3 * fixture_body_ + 0] = xy.x();
  model_->body_pos[3 * fixture_body_ + 1] = xy.y();
  forward();
}

double WidowXEnv::teleport_ee(const Eigen::Vector3d& pos, double opening) {
  std::array<double, 6> q = ready_q_;
  const Eigen::Matrix3d r = down_rotation(pos);
  IkOptions o = cfg_.ik;
  o.iterations = 100;
  o.tolerance = 1e-9;
  const IkResult res = ik_->solve(data_->qpos, q, pos, &r, o);
  for (int i = 0; i < 6; ++i) {
    data_->qpos[arm_qadr_[i]] = q[i];
    data_->qvel[arm_dadr_[i]] = 0;
    data_->ctrl[arm_act_[i]] = q[i];
  }
  const double f = G::finger_min + std::clamp(opening, 0.0, 1.0) * (G::finger_max - G::finger_min);
  for (int i = 0; i < 2; ++i) {
    data_->qpos[finger_qadr_[i]] = f;
    data_->qvel[finger_dadr_[i]] = 0;
    data_->ctrl[finger_act_[i]] = f;
  }
  forward();
  return res.position_error;
}

void WidowXEnv::reset(std::uint64_t seed) {
  reset_base();
  Rng rng(mix_seed(seed, 0x77696478));  // "widx"
  switch (cfg_.task) {
    case WidowXTask::reach_block:
      set_block_position({rng.uniform(0.25, 0.42), rng.uniform(-0.18, 0.18), G::block_half},
                         rng.uniform(-M_PI / 4, M_PI / 4));
      break;
    case WidowXTask::push_button:
      set_fixture_position({rng.uniform(0.26, 0.40), rng.uniform(-0.18, 0.18)});
      break;
    case WidowXTask::close_microwave:
      set_fixture_position({rng.uniform(0.30, 0.36), rng.uniform(-0.12, 0.04)});
      set_door_angle(rng.uniform(0.8, 1.4));
      break;
    case WidowXTask::place_in_bin: {
      const Eigen::Vector2d block(rng.uniform(0.24, 0.40), rng.uniform(-0.20, 0.20));
      Eigen::Vector2d bin;
      // Rejection sampling keeps the bin clear of the block (bounded: the region is large).
      for (int tries = 0;; ++tries) {
        bin = {rng.uniform(0.26, 0.40), rng.uniform(-0.20, 0.20)};
        if ((bin - block).norm() >= 0.17 || tries > 1000) break;
      }
      set_fixture_position(bin);
      set_block_position({block.x(), block.y(), G::block_half}, rng.uniform(-M_PI / 4, M_PI / 4));
      break;
    }
  }
  const Eigen::Vector3d start(rng.uniform(0.22, 0.32), rng.uniform(-0.08, 0.08),
                              rng.uniform(0.18, 0.26));
  teleport_ee(start, 1.0);
}

void WidowXEnv::apply_ik_targets(const Eigen::Vector3d& pos, const Eigen::Matrix3d& rot,
                                 double grip_cmd) {
  for (int i = 0; i < 6; ++i) q_buf_[i] = data_->qpos[arm_qadr_[i]];
  ik_->solve(data_->qpos, q_buf_, pos, &rot, cfg_.ik);
  for (int i = 0; i < 6; ++i) data_->ctrl[arm_act_[i]] = q_buf_[i];
  const double f =
      G::finger_min + 0.5 * (std::clamp(grip_cmd, -1.0, 1.0) + 1.0) * (G::finger_max - G::finger_min);
  for (int i = 0; i < 2; ++i) data_->ctrl[finger_act_[i]] = f;
}

StepResult WidowXEnv::step(std::span<const float> action) {
  begin_step();
  clip_action(action, act_buf_);
  const Eigen::Vector3d ee = ee_position();
  Eigen::Vector3d target = ee + cfg_.max_delta_pos * Eigen::Vector3d(act_buf_[0], act_buf_[1], act_buf_[2]);
  target = ws_.clamp(target);
  Eigen::Matrix3d rot;
  if (cfg_.rotation_actions) {
    const Eigen::Vector3d w =
        cfg_.max_delta_rot * Eigen::Vector3d(act_buf_[3], act_buf_[4], act_buf_[5]);
    const double a = w.norm();
    const Eigen::Matrix3d d =
        a > 1e-12 ? Eigen::AngleAxisd(a, w / a).toRotationMatrix() : Eigen::Matrix3d::Identity();
    rot = d * ee_rotation();
  } else {
    rot = down_rotation(target);
  }
  apply_ik_targets(target, rot, act_buf_[gripper_action_index()]);

  bool finite = true;
  for (int k = 0; k < frame_skip_ && finite; ++k) {
    mj_step1(model_.get(), data_.get());
    // Gravity + Coriolis compensation on the robot's own dofs (servo-style holding torque).
    for (int i = 0; i < 6; ++i) data_->qfrc_applied[arm_dadr_[i]] = data_->qfrc_bias[arm_dadr_[i]];
    for (int i = 0; i < 2; ++i)
      data_->qfrc_applied[finger_dadr_[i]] = data_->qfrc_bias[finger_dadr_[i]];
    mj_step2(model_.get(), data_.get());
    finite = std::isfinite(data_->qpos[arm_qadr_[0]]) && std::isfinite(data_->qacc[arm_dadr_[0]]);
  }
  StepResult r;
  r.success = finite && success();
  r.reward = r.success ? 1.0 : 0.0;
  r.terminated = !finite || (r.success && cfg_.terminate_on_success);
  end_step(r);
  return r;
}

void WidowXEnv::observation(std::span<float> out) const {
  if (static_cast<int>(out.size()) != obs_dim_)
    throw std::invalid_argument("clam::mujoco: observation buffer has " +
                                std::to_string(out.size()) + " entries, env '" +
                                std::string(name()) + "' needs " + std::to_string(obs_dim_));
  int k = 0;
  auto put3 = [&](const Eigen::Vector3d& v) {
    for (int i = 0; i < 3; ++i) out[k++] = static_cast<float>(v[i]);
  };
  put3(ee_position());
  out[k++] = static_cast<float>(gripper_opening());
  if (cfg_.rotation_actions) {
    const Eigen::Matrix3d r = ee_rotation();
    put3(r.col(0));
    put3(r.col(1));
  }
  switch (cfg_.task) {
    case WidowXTask::reach_block: put3(block_position()); break;
    case WidowXTask::push_button: put3(button_top()); break;
    case WidowXTask::close_microwave: {
      const Eigen::Vector3d h = hinge_position();
      put3(h);
      out[k++] = static_cast<float>(door_angle());
      Eigen::Matrix3d r;
      for (int i = 0; i < 3; ++i)
        for (int j = 0; j < 3; ++j) r(i, j) = data_->xmat[9 * door_body_ + 3 * i + j];
      put3(h + r * Eigen::Vector3d(-0.02, -0.165, 0.072));  // handle (see the scene MJCF)
      break;
    }
    case WidowXTask::place_in_bin:
      put3(block_position());
      put3(bin_position());
      break;
  }
}

}  // namespace clam::mujoco
