#include "clam_mujoco/mj_env.hpp"

#include <cmath>
#include <cstdio>
#include <cstring>
#include <mutex>
#include <stdexcept>

#include <clam/core/error.hpp>

#include "clam_mujoco/render.hpp"

namespace clam::mujoco {
namespace {

// MuJoCo's default fatal-error handler prints and calls exit(); a library must not kill its
// host. Install (once, only if the host has not set its own) a handler that throws instead.
// x86-64 C code carries unwind tables, so the exception propagates through MuJoCo's frames.
[[noreturn]] void throwing_error_handler(const char* msg) {
  throw std::runtime_error(std::string("MuJoCo error: ") + msg);
}

void install_error_handler() {
  static std::once_flag once;
  std::call_once(once, [] {
    if (mju_user_error == nullptr) mju_user_error = throwing_error_handler;
  });
}

std::string numbers(const mjtNum* v, int n) {
  std::string s;
  for (int i = 0; i < n; ++i) {
    char b[32];
    std::snprintf(b, sizeof b, "%s%g", i ? " " : "", v[i]);
    s += b;
  }
  return s;
}

// MuJoCo 2.2.2 parses "nan" and "inf" in <option> (with only a printed warning) and then
// simulates garbage; refuse them here, naming the option, before any env uses the model.
void check_options(const mjOption& o, std::string_view what) {
  auto refuse = [&](const char* option, const mjtNum* v, int n, const char* rule) {
    throw clam::ConfigError("clam::mujoco: MJCF model '" + std::string(what) + "': option '" + option +
                            "' is " + numbers(v, n) + " (" + rule + ")");
  };
  auto finite = [&](const char* option, const mjtNum* v, int n) {
    for (int i = 0; i < n; ++i)
      if (!std::isfinite(v[i])) refuse(option, v, n, "must be finite");
  };
  finite("timestep", &o.timestep, 1);
  if (!(o.timestep > 0)) refuse("timestep", &o.timestep, 1, "must be > 0");
  finite("apirate", &o.apirate, 1);
  finite("impratio", &o.impratio, 1);
  finite("tolerance", &o.tolerance, 1);
  finite("noslip_tolerance", &o.noslip_tolerance, 1);
  finite("mpr_tolerance", &o.mpr_tolerance, 1);
  finite("gravity", o.gravity, 3);
  finite("wind", o.wind, 3);
  finite("magnetic", o.magnetic, 3);
  finite("density", &o.density, 1);
  finite("viscosity", &o.viscosity, 1);
  finite("o_margin", &o.o_margin, 1);
  finite("o_solref", o.o_solref, mjNREF);
  finite("o_solimp", o.o_solimp, mjNIMP);
}

ModelPtr check_loaded(mjModel* m, const char* err, std::string_view what) {
  if (m == nullptr) {
    std::string msg = "clam::mujoco: cannot load MJCF model '" + std::string(what) + "'";
    if (err[0] != '\0') msg += ": " + std::string(err);
    throw std::runtime_error(msg);
  }
  ModelPtr model(m);
  check_options(model->opt, what);
  return model;
}

}  // namespace

ModelPtr load_model_from_string(std::string_view xml, std::string_view name) {
  install_error_handler();
  const std::string fname(name);
  if (fname.empty() || fname.size() >= mjMAXVFSNAME)
    throw std::invalid_argument("clam::mujoco: bad virtual model name '" + fname + "'");
  // mjVFS is ~2 MB of fixed arrays: keep it off the stack.
  auto vfs = std::make_unique<mjVFS>();
  mj_defaultVFS(vfs.get());
  if (mj_makeEmptyFileVFS(vfs.get(), fname.c_str(), static_cast<int>(xml.size())) != 0)
    throw std::runtime_error("clam::mujoco: cannot create virtual file '" + fname + "'");
  const int idx = mj_findFileVFS(vfs.get(), fname.c_str());
  if (idx < 0) throw std::runtime_error("clam::mujoco: virtual file '" + fname + "' vanished");
  std::memcpy(vfs->filedata[idx], xml.data(), xml.size());
  char err[1024] = {0};
  mjModel* m = mj_loadXML(fname.c_str(), vfs.get(), err, sizeof(err));
  mj_deleteVFS(vfs.get());
  return check_loaded(m, err, fname);
}

ModelPtr load_model_from_file(const std::filesystem::path& path) {
  install_error_handler();
  std::error_code ec;
  if (!std::filesystem::is_regular_file(path, ec))
    throw std::runtime_error("clam::mujoco: cannot load MJCF model '" + path.string() +
                             "': no such file");
  char err[1024] = {0};
  mjModel* m = mj_loadXML(path.string().c_str(), nullptr, err, sizeof(err));
  return check_loaded(m, err, path.string());
}

MjEnv::MjEnv(ModelPtr model, std::string source, int frame_skip, int max_steps)
    : model_(std::move(model)), source_(std::move(source)), frame_skip_(frame_skip) {
  if (!model_) throw std::invalid_argument("clam::mujoco: null model for '" + source_ + "'");
  if (frame_skip_ < 1)
    throw std::invalid_argument("clam::mujoco: frame_skip must be >= 1, got " +
                                std::to_string(frame_skip_));
  set_max_episode_steps(max_steps);
  data_.reset(mj_makeData(model_.get()));
  if (!data_) throw std::runtime_error("clam::mujoco: mj_makeData failed for '" + source_ + "'");
}

MjEnv::~MjEnv() = default;

void MjEnv::set_max_episode_steps(int steps) {
  if (steps < 1)
    throw std::invalid_argument("clam::mujoco: max_episode_steps must be >= 1, got " +
                                std::to_string(steps));
  max_steps_ = steps;
}

int MjEnv::require_id(int type, std::string_view name, std::string_view what) const {
  const std::string n(name);
  const int id = mj_name2id(model_.get(), type, n.c_str());
  if (id < 0)
    throw std::runtime_error("clam::mujoco: model '" + source_ + "' has no " + std::string(what) +
                             " named '" + n + "' (required by env '" + std::string(this->name()) +
                             "')");
  return id;
}

void MjEnv::reset_base() {
  mj_resetData(model_.get(), data_.get());
  steps_ = 0;
  ended_ = false;
}

void MjEnv::begin_step() {
  if (ended_)
    throw std::logic_error("clam::mujoco: step() called on ended episode of '" +
                           std::string(name()) + "'; call reset() first");
}

void MjEnv::end_step(StepResult& r) {
  ++steps_;
  if (!r.terminated && steps_ >= max_steps_) r.truncated = true;
  ended_ = r.terminated || r.truncated;
}

void MjEnv::clip_action(std::span<const float> in, std::span<float> out) const {
  if (in.size() != low_.size())
    throw std::invalid_argument("clam::mujoco: env '" + std::string(name()) + "' expects " +
                                std::to_string(low_.size()) + " action dims, got " +
                                std::to_string(in.size()));
  for (std::size_t i = 0; i < in.size(); ++i) {
    const float a = std::isfinite(in[i]) ? in[i] : 0.0f;
    out[i] = a < low_[i] ? low_[i] : (a > high_[i] ? high_[i] : a);
  }
}

void MjEnv::render(int width, int height, std::span<std::uint8_t> out) {
  if (!renderer_) renderer_ = std::make_unique<Renderer>(*model_);
  renderer_->render(*data_, width, height, camera_, out);
}

std::vector<int> MjEnv::render_geom_ids(int width, int height) {
  if (!renderer_) renderer_ = std::make_unique<Renderer>(*model_);
  return renderer_->render_geom_ids(*data_, width, height, camera_);
}

void MjEnv::set_camera(const std::string& name) {
  if (!name.empty() && mj_name2id(model_.get(), mjOBJ_CAMERA, name.c_str()) < 0)
    throw std::invalid_argument("clam::mujoco: model '" + source_ + "' has no camera named '" + name + "'");
  camera_ = name;
}

}  // namespace clam::mujoco
