#pragma once
// Headless offscreen rendering: EGL surfaceless platform (Mesa llvmpipe on CPU-only machines)
// + MuJoCo's mjr renderer.
//
// One Renderer owns one EGL context; contexts are made current on the calling thread at each
// render, so use one Renderer per thread (each Env owns its own). Small frames (<= 128 px)
// use fast settings: no multisampling, no shadows, no reflections (~20x faster on llvmpipe).
// Unless LP_NUM_THREADS is set, llvmpipe rasterizes in the calling thread (the first use sets
// LP_NUM_THREADS=0): the callers render one env per core themselves.
#include <cstdint>
#include <memory>
#include <span>
#include <string>
#include <vector>

#include <mujoco/mujoco.h>

namespace clam::mujoco {

/// True when an EGL display could be initialised; otherwise *why says what failed.
bool rendering_available(std::string* why = nullptr);

class Renderer {
 public:
  /// Throws std::runtime_error with a clear message if EGL or OpenGL is unavailable.
  explicit Renderer(const mjModel& model);
  ~Renderer();
  Renderer(const Renderer&) = delete;
  Renderer& operator=(const Renderer&) = delete;

  /// Render `data` (which must belong to a model with the same structure as the one given at
  /// construction) from the named camera ("" = MuJoCo's default free camera; an unknown name
  /// throws std::invalid_argument) into `out`: width*height*3 bytes, RGB, top row first (HWC).
  /// Allocates nothing once the first frame of the largest size has been drawn.
  void render(const mjData& data, int width, int height, const std::string& camera,
              std::span<std::uint8_t> out);
  /// The same into a fresh vector.
  std::vector<std::uint8_t> render(const mjData& data, int width, int height,
                                   const std::string& camera);
  /// Which geom is seen at each pixel (-1: none, e.g. the sky), top row first: MuJoCo's
  /// segmentation rendering, for checking what a camera shows.
  std::vector<int> render_geom_ids(const mjData& data, int width, int height,
                                   const std::string& camera);

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace clam::mujoco
