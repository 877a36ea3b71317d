// The simulated wx250s rig shared by the driver tests: a SimServoBus on a pty, the real SerialPort
// and WidowX driver on it, and checks made on the simulator's side (what the servos received).
#pragma once

#include <clam/robot/rate_loop.hpp>
#include <clam/robot/testing/sim_servo_bus.hpp>
#include <clam/robot/arm/widowx.hpp>

#include <doctest/doctest.h>

#include <chrono>
#include <functional>
#include <map>
#include <memory>
#include <string>
#include <thread>
#include <vector>

namespace widowx_rig {

using namespace clam::robot;
using namespace clam::robot::testing;
using namespace std::chrono_literals;

inline const std::array<double, 6> start_pose = {0.3, -0.8, 0.9, 0.0, 0.6, 0.0};

inline WidowXConfig test_config() {
  WidowXConfig c;
  c.bus.timeout = 40ms;  // generous: the CI machine is shared
  c.bus.retries = 3;
  c.bus.quiet_time = 3ms;
  c.control_rate_hz = 20.0;
  c.control_profile = {100ms, 30ms};
  c.home_speed = 2.0;
  c.home_rate_hz = 50.0;
  c.home_tolerance = 0.03;
  c.home_timeout = 5000ms;
  c.safety.watchdog_timeout = 2000ms;
  c.monitor_period = 10ms;
  c.health_period = 50ms;
  c.reboot_wait = 60ms;
  return c;
}

inline std::unique_ptr<Transport> port_for(const SimServoBus& sim) { return std::make_unique<SerialPort>(sim.device_path()); }

struct Rig {
  explicit Rig(WidowXConfig cfg = test_config(), std::vector<SimServoConfig> servos = SimServoBus::wx250s_servos(start_pose))
      : sim(servos), arm(port_for(sim), cfg) {}
  SimServoBus sim;
  WidowX arm;
};

inline bool contains(const std::string& s, const std::string& part) { return s.find(part) != std::string::npos; }

// Joint index of a servo ID (shadows map to their primary's joint); -1 for the gripper.
inline int joint_of(std::uint8_t servo) {
  for (std::size_t j = 0; j < 6; ++j)
    if (wx250s_arm_joints[j].id == servo || wx250s_arm_joints[j].shadow_id == servo) return static_cast<int>(j);
  return -1;
}

// Everything the simulated servos received: inside the limits (with the configured margin), shadows
// only ever reached through their primary, and (if asked) no goal step above max_step.
inline void check_goal_log(const SimServoBus& sim, const WidowXConfig& cfg, bool check_steps) {
  std::map<std::uint8_t, std::int32_t> last;
  const double margin = cfg.safety.joint_margin;
  const double step_ticks = cfg.safety.max_joint_step * ticks_per_rad + 1.0;
  std::size_t n = 0;
  for (const GoalRecord& g : sim.goal_log()) {
    if (g.servo_id == 3 || g.servo_id == 5) CHECK(g.addressed_id == g.servo_id - 1);
    if (g.address == reg::goal_pwm.address) {
      CHECK(g.servo_id == wx250s_gripper_joint.id);
      CHECK(std::abs(g.value) <= cfg.gripper.pwm);
      continue;
    }
    REQUIRE(g.address == reg::goal_position.address);
    const int j = joint_of(g.servo_id);
    if (j < 0) {
      CHECK(g.value >= rad_to_ticks(cfg.gripper.closed_rad) - 1);
      CHECK(g.value <= rad_to_ticks(cfg.gripper.open_rad) + 1);
      continue;
    }
    ++n;
    const auto& js = wx250s_arm_joints[static_cast<std::size_t>(j)];
    CAPTURE(js.name);
    CAPTURE(g.value);
    CHECK(g.value >= rad_to_ticks(js.lower + margin) - 1);
    CHECK(g.value <= rad_to_ticks(js.upper - margin) + 1);
    if (check_steps && last.count(g.servo_id)) CHECK(std::abs(g.value - last[g.servo_id]) <= step_ticks);
    last[g.servo_id] = g.value;
  }
  CHECK(n > 0);
}

inline Joints6 sim_goals(const SimServoBus& sim) {
  Joints6 q;
  for (std::size_t j = 0; j < 6; ++j) q[static_cast<Eigen::Index>(j)] = ticks_to_rad(sim.state(wx250s_arm_joints[j].id).goal_position);
  return q;
}

inline Joints6 sim_present(const SimServoBus& sim) {
  Joints6 q;
  for (std::size_t j = 0; j < 6; ++j) q[static_cast<Eigen::Index>(j)] = ticks_to_rad(sim.state(wx250s_arm_joints[j].id).present_position);
  return q;
}

inline bool wait_for(const std::function<bool()>& pred, std::chrono::milliseconds limit) {
  const auto end = std::chrono::steady_clock::now() + limit;
  while (std::chrono::steady_clock::now() < end) {
    if (pred()) return true;
    std::this_thread::sleep_for(5ms);
  }
  return pred();
}

inline bool all_torque_off(const SimServoBus& sim) {
  for (std::uint8_t id : wx250s_all_ids)
    if (sim.state(id).torque) return false;
  return true;
}

inline Action action(double dx, double dy, double dz, double dr = 0, double dp = 0, double dyaw = 0, double g = 1.0) {
  Action a(wx250s_action_size);
  a << dx, dy, dz, dr, dp, dyaw, g;
  return a;
}


}  // namespace widowx_rig
