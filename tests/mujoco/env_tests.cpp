// Environment contract: dimensions, determinism under a seed, episode bookkeeping, gym-style
// locomotion semantics, and loading user MJCF files with clear errors.
#include <doctest/doctest.h>

#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include <unistd.h>

#include <clam/core/error.hpp>
#include <clam/core/rng.hpp>

#include "clam_mujoco/locomotion.hpp"
#include "clam_mujoco/tasks.hpp"
#include "clam_mujoco/widowx.hpp"

namespace cm = clam::mujoco;
namespace fs = std::filesystem;

namespace {

// doctest::Contains takes a doctest::String, not a std::string.
doctest::Contains has(const std::string& s) { return doctest::Contains(s.c_str()); }

struct Trace {
  std::vector<float> obs;
  std::vector<double> rewards;
  std::vector<int> flags;
};

Trace run(cm::Env& env, std::uint64_t seed, int steps, std::uint64_t action_seed) {
  Trace t;
  clam::Rng rng(action_seed);
  env.reset(seed);
  std::vector<float> o(env.obs_dim()), a(env.act_dim());
  for (int i = 0; i < steps; ++i) {
    env.observation(o);
    t.obs.insert(t.obs.end(), o.begin(), o.end());
    for (int k = 0; k < env.act_dim(); ++k)
      a[k] = static_cast<float>(rng.uniform(env.action_low()[k], env.action_high()[k]));
    const auto r = env.step(a);
    t.rewards.push_back(r.reward);
    t.flags.push_back(r.terminated + 2 * r.truncated + 4 * r.success);
    if (r.done()) break;
  }
  return t;
}

bool bitwise_equal(const Trace& a, const Trace& b) {
  return a.obs.size() == b.obs.size() && a.rewards == b.rewards && a.flags == b.flags &&
         std::memcmp(a.obs.data(), b.obs.data(), a.obs.size() * sizeof(float)) == 0;
}

fs::path temp_file(const std::string& name, const std::string& text) {
  const fs::path dir = fs::temp_directory_path() / ("clam-mujoco-env-" + std::to_string(::getpid()));
  fs::create_directories(dir);
  const fs::path p = dir / name;
  std::ofstream(p) << text;
  return p;
}

}  // namespace

TEST_CASE("every task has the documented observation and action sizes") {
  const std::pair<const char*, std::pair<int, int>> dims[] = {
      {"hopper", {11, 3}},       {"halfcheetah", {17, 6}},    {"reach-block", {7, 4}},
      {"push-button", {7, 4}},   {"close-microwave", {11, 4}}, {"place-in-bin", {10, 4}}};
  for (const auto& [name, d] : dims) {
    CAPTURE(name);
    auto task = cm::make_task(name);
    auto env = task->env_factory()();
    CHECK(env->name() == name);
    CHECK(env->obs_dim() == d.first);
    CHECK(env->act_dim() == d.second);
    CHECK(env->action_low().size() == static_cast<std::size_t>(d.second));
    CHECK(task->obs_dim() == d.first);
  }
  CHECK_THROWS_WITH_AS(cm::make_task("walker"), doctest::Contains("unknown task 'walker'"),
                       std::invalid_argument);
  cm::WidowXConfig rc;
  rc.rotation_actions = true;
  cm::WidowXEnv rot(rc);
  CHECK(rot.act_dim() == 7);
  CHECK(rot.obs_dim() == 13);
}

TEST_CASE("same seed and actions give bitwise identical trajectories; other seeds differ") {
  for (const auto& name : cm::task_names()) {
    CAPTURE(name);
    cm::TaskOptions opt;
    opt.locomotion_steps = 120;
    auto task = cm::make_task(name, opt);
    auto a = task->env_factory()();
    auto b = task->env_factory()();
    const Trace t1 = run(*a, 11, 60, 5);
    const Trace t2 = run(*b, 11, 60, 5);
    CHECK(bitwise_equal(t1, t2));
    // Re-using an env after other episodes must not leak state into the next reset.
    (void)run(*a, 99, 30, 6);
    CHECK(bitwise_equal(run(*a, 11, 60, 5), t1));
    const auto o1 = (a->reset(11), a->observe());
    const auto o2 = (a->reset(12), a->observe());
    CHECK(o1 != o2);
  }
}

TEST_CASE("episode bookkeeping: truncation at the limit, no step after the end, action checks") {
  cm::LocomotionEnv cheetah(cm::LocomotionKind::halfcheetah, cm::LocomotionConfig::halfcheetah(25));
  cheetah.reset(1);
  std::vector<float> a(6, 0.0f);
  for (int i = 0; i < 24; ++i) {
    const auto r = cheetah.step(a);
    REQUIRE_FALSE(r.done());
  }
  const auto last = cheetah.step(a);
  CHECK(last.truncated);
  CHECK_FALSE(last.terminated);
  CHECK(cheetah.elapsed_steps() == 25);
  CHECK_THROWS_AS(cheetah.step(a), std::logic_error);
  cheetah.reset(1);
  std::vector<float> wrong(5, 0.0f);
  CHECK_THROWS_WITH_AS(cheetah.step(wrong), doctest::Contains("expects 6 action dims, got 5"),
                       std::invalid_argument);
  std::vector<float> small(3);
  CHECK_THROWS_AS(cheetah.observation(small), std::invalid_argument);

  // Out-of-range and non-finite actions are clipped / zeroed exactly as the bounds say.
  cm::LocomotionEnv h1(cm::LocomotionKind::hopper, cm::LocomotionConfig::hopper(50));
  cm::LocomotionEnv h2(cm::LocomotionKind::hopper, cm::LocomotionConfig::hopper(50));
  h1.reset(3);
  h2.reset(3);
  std::vector<float> big{5.0f, -7.0f, NAN}, clipped{1.0f, -1.0f, 0.0f};
  const auto r1 = h1.step(big), r2 = h2.step(clipped);
  CHECK(r1.reward == r2.reward);
  CHECK(h1.observe() == h2.observe());
}

TEST_CASE("hopper follows gym's reward, observation and termination definitions") {
  cm::LocomotionEnv env(cm::LocomotionKind::hopper, cm::LocomotionConfig::hopper(1000));
  env.reset(0);
  CHECK(env.control_dt() == doctest::Approx(0.008));
  const auto& d = env.data();
  auto o = env.observe();
  // obs = qpos[1:] (5) then qvel (6)
  for (int i = 0; i < 5; ++i) CHECK(o[i] == static_cast<float>(d.qpos[i + 1]));
  CHECK(o[0] == doctest::Approx(1.25).epsilon(0.01));  // torso height
  std::vector<float> a{0.2f, -0.3f, 0.1f};
  const double x0 = env.x_position();
  const auto r = env.step(a);
  const double expect = (env.x_position() - x0) / 0.008 + 1.0 - 1e-3 * (0.04 + 0.09 + 0.01);
  CHECK(r.reward == doctest::Approx(expect).epsilon(1e-6));
  // Velocities in the observation are clipped to +-10.
  env.data().qvel[3] = 50.0;
  o = env.observe();
  CHECK(o[5 + 3] == 10.0f);
  // With no torques the hopper falls and the episode terminates (unhealthy).
  env.reset(0);
  std::vector<float> zero(3, 0.0f);
  int steps = 0;
  cm::StepResult s;
  do {
    s = env.step(zero);
    ++steps;
  } while (!s.done());
  CHECK(s.terminated);
  CHECK(steps < 1000);
  CHECK_FALSE(env.healthy());
}

TEST_CASE("halfcheetah: dt 0.05, reward = forward velocity - 0.1 |a|^2, never terminates") {
  cm::LocomotionEnv env(cm::LocomotionKind::halfcheetah, cm::LocomotionConfig::halfcheetah(200));
  env.reset(4);
  CHECK(env.control_dt() == doctest::Approx(0.05));
  std::vector<float> a(6, 0.5f);
  const double x0 = env.x_position();
  const auto r = env.step(a);
  CHECK(r.reward == doctest::Approx((env.x_position() - x0) / 0.05 - 0.1 * 6 * 0.25).epsilon(1e-6));
  cm::StepResult s;
  int steps = 1;
  clam::Rng rng(1);
  do {
    for (auto& v : a) v = static_cast<float>(rng.uniform(-1, 1));
    s = env.step(a);
    ++steps;
  } while (!s.done());
  CHECK(s.truncated);
  CHECK_FALSE(s.terminated);
  CHECK(steps == 200);
}

TEST_CASE("user MJCF files: a copy of the built-in model behaves identically") {
  const auto path = temp_file("my_hopper.xml", std::string(cm::hopper_mjcf()));
  cm::LocomotionEnv from_file(cm::LocomotionKind::hopper, path, cm::LocomotionConfig::hopper(100));
  cm::LocomotionEnv builtin(cm::LocomotionKind::hopper, cm::LocomotionConfig::hopper(100));
  CHECK(from_file.source() == path.string());
  CHECK(bitwise_equal(run(from_file, 8, 50, 2), run(builtin, 8, 50, 2)));
  const auto wpath = temp_file("my_widowx.xml", cm::widowx_mjcf(cm::WidowXTask::push_button));
  cm::WidowXConfig wc;
  wc.task = cm::WidowXTask::push_button;
  cm::WidowXEnv w1(wpath, wc), w2(wc);
  CHECK(bitwise_equal(run(w1, 8, 20, 2), run(w2, 8, 20, 2)));
}

TEST_CASE("bad or unsuitable MJCF files fail with an error naming the file") {
  const auto broken = temp_file("broken.xml", "<mujoco><worldbody><body></worldbody></mujoco>");
  CHECK_THROWS_WITH_AS(cm::load_model_from_file(broken),
                       has("cannot load MJCF model '" + broken.string() + "': "),
                       std::runtime_error);
  try {
    (void)cm::load_model_from_file(broken);
  } catch (const std::runtime_error& e) {
    CHECK(std::string(e.what()).find("XML") != std::string::npos);  // MuJoCo's own message
  }
  CHECK_THROWS_WITH_AS(
      cm::LocomotionEnv(cm::LocomotionKind::hopper, broken, cm::LocomotionConfig::hopper()),
      has(broken.string()), std::runtime_error);

  const fs::path missing = fs::temp_directory_path() / "no-such-dir-clam" / "model.xml";
  std::string want = missing.string();  // (built stepwise: GCC 12 -Wrestrict false positive)
  want += "': no such file";
  CHECK_THROWS_WITH_AS(cm::load_model_from_file(missing), has(want), std::runtime_error);

  // Valid MJCF, wrong model for the task: names the file and the missing joint.
  const auto box = temp_file(
      "box.xml", "<mujoco><worldbody><body><freejoint/><geom type='box' size='.1 .1 .1'/></body>"
                 "</worldbody></mujoco>");
  CHECK_THROWS_WITH_AS(
      cm::LocomotionEnv(cm::LocomotionKind::hopper, box, cm::LocomotionConfig::hopper()),
      has("model '" + box.string() + "' has no joint named 'rootx'"), std::runtime_error);
  cm::WidowXConfig wc;
  CHECK_THROWS_WITH_AS(cm::WidowXEnv(box, wc), doctest::Contains("has no joint named 'waist'"),
                       std::runtime_error);
  // Bad XML given as a string names the virtual file.
  CHECK_THROWS_WITH_AS(cm::load_model_from_string("<mujoco><oops/></mujoco>", "inline.xml"),
                       doctest::Contains("'inline.xml'"), std::runtime_error);
  fs::remove_all(broken.parent_path());
}

TEST_CASE("a model with a non-finite or non-positive simulation option is refused when loaded, naming it") {
  // Each case: the <option> attribute text and the name the error must give.
  const std::pair<const char*, const char*> cases[] = {
      {"timestep=\"nan\"", "timestep"},          {"timestep=\"inf\"", "timestep"},
      {"timestep=\"0\"", "timestep"},            {"timestep=\"-0.01\"", "timestep"},
      {"gravity=\"0 0 nan\"", "gravity"},        {"wind=\"inf 0 0\"", "wind"},
      {"magnetic=\"0 -nan 0\"", "magnetic"},     {"density=\"nan\"", "density"},
      {"viscosity=\"inf\"", "viscosity"},        {"impratio=\"nan\"", "impratio"},
      {"tolerance=\"nan\"", "tolerance"},        {"o_margin=\"nan\"", "o_margin"},
      {"o_solref=\"0.02 nan\"", "o_solref"},     {"o_solimp=\"0.9 0.95 nan 0.5 2\"", "o_solimp"},
      {"apirate=\"inf\"", "apirate"},            {"noslip_tolerance=\"nan\"", "noslip_tolerance"},
      {"mpr_tolerance=\"nan\"", "mpr_tolerance"}};
  for (const auto& [attr, option] : cases) {
    const std::string text = attr;
    CAPTURE(text);
    const std::string xml = std::string("<mujoco><option ") + attr +
                            "/><worldbody><body><freejoint/><geom type='box' size='.1 .1 .1'/>"
                            "</body></worldbody></mujoco>";
    CHECK_THROWS_WITH_AS(cm::load_model_from_string(xml, "opt.xml"),
                         has("'opt.xml': option '" + std::string(option) + "'"), clam::ConfigError);
  }
  // From a file, through an env constructor: the message names the file.
  std::string hopper(cm::hopper_mjcf());
  const std::string good = "<option timestep=\"0.002\"";
  REQUIRE(hopper.find(good) != std::string::npos);
  hopper.replace(hopper.find(good), good.size(), "<option timestep=\"nan\"");
  const auto path = temp_file("nan_hopper.xml", hopper);
  std::string want = path.string();  // (built stepwise: GCC 12 -Wrestrict false positive)
  want += "': option 'timestep' is nan";
  CHECK_THROWS_WITH_AS(
      cm::LocomotionEnv(cm::LocomotionKind::hopper, path, cm::LocomotionConfig::hopper()),
      has(want), clam::ConfigError);
  fs::remove_all(path.parent_path());
}
