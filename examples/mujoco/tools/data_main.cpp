// clam-mujoco-data: generate (or verify the cache of) the experiment's data sets.
//
//   clam-mujoco-data [--root runs/data] [--task NAME|all] [--scale default|paper]
//                    [--unlabeled N] [--labeled N] [--expert N] [--loco-steps N]
//                    [--frames S] [--threads N] [--force] [--speed] [--list]
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <iostream>
#include <string>
#include <vector>

#include "clam_mujoco/datagen.hpp"
#include "clam_mujoco/mj_env.hpp"
#include "clam_mujoco/tasks.hpp"

namespace cm = clam::mujoco;

namespace {

[[noreturn]] void usage(const std::string& err = "") {
  if (!err.empty()) std::cerr << "clam-mujoco-data: " << err << "\n\n";
  std::cerr << "usage: clam-mujoco-data [options]\n"
               "  --root DIR          data root (default runs/data); data goes to DIR/<task>/\n"
               "  --task NAME|all     task to generate (repeatable; default all)\n"
               "  --scale S           default (small, minutes) or paper (1000/50/20, 1000 steps)\n"
               "  --unlabeled N --labeled N --expert N   episodes per regime\n"
               "  --loco-steps N      hopper/halfcheetah episode length\n"
               "  --frames S          also render frames.npy: S x S RGB from the task camera (e.g. 64;\n"
               "                      default 0 = states only); keep such data under its own --root\n"
               "  --threads N         worker threads (default all cores; data do not depend on it)\n"
               "  --force             regenerate even if the cache is up to date\n"
               "  --speed             measure env steps/s (random actions, one thread) and exit\n"
               "  --list              list tasks and exit\n";
  std::exit(err.empty() ? 0 : 2);
}

int to_int(const std::string& flag, const char* v) {
  char* end = nullptr;
  const long x = std::strtol(v, &end, 10);
  if (end == v || *end != '\0' || x < 0 || x > 100000000) usage("bad value '" + std::string(v) + "' for " + flag);
  return static_cast<int>(x);
}

void speed(const cm::DataConfig& cfg) {
  std::printf("%-16s %8s %8s %12s %12s\n", "task", "obs", "act", "steps/s", "sim s/step");
  for (const auto& name : cm::task_names()) {
    auto task = cm::make_task(name, cfg.task_options());
    auto env = task->env_factory()();
    cm::RandomPolicy pol(*env);
    std::vector<float> o(env->obs_dim()), a(env->act_dim());
    long steps = 0;
    std::uint64_t ep = 0;
    env->reset(ep);
    pol.reset(ep);
    const auto t0 = std::chrono::steady_clock::now();
    double el = 0;
    while (el < 2.0) {
      for (int k = 0; k < 200; ++k) {
        env->observation(o);
        pol.act(o, a);
        if (env->step(a).done()) {
          env->reset(++ep);
          pol.reset(ep);
        }
        ++steps;
      }
      el = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    }
    const auto* mj = dynamic_cast<const cm::MjEnv*>(env.get());
    std::printf("%-16s %8d %8d %12.0f %12.4f\n", name.c_str(), env->obs_dim(), env->act_dim(), steps / el,
                mj ? mj->control_dt() : 0.0);
  }
}

}  // namespace

int main(int argc, char** argv) {
  std::filesystem::path root = "runs/data";
  std::vector<std::string> tasks;
  cm::DataConfig cfg = cm::DataConfig::defaults();
  int unl = -1, lab = -1, exp = -1, loco = -1, threads = 0, frames = 0;
  bool force = false, do_speed = false;
  try {
    for (int i = 1; i < argc; ++i) {
      const std::string a = argv[i];
      auto next = [&]() -> const char* {
        if (i + 1 >= argc) usage("missing value for " + a);
        return argv[++i];
      };
      if (a == "--help" || a == "-h") usage();
      else if (a == "--root") root = next();
      else if (a == "--task") {
        const std::string t = next();
        if (t == "all") tasks = cm::task_names();
        else tasks.push_back(t);
      } else if (a == "--scale") {
        const std::string s = next();
        if (s == "default") cfg = cm::DataConfig::defaults();
        else if (s == "paper") cfg = cm::DataConfig::paper();
        else usage("--scale must be 'default' or 'paper', got '" + s + "'");
      } else if (a == "--unlabeled") unl = to_int(a, next());
      else if (a == "--labeled") lab = to_int(a, next());
      else if (a == "--expert") exp = to_int(a, next());
      else if (a == "--loco-steps") loco = to_int(a, next());
      else if (a == "--threads") threads = to_int(a, next());
      else if (a == "--frames") frames = to_int(a, next());
      else if (a == "--force") force = true;
      else if (a == "--speed") do_speed = true;
      else if (a == "--list") {
        for (const auto& t : cm::task_names()) std::cout << t << "\n";
        return 0;
      } else usage("unknown option '" + a + "'");
    }
    if (unl >= 0) cfg.unlabeled_episodes = unl;
    if (lab >= 0) cfg.labeled_episodes = lab;
    if (exp >= 0) cfg.expert_episodes = exp;
    if (loco >= 0) {
      cfg.locomotion_steps = loco;
      cfg.hopper_ars.horizon = loco;
      cfg.halfcheetah_ars.horizon = loco;
    }
    if (frames > 0) cfg.frames = cm::FrameSize{frames, frames};
    cfg.threads = threads;
    cfg.hopper_ars.threads = threads;
    cfg.halfcheetah_ars.threads = threads;
    if (do_speed) {
      speed(cfg);
      return 0;
    }
    if (tasks.empty()) tasks = cm::task_names();
    for (const auto& t : tasks) (void)cm::make_task(t, cfg.task_options());  // validate names first

    const auto t0 = std::chrono::steady_clock::now();
    std::vector<cm::TaskData> out;
    for (const auto& t : tasks) {
      if (force) std::filesystem::remove(root / t / "meta.txt");
      out.push_back(cm::ensure_task_data(t, root, cfg, &std::cout));
    }
    const double total = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();

    std::printf("\n%-16s %9s %9s %9s %12s %12s %12s %12s %9s\n", "task", "unlab", "lab", "expert",
                "random", "play", "medium", "expert", "gen s");
    for (const auto& d : out) {
      auto score = [&](const char* b) {
        const auto& s = d.behaviours.at(b);
        char buf[32];
        if (d.reference.scoring == cm::Scoring::success_rate) std::snprintf(buf, sizeof buf, "%.2f", s.success_rate);
        else std::snprintf(buf, sizeof buf, "%.1f", s.mean_return);
        return std::string(buf);
      };
      std::printf("%-16s %9ld %9ld %9ld %12s %12s %12s %12s %9.1f\n", d.task.c_str(),
                  d.regimes.at("unlabeled").transitions, d.regimes.at("labeled").transitions,
                  d.regimes.at("expert").transitions, score("random").c_str(), score("play").c_str(),
                  score("medium").c_str(), score("expert").c_str(), d.generation_seconds);
    }
    std::printf("(transitions per regime; reference return for locomotion, success rate for "
                "manipulation; total %.1f s)\n", total);
  } catch (const std::exception& e) {
    std::cerr << "clam-mujoco-data: error: " << e.what() << "\n";
    return 1;
  }
  return 0;
}
