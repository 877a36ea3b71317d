// The WidowX driver end to end: real SerialPort on the simulator's pty, every safety rule checked
// on the simulator's side (what the servos actually received), every injected fault ending in a
// safe state.
#include "widowx_rig.hpp"

#include <csignal>

using namespace widowx_rig;

TEST_CASE("start-up configures the servos, keeps the shadows reversed, leaves torque off") {
  Rig r;
  CHECK(r.arm.servos().size() == 9);
  CHECK_FALSE(r.arm.torque_enabled());
  for (std::uint8_t id : wx250s_all_ids) {
    CAPTURE(static_cast<int>(id));
    const SimServoState s = r.sim.state(id);
    CHECK_FALSE(s.torque);
    CHECK((s.drive_mode & drive_mode_bit::time_based) != 0);
    CHECK(s.operating_mode == (id == 9 ? static_cast<std::uint8_t>(OperatingMode::pwm) : static_cast<std::uint8_t>(OperatingMode::position)));
  }
  // Writing Drive Mode to IDs 2 and 4 reached 3 and 5 through their Secondary ID; the driver put the
  // reverse bit back.
  CHECK((r.sim.state(3).drive_mode & drive_mode_bit::reverse) != 0);
  CHECK((r.sim.state(5).drive_mode & drive_mode_bit::reverse) != 0);
  CHECK((r.sim.state(2).drive_mode & drive_mode_bit::reverse) == 0);
  for (const GoalRecord& g : r.sim.goal_log()) {  // configuring sends no position goal, only PWM 0
    CHECK(g.address == reg::goal_pwm.address);
    CHECK(g.value == 0);
  }
  const Observation o = r.arm.observe();
  for (int j = 0; j < 6; ++j) CHECK(o.joint_positions[j] == doctest::Approx(start_pose[static_cast<std::size_t>(j)]).epsilon(0.002));
}

TEST_CASE("torque on moves nothing: goal := present first") {
  Rig r;
  r.arm.enable_torque();
  CHECK(r.arm.torque_enabled());
  CHECK(all_torque_off(r.sim) == false);
  for (std::uint8_t id : wx250s_all_ids) CHECK(r.sim.state(id).torque);  // shadows via Secondary ID
  std::this_thread::sleep_for(100ms);
  for (std::size_t j = 0; j < 6; ++j)
    CHECK(r.sim.state(wx250s_arm_joints[j].id).present_position == rad_to_ticks(start_pose[j]));
  check_goal_log(r.sim, r.arm.config(), true);
}

TEST_CASE("reset() streams to home within the step limit; FK home pose in the observation") {
  Rig r;
  RobotInterface& robot = r.arm;
  CHECK(robot.name() == "widowx250s");
  const auto t0 = std::chrono::steady_clock::now();
  const Observation o = robot.reset();
  MESSAGE("reset took " << std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count() << " s");
  CHECK(o.joint_positions.cwiseAbs().maxCoeff() <= 0.03);
  CHECK((o.ee_position - Eigen::Vector3d(0.458325, 0.0, 0.360650)).norm() < 0.015);
  CHECK(o.to_vector().size() == Observation::vector_size(6));
  check_goal_log(r.sim, r.arm.config(), true);
  // The gripper opened (PWM) and was stopped at its open limit by the monitor thread.
  CHECK(wait_for([&] { return r.sim.state(9).goal_pwm == 0; }, 2000ms));
  CHECK(r.arm.observe().gripper > 0.9);
  // Stopped by the driver, not by the simulated hard stop (which is 0.15 rad further out).
  CHECK(r.sim.state(9).max_position_seen <= rad_to_ticks(r.arm.config().gripper.open_rad + 0.12));
}

TEST_CASE("move_to_joints reaches an arbitrary pose; command_joints steps toward it") {
  Rig r;
  r.arm.enable_torque();
  Joints6 q;
  q << 0.5, -0.3, 0.4, 0.2, 0.3, -0.4;
  r.arm.move_to_joints(q);
  CHECK((r.arm.read_joints().position - q).cwiseAbs().maxCoeff() <= r.arm.config().home_tolerance);
  check_goal_log(r.sim, r.arm.config(), true);
  const Joints6 before = r.arm.last_goal();
  r.arm.command_joints(Joints6::Zero());  // one command: at most one max step
  CHECK((r.arm.last_goal() - before).cwiseAbs().maxCoeff() <= r.arm.config().safety.max_joint_step + 1e-3);
}

TEST_CASE("apply_action: Cartesian deltas move the end effector, orientation kept") {
  Rig r;
  Observation o = r.arm.reset();
  r.sim.clear_goal_log();
  const Eigen::Vector3d p0 = o.ee_position, rpy0 = o.ee_rpy;
  RateLoop loop(r.arm.config().control_rate_hz);
  for (int i = 0; i < 10; ++i) {
    r.arm.apply_action(action(-0.01, 0.005, -0.01));
    loop.wait();
  }
  std::this_thread::sleep_for(300ms);  // let the last profile finish
  o = r.arm.observe();
  CHECK(o.ee_position.x() == doctest::Approx(p0.x() - 0.10).epsilon(0.03));
  CHECK(o.ee_position.y() == doctest::Approx(p0.y() + 0.05).epsilon(0.03));
  CHECK(o.ee_position.z() == doctest::Approx(p0.z() - 0.10).epsilon(0.03));
  // 0.03 rad: under heavy machine load the simulated profiles can lag a tick (0.0205 was seen).
  CHECK((o.ee_rpy - rpy0).norm() < 0.03);
  CHECK(r.arm.last_ik().converged);
  // A rotation delta. Keeping a fixed orientation with the waist turned needs roll-pitch-roll wrist
  // motion that the step limit spreads over several commands; zero actions finish it (the target is
  // kept, with a bounded lead).
  for (int i = 0; i < 10; ++i) {
    r.arm.apply_action(i < 5 ? action(0, 0, 0, 0, 0.05, 0) : action(0, 0, 0));
    loop.wait();
  }
  std::this_thread::sleep_for(300ms);
  CHECK(r.arm.observe().ee_rpy.y() == doctest::Approx(rpy0.y() + 0.25).epsilon(0.05));
  check_goal_log(r.sim, r.arm.config(), true);
  MESSAGE("control loop overruns: " << loop.stats().overruns);  // load-dependent: reported, not asserted
}

TEST_CASE("limits: huge actions are clamped; nothing beyond a joint or workspace limit reaches a servo") {
  Rig r;
  r.arm.reset();
  r.sim.clear_goal_log();
  const auto& ws = r.arm.config().safety.workspace;
  // Straight down into the table, far beyond the floor margin, and sideways into the base.
  for (int i = 0; i < 40; ++i) {
    r.arm.apply_action(action(-0.5, 0.3 * (i % 2 ? 1 : -1), -1.0, 0.4, -0.4, 0.4, i % 2));
    const Pose p = r.arm.kinematics().forward(sim_goals(r.sim));
    CHECK(ws.violation(p.position) <= 1e-4);
    std::this_thread::sleep_for(20ms);
  }
  check_goal_log(r.sim, r.arm.config(), true);
  // Joint space: a goal far beyond the elbow limit is clamped to limit - margin.
  const double elbow_max = wx250s_arm_joints[2].upper - r.arm.config().safety.joint_margin;
  for (int i = 0; i < 150 && r.arm.last_goal()[2] < elbow_max - 1e-3; ++i) {
    Joints6 q = r.arm.last_goal();
    q[2] = 3.0;
    r.arm.command_joints(q);
    std::this_thread::sleep_for(20ms);
  }
  CHECK(r.arm.last_goal()[2] == doctest::Approx(elbow_max).epsilon(1e-3));
  check_goal_log(r.sim, r.arm.config(), true);
}

TEST_CASE("limits: refuse policy throws SafetyViolation and sends nothing; NaN always refused") {
  WidowXConfig cfg = test_config();
  cfg.safety.joint_policy = LimitPolicy::refuse;
  cfg.safety.workspace_policy = LimitPolicy::refuse;
  Rig r(cfg);
  r.arm.reset();
  r.sim.clear_goal_log();
  const auto before = r.sim.goal_log().size();
  CHECK_THROWS_AS(r.arm.apply_action(action(0, 0, -0.2)), SafetyViolation);  // above max translation
  // Walk +x until the target leaves the box (x max 0.55): that action is refused.
  bool refused = false;
  for (int i = 0; i < 20 && !refused; ++i) {
    try {
      r.arm.apply_action(action(0.04, 0, 0));
    } catch (const SafetyViolation& e) {
      refused = true;
      CAPTURE(e.what());
      CHECK(contains(e.what(), "outside the workspace"));
      CHECK(r.arm.target_pose().position.x() + 0.04 > 0.55);
    }
    std::this_thread::sleep_for(60ms);
  }
  CHECK(refused);
  const auto after_ws = r.sim.goal_log().size();
  Action nan_action = action(0, 0, 0);
  nan_action[2] = std::nan("");
  CHECK_THROWS_AS(r.arm.apply_action(nan_action), SafetyViolation);
  Joints6 q = r.arm.last_goal();
  q[4] = 2.5;  // beyond wrist_angle's 2.146
  try {
    r.arm.command_joints(q);
    FAIL("joint limit not refused");
  } catch (const SafetyViolation& e) {
    CHECK(contains(e.what(), "wrist_angle"));
  }
  CHECK(r.sim.goal_log().size() == after_ws);  // the refused commands sent nothing
  CHECK(after_ws >= before);
  check_goal_log(r.sim, r.arm.config(), true);
}

TEST_CASE("watchdog: the controller stops sending -> hold position, fault until cleared") {
  WidowXConfig cfg = test_config();
  cfg.safety.watchdog_timeout = 300ms;
  Rig r(cfg);
  r.arm.reset();
  for (int i = 0; i < 5; ++i) {
    r.arm.apply_action(action(0, 0, -0.02));
    std::this_thread::sleep_for(50ms);
  }
  // ...and now the controller hangs.
  CHECK(wait_for([&] { return r.arm.faulted(); }, 1500ms));
  CHECK(contains(r.arm.fault_reason(), "watchdog"));
  for (std::uint8_t id : wx250s_all_ids) CHECK(r.sim.state(id).torque);  // holding, not limp
  const Joints6 goal = sim_goals(r.sim), present = sim_present(r.sim);
  CHECK((goal - present).cwiseAbs().maxCoeff() <= 0.01);  // goal := where the arm is
  CHECK(r.sim.state(9).goal_pwm == 0);
  CHECK_THROWS_AS(r.arm.apply_action(action(0, 0, 0)), RobotFault);
  r.arm.clear_fault();
  r.arm.apply_action(action(0, 0, 0.01));
  CHECK_FALSE(r.arm.faulted());
}

TEST_CASE("hardware error on a servo -> torque off everywhere; clear only after a reboot") {
  Rig r;
  r.arm.reset();
  r.sim.set_hardware_error(4, 0x20);  // overload on the elbow
  CHECK(wait_for([&] { return r.arm.faulted(); }, 1000ms));
  const std::string why = r.arm.fault_reason();
  CHECK(contains(why, "servo ID 4"));
  CHECK(contains(why, "elbow"));
  CHECK(contains(why, "Overload Error"));
  CHECK(wait_for([&] { return all_torque_off(r.sim); }, 500ms));
  CHECK_THROWS_AS(r.arm.apply_action(action(0, 0, 0)), RobotFault);
  try {
    r.arm.clear_fault();
    FAIL("fault cleared with a latched hardware error");
  } catch (const RobotFault& e) {
    CHECK(contains(e.what(), "reboot_servo(4)"));
  }
  r.arm.reboot_servo(4);
  r.arm.clear_fault();
  CHECK(r.sim.state(4).hardware_error == 0);
  r.arm.enable_torque();
  r.arm.apply_action(action(0, 0, -0.01));
  CHECK_FALSE(r.arm.faulted());
}

TEST_CASE("the alert bit in a status packet is acted on at once (not only by the health poll)") {
  WidowXConfig cfg = test_config();
  cfg.start_monitor = false;  // no monitor thread: the command path alone must notice
  Rig r(cfg);
  r.arm.reset();
  r.sim.set_hardware_error(7, 0x01);  // input voltage: not in the Shutdown mask, torque stays on
  r.arm.observe();
  CHECK(r.arm.faulted());
  CHECK(contains(r.arm.fault_reason(), "Input Voltage Error"));
  CHECK(all_torque_off(r.sim));
}

TEST_CASE("SIGINT -> the monitor thread turns torque off even if the main loop is stuck") {
  Rig r;
  r.arm.reset();
  {
    ShutdownSignalGuard guard;
    std::raise(SIGINT);
    CHECK(wait_for([&] { return all_torque_off(r.sim); }, 1000ms));
    CHECK(r.arm.faulted());
    CHECK(contains(r.arm.fault_reason(), "shutdown signal 2"));
    CHECK_THROWS_AS(r.arm.clear_fault(), RobotFault);
  }
  ShutdownSignalGuard::clear();
}

TEST_CASE("the destructor turns torque off") {
  SimServoBus sim(SimServoBus::wx250s_servos(start_pose));
  {
    WidowX arm(port_for(sim), test_config());
    arm.enable_torque();
    for (std::uint8_t id : wx250s_all_ids) CHECK(sim.state(id).torque);
  }
  CHECK(all_torque_off(sim));
}

TEST_CASE("a servo that stops answering mid-run -> fault, the others go limp") {
  Rig r;
  r.arm.reset();
  r.sim.set_unresponsive(7, true);  // wrist cable cut
  CHECK(wait_for([&] { return r.arm.faulted(); }, 3000ms));
  CHECK(contains(r.arm.fault_reason(), "servo ID 7"));
  CHECK(wait_for([&] {
    for (std::uint8_t id : wx250s_all_ids)
      if (id != 7 && r.sim.state(id).torque) return false;
    return true;
  }, 3000ms));
}

TEST_CASE("a noisy bus during control: only the specific errors, limits kept, ends safe") {
  Rig r;
  r.arm.reset();
  r.sim.clear_goal_log();
  RandomFaults rf;
  rf.drop = 0.02;
  rf.corrupt = 0.02;
  rf.garbage_prefix = 0.05;
  rf.split = 0.05;
  rf.seed = 17;
  r.sim.set_random_faults(rf);
  int ok = 0, protocol_errors = 0, faults = 0;
  RateLoop loop(20.0);
  for (int i = 0; i < 30; ++i) {
    try {
      r.arm.observe();
      r.arm.apply_action(action(0.003 * std::sin(i * 0.3), 0.004, -0.003, 0, 0, 0.01, i % 10 < 5));
      ++ok;
    } catch (const ProtocolError&) {
      ++protocol_errors;
    } catch (const RobotFault&) {
      ++faults;
      break;
    }
    loop.wait();
  }
  MESSAGE("noisy control: " << ok << " ok, " << protocol_errors << " protocol errors, " << faults << " faults; bus retries "
                            << r.arm.bus_stats().retries);
  CHECK(ok >= 25);
  r.sim.set_random_faults(RandomFaults{});
  check_goal_log(r.sim, r.arm.config(), true);
  // Safe at the end either way: still controllable, or faulted with the arm held or limp.
  if (r.arm.faulted()) CHECK(!contains(r.arm.fault_reason(), "internal"));
}

TEST_CASE("shadow disagreeing with its primary -> fault") {
  WidowXConfig cfg = test_config();
  cfg.start_monitor = false;
  Rig r(cfg);
  r.arm.enable_torque();
  r.sim.set_present_position(5, rad_to_ticks(start_pose[2] + 0.4));  // the elbow shadow slipped
  r.arm.observe();
  CHECK(r.arm.faulted());
  CHECK(contains(r.arm.fault_reason(), "shadow servo ID 5"));
  CHECK(all_torque_off(r.sim));
}

TEST_CASE("start-up refuses a bus that is not a correctly configured wx250s") {
  SUBCASE("a missing servo") {
    SimServoBus sim(SimServoBus::wx250s_servos(start_pose));
    sim.set_unresponsive(5, true);
    try {
      WidowX arm(port_for(sim), test_config());
      FAIL("started without servo 5");
    } catch (const ServoConfigError& e) {
      CHECK(contains(e.what(), "servo ID 5 (elbow_shadow)"));
      CHECK(contains(e.what(), sim.device_path()));
    }
  }
  SUBCASE("a shadow without its Secondary ID") {
    auto servos = SimServoBus::wx250s_servos(start_pose);
    for (auto& s : servos)
      if (s.id == 3) s.secondary_id = 255;
    SimServoBus sim(servos);
    try {
      WidowX arm(port_for(sim), test_config());
      FAIL("started with a shadow that does not follow");
    } catch (const ServoConfigError& e) {
      CHECK(contains(e.what(), "Secondary ID 255"));
    }
  }
  SUBCASE("a shadow turning the same way as its primary") {
    auto servos = SimServoBus::wx250s_servos(start_pose);
    for (auto& s : servos)
      if (s.id == 5) s.drive_mode = 0;
    SimServoBus sim(servos);
    CHECK_THROWS_AS(WidowX(port_for(sim), test_config()), ServoConfigError);
  }
  SUBCASE("an unknown model") {
    auto servos = SimServoBus::wx250s_servos(start_pose);
    servos[7].model_number = 1030;
    SimServoBus sim(servos);
    try {
      WidowX arm(port_for(sim), test_config());
      FAIL("started with an unknown model");
    } catch (const ServoConfigError& e) {
      CHECK(contains(e.what(), "model number 1030"));
    }
  }
  SUBCASE("a latched hardware error") {
    SimServoBus sim(SimServoBus::wx250s_servos(start_pose));
    sim.set_hardware_error(2, 0x04);
    try {
      WidowX arm(port_for(sim), test_config());
      FAIL("started with a hardware error");
    } catch (const ServoConfigError& e) {
      CHECK(contains(e.what(), "Overheating Error"));
    }
    WidowXConfig cfg = test_config();
    cfg.reboot_on_hardware_error = true;
    WidowX arm(port_for(sim), cfg);  // ...unless asked to reboot it
    CHECK(sim.state(2).hardware_error == 0);
  }
  SUBCASE("current-based position gripper on an XL430") {
    SimServoBus sim(SimServoBus::wx250s_servos(start_pose));
    WidowXConfig cfg = test_config();
    cfg.gripper.mode = GripperMode::current_based_position;
    try {
      WidowX arm(port_for(sim), cfg);
      FAIL("XL430 accepted current-based position mode");
    } catch (const ServoConfigError& e) {
      CHECK(contains(e.what(), "servo ID 9 (gripper)"));
      CHECK(contains(e.what(), "Data Range Error"));
    }
  }
  SUBCASE("a joint outside its limits at torque on") {
    auto pose = start_pose;
    pose[2] = 1.8;  // elbow beyond 1.604
    SimServoBus sim(SimServoBus::wx250s_servos(pose));
    WidowX arm(port_for(sim), test_config());
    try {
      arm.enable_torque();
      FAIL("torque enabled outside the limits");
    } catch (const SafetyViolation& e) {
      CHECK(contains(e.what(), "elbow"));
    }
    CHECK(all_torque_off(sim));
  }
}

TEST_CASE("gripper in position mode: goals inside the calibrated range") {
  WidowXConfig cfg = test_config();
  cfg.gripper.mode = GripperMode::position;
  Rig r(cfg);
  r.arm.reset();
  r.arm.set_gripper(0.0);
  std::this_thread::sleep_for(200ms);
  CHECK(r.arm.observe().gripper < 0.05);
  r.arm.set_gripper(7.0);  // clamped to 1
  std::this_thread::sleep_for(300ms);
  CHECK(r.arm.observe().gripper > 0.95);
  CHECK_THROWS_AS(r.arm.set_gripper(std::nan("")), SafetyViolation);
  check_goal_log(r.sim, r.arm.config(), false);
}

TEST_CASE("gripper in PWM mode closes and stops at the closed limit") {
  Rig r;
  r.arm.reset();
  r.sim.reset_position_ranges();
  r.arm.set_gripper(0.0);
  CHECK(r.sim.state(9).goal_pwm == -r.arm.config().gripper.pwm);
  CHECK(wait_for([&] { return r.sim.state(9).goal_pwm == 0; }, 2000ms));
  CHECK(r.arm.observe().gripper < 0.1);
  CHECK(r.sim.state(9).min_position_seen >= rad_to_ticks(r.arm.config().gripper.closed_rad - 0.12));
  check_goal_log(r.sim, r.arm.config(), false);
}
