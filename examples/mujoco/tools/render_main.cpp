// clam-mujoco-render: pictures of the tasks for the docs, strips of the frames a policy sees,
// and the rendering speed.
//
//   clam-mujoco-render [--out docs/images] [--root runs/data] [--task NAME|all]
//                      [--width 480] [--height 360] [--size 64] [--strip 8] [--frames 300]
//
// Per task: <task>.png (width x height, the "front" camera of the arm tasks, the tracking camera
// of the locomotion ones), frames-<task>.png (--strip frames of size x size from the task's own
// camera, evenly spaced over one expert episode, each upscaled 4x), and the speed of rendering
// size x size frames along that episode: frames per second of wall time and per CPU second
// (Mesa's llvmpipe may use helper threads, so CPU time is what "per core" means).
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <ctime>
#include <filesystem>
#include <iostream>
#include <string>
#include <vector>

#include "clam_mujoco/datagen.hpp"
#include "clam_mujoco/mj_env.hpp"
#include "clam_mujoco/png.hpp"
#include "clam_mujoco/render.hpp"
#include "clam_mujoco/tasks.hpp"

namespace cm = clam::mujoco;
namespace fs = std::filesystem;

namespace {

[[noreturn]] void usage(const std::string& err = "") {
  if (!err.empty()) std::cerr << "clam-mujoco-render: " << err << "\n\n";
  std::cerr << "usage: clam-mujoco-render [options]\n"
               "  --out DIR         where the PNGs go (default docs/images)\n"
               "  --root DIR        data root whose ARS caches give the locomotion experts (default\n"
               "                    runs/data; trained there if missing)\n"
               "  --task NAME|all   task (repeatable; default all)\n"
               "  --width W --height H   size of the <task>.png pictures (default 480 x 360)\n"
               "  --size S          side of the policy frames (default 64)\n"
               "  --strip N         frames per strip (default 8)\n"
               "  --frames N        frames rendered for the speed measurement (default 300)\n";
  std::exit(err.empty() ? 0 : 2);
}

int to_int(const std::string& flag, const char* v, int lo, int hi) {
  char* end = nullptr;
  const long x = std::strtol(v, &end, 10);
  if (end == v || *end != '\0' || x < lo || x > hi)
    usage("bad value '" + std::string(v) + "' for " + flag + " (expected " + std::to_string(lo) + ".." +
          std::to_string(hi) + ")");
  return static_cast<int>(x);
}

// One expert episode: the observations' states are replayed by re-running the actions.
struct Episode {
  std::uint64_t seed = 0;
  std::vector<std::vector<float>> actions;
};

Episode expert_episode(const cm::Task& task, cm::Env& env, std::uint64_t seed) {
  auto policy = task.make_policy(cm::Behaviour::expert);
  Episode ep{seed, {}};
  env.reset(seed);
  policy->reset(seed + 1);
  std::vector<float> o(env.obs_dim()), a(env.act_dim());
  for (;;) {
    env.observation(o);
    policy->act(o, a);
    ep.actions.push_back(a);
    if (env.step(a).done()) break;
  }
  return ep;
}

// Nearest-neighbour upscaling of `frames` side by side, `gap` white pixels between them.
std::vector<std::uint8_t> strip(const std::vector<std::vector<std::uint8_t>>& frames, int size, int scale,
                                int gap, int& width, int& height) {
  const int n = static_cast<int>(frames.size());
  const int cell = size * scale;
  width = n * cell + (n - 1) * gap;
  height = cell;
  std::vector<std::uint8_t> img(static_cast<std::size_t>(width) * height * 3, 255);
  for (int k = 0; k < n; ++k)
    for (int y = 0; y < cell; ++y)
      for (int x = 0; x < cell; ++x)
        for (int c = 0; c < 3; ++c)
          img[(static_cast<std::size_t>(y) * width + k * (cell + gap) + x) * 3 + c] =
              frames[k][(static_cast<std::size_t>(y / scale) * size + x / scale) * 3 + c];
  return img;
}

}  // namespace

int main(int argc, char** argv) {
  fs::path out = "docs/images", root = "runs/data";
  std::vector<std::string> tasks;
  int width = 480, height = 360, size = 64, strip_n = 8, frames = 300;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    auto next = [&]() -> const char* {
      if (i + 1 >= argc) usage("missing value for " + a);
      return argv[++i];
    };
    if (a == "--help" || a == "-h") usage();
    else if (a == "--out") out = next();
    else if (a == "--root") root = next();
    else if (a == "--task") {
      const std::string t = next();
      if (t == "all") tasks = cm::task_names();
      else tasks.push_back(t);
    } else if (a == "--width") width = to_int(a, next(), 1, 4096);
    else if (a == "--height") height = to_int(a, next(), 1, 4096);
    else if (a == "--size") size = to_int(a, next(), 8, 512);
    else if (a == "--strip") strip_n = to_int(a, next(), 1, 64);
    else if (a == "--frames") frames = to_int(a, next(), 1, 1000000);
    else usage("unknown option '" + a + "'");
  }
  if (tasks.empty()) tasks = cm::task_names();
  std::string why;
  if (!cm::rendering_available(&why)) {
    std::cerr << "clam-mujoco-render: headless rendering unavailable: " << why << "\n";
    return 1;
  }
  try {
    fs::create_directories(out);
    const cm::DataConfig cfg = cm::DataConfig::defaults();
    std::printf("%-16s %-10s %12s %14s\n", "task", "camera", "frames/s", "frames/CPU-s");
    for (const auto& name : tasks) {
      auto task = cm::make_task(name, cfg.task_options());
      if (cm::is_locomotion(name)) {
        fs::create_directories(root / name);
        task->prepare(root / name / "ars.txt", cfg.ars_for(name), &std::cerr);
      }
      auto env_ptr = task->env_factory()();
      auto& env = dynamic_cast<cm::MjEnv&>(*env_ptr);
      const std::string policy_camera = env.camera();
      const Episode ep = expert_episode(*task, env, 3);

      // The picture: a few steps into the episode, from the pictures' camera.
      env.reset(ep.seed);
      for (std::size_t k = 0; k < std::min<std::size_t>(6, ep.actions.size() - 1); ++k) env.step(ep.actions[k]);
      if (!cm::is_locomotion(name)) env.set_camera("front");
      cm::png::write(out / (name + ".png"), env.render(width, height), width, height);
      env.set_camera(policy_camera);

      // The strip: evenly spaced frames of the same episode from the task's camera.
      const int len = static_cast<int>(ep.actions.size());
      std::vector<int> at;
      for (int k = 0; k < strip_n; ++k) at.push_back(strip_n == 1 ? 0 : k * (len - 1) / (strip_n - 1));
      std::vector<std::vector<std::uint8_t>> shots;
      env.reset(ep.seed);
      for (int t = 0; t < len && shots.size() < at.size(); ++t) {
        while (shots.size() < at.size() && at[shots.size()] == t) shots.push_back(env.render(size, size));
        if (t + 1 < len) env.step(ep.actions[static_cast<std::size_t>(t)]);
      }
      int sw = 0, sh = 0;
      const auto img = strip(shots, size, 4, 4, sw, sh);
      cm::png::write(out / ("frames-" + name + ".png"), img, sw, sh);

      // Speed: render every step of the episode (replayed as often as needed), one thread;
      // only the render calls are timed.
      std::vector<std::uint8_t> frame(static_cast<std::size_t>(size) * size * 3);
      env.reset(ep.seed);
      env.render(size, size, frame);  // builds the GL context outside the timing
      double wall = 0, cpu = 0;
      for (int k = 0, t = 0; k < frames; ++k) {
        const std::clock_t c0 = std::clock();
        const auto t0 = std::chrono::steady_clock::now();
        env.render(size, size, frame);
        wall += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
        cpu += static_cast<double>(std::clock() - c0) / CLOCKS_PER_SEC;
        if (t + 1 < len) {
          env.step(ep.actions[static_cast<std::size_t>(t)]);
          ++t;
        } else {
          env.reset(ep.seed);
          t = 0;
        }
      }
      std::printf("%-16s %-10s %12.0f %14.0f\n", name.c_str(), policy_camera.c_str(), frames / wall,
                  frames / cpu);
    }
    std::printf("(%dx%d frames, one thread; pictures and strips in %s)\n", size, size, out.string().c_str());
  } catch (const std::exception& e) {
    std::cerr << "clam-mujoco-render: error: " << e.what() << "\n";
    return 1;
  }
  return 0;
}
