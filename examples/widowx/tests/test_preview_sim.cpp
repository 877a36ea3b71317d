// The dry-run preview (command_filter.hpp) must predict exactly what the real WidowX driver sends:
// same limits, same IK, same quantisation. Checked on the simulated servo bus (real SerialPort,
// real driver), on the goals the servos actually received.
#include <clam/robot/testing/sim_servo_bus.hpp>
#include <clam/robot/arm/widowx.hpp>

#include <clam/robot/arm/command_filter.hpp>
#include "clam_widowx/demo_task.hpp"

#include <doctest/doctest.h>

#include <chrono>
#include <thread>

using namespace clam::robot;
using namespace clam::robot::testing;
using namespace std::chrono_literals;

namespace {

WidowXConfig fast_config() {
  WidowXConfig c;
  c.bus.timeout = 40ms;
  c.bus.retries = 3;
  c.bus.quiet_time = 3ms;
  c.control_rate_hz = 20.0;
  c.control_profile = {100ms, 30ms};
  c.home = clam::widowx::demo::home_pose();
  c.home_speed = 2.0;
  c.home_rate_hz = 50.0;
  c.home_tolerance = 0.03;
  c.home_timeout = 5000ms;
  c.safety.watchdog_timeout = 3000ms;
  return c;
}

Joints6 sim_goals(const SimServoBus& sim) {
  Joints6 q;
  for (std::size_t j = 0; j < 6; ++j) q[static_cast<Eigen::Index>(j)] = ticks_to_rad(sim.state(wx250s_arm_joints[j].id).goal_position);
  return q;
}

Action action(double dx, double dy, double dz, double dr = 0, double dp = 0, double dyaw = 0, double g = 1.0) {
  Action a(wx250s_action_size);
  a << dx, dy, dz, dr, dp, dyaw, g;
  return a;
}

}  // namespace

TEST_CASE("preview equals the goal the driver sends, including clamped actions") {
  std::array<double, 6> start{};
  for (int i = 0; i < 6; ++i) start[static_cast<std::size_t>(i)] = clam::widowx::demo::home_pose()[i];
  SimServoBus sim(SimServoBus::wx250s_servos(start, 0.5));
  WidowX arm(std::make_unique<SerialPort>(sim.device_path()), fast_config());
  arm.reset();
  const std::vector<Action> actions = {
      action(0.01, 0, 0),           action(0, 0.02, -0.01),      action(0, 0, 0, 0.05, -0.05, 0.1),
      action(0.3, -0.2, 0.4),        // far beyond the 5 cm per-command limit: scaled down
      action(0, 0, 0, 1.0, 0, 0),     // beyond the 0.3 rad rotation limit
      action(0, 0, -0.05, 0, 0, 0, 0), action(0.02, 0.02, 0.02, 0, 0.2, 0, 0.5)};
  int limited = 0;
  for (const Action& a : actions) {
    std::this_thread::sleep_for(150ms);  // let the arm settle: the tracking bound depends on where it is
    const ArmCommand c = arm.preview_action(a);
    arm.apply_action(a);
    const Joints6 sent = arm.last_goal();
    CAPTURE(a.transpose());
    CAPTURE(c.limits());
    for (int j = 0; j < 6; ++j) CHECK(rad_to_ticks(c.goal[j]) == rad_to_ticks(sent[j]));
    std::this_thread::sleep_for(20ms);  // the Sync Write reaches the simulator
    const Joints6 received = sim_goals(sim);
    for (int j = 0; j < 6; ++j) CHECK(rad_to_ticks(received[j]) == rad_to_ticks(c.goal[j]));
    const Pose kept = arm.target_pose();
    CHECK((kept.position - c.next_target.position).norm() < 1e-9);
    CHECK((kept.rotation - c.next_target.rotation).norm() < 1e-9);
    limited += c.translation_limited || c.rotation_limited || c.step_limited;
  }
  CHECK(limited >= 2);  // the large actions really went through the limiting branches
}

TEST_CASE("preview sends nothing and refuses NaN like the driver") {
  SimServoBus sim(SimServoBus::wx250s_servos({0.0, -0.4, 0.4, 0.0, 0.8, 0.0}, 0.5));
  WidowX arm(std::make_unique<SerialPort>(sim.device_path()), fast_config());
  sim.clear_goal_log();
  for (int i = 0; i < 5; ++i) {
    const ArmCommand c = arm.preview_action(action(0.05, 0.0, -0.05));
    CHECK(c.translation.norm() <= arm.config().safety.max_action_translation + 1e-12);
  }
  Action bad = action(0, 0, 0);
  bad[2] = std::nan("");
  CHECK_THROWS_AS(arm.preview_action(bad), SafetyViolation);
  CHECK(sim.goal_log().empty());  // previews read the joints, never write a goal
  CHECK_FALSE(arm.torque_enabled());
}
