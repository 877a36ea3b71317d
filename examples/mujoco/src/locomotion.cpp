#include "clam_mujoco/locomotion.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>

#include <clam/core/rng.hpp>

#include "clam_mujoco/seeds.hpp"

namespace clam::mujoco {

LocomotionConfig LocomotionConfig::hopper(int max_steps) {
  LocomotionConfig c;
  c.max_episode_steps = max_steps;
  c.ctrl_cost_weight = 1e-3;
  c.healthy_reward = 1.0;
  c.reset_noise_scale = 5e-3;
  return c;
}

LocomotionConfig LocomotionConfig::halfcheetah(int max_steps) {
  LocomotionConfig c;
  c.max_episode_steps = max_steps;
  c.ctrl_cost_weight = 0.1;
  c.healthy_reward = 0.0;
  c.reset_noise_scale = 0.1;
  c.qvel_clip = 0.0;
  return c;
}

namespace {
int frame_skip_of(LocomotionKind k) { return k == LocomotionKind::hopper ? 4 : 5; }
int act_dim_of(LocomotionKind k) { return k == LocomotionKind::hopper ? 3 : 6; }
std::string_view builtin_xml(LocomotionKind k) {
  return k == LocomotionKind::hopper ? hopper_mjcf() : halfcheetah_mjcf();
}
std::string_view builtin_name(LocomotionKind k) {
  return k == LocomotionKind::hopper ? "hopper.xml" : "halfcheetah.xml";
}
}  // namespace

LocomotionEnv::LocomotionEnv(LocomotionKind kind, LocomotionConfig cfg)
    : LocomotionEnv(kind, load_model_from_string(builtin_xml(kind), builtin_name(kind)),
                    std::string(builtin_name(kind)), cfg) {}

LocomotionEnv::LocomotionEnv(LocomotionKind kind, const std::filesystem::path& mjcf,
                             LocomotionConfig cfg)
    : LocomotionEnv(kind, load_model_from_file(mjcf), mjcf.string(), cfg) {}

LocomotionEnv::LocomotionEnv(LocomotionKind kind, ModelPtr model, std::string source,
                             LocomotionConfig cfg)
    : MjEnv(std::move(model), std::move(source), frame_skip_of(kind), cfg.max_episode_steps),
      kind_(kind),
      cfg_(cfg) {
  validate();
  camera_ = mj_name2id(model_.get(), mjOBJ_CAMERA, "track") >= 0 ? "track" : "";
  reset(0);
}

void LocomotionEnv::validate() {
  // The reward and observation definitions need the planar root joints at qpos[0..2].
  const char* roots[3] = {"rootx", "rootz", "rooty"};
  for (int i = 0; i < 3; ++i) {
    const int j = joint_id(roots[i]);
    if (model_->jnt_qposadr[j] != i)
      throw std::runtime_error("clam::mujoco: model '" + source_ + "': joint '" + roots[i] +
                               "' must be qpos[" + std::to_string(i) + "] for env '" +
                               std::string(name()) + "'");
  }
  if (model_->nq != model_->nv)
    throw std::runtime_error("clam::mujoco: model '" + source_ +
                             "': planar locomotion needs hinge/slide joints only (nq == nv)");
  const int want = act_dim_of(kind_);
  if (model_->nu != want)
    throw std::runtime_error("clam::mujoco: model '" + source_ + "' has " +
                             std::to_string(model_->nu) + " actuators, env '" +
                             std::string(name()) + "' needs " + std::to_string(want));
  obs_dim_ = model_->nq - 1 + model_->nv;
  low_.assign(want, -1.0f);
  high_.assign(want, 1.0f);
  for (int i = 0; i < want; ++i) {
    if (model_->actuator_ctrllimited[i]) {
      low_[i] = static_cast<float>(model_->actuator_ctrlrange[2 * i]);
      high_[i] = static_cast<float>(model_->actuator_ctrlrange[2 * i + 1]);
    }
  }
  act_buf_.resize(want);
}

void LocomotionEnv::reset(std::uint64_t seed) {
  reset_base();
  Rng rng(mix_seed(seed, 0x6c6f636f));  // "loco"
  const double s = cfg_.reset_noise_scale;
  for (int i = 0; i < model_->nq; ++i) data_->qpos[i] = model_->qpos0[i] + rng.uniform(-s, s);
  for (int i = 0; i < model_->nv; ++i)
    data_->qvel[i] = kind_ == LocomotionKind::hopper ? rng.uniform(-s, s) : s * rng.normal();
  mj_forward(model_.get(), data_.get());
}

bool LocomotionEnv::healthy() const {
  if (kind_ != LocomotionKind::hopper) return true;
  const double z = data_->qpos[1], angle = data_->qpos[2];
  for (int i = 2; i < model_->nq; ++i)
    if (std::abs(data_->qpos[i]) >= cfg_.healthy_state_max) return false;
  for (int i = 0; i < model_->nv; ++i)
    if (std::abs(data_->qvel[i]) >= cfg_.healthy_state_max) return false;
  return z > cfg_.healthy_z_min && std::abs(angle) < cfg_.healthy_angle_max;
}

StepResult LocomotionEnv::step(std::span<const float> action) {
  begin_step();
  clip_action(action, act_buf_);
  double ctrl_cost = 0.0;
  for (int i = 0; i < model_->nu; ++i) {
    data_->ctrl[i] = act_buf_[i];
    ctrl_cost += static_cast<double>(act_buf_[i]) * act_buf_[i];
  }
  const double x0 = data_->qpos[0];
  for (int k = 0; k < frame_skip_; ++k) mj_step(model_.get(), data_.get());
  const double xvel = (data_->qpos[0] - x0) / control_dt();

  StepResult r;
  r.reward = cfg_.forward_reward_weight * xvel + cfg_.healthy_reward -
             cfg_.ctrl_cost_weight * ctrl_cost;
  bool finite = true;
  for (int i = 0; i < model_->nq && finite; ++i) finite = std::isfinite(data_->qpos[i]);
  // A diverged simulation ends the episode rather than poisoning the data set with NaNs.
  r.terminated = !finite || (kind_ == LocomotionKind::hopper && !healthy());
  if (!finite) r.reward = 0.0;
  end_step(r);
  return r;
}

void LocomotionEnv::observation(std::span<float> out) const {
  if (static_cast<int>(out.size()) != obs_dim_)
    throw std::invalid_argument("clam::mujoco: observation buffer has " +
                                std::to_string(out.size()) + " entries, env '" +
                                std::string(name()) + "' needs " + std::to_string(obs_dim_));
  int k = 0;
  for (int i = 1; i < model_->nq; ++i) out[k++] = static_cast<float>(data_->qpos[i]);
  const double c = cfg_.qvel_clip;
  for (int i = 0; i < model_->nv; ++i) {
    double v = data_->qvel[i];
    if (c > 0) v = std::clamp(v, -c, c);
    out[k++] = static_cast<float>(v);
  }
}

}  // namespace clam::mujoco
