// Headless rendering: real frames when EGL works, a clear error (not a crash) when it does not;
// every task's camera shows the robot and the objects at 64x64.
#include <doctest/doctest.h>

#include <algorithm>
#include <cmath>
#include <map>
#include <mutex>
#include <string>
#include <vector>

#include "clam_mujoco/evaluate.hpp"
#include "clam_mujoco/mj_env.hpp"
#include "clam_mujoco/render.hpp"
#include "clam_mujoco/tasks.hpp"

namespace cm = clam::mujoco;

namespace {
double stddev(const std::vector<std::uint8_t>& img) {
  double m = 0, s = 0;
  for (auto v : img) m += v;
  m /= img.size();
  for (auto v : img) s += (v - m) * (v - m);
  return std::sqrt(s / img.size());
}

std::unique_ptr<cm::MjEnv> make_env(const std::string& task) {
  auto env = cm::make_task(task)->env_factory()();
  return std::unique_ptr<cm::MjEnv>(dynamic_cast<cm::MjEnv*>(env.release()));
}

// Pixels of a 64x64 frame of the task camera that show a geom of one of `bodies`.
int visible_pixels(cm::MjEnv& env, const std::vector<std::string>& bodies) {
  std::vector<int> body_ids;
  for (const auto& b : bodies) {
    const int id = mj_name2id(&env.model(), mjOBJ_BODY, b.c_str());
    REQUIRE_MESSAGE(id >= 0, "no body " << b);
    body_ids.push_back(id);
  }
  int n = 0;
  for (int g : env.render_geom_ids(64, 64))
    if (g >= 0 && std::find(body_ids.begin(), body_ids.end(), env.model().geom_bodyid[g]) != body_ids.end()) ++n;
  return n;
}

bool skip_without_egl() {
  std::string why;
  if (cm::rendering_available(&why)) return false;
  MESSAGE("EGL unavailable here, not rendering: " << why);
  return true;
}
}  // namespace

TEST_CASE("rendering works headless, or fails with a message that says why") {
  std::string why;
  if (!cm::rendering_available(&why)) {
    MESSAGE("EGL unavailable here: " << why);
    CHECK_FALSE(why.empty());
    auto env = cm::make_task("hopper")->env_factory()();
    CHECK_THROWS_WITH_AS(env->render(64, 64), doctest::Contains("EGL"), std::runtime_error);
    return;
  }
  for (const char* name : {"hopper", "reach-block"}) {
    CAPTURE(name);
    auto env = cm::make_task(name)->env_factory()();
    env->reset(1);
    const auto a = env->render(64, 64);
    CHECK(a.size() == 64u * 64u * 3u);
    CHECK(stddev(a) > 10.0);              // a scene, not a blank buffer
    CHECK(env->render(64, 64) == a);      // same state, same picture
    std::vector<std::uint8_t> into(64 * 64 * 3);
    env->render(64, 64, into);            // the allocation-free form gives the same bytes
    CHECK(into == a);
    const auto big = env->render(160, 120);  // larger frames switch to the quality settings
    CHECK(big.size() == 160u * 120u * 3u);
    CHECK(stddev(big) > 10.0);
    CHECK(env->render(64, 64) == a);      // and back: the small settings give the same frame
    // The picture changes with the state.
    std::vector<float> act(env->act_dim(), 0.7f);
    for (int i = 0; i < 5; ++i)
      if (env->step(act).done()) break;
    CHECK(env->render(64, 64) != a);
  }
  auto env = make_env("hopper");
  CHECK_THROWS_AS(env->render(0, 10), std::invalid_argument);
  std::vector<std::uint8_t> small(10);
  CHECK_THROWS_WITH_AS(env->render(64, 64, small), doctest::Contains("needs 12288"), std::invalid_argument);
  CHECK_THROWS_WITH_AS(env->set_camera("no-such-camera"), doctest::Contains("no camera named 'no-such-camera'"),
                       std::invalid_argument);
}

// The policy's view must hold what the state holds: the robot, and every object of the task.
TEST_CASE("each arm task's camera shows the gripper and the task's objects at 64x64") {
  if (skip_without_egl()) return;
  const std::vector<std::string> gripper{"gripper_link", "left_finger", "right_finger"};
  const std::pair<const char*, std::vector<std::vector<std::string>>> tasks[] = {
      {"reach-block", {{"block"}}},
      {"push-button", {{"button_cap"}, {"button_base"}}},
      {"close-microwave", {{"door"}, {"cabinet"}}},
      {"place-in-bin", {{"block"}, {"bin"}}}};
  for (const auto& [name, objects] : tasks) {
    CAPTURE(name);
    auto env = make_env(name);
    CHECK(env->camera() == "shoulder");
    std::vector<int> least(objects.size() + 1, 1 << 30);
    for (std::uint64_t seed = 0; seed < 8; ++seed) {
      env->reset(seed);  // random object placement and arm start
      least[0] = std::min(least[0], visible_pixels(*env, gripper));
      for (std::size_t k = 0; k < objects.size(); ++k)
        least[k + 1] = std::min(least[k + 1], visible_pixels(*env, objects[k]));
    }
    MESSAGE(std::string(name) << ": fewest visible pixels over 8 resets: gripper " << least[0] << ", objects "
                 << least[1] << (objects.size() > 1 ? ", " + std::to_string(least[2]) : std::string()));
    CHECK(least[0] >= 40);
    for (std::size_t k = 1; k < least.size(); ++k) CHECK(least[k] >= 10);
  }
}

TEST_CASE("the locomotion cameras follow the robot: every body stays in view") {
  if (skip_without_egl()) return;
  const std::pair<const char*, std::vector<std::string>> tasks[] = {
      {"hopper", {"torso", "thigh", "leg", "foot"}},
      {"halfcheetah", {"torso", "bthigh", "bshin", "bfoot", "fthigh", "fshin", "ffoot"}}};
  for (const auto& [name, bodies] : tasks) {
    CAPTURE(name);
    auto env = make_env(name);
    CHECK(env->camera() == "track");
    for (double x : {0.0, 25.0, -7.5}) {  // far along the track: the camera moves with the torso
      CAPTURE(x);
      env->reset(1);
      env->data().qpos[0] = x;
      mj_forward(&env->model(), &env->data());
      for (const auto& b : bodies) {
        CAPTURE(b);
        CHECK(visible_pixels(*env, {b}) >= 6);
      }
    }
  }
}

namespace {
// An image policy that acts like the state-based scripted expert and fingerprints every frame
// it is given (FNV-1a over the frames of an episode, keyed by the policy seed).
class FingerprintingPolicy final : public cm::ImagePolicy {
 public:
  FingerprintingPolicy(const cm::Task& task, std::mutex& mu, std::map<std::uint64_t, std::uint64_t>& prints)
      : inner_(task.make_policy(cm::Behaviour::expert)), mu_(mu), prints_(prints) {}
  void reset(std::uint64_t seed) override {
    inner_->reset(seed);
    seed_ = seed;
    hash_ = 0xCBF29CE484222325ull;
    last_.clear();
  }
  void act(std::span<const float> state, std::span<const std::uint8_t> frame, std::span<float> action) override {
    const bool changed = !last_.empty() && !std::equal(frame.begin(), frame.end(), last_.begin());
    last_.assign(frame.begin(), frame.end());
    for (auto v : frame) hash_ = (hash_ ^ v) * 0x100000001B3ull;
    inner_->act(state, action);
    std::lock_guard<std::mutex> lock(mu_);  // doctest's CHECK and the shared tallies
    CHECK(frame.size() == 64u * 64u * 3u);
    prints_[seed_] = hash_;
    changed_ += changed;
    steps_ += 1;
  }
  static inline long changed_ = 0, steps_ = 0;

 private:
  std::unique_ptr<cm::Policy> inner_;
  std::mutex& mu_;
  std::map<std::uint64_t, std::uint64_t>& prints_;
  std::uint64_t seed_ = 0, hash_ = 0;
  std::vector<std::uint8_t> last_;
};
}  // namespace

TEST_CASE("evaluate renders in the closed loop for image policies, identically for any thread count") {
  if (skip_without_egl()) return;
  auto task = cm::make_task("push-button");
  std::mutex mu;
  std::map<std::uint64_t, std::uint64_t> prints1, prints2;
  auto factory = [&](std::map<std::uint64_t, std::uint64_t>& prints) {
    return cm::ImagePolicyFactory([&] { return std::make_unique<FingerprintingPolicy>(*task, mu, prints); });
  };
  const auto a = cm::evaluate(task->env_factory(), factory(prints1), cm::FrameSize{64, 64}, 4, 21, 1);
  const auto b = cm::evaluate(task->env_factory(), factory(prints2), cm::FrameSize{64, 64}, 4, 21, 2);
  CHECK(a.returns == b.returns);
  CHECK(a.lengths == b.lengths);
  CHECK(prints1.size() == 4);
  CHECK(prints1 == prints2);  // the same frames, whichever thread rendered them
  CHECK(FingerprintingPolicy::changed_ > FingerprintingPolicy::steps_ / 2);  // frames follow the state
  // Same seeds as the state-only path: a policy that ignores the frame scores the same.
  const auto s = cm::evaluate(task->env_factory(), cm::PolicyFactory([&] { return task->make_policy(cm::Behaviour::expert); }),
                              4, 21, 2);
  CHECK(s.returns == a.returns);
  CHECK(s.lengths == a.lengths);
  CHECK(s.successes == a.successes);
  CHECK_THROWS_AS(cm::evaluate(task->env_factory(), factory(prints1), cm::FrameSize{0, 64}, 1, 1), std::invalid_argument);
}
