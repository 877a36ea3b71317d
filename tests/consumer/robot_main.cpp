// A user of clam::robot (find_package(clam) / add_subdirectory, then target_link_libraries(...
// clam::robot)): a Dynamixel packet round trip, then the real SerialPort and WidowX driver on the
// simulated wx250s servo bus (the library's test double): start-up, torque on, one joint command
// through the safety pipeline, torque off read back on every servo. Exits 0 when everything worked.
#include <clam/robot/arm/widowx.hpp>
#include <clam/robot/protocol.hpp>
#include <clam/robot/testing/sim_servo_bus.hpp>

#include <chrono>
#include <cstdio>
#include <memory>
#include <thread>

int main() {
  using namespace clam::robot;
  using namespace std::chrono_literals;
  int failures = 0;
  auto expect = [&](bool ok, const char* what) {
    std::printf("%-60s %s\n", what, ok ? "ok" : "FAILED");
    if (!ok) ++failures;
  };
  try {
    const Packet ping = decode_packet(make_ping(7));
    expect(ping.id == 7 && ping.instruction == static_cast<std::uint8_t>(Instruction::ping), "Ping packet encodes and decodes");

    testing::SimServoBus sim(testing::SimServoBus::wx250s_servos({0.3, -0.8, 0.9, 0.0, 0.6, 0.0}));
    WidowXConfig cfg;
    cfg.bus.timeout = 40ms;  // a pty on a possibly busy machine
    cfg.bus.retries = 3;
    WidowX arm(std::make_unique<SerialPort>(sim.device_path()), cfg);
    const RobotInterface& robot = arm;
    expect(arm.servos().size() == 9 && robot.action_size() == 7, "the driver found nine servos; 7-value actions");
    arm.enable_torque();
    Joints6 q = arm.last_goal();
    q[0] += 0.05;
    arm.command_joints(q);
    // A Sync Write has no reply: give the simulator's thread a moment to take it.
    const auto deadline = std::chrono::steady_clock::now() + 2s;
    while (sim.state(1).goal_position != rad_to_ticks(arm.last_goal()[0]) && std::chrono::steady_clock::now() < deadline)
      std::this_thread::sleep_for(5ms);
    expect(sim.state(1).goal_position == rad_to_ticks(arm.last_goal()[0]), "the waist servo received the goal the driver sent");
    arm.disable_torque();
    bool off = true;
    for (std::uint8_t id : wx250s_all_ids) off = off && !sim.state(id).torque;
    expect(off, "torque off on all nine simulated servos");
  } catch (const clam::Error& e) {
    std::printf("FAILED: %s\n", e.what());
    return 1;
  }
  return failures == 0 ? 0 : 1;
}
