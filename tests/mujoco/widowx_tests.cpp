// WidowX arm: kinematics facts, damped-least-squares IK, closed-loop delta control, and every
// task's success test on hand-made states (both outcomes).
#include <doctest/doctest.h>

#include <cmath>

#include <Eigen/Geometry>

#include <clam/core/rng.hpp>

#include "clam_mujoco/policies.hpp"
#include "clam_mujoco/widowx.hpp"

namespace cm = clam::mujoco;
using V3 = Eigen::Vector3d;
using G = cm::WidowXGeometry;

namespace {
cm::WidowXEnv make(cm::WidowXTask t) {
  cm::WidowXConfig c;
  c.task = t;
  return cm::WidowXEnv(c);
}
}  // namespace

TEST_CASE("home pose matches the wx250s kinematics (site at 0.458325, 0, 0.36065)") {
  auto env = make(cm::WidowXTask::reach_block);
  std::array<double, 6> zero{};
  V3 p;
  Eigen::Matrix3d r;
  env.ik().forward(env.data().qpos, zero, p, r);
  CHECK(p.x() == doctest::Approx(0.458325).epsilon(1e-9));
  CHECK(p.y() == doctest::Approx(0.0).epsilon(1e-9));
  CHECK(p.z() == doctest::Approx(0.36065).epsilon(1e-9));
  CHECK((r - Eigen::Matrix3d::Identity()).norm() < 1e-9);
}

TEST_CASE("DLS IK recovers poses produced by forward kinematics") {
  auto env = make(cm::WidowXTask::reach_block);
  clam::Rng rng(17);
  cm::IkOptions opt;
  opt.iterations = 100;
  opt.tolerance = 1e-10;
  int solved = 0;
  for (int trial = 0; trial < 30; ++trial) {
    // A random, comfortably non-singular configuration around the working posture.
    std::array<double, 6> q{rng.uniform(-1.0, 1.0), rng.uniform(-0.3, 0.6), rng.uniform(-0.2, 0.8),
                            rng.uniform(-0.5, 0.5), rng.uniform(0.5, 1.5),  rng.uniform(-0.5, 0.5)};
    V3 p;
    Eigen::Matrix3d r;
    env.ik().forward(env.data().qpos, q, p, r);
    std::array<double, 6> guess{0.0, 0.2, 0.3, 0.0, 1.07, 0.0};
    const auto res = env.ik().solve(env.data().qpos, guess, p, &r, opt);
    if (res.position_error < 1e-5 && res.rotation_error < 1e-4) ++solved;
  }
  CHECK(solved >= 28);  // a far-away start can land in another IK branch only rarely
}

TEST_CASE("teleporting the gripper reaches workspace points pointing down") {
  auto env = make(cm::WidowXTask::place_in_bin);
  const cm::Workspace& ws = env.workspace();
  clam::Rng rng(3);
  for (int i = 0; i < 25; ++i) {
    const V3 want = ws.clamp(V3(rng.uniform(0.15, 0.45), rng.uniform(-0.25, 0.25), rng.uniform(0.02, 0.28)));
    const double err = env.teleport_ee(want);
    CAPTURE(want.transpose());
    CHECK(err < 1e-3);
    CHECK((env.ee_position() - want).norm() < 1e-3);
    CHECK(env.ee_rotation().col(0).dot(V3(0, 0, -1)) > 0.999);  // approach axis points down
  }
}

TEST_CASE("delta actions: zero holds still, closed-loop P control reaches targets") {
  auto env = make(cm::WidowXTask::reach_block);
  env.reset(5);
  std::vector<float> a(4, 0.0f);
  a[3] = 1.0f;
  const V3 p0 = env.ee_position();
  for (int i = 0; i < 20; ++i) env.step(a);
  CHECK((env.ee_position() - p0).norm() < 1e-3);  // gravity compensated

  clam::Rng rng(9);
  for (int trial = 0; trial < 4; ++trial) {
    env.reset(100 + trial);
    const V3 goal(rng.uniform(0.2, 0.4), rng.uniform(-0.15, 0.15), rng.uniform(0.08, 0.22));
    for (int i = 0; i < 45; ++i) {
      const V3 d = (goal - env.ee_position()) / env.config().max_delta_pos;
      for (int k = 0; k < 3; ++k) a[k] = static_cast<float>(std::clamp(d[k], -1.0, 1.0));
      if (env.step(a).done()) break;
    }
    CAPTURE(goal.transpose());
    CHECK((env.ee_position() - goal).norm() < 5e-3);
  }
  // The workspace clamp keeps far targets reachable (the arm never stretches out).
  const V3 c = env.workspace().clamp(V3(0.9, 0.0, 0.3));
  CHECK(env.teleport_ee(c) < 1e-3);
}

TEST_CASE("gripper command maps to the finger opening") {
  auto env = make(cm::WidowXTask::reach_block);
  env.reset(1);
  CHECK(env.gripper_opening() == doctest::Approx(1.0));
  std::vector<float> a{0, 0, 0, -1.0f};
  for (int i = 0; i < 6; ++i) env.step(a);
  CHECK(env.gripper_opening() < 0.05);
  a[3] = 1.0f;
  for (int i = 0; i < 6; ++i) env.step(a);
  CHECK(env.gripper_opening() > 0.95);
}

TEST_CASE("no task starts solved") {
  for (auto t : cm::all_widowx_tasks()) {
    auto env = make(t);
    for (std::uint64_t s = 0; s < 25; ++s) {
      env.reset(s);
      CAPTURE(env.name());
      CHECK_FALSE(env.success());
    }
  }
}

TEST_CASE("reach-block success: gripper within 2.5 cm of the point above the block") {
  auto env = make(cm::WidowXTask::reach_block);
  env.reset(2);
  const V3 b(0.33, 0.05, G::block_half);
  env.set_block_position(b);
  const V3 goal = b + V3(0, 0, G::reach_height);
  env.teleport_ee(goal);
  CHECK(env.success());
  env.teleport_ee(goal + V3(0.015, 0.0, 0.01));
  CHECK(env.success());
  env.teleport_ee(goal + V3(0.03, 0.0, 0.0));
  CHECK_FALSE(env.success());
  env.teleport_ee(goal + V3(0.0, 0.0, 0.05));
  CHECK_FALSE(env.success());
}

TEST_CASE("push-button success: cap pressed at least 12 mm") {
  auto env = make(cm::WidowXTask::push_button);
  env.reset(2);
  env.set_button_depth(0.0);
  CHECK_FALSE(env.success());
  env.set_button_depth(0.008);
  CHECK_FALSE(env.success());
  env.set_button_depth(0.015);
  CHECK(env.success());
  CHECK(env.button_top().z() == doctest::Approx(G::button_cap_top - 0.015));
  // The observation reports the pressed cap height.
  CHECK(env.observe()[env.obs_task() + 2] == doctest::Approx(G::button_cap_top - 0.015).epsilon(1e-6));
}

TEST_CASE("close-microwave success: door angle below 0.1 rad") {
  auto env = make(cm::WidowXTask::close_microwave);
  env.reset(2);
  CHECK(env.door_angle() > 0.7);
  CHECK_FALSE(env.success());
  env.set_door_angle(0.3);
  CHECK_FALSE(env.success());
  env.set_door_angle(0.05);
  CHECK(env.success());
  env.set_door_angle(0.0);
  CHECK(env.success());
  // The handle point in the observation swings with the door.
  const auto closed = env.observe();
  env.set_door_angle(1.0);
  const auto open = env.observe();
  const int h = env.obs_task() + 4;
  CHECK(std::hypot(open[h] - closed[h], open[h + 1] - closed[h + 1]) > 0.1);
}

TEST_CASE("place-in-bin success: block resting inside the bin") {
  auto env = make(cm::WidowXTask::place_in_bin);
  env.reset(2);
  env.set_fixture_position({0.30, -0.15});
  const V3 c = env.bin_position();
  env.set_block_position(c + V3(0.01, -0.02, 0.02));
  CHECK(env.success());
  env.set_block_position(c + V3(0.0, 0.0, 0.07));  // held above the bin
  CHECK_FALSE(env.success());
  env.set_block_position(c + V3(0.09, 0.0, 0.015));  // next to the bin
  CHECK_FALSE(env.success());
  env.set_block_position(V3(0.3, 0.15, G::block_half));
  CHECK_FALSE(env.success());
}

TEST_CASE("7-D actions (BridgeData-like): rotation deltas turn the gripper, experts still work") {
  cm::WidowXConfig c;
  c.task = cm::WidowXTask::reach_block;
  c.rotation_actions = true;
  cm::WidowXEnv env(c);
  env.reset(4);
  std::vector<float> a(7, 0.0f);
  a[6] = 1.0f;
  a[5] = 1.0f;  // yaw about world z
  const Eigen::Matrix3d r0 = env.ee_rotation();
  for (int i = 0; i < 3; ++i) env.step(a);
  const double yaw = std::atan2(env.ee_rotation().col(1).y(), env.ee_rotation().col(1).x()) -
                     std::atan2(r0.col(1).y(), r0.col(1).x());
  CHECK(yaw == doctest::Approx(3 * c.max_delta_rot).epsilon(0.15));
  CHECK(env.ee_rotation().col(0).dot(V3(0, 0, -1)) > 0.99);  // still pointing down
  // The observation carries the site's x and y axes after the ee position and opening.
  const auto o = env.observe();
  for (int k = 0; k < 3; ++k) CHECK(o[4 + k] == doctest::Approx(env.ee_rotation()(k, 0)).epsilon(1e-5));
  int ok = 0;
  for (std::uint64_t s = 0; s < 6; ++s) {
    auto pol = cm::make_widowx_script(env, cm::ScriptStyle::expert());
    env.reset(s);
    pol->reset(s);
    std::vector<float> obs(env.obs_dim());
    for (int t = 0; t < env.max_episode_steps(); ++t) {
      env.observation(obs);
      pol->act(obs, a);
      const auto r = env.step(a);
      if (r.success) ++ok;
      if (r.done()) break;
    }
  }
  CHECK(ok >= 5);
}
