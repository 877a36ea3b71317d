#include "clam_mujoco/render.hpp"

#include <algorithm>
#include <cstdlib>
#include <cstring>
#include <mutex>
#include <stdexcept>

#ifdef CLAM_MUJOCO_HAVE_EGL
#include <EGL/egl.h>
#include <EGL/eglext.h>
#endif

namespace clam::mujoco {

#ifdef CLAM_MUJOCO_HAVE_EGL
namespace {

struct Display {
  EGLDisplay dpy = EGL_NO_DISPLAY;
  EGLConfig config = nullptr;
  std::string error;  // empty when usable
};

std::string egl_error_name(EGLint e) {
  switch (e) {
    case EGL_SUCCESS: return "EGL_SUCCESS";
    case EGL_NOT_INITIALIZED: return "EGL_NOT_INITIALIZED";
    case EGL_BAD_ACCESS: return "EGL_BAD_ACCESS";
    case EGL_BAD_ALLOC: return "EGL_BAD_ALLOC";
    case EGL_BAD_ATTRIBUTE: return "EGL_BAD_ATTRIBUTE";
    case EGL_BAD_CONFIG: return "EGL_BAD_CONFIG";
    case EGL_BAD_CONTEXT: return "EGL_BAD_CONTEXT";
    case EGL_BAD_DISPLAY: return "EGL_BAD_DISPLAY";
    case EGL_BAD_MATCH: return "EGL_BAD_MATCH";
    case EGL_BAD_PARAMETER: return "EGL_BAD_PARAMETER";
    default: return "EGL error 0x" + [&] {
      char b[16];
      std::snprintf(b, sizeof b, "%04x", static_cast<unsigned>(e));
      return std::string(b);
    }();
  }
}

// One process-wide surfaceless display, initialised once and never terminated: terminating it
// would destroy every other Renderer's context.
Display& display() {
  static Display d;
  static std::once_flag once;
  std::call_once(once, [] {
    // The experiment renders with one env per core (data generation, evaluation), so llvmpipe's
    // own rasterizer threads only contend with them: measured at 64x64, 1.0-2.0k frames per
    // CPU-second rendering in the calling thread against 0.7-1.1k with them. A value the user
    // set is kept (LP_NUM_THREADS=2 brings them back, e.g. for large pictures).
    setenv("LP_NUM_THREADS", "0", /*overwrite=*/0);
    const char* client_ext = eglQueryString(EGL_NO_DISPLAY, EGL_EXTENSIONS);
    if (client_ext == nullptr || std::strstr(client_ext, "EGL_MESA_platform_surfaceless") == nullptr) {
      d.error = "EGL client extension EGL_MESA_platform_surfaceless is missing (install "
                "libegl-mesa0 and libgl1-mesa-dri)";
      return;
    }
    auto get_platform_display = reinterpret_cast<PFNEGLGETPLATFORMDISPLAYEXTPROC>(
        eglGetProcAddress("eglGetPlatformDisplayEXT"));
    if (get_platform_display == nullptr) {
      d.error = "eglGetPlatformDisplayEXT is not available";
      return;
    }
    EGLDisplay dpy = get_platform_display(EGL_PLATFORM_SURFACELESS_MESA, EGL_DEFAULT_DISPLAY, nullptr);
    if (dpy == EGL_NO_DISPLAY) {
      d.error = "eglGetPlatformDisplayEXT(SURFACELESS) failed: " + egl_error_name(eglGetError());
      return;
    }
    EGLint major = 0, minor = 0;
    if (eglInitialize(dpy, &major, &minor) != EGL_TRUE) {
      d.error = "eglInitialize failed: " + egl_error_name(eglGetError());
      return;
    }
    // Surfaceless configs only advertise pbuffer support; eglChooseConfig defaults to window
    // surfaces, so ask for pbuffers explicitly. MuJoCo renders into its own FBO, so the config
    // only has to be OpenGL-capable; prefer plain 8-bit RGBA (EGL sorts deeper formats first).
    const EGLint attribs[] = {EGL_RED_SIZE, 8, EGL_GREEN_SIZE, 8, EGL_BLUE_SIZE, 8,
                              EGL_ALPHA_SIZE, 8, EGL_DEPTH_SIZE, 24,
                              EGL_SURFACE_TYPE, EGL_PBUFFER_BIT,
                              EGL_RENDERABLE_TYPE, EGL_OPENGL_BIT, EGL_NONE};
    EGLConfig configs[64];
    EGLint n = 0;
    if (eglChooseConfig(dpy, attribs, configs, 64, &n) != EGL_TRUE || n < 1) {
      d.error = "eglChooseConfig found no OpenGL-capable config with 8-bit RGBA and a 24-bit "
                "depth buffer";
      return;
    }
    d.config = configs[0];
    for (EGLint i = 0; i < n; ++i) {
      EGLint r = 0;
      eglGetConfigAttrib(dpy, configs[i], EGL_RED_SIZE, &r);
      if (r == 8) {
        d.config = configs[i];
        break;
      }
    }
    d.dpy = dpy;
  });
  return d;
}

}  // namespace

struct Renderer::Impl {
  EGLContext ctx = EGL_NO_CONTEXT;
  mjModel* model = nullptr;  // own copy: offscreen size and quality live in mjModel.vis
  mjvScene scene;
  mjvCamera camera;
  mjvOption option;
  mjrContext context;
  bool have_context = false;
  bool fast = true;
  int buf_w = 0, buf_h = 0;
  std::vector<std::uint8_t> row_buf;  // for flipping rows in place

  void draw(const mjData& data, int width, int height, const std::string& camera_name,
            bool segmentation);
  void read_rgb(int width, int height, std::span<std::uint8_t> out);

  void make_current() {
    eglBindAPI(EGL_OPENGL_API);  // the bound API is per thread
    if (eglMakeCurrent(display().dpy, EGL_NO_SURFACE, EGL_NO_SURFACE, ctx) != EGL_TRUE)
      throw std::runtime_error("clam::mujoco::Renderer: eglMakeCurrent failed: " +
                               egl_error_name(eglGetError()));
  }

  // (Re)build MuJoCo's GPU-side context for a given offscreen size and quality.
  void build(int w, int h, bool fast_mode) {
    if (have_context) {
      mjr_freeContext(&context);
      have_context = false;
    }
    model->vis.global.offwidth = w;
    model->vis.global.offheight = h;
    model->vis.quality.offsamples = fast_mode ? 0 : 4;
    mjr_defaultContext(&context);
    mjr_makeContext(model, &context, mjFONTSCALE_100);
    have_context = true;
    mjr_setBuffer(mjFB_OFFSCREEN, &context);
    if (context.currentBuffer != mjFB_OFFSCREEN)
      throw std::runtime_error("clam::mujoco::Renderer: offscreen framebuffer not supported");
    buf_w = w;
    buf_h = h;
    fast = fast_mode;
    scene.flags[mjRND_SHADOW] = fast_mode ? 0 : 1;
    scene.flags[mjRND_REFLECTION] = fast_mode ? 0 : 1;
    scene.flags[mjRND_SKYBOX] = 1;
  }
};

bool rendering_available(std::string* why) {
  Display& d = display();
  if (why) *why = d.error;
  return d.error.empty();
}

Renderer::Renderer(const mjModel& model) : impl_(std::make_unique<Impl>()) {
  Display& d = display();
  if (!d.error.empty())
    throw std::runtime_error("clam::mujoco::Renderer: headless EGL rendering unavailable: " + d.error);
  eglBindAPI(EGL_OPENGL_API);
  impl_->ctx = eglCreateContext(d.dpy, d.config, EGL_NO_CONTEXT, nullptr);
  if (impl_->ctx == EGL_NO_CONTEXT)
    throw std::runtime_error("clam::mujoco::Renderer: eglCreateContext failed: " +
                             egl_error_name(eglGetError()));
  impl_->model = mj_copyModel(nullptr, &model);
  mjv_defaultScene(&impl_->scene);
  mjv_makeScene(impl_->model, &impl_->scene, 2000);
  mjv_defaultCamera(&impl_->camera);
  mjv_defaultOption(&impl_->option);
  // Sites are markers for code (the gripper's "ee" point), not things a camera would see.
  for (int g = 0; g < mjNGROUP; ++g) impl_->option.sitegroup[g] = 0;
  mjr_defaultContext(&impl_->context);
}

Renderer::~Renderer() {
  if (!impl_) return;
  if (impl_->ctx != EGL_NO_CONTEXT) {
    eglBindAPI(EGL_OPENGL_API);
    eglMakeCurrent(display().dpy, EGL_NO_SURFACE, EGL_NO_SURFACE, impl_->ctx);
    if (impl_->have_context) mjr_freeContext(&impl_->context);
    eglMakeCurrent(display().dpy, EGL_NO_SURFACE, EGL_NO_SURFACE, EGL_NO_CONTEXT);
    eglDestroyContext(display().dpy, impl_->ctx);
  }
  mjv_freeScene(&impl_->scene);
  if (impl_->model) mj_deleteModel(impl_->model);
}

namespace {
void check_size(int width, int height) {
  if (width < 1 || height < 1 || width > 4096 || height > 4096)
    throw std::invalid_argument("clam::mujoco::Renderer: bad frame size " + std::to_string(width) +
                                "x" + std::to_string(height));
}
}  // namespace

void Renderer::Impl::draw(const mjData& data, int width, int height, const std::string& camera_name,
                          bool segmentation) {
  check_size(width, height);
  make_current();
  const bool fast_mode = std::max(width, height) <= 128;
  if (!have_context || width > buf_w || height > buf_h || fast_mode != fast)
    build(std::max(width, have_context && fast_mode == fast ? buf_w : 0),
          std::max(height, have_context && fast_mode == fast ? buf_h : 0), fast_mode);

  if (camera_name.empty()) {
    mjv_defaultFreeCamera(model, &camera);
  } else {
    const int cam = mj_name2id(model, mjOBJ_CAMERA, camera_name.c_str());
    if (cam < 0)
      throw std::invalid_argument("clam::mujoco::Renderer: the model has no camera named '" +
                                  camera_name + "'");
    camera.type = mjCAMERA_FIXED;
    camera.fixedcamid = cam;
  }
  // mjv_updateScene only reads the state; MuJoCo's signature is not const-correct.
  mjv_updateScene(model, const_cast<mjData*>(&data), &option, nullptr, &camera, mjCAT_ALL, &scene);
  const unsigned char segment = scene.flags[mjRND_SEGMENT], idcolor = scene.flags[mjRND_IDCOLOR];
  const unsigned char skybox = scene.flags[mjRND_SKYBOX];
  if (segmentation) {
    scene.flags[mjRND_SEGMENT] = 1;
    scene.flags[mjRND_IDCOLOR] = 1;
    scene.flags[mjRND_SKYBOX] = 0;
  }
  const mjrRect viewport{0, 0, width, height};
  mjr_setBuffer(mjFB_OFFSCREEN, &context);
  mjr_render(viewport, &scene, &context);
  scene.flags[mjRND_SEGMENT] = segment;
  scene.flags[mjRND_IDCOLOR] = idcolor;
  scene.flags[mjRND_SKYBOX] = skybox;
}

void Renderer::Impl::read_rgb(int width, int height, std::span<std::uint8_t> out) {
  const mjrRect viewport{0, 0, width, height};
  mjr_readPixels(out.data(), nullptr, viewport, &context);
  // OpenGL returns the bottom row first; flip to the usual top-first image order.
  const std::size_t row = static_cast<std::size_t>(width) * 3;
  if (row_buf.size() < row) row_buf.resize(row);
  for (int y = 0; y < height / 2; ++y) {
    std::uint8_t* a = out.data() + y * row;
    std::uint8_t* b = out.data() + (height - 1 - y) * row;
    std::memcpy(row_buf.data(), a, row);
    std::memcpy(a, b, row);
    std::memcpy(b, row_buf.data(), row);
  }
}

void Renderer::render(const mjData& data, int width, int height, const std::string& camera,
                      std::span<std::uint8_t> out) {
  check_size(width, height);
  const std::size_t need = static_cast<std::size_t>(width) * height * 3;
  if (out.size() != need)
    throw std::invalid_argument("clam::mujoco::Renderer: output has " + std::to_string(out.size()) +
                                " bytes, a " + std::to_string(width) + "x" + std::to_string(height) +
                                " RGB frame needs " + std::to_string(need));
  impl_->draw(data, width, height, camera, false);
  impl_->read_rgb(width, height, out);
}

std::vector<std::uint8_t> Renderer::render(const mjData& data, int width, int height,
                                           const std::string& camera) {
  check_size(width, height);
  std::vector<std::uint8_t> rgb(static_cast<std::size_t>(width) * height * 3);
  render(data, width, height, camera, rgb);
  return rgb;
}

std::vector<int> Renderer::render_geom_ids(const mjData& data, int width, int height,
                                           const std::string& camera) {
  check_size(width, height);
  Impl& s = *impl_;
  s.draw(data, width, height, camera, true);
  std::vector<std::uint8_t> rgb(static_cast<std::size_t>(width) * height * 3);
  s.read_rgb(width, height, rgb);
  // With mjRND_IDCOLOR every scene geom is drawn in the colour segid + 1 (0 = nothing).
  std::vector<int> geom_of_segment;
  for (int g = 0; g < s.scene.ngeom; ++g) {
    const mjvGeom& vg = s.scene.geoms[g];
    if (vg.segid < 0) continue;
    if (static_cast<std::size_t>(vg.segid) >= geom_of_segment.size())
      geom_of_segment.resize(static_cast<std::size_t>(vg.segid) + 1, -1);
    geom_of_segment[static_cast<std::size_t>(vg.segid)] = vg.objtype == mjOBJ_GEOM ? vg.objid : -1;
  }
  std::vector<int> ids(static_cast<std::size_t>(width) * height, -1);
  for (std::size_t p = 0; p < ids.size(); ++p) {
    const long seg = rgb[3 * p] + (rgb[3 * p + 1] << 8) + (rgb[3 * p + 2] << 16) - 1L;
    if (seg >= 0 && static_cast<std::size_t>(seg) < geom_of_segment.size())
      ids[p] = geom_of_segment[static_cast<std::size_t>(seg)];
  }
  return ids;
}

#else  // !CLAM_MUJOCO_HAVE_EGL

struct Renderer::Impl {};

bool rendering_available(std::string* why) {
  if (why) *why = "clam_mujoco was built without EGL (install libegl-dev and reconfigure)";
  return false;
}

Renderer::Renderer(const mjModel&) {
  throw std::runtime_error(
      "clam::mujoco::Renderer: headless EGL rendering unavailable: clam_mujoco was built "
      "without EGL (install libegl-dev and reconfigure)");
}
Renderer::~Renderer() = default;
void Renderer::render(const mjData&, int, int, const std::string&, std::span<std::uint8_t>) {
  throw std::runtime_error("clam::mujoco::Renderer: built without EGL");
}
std::vector<std::uint8_t> Renderer::render(const mjData&, int, int, const std::string&) {
  throw std::runtime_error("clam::mujoco::Renderer: built without EGL");
}
std::vector<int> Renderer::render_geom_ids(const mjData&, int, int, const std::string&) {
  throw std::runtime_error("clam::mujoco::Renderer: built without EGL");
}

#endif

}  // namespace clam::mujoco
