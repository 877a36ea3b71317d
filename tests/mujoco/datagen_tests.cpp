// Data generation: files exactly as docs/data-format.md says, regime composition, caching and
// regeneration when stale, independence of the thread count.
#include <doctest/doctest.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>

#include <unistd.h>

#include <xtensor/xnpy.hpp>
#include <xtensor/xtensor.hpp>

#include "clam_mujoco/datagen.hpp"
#include "clam_mujoco/frames.hpp"
#include "clam_mujoco/render.hpp"

namespace cm = clam::mujoco;
namespace fs = std::filesystem;

namespace {

fs::path temp_root(const std::string& tag) {
  const fs::path p = fs::temp_directory_path() / ("clam-mujoco-data-" + tag + "-" + std::to_string(::getpid()));
  fs::remove_all(p);
  return p;
}

cm::DataConfig tiny() {
  cm::DataConfig c = cm::DataConfig::defaults();
  c.unlabeled_episodes = 6;
  c.labeled_episodes = 4;
  c.expert_episodes = 3;
  c.manipulation_steps = 30;
  c.locomotion_steps = 40;
  c.reference_rollouts = 3;
  for (cm::ArsConfig* a : {&c.hopper_ars, &c.halfcheetah_ars}) {
    a->iterations = 2;
    a->directions = 4;
    a->top = 2;
    a->horizon = 40;
    a->eval_every = 1;
    a->eval_rollouts = 2;
  }
  c.threads = 2;
  return c;
}

std::string slurp(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  return std::string((std::istreambuf_iterator<char>(in)), {});
}

// The dtype descriptor written in a .npy header, e.g. "<f4".
std::string npy_descr(const fs::path& p) {
  const std::string s = slurp(p);
  REQUIRE(s.size() > 10);
  REQUIRE(s.compare(0, 6, "\x93NUMPY") == 0);
  CHECK(s[6] == 1);  // format 1.0
  const auto k = s.find("'descr': '");
  REQUIRE(k != std::string::npos);
  return s.substr(k + 10, 3);
}

void check_regime(const fs::path& dir, int episodes, int obs_dim, int act_dim, const cm::Env& env) {
  CAPTURE(dir.string());
  CHECK(npy_descr(dir / "observations.npy") == "<f4");
  CHECK(npy_descr(dir / "episode_lengths.npy") == "<i8");
  CHECK(npy_descr(dir / "actions.npy") == "<f4");
  CHECK(npy_descr(dir / "rewards.npy") == "<f4");
  const auto obs = xt::load_npy<float>((dir / "observations.npy").string());
  const auto len = xt::load_npy<std::int64_t>((dir / "episode_lengths.npy").string());
  const auto act = xt::load_npy<float>((dir / "actions.npy").string());
  const auto rew = xt::load_npy<float>((dir / "rewards.npy").string());
  REQUIRE(obs.dimension() == 2);
  REQUIRE(len.dimension() == 1);
  REQUIRE(act.dimension() == 2);
  REQUIRE(rew.dimension() == 1);
  CHECK(len.shape()[0] == static_cast<std::size_t>(episodes));
  std::int64_t total = 0;
  for (auto l : len) {
    CHECK(l >= 1);
    total += l;
  }
  CHECK(obs.shape()[0] == static_cast<std::size_t>(total));
  CHECK(obs.shape()[1] == static_cast<std::size_t>(obs_dim));
  CHECK(act.shape()[0] == static_cast<std::size_t>(total));
  CHECK(act.shape()[1] == static_cast<std::size_t>(act_dim));
  CHECK(rew.shape()[0] == static_cast<std::size_t>(total));
  bool finite = true, in_bounds = true;
  for (float v : obs) finite = finite && std::isfinite(v);
  for (std::size_t i = 0; i < act.shape()[0]; ++i)
    for (std::size_t j = 0; j < act.shape()[1]; ++j) {
      finite = finite && std::isfinite(act(i, j));
      in_bounds = in_bounds && act(i, j) >= env.action_low()[j] && act(i, j) <= env.action_high()[j];
    }
  CHECK(finite);
  CHECK(in_bounds);
}

}  // namespace

TEST_CASE("generated data sets follow docs/data-format.md and the paper's regimes") {
  const fs::path root = temp_root("format");
  const cm::DataConfig cfg = tiny();
  const auto d = cm::ensure_task_data("reach-block", root, cfg, nullptr);
  CHECK(d.regenerated);
  auto env = cm::make_task("reach-block", cfg.task_options())->env_factory()();
  check_regime(root / "reach-block" / "unlabeled", 6, 7, 4, *env);
  check_regime(root / "reach-block" / "labeled", 4, 7, 4, *env);
  check_regime(root / "reach-block" / "expert", 3, 7, 4, *env);
  // Labeled holds no expert episodes; expert holds only expert episodes.
  CHECK(d.regimes.at("labeled").by_behaviour.count("expert") == 0);
  CHECK(d.regimes.at("expert").by_behaviour.size() == 1);
  CHECK(d.regimes.at("expert").by_behaviour.at("expert").episodes == 3);
  // References are stored with the data and read back identically.
  const auto m = cm::read_task_meta(root / "reach-block");
  CHECK(m.task == "reach-block");
  CHECK(m.obs_dim == 7);
  CHECK(m.act_dim == 4);
  CHECK(m.max_episode_steps == 30);
  CHECK(m.reference.scoring == cm::Scoring::success_rate);
  CHECK(m.reference.expert_success == d.reference.expert_success);
  CHECK(m.reference.random_return == d.reference.random_return);
  CHECK(m.regimes.at("unlabeled").transitions == d.regimes.at("unlabeled").transitions);
  fs::remove_all(root);
}

TEST_CASE("the cache is reused when fresh and regenerated when stale") {
  const fs::path root = temp_root("cache");
  cm::DataConfig cfg = tiny();
  const fs::path dir = root / "push-button";
  CHECK(cm::ensure_task_data("push-button", root, cfg, nullptr).regenerated);
  const auto stamp = fs::last_write_time(dir / "unlabeled" / "observations.npy");
  CHECK_FALSE(cm::ensure_task_data("push-button", root, cfg, nullptr).regenerated);
  CHECK(fs::last_write_time(dir / "unlabeled" / "observations.npy") == stamp);

  // Another config (here: the seed) makes it stale.
  cm::DataConfig other = cfg;
  other.seed += 1;
  CHECK_FALSE(cm::load_task_data("push-button", root, other).has_value());
  CHECK(cm::ensure_task_data("push-button", root, other, nullptr).regenerated);
  CHECK(cm::ensure_task_data("push-button", root, cfg, nullptr).regenerated);

  // Another format version in meta.txt.
  {
    std::string meta = slurp(dir / "meta.txt");
    const auto k = meta.find("version = ");
    REQUIRE(k != std::string::npos);
    meta.replace(k, 11, "version = 0");
    std::ofstream(dir / "meta.txt", std::ios::trunc) << meta;
  }
  CHECK_FALSE(cm::load_task_data("push-button", root, cfg).has_value());
  CHECK(cm::ensure_task_data("push-button", root, cfg, nullptr).regenerated);

  // A missing file.
  fs::remove(dir / "labeled" / "actions.npy");
  CHECK(cm::ensure_task_data("push-button", root, cfg, nullptr).regenerated);
  CHECK(fs::exists(dir / "labeled" / "actions.npy"));

  // A damaged meta.txt: a clear error from the reader, and regeneration from ensure.
  {
    std::string meta = slurp(dir / "meta.txt");
    const auto k = meta.find("obs_dim = 7");
    REQUIRE(k != std::string::npos);
    meta.replace(k, 11, "obs_dim = x");
    std::ofstream(dir / "meta.txt", std::ios::trunc) << meta;
  }
  CHECK_THROWS_WITH_AS(cm::read_task_meta(dir), doctest::Contains("field 'obs_dim' has bad value 'x'"),
                       std::runtime_error);
  CHECK(cm::ensure_task_data("push-button", root, cfg, nullptr).regenerated);
  fs::remove_all(root);
}

TEST_CASE("data do not depend on the thread count") {
  const fs::path a = temp_root("t1"), b = temp_root("t2");
  cm::DataConfig cfg = tiny();
  cfg.threads = 1;
  cm::ensure_task_data("place-in-bin", a, cfg, nullptr);
  cfg.threads = 2;
  cm::ensure_task_data("place-in-bin", b, cfg, nullptr);
  for (const char* r : cm::kRegimes)
    for (const char* f : {"observations.npy", "actions.npy", "episode_lengths.npy", "rewards.npy"}) {
      CAPTURE(r);
      CAPTURE(f);
      CHECK(slurp(a / "place-in-bin" / r / f) == slurp(b / "place-in-bin" / r / f));
    }
  fs::remove_all(a);
  fs::remove_all(b);
}

TEST_CASE("locomotion data train ARS once and reuse the cached experts") {
  const fs::path root = temp_root("loco");
  cm::DataConfig cfg = tiny();
  std::ostringstream log1, log2;
  const auto d = cm::ensure_task_data("halfcheetah", root, cfg, &log1);
  CHECK(log1.str().find("training ARS") != std::string::npos);
  CHECK(fs::exists(root / "halfcheetah" / "ars.txt"));
  CHECK(d.obs_dim == 17);
  CHECK(d.reference.scoring == cm::Scoring::normalized_return);
  CHECK(d.regimes.at("expert").transitions == 3 * 40);  // the cheetah never terminates early
  // New data config, same ARS config: the data are regenerated, the experts are not retrained.
  cfg.unlabeled_episodes = 5;
  cm::ensure_task_data("halfcheetah", root, cfg, &log2);
  CHECK(log2.str().find("ARS experts loaded") != std::string::npos);
  CHECK(log2.str().find("training ARS") == std::string::npos);
  fs::remove_all(root);
}

TEST_CASE("bad configurations are rejected naming the field") {
  cm::DataConfig c = tiny();
  c.labeled_mix.expert = 0.2;  // expert episodes in D_labeled: the expertise ablation's "with expert" regime
  CHECK_NOTHROW(c.validate());
  c.labeled_mix.expert = -0.1;
  CHECK_THROWS_WITH_AS(c.validate(), doctest::Contains("'labeled_mix'"), std::invalid_argument);
  c = tiny();
  c.expert_episodes = 0;
  CHECK_THROWS_WITH_AS(c.validate(), doctest::Contains("'expert_episodes'"), std::invalid_argument);
  c = tiny();
  c.unlabeled_mix = {0, 0, 0, 0};
  CHECK_THROWS_WITH_AS(c.validate(), doctest::Contains("'unlabeled_mix'"), std::invalid_argument);
  const fs::path bad = temp_root("bad");
  CHECK_THROWS_WITH_AS(cm::ensure_task_data("no-such-task", bad, tiny(), nullptr),
                       doctest::Contains("unknown task 'no-such-task'"), std::invalid_argument);
  CHECK_FALSE(fs::exists(bad));  // nothing written for a bad name
}

namespace {
cm::DataConfig tiny_with_frames() {
  cm::DataConfig c = tiny();
  c.unlabeled_episodes = 3;
  c.labeled_episodes = 2;
  c.expert_episodes = 2;
  c.manipulation_steps = 12;
  c.reference_rollouts = 2;
  c.frames = cm::FrameSize{64, 64};
  return c;
}
}  // namespace

TEST_CASE("frames.npy: a uint8 (N, 64, 64, 3) frame per observation, cached like the states, any thread count") {
  std::string why;
  if (!cm::rendering_available(&why)) {
    MESSAGE("EGL unavailable here: " << why);
    const fs::path root = temp_root("frames-noegl");
    CHECK_THROWS_WITH_AS(cm::ensure_task_data("push-button", root, tiny_with_frames(), nullptr),
                         doctest::Contains("headless rendering unavailable"), std::runtime_error);
    fs::remove_all(root);
    return;
  }
  const fs::path a = temp_root("frames1"), b = temp_root("frames2"), plain = temp_root("frames-none");
  cm::DataConfig cfg = tiny_with_frames();
  cfg.threads = 1;
  const auto d = cm::ensure_task_data("push-button", a, cfg, nullptr);
  REQUIRE(d.frames.has_value());
  CHECK(*d.frames == cm::FrameSize{64, 64});
  CHECK(cm::read_task_meta(a / "push-button").frames == d.frames);
  cfg.threads = 2;
  cm::ensure_task_data("push-button", b, cfg, nullptr);
  cm::DataConfig states_only = cfg;
  states_only.frames.reset();
  const auto p = cm::ensure_task_data("push-button", plain, states_only, nullptr);
  CHECK_FALSE(p.frames.has_value());
  for (const char* r : cm::kRegimes) {
    CAPTURE(r);
    const fs::path dir = a / "push-button" / r;
    CHECK(npy_descr(dir / "frames.npy") == "|u1");
    const auto frames = xt::load_npy<std::uint8_t>((dir / "frames.npy").string());
    const auto obs = xt::load_npy<float>((dir / "observations.npy").string());
    REQUIRE(frames.dimension() == 4);
    CHECK(frames.shape()[0] == obs.shape()[0]);
    CHECK(frames.shape()[1] == 64);
    CHECK(frames.shape()[2] == 64);
    CHECK(frames.shape()[3] == 3);
    CHECK(slurp(dir / "frames.npy") == slurp(b / "push-button" / r / "frames.npy"));
    // Frames are an addition: the states are the same with or without them.
    for (const char* f : {"observations.npy", "actions.npy", "episode_lengths.npy"})
      CHECK(slurp(dir / f) == slurp(plain / "push-button" / r / f));
    CHECK_FALSE(fs::exists(plain / "push-button" / r / "frames.npy"));
  }
  // The frame settings are part of the cache key; a missing frames.npy makes the set stale.
  CHECK_FALSE(cm::ensure_task_data("push-button", a, cfg, nullptr).regenerated);
  cm::DataConfig bigger = cfg;
  bigger.frames = cm::FrameSize{32, 32};
  CHECK(cm::config_hash(bigger, "push-button") != cm::config_hash(cfg, "push-button"));
  CHECK(cm::config_hash(states_only, "push-button") != cm::config_hash(cfg, "push-button"));
  CHECK_FALSE(cm::load_task_data("push-button", a, bigger).has_value());
  CHECK_FALSE(cm::load_task_data("push-button", a, states_only).has_value());
  fs::remove(a / "push-button" / "expert" / "frames.npy");
  CHECK_FALSE(cm::load_task_data("push-button", a, cfg).has_value());
  CHECK(cm::ensure_task_data("push-button", a, cfg, nullptr).regenerated);
  CHECK(slurp(a / "push-button" / "expert" / "frames.npy") == slurp(b / "push-button" / "expert" / "frames.npy"));
  // Bad sizes are refused naming the field.
  bigger.frames = cm::FrameSize{4, 64};
  CHECK_THROWS_WITH_AS(bigger.validate(), doctest::Contains("'frames.width'"), std::invalid_argument);
  for (const auto& root : {a, b, plain}) fs::remove_all(root);
}

TEST_CASE("write_frames_npy: row t is observation t as the task camera sees it") {
  if (!cm::rendering_available()) return;  // the case above checks the error
  auto task = cm::make_task("reach-block", tiny().task_options());
  auto env = task->env_factory()();
  // Two recorded episodes, rendering each state while recording, to compare with the replay.
  std::vector<std::vector<float>> obs(2), act(2);
  std::vector<std::uint8_t> seen;
  const std::uint64_t seeds[2] = {11, 12};
  for (int e = 0; e < 2; ++e) {
    auto policy = task->make_policy(cm::Behaviour::play);
    env->reset(seeds[e]);
    policy->reset(seeds[e] + 100);
    std::vector<float> o(env->obs_dim()), a(env->act_dim());
    for (int t = 0; t < 6; ++t) {
      env->observation(o);
      const auto frame = env->render(64, 64);
      seen.insert(seen.end(), frame.begin(), frame.end());
      policy->act(o, a);
      for (int k = 0; k < env->act_dim(); ++k) a[k] = std::clamp(a[k], env->action_low()[k], env->action_high()[k]);
      obs[e].insert(obs[e].end(), o.begin(), o.end());
      act[e].insert(act[e].end(), a.begin(), a.end());
      env->step(a);
    }
  }
  const fs::path dir = temp_root("write-frames");
  fs::create_directories(dir);
  const std::vector<cm::RecordedEpisode> recorded{{seeds[0], obs[0], act[0]}, {seeds[1], obs[1], act[1]}};
  long reported = 0;
  cm::write_frames_npy(dir / "frames.npy", recorded, task->env_factory(), {64, 64}, 2,
                       [&](long n) { reported += n; });
  CHECK(reported == 12);
  const auto frames = xt::load_npy<std::uint8_t>((dir / "frames.npy").string());
  REQUIRE(frames.size() == seen.size());
  CHECK(std::equal(frames.begin(), frames.end(), seen.begin()));
  // A replay that does not reproduce the recorded states is refused, not written silently.
  std::vector<float> wrong = obs[1];
  wrong[3 * env->obs_dim()] += 0.5f;
  const std::vector<cm::RecordedEpisode> bad{{seeds[1], wrong, act[1]}};
  CHECK_THROWS_WITH_AS(cm::write_frames_npy(dir / "bad.npy", bad, task->env_factory(), {64, 64}, 1),
                       doctest::Contains("diverged at step 3"), std::runtime_error);
  fs::remove_all(dir);
}
