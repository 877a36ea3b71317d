#pragma once
// MuJoCo model loading (from files or from in-memory strings) and the common MuJoCo env base.
#include <filesystem>
#include <memory>
#include <string>
#include <string_view>
#include <vector>

#include <mujoco/mujoco.h>

#include "clam_mujoco/env.hpp"

namespace clam::mujoco {

struct ModelDeleter {
  void operator()(mjModel* m) const noexcept { mj_deleteModel(m); }
};
struct DataDeleter {
  void operator()(mjData* d) const noexcept { mj_deleteData(d); }
};
using ModelPtr = std::unique_ptr<mjModel, ModelDeleter>;
using DataPtr = std::unique_ptr<mjData, DataDeleter>;

/// Compile an MJCF document held in memory (through MuJoCo's virtual file system).
/// `name` is the virtual file name and appears in error messages.
/// Throws std::runtime_error with MuJoCo's message on failure.
ModelPtr load_model_from_string(std::string_view xml, std::string_view name);

/// Compile an MJCF file. Throws std::runtime_error naming the file and MuJoCo's message.
ModelPtr load_model_from_file(const std::filesystem::path& path);

class Renderer;

/// Common base of the MuJoCo environments: owns model + data, step counting, truncation,
/// name lookups that fail loudly, and the render hook.
class MjEnv : public Env {
 public:
  ~MjEnv() override;
  MjEnv(const MjEnv&) = delete;
  MjEnv& operator=(const MjEnv&) = delete;

  std::span<const float> action_low() const override { return low_; }
  std::span<const float> action_high() const override { return high_; }
  int act_dim() const override { return static_cast<int>(low_.size()); }
  int max_episode_steps() const override { return max_steps_; }
  int elapsed_steps() const override { return steps_; }
  using Env::render;
  void render(int width, int height, std::span<std::uint8_t> out) override;
  /// The geom seen at each pixel of the task camera's view (-1: none), top row first; for
  /// checking that a camera shows what a policy needs.
  std::vector<int> render_geom_ids(int width, int height);
  /// The camera render() uses: the task's own (see docs/experiments.md, Rendering), or another
  /// camera of the model (e.g. "front" for pictures). Throws std::invalid_argument naming the
  /// model if it has no such camera.
  void set_camera(const std::string& name);
  const std::string& camera() const noexcept { return camera_; }

  /// Override the time limit (episode length), e.g. shorter episodes at the default scale.
  void set_max_episode_steps(int steps);

  const mjModel& model() const noexcept { return *model_; }
  /// Raw simulator state, for tests and tools that build hand-made states (call mj_forward after).
  mjData& data() noexcept { return *data_; }
  const mjData& data() const noexcept { return *data_; }
  /// Where the model came from (file path or virtual name); used in error messages.
  const std::string& source() const noexcept { return source_; }

  /// Simulator seconds per control step.
  double control_dt() const noexcept { return model_->opt.timestep * frame_skip_; }

 protected:
  MjEnv(ModelPtr model, std::string source, int frame_skip, int max_steps);

  int require_id(int type, std::string_view name, std::string_view what) const;
  int joint_id(std::string_view name) const { return require_id(mjOBJ_JOINT, name, "joint"); }
  int body_id(std::string_view name) const { return require_id(mjOBJ_BODY, name, "body"); }
  int site_id(std::string_view name) const { return require_id(mjOBJ_SITE, name, "site"); }
  int actuator_id(std::string_view name) const {
    return require_id(mjOBJ_ACTUATOR, name, "actuator");
  }
  int qpos_adr(std::string_view joint) const { return model_->jnt_qposadr[joint_id(joint)]; }
  int dof_adr(std::string_view joint) const { return model_->jnt_dofadr[joint_id(joint)]; }

  /// Reset MuJoCo data to the model's reference state and zero the step counter.
  void reset_base();
  /// Throws if the episode already ended; call at the start of step().
  void begin_step();
  /// Counts the step and sets truncation; call at the end of step().
  void end_step(StepResult& r);
  /// Clip an action into [low_, high_] (non-finite entries become 0).
  void clip_action(std::span<const float> in, std::span<float> out) const;

  ModelPtr model_;
  DataPtr data_;
  std::string source_;
  int frame_skip_ = 1;
  int max_steps_ = 1000;
  int steps_ = 0;
  bool ended_ = false;
  std::vector<float> low_, high_;
  std::string camera_;  ///< camera used by render() ("" = MuJoCo's free camera)

 private:
  std::unique_ptr<Renderer> renderer_;
};

}  // namespace clam::mujoco
