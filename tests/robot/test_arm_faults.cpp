// The arm's safety under servo and bus faults (issue 10, "The arm"), each injected on the simulated
// servo bus and checked on the simulator's side: torque off goes out first, the servos' own limit
// registers are honoured, every joint is watched on every tick, nothing moves after a stop signal.
#include "widowx_rig.hpp"

#include <csignal>

using namespace widowx_rig;

namespace {

// The commanded servo and its shadow (if any) of arm joint j.
std::vector<std::uint8_t> servos_of(std::size_t j) {
  std::vector<std::uint8_t> ids = {wx250s_arm_joints[j].id};
  if (wx250s_arm_joints[j].shadow_id > 0) ids.push_back(static_cast<std::uint8_t>(wx250s_arm_joints[j].shadow_id));
  return ids;
}

// Control ticks (observe, then command) until the driver refuses with a RobotFault; returns its message.
std::string command_until_fault(WidowX& arm, const Joints6& q, int max_commands = 150) {
  for (int i = 0; i < max_commands; ++i) {
    try {
      arm.observe();
      arm.command_joints(q);
    } catch (const RobotFault& e) {
      return e.what();
    }
    std::this_thread::sleep_for(10ms);
  }
  return "";
}

// A stop request that is always withdrawn, whatever the test's outcome.
struct StopRequest {
  StopRequest() { ShutdownSignalGuard::request(SIGTERM); }
  ~StopRequest() { ShutdownSignalGuard::clear(); }
};

}  // namespace

TEST_CASE("torque off: the broadcast Sync Write goes out first, even with the gripper silent or every reply corrupt") {
  for (const bool silent_gripper : {true, false}) {
    CAPTURE(silent_gripper);
    Rig r;
    r.arm.enable_torque();
    REQUIRE_FALSE(all_torque_off(r.sim));
    if (silent_gripper) {
      r.sim.set_unresponsive(9, true);
    } else {
      RandomFaults all_corrupt;
      all_corrupt.corrupt = 1.0;
      r.sim.set_random_faults(all_corrupt);
    }
    r.sim.clear_packet_log();
    std::string error;
    try {
      r.arm.disable_torque();
    } catch (const std::exception& e) {
      error = e.what();
    }
    const auto log = r.sim.packet_log();
    REQUIRE_FALSE(log.empty());
    // Before anything that waits for a reply: one Sync Write of Torque Enable to every servo.
    CHECK(log.front().instruction == static_cast<std::uint8_t>(Instruction::sync_write));
    CHECK(log.front().address == reg::torque_enable.address);
    for (std::uint8_t id : wx250s_all_ids) {
      CAPTURE(static_cast<int>(id));
      if (silent_gripper && id == 9) continue;  // unplugged: it hears nothing
      CHECK_FALSE(r.sim.state(id).torque);
    }
    CHECK_FALSE(r.arm.torque_enabled());
    // What could not be verified is reported, naming the servo.
    INFO(error);
    CHECK(contains(error, silent_gripper ? "servo ID 9 (gripper)" : "servo ID 1 (waist)"));
    CHECK(contains(error, "torque off was sent"));
    r.sim.set_unresponsive(9, false);
    r.sim.set_random_faults(RandomFaults{});
  }
}

TEST_CASE("torque off on a vanished bus says it could not be sent, not that it could not be verified") {
  Rig r;
  r.arm.enable_torque();
  r.sim.disconnect();
  try {
    r.arm.disable_torque();
    FAIL("torque off on a vanished bus reported success");
  } catch (const std::exception& e) {
    INFO(e.what());
    CHECK(contains(e.what(), "could not be sent"));
    CHECK_FALSE(contains(e.what(), "verified"));
  }
}

TEST_CASE("the servos' own limit registers, narrower than the model, are read at connect and intersected") {
  auto servos = SimServoBus::wx250s_servos(start_pose);
  const double elbow_max = 1.0, waist_min = -0.5;
  for (auto& s : servos) {
    if (s.id == 4 || s.id == 5) s.max_position_limit = rad_to_ticks(elbow_max);  // shadow 5 checks the same goal value
    if (s.id == 1) s.min_position_limit = rad_to_ticks(waist_min);
    if (s.id == 6) s.velocity_limit = 40;  // 0.96 rad/s, below the test's home_speed of 2 rad/s
    if (s.id == 9) s.pwm_limit = 200;      // below the gripper's Goal PWM of 300
  }
  WidowXConfig cfg = test_config();
  cfg.home_timeout = 4000ms;
  Rig r(cfg, servos);
  const double margin = cfg.safety.joint_margin;
  CHECK(r.arm.limiter().upper()[2] == doctest::Approx(ticks_to_rad(rad_to_ticks(elbow_max)) - margin).epsilon(1e-6));
  CHECK(r.arm.limiter().lower()[0] == doctest::Approx(ticks_to_rad(rad_to_ticks(waist_min)) + margin).epsilon(1e-6));
  CHECK(r.arm.limiter().upper()[1] == doctest::Approx(wx250s_arm_joints[1].upper - margin));  // the model's where narrower

  r.arm.enable_torque();
  r.sim.clear_goal_log();
  Joints6 q = r.arm.last_goal();
  q[0] = -1.0;  // beyond the waist's Min Position Limit
  q[2] = 1.5;   // beyond the elbow's Max Position Limit, inside the model's
  q[3] = 0.6;
  r.arm.move_to_joints(q);  // clamped to the servos' limits: reached, not refused by the servos
  const Joints6 reached = r.arm.read_joints().position;
  CHECK(reached[2] == doctest::Approx(elbow_max - margin).epsilon(0.03));
  CHECK(reached[0] == doctest::Approx(waist_min + margin).epsilon(0.03));
  std::map<std::uint8_t, std::int32_t> last;
  const double step_ticks = 0.96 / cfg.home_rate_hz * ticks_per_rad + 1.0;
  for (const GoalRecord& g : r.sim.goal_log()) {
    CAPTURE(static_cast<int>(g.servo_id));
    CAPTURE(g.value);
    CHECK(g.accepted);  // no goal the servo had to refuse
    if (g.servo_id == 6 && g.address == reg::goal_position.address) {
      if (last.count(6)) CHECK(std::abs(g.value - last[6]) <= step_ticks);  // at most its Velocity Limit
      last[6] = g.value;
    }
  }
  // The PWM gripper pushes with at most the servo's PWM Limit.
  r.arm.set_gripper(0.0);
  CHECK(r.sim.state(9).goal_pwm < 0);
  CHECK(r.sim.state(9).goal_pwm >= -200);
}

TEST_CASE("every joint: limp and pushed -> fault naming it, torque off, and its goal never follows the push") {
  WidowXConfig cfg = test_config();
  cfg.start_monitor = false;  // the command path alone must notice
  for (std::size_t j = 0; j < 6; ++j) {
    const std::string name(wx250s_arm_joints[j].name);
    CAPTURE(name);
    Rig r(cfg);
    r.arm.enable_torque();
    const Joints6 hold = r.arm.last_goal();
    const auto& spec = wx250s_arm_joints[j];
    const double toward_far_limit = spec.upper - start_pose[j] > start_pose[j] - spec.lower ? 1.0 : -1.0;
    for (std::uint8_t id : servos_of(j)) {
      r.sim.set_limp(id, true);
      r.sim.push(id, 2.0 * toward_far_limit);  // rad/s
    }
    r.sim.clear_goal_log();
    const std::string fault = command_until_fault(r.arm, hold);
    INFO(fault);
    CHECK(contains(fault, name));
    CHECK(r.arm.faulted());
    CHECK(contains(r.arm.fault_reason(), "not following"));
    CHECK(wait_for([&] { return all_torque_off(r.sim); }, 500ms));
    for (const GoalRecord& g : r.sim.goal_log())
      if (g.servo_id == wx250s_arm_joints[j].id && g.address == reg::goal_position.address)
        CHECK(std::abs(g.value - rad_to_ticks(hold[static_cast<Eigen::Index>(j)])) <= 1);
  }
}

TEST_CASE("a limp joint is caught by the monitor thread too, with no command coming") {
  Rig r;
  r.arm.enable_torque();
  r.sim.set_limp(7, true);
  r.sim.push(7, 1.5);
  CHECK(wait_for([&] { return r.arm.faulted(); }, 2000ms));
  CHECK(contains(r.arm.fault_reason(), "wrist_angle"));
  CHECK(wait_for([&] { return all_torque_off(r.sim); }, 500ms));
}

TEST_CASE("every servo: torque found off by itself -> fault naming it, torque off everywhere") {
  WidowXConfig cfg = test_config();
  cfg.start_monitor = false;
  Rig r(cfg);
  for (std::uint8_t id : wx250s_all_ids) {
    CAPTURE(static_cast<int>(id));
    r.arm.enable_torque();
    r.sim.force_torque_off(id);
    const std::string fault = command_until_fault(r.arm, r.arm.last_goal(), 2);
    INFO(fault);
    CHECK(contains(fault, "servo ID " + std::to_string(id) + " (" + wx250s_servo_name(id) + ")"));
    CHECK(contains(fault, "torque"));
    CHECK(all_torque_off(r.sim));
    r.arm.clear_fault();
  }
}

TEST_CASE("every joint: found beyond its limits with torque on -> fault naming it") {
  WidowXConfig cfg = test_config();
  cfg.start_monitor = false;
  Rig r(cfg);
  for (std::size_t j = 0; j < 6; ++j) {
    const std::string name(wx250s_arm_joints[j].name);
    CAPTURE(name);
    r.arm.enable_torque();
    const Joints6 hold = r.arm.last_goal();
    for (std::uint8_t id : servos_of(j)) r.sim.set_present_position(id, rad_to_ticks(wx250s_arm_joints[j].upper + 0.15));
    const std::string fault = command_until_fault(r.arm, hold, 2);
    INFO(fault);
    CHECK(contains(fault, name));
    CHECK(contains(fault, "limits"));
    CHECK(all_torque_off(r.sim));
    for (std::uint8_t id : servos_of(j)) r.sim.set_present_position(id, rad_to_ticks(hold[static_cast<Eigen::Index>(j)]));
    r.arm.clear_fault();
  }
}

TEST_CASE("no goal is sent after a stop signal, even before the monitor thread has seen it") {
  WidowXConfig cfg = test_config();
  cfg.start_monitor = false;
  Rig r(cfg);
  r.arm.enable_torque();
  r.sim.clear_goal_log();
  {
    StopRequest stop;
    CHECK_THROWS_AS(r.arm.apply_action(action(0, 0, 0.01)), RobotFault);
    CHECK_THROWS_AS(r.arm.command_joints(r.arm.last_goal()), RobotFault);
    CHECK_THROWS_AS(r.arm.move_to_joints(Joints6::Zero()), RobotFault);
    CHECK_THROWS_AS(r.arm.set_gripper(0.0), RobotFault);
    CHECK(all_torque_off(r.sim));
  }
  for (const GoalRecord& g : r.sim.goal_log()) {
    CHECK(g.address != reg::goal_position.address);
    CHECK(g.value == 0);  // at most the gripper's PWM stop
  }
}

TEST_CASE("a 100 ms stall of the line does not fault the monitor; a gripper that stays silent does, naming it") {
  Rig r;
  r.arm.enable_torque();
  r.sim.stall(100ms);
  std::this_thread::sleep_for(400ms);
  CHECK_FALSE(r.arm.faulted());
  r.sim.set_unresponsive(9, true);
  CHECK(wait_for([&] { return r.arm.faulted(); }, 3000ms));
  CHECK(contains(r.arm.fault_reason(), "servo ID 9"));
  for (std::uint8_t id : wx250s_all_ids)
    if (id != 9) CHECK_FALSE(r.sim.state(id).torque);
}
