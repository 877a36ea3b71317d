// The real SerialPort and DynamixelBus against the simulated servo bus on a pseudo-terminal.
#include <clam/robot/protocol/bus.hpp>
#include <clam/robot/protocol/serial_port.hpp>
#include <clam/robot/testing/sim_servo_bus.hpp>

#include <doctest/doctest.h>

#include <fcntl.h>
#include <unistd.h>

#include <chrono>
#include <thread>

using namespace clam::robot;
using namespace clam::robot::testing;
using namespace std::chrono_literals;

namespace {

// Time-outs generous enough for a loaded 2-core CI machine (the simulator thread competes for CPU);
// the fault tests below do not depend on the exact value.
BusOptions test_bus_options(int retries = 2) {
  BusOptions o;
  o.timeout = 40ms;
  o.retries = retries;
  o.quiet_time = 3ms;
  return o;
}

struct SimBus {
  explicit SimBus(int retries = 2, SimServoBusOptions so = {})
      : sim(SimServoBus::wx250s_servos(), so), port(sim.device_path()), bus(port, test_bus_options(retries)) {}
  SimServoBus sim;
  SerialPort port;
  DynamixelBus bus;
};

bool contains(const std::string& s, const std::string& part) { return s.find(part) != std::string::npos; }

}  // namespace

TEST_CASE("SerialPort: errors name the device and the errno text") {
  try {
    SerialPort p("/dev/clam-no-such-device");
    FAIL("opened a missing device");
  } catch (const SerialPortError& e) {
    CHECK(contains(e.what(), "/dev/clam-no-such-device"));
    CHECK(contains(e.what(), "No such file or directory"));
    CHECK(e.code().value() == ENOENT);
    CHECK(e.device() == "/dev/clam-no-such-device");
  }
  try {
    SerialPort p("/dev/null");
    FAIL("/dev/null accepted as a serial port");
  } catch (const SerialPortError& e) {
    CHECK(contains(e.what(), "/dev/null"));
    CHECK(contains(e.what(), "tcgetattr"));
  }
  CHECK_THROWS_AS(SerialPort("/dev/null", 123456), clam::ConfigError);
  CHECK(baud_to_speed(1'000'000) == B1000000);
}

TEST_CASE("SerialPort on a pty: raw mode at 1 Mbps, poll() time-outs, exclusive lock") {
  SimServoBus sim(SimServoBus::wx250s_servos());
  SerialPort port(sim.device_path());
  CHECK(port.baud() == 1'000'000);
  CHECK(port.name() == sim.device_path());

  termios tio{};
  REQUIRE(::tcgetattr(port.native_handle(), &tio) == 0);
  CHECK(::cfgetospeed(&tio) == B1000000);
  CHECK((tio.c_lflag & (ICANON | ECHO | ISIG)) == 0);
  CHECK((tio.c_cflag & CSIZE) == CS8);

  std::array<std::uint8_t, 16> buf{};
  const auto t0 = std::chrono::steady_clock::now();
  CHECK(port.read(buf, 30ms) == 0);  // nothing sent, nothing to read
  const auto waited = std::chrono::steady_clock::now() - t0;
  CHECK(waited >= 29ms);
  CHECK(waited < 200ms);

  try {
    SerialPort second(sim.device_path());
    FAIL("second open of a locked port succeeded");
  } catch (const SerialPortError& e) {
    CHECK(contains(e.what(), sim.device_path()));
    CHECK(contains(e.what(), "already in use"));
  }
}

TEST_CASE("bus: ping every servo of the wx250s") {
  SimBus s;
  for (std::uint8_t id : wx250s_all_ids) {
    const PingInfo p = s.bus.ping(id);
    CHECK(p.id == id);
    CHECK(p.model_number == (id >= 8 ? model::xl430_w250 : model::xm430_w350));
  }
  const auto all = s.bus.broadcast_ping(30ms);
  REQUIRE(all.size() == 9);
  for (std::size_t i = 0; i < 9; ++i) CHECK(all[i].id == i + 1);
  CHECK(s.bus.stats().retries == 0);
}

TEST_CASE("bus: a missing servo times out after the configured retries, naming its ID") {
  SimBus s(2);
  try {
    s.bus.ping(42);
    FAIL("ping of a missing servo succeeded");
  } catch (const TimeoutError& e) {
    CHECK(e.id() == 42);
    CHECK(contains(e.what(), "servo ID 42"));
    CHECK(contains(e.what(), "Ping"));
  }
  CHECK(s.bus.stats().timeouts == 3);
  CHECK(s.bus.stats().retries == 2);
}

TEST_CASE("bus: a servo missing from a Sync Read is a time-out naming it, not a reply from the next ID") {
  SimBus s(1);
  s.sim.set_unresponsive(4, true);
  const std::vector<std::uint8_t> ids = {1, 2, 3, 4, 5, 6};
  try {
    s.bus.sync_read(reg::present_position.address, 4, ids);
    FAIL("a Sync Read with a silent servo succeeded");
  } catch (const TimeoutError& e) {
    CHECK(e.id() == 4);
    CHECK(contains(e.what(), "servo ID 4"));
    CHECK(contains(e.what(), "Sync Read"));
  } catch (const ProtocolError& e) {
    FAIL("wrong error for a silent servo: " << std::string(e.what()));
  }
  CHECK(s.bus.stats().unexpected_ids == 0);
  // The same for a Bulk Read.
  const std::vector<BulkReadItem> items = {{2, reg::led.address, 1}, {4, reg::led.address, 1}, {6, reg::led.address, 1}};
  CHECK_THROWS_AS(s.bus.bulk_read(items), TimeoutError);
}

TEST_CASE("bus: registers, signed values, and servo-side refusals") {
  SimBus s;
  s.bus.write(1, reg::led, 1);
  CHECK(s.bus.read(1, reg::led) == 1);
  CHECK(s.bus.read(1, reg::model_number) == 1020);
  CHECK(s.bus.read_u16(1, reg::model_number.address) == 1020);
  s.bus.write(1, reg::goal_pwm, static_cast<std::uint32_t>(-100));
  CHECK(s.bus.read_signed(1, reg::goal_pwm) == -100);

  // An EEPROM item with torque on: Access Error, reported with ID and field, not retried.
  s.bus.write(1, reg::torque_enable, 1);
  const auto retries_before = s.bus.stats().retries;
  try {
    s.bus.write(1, reg::operating_mode, 16);
    FAIL("EEPROM write with torque on accepted");
  } catch (const ServoError& e) {
    CHECK(e.id() == 1);
    CHECK(e.error_number() == static_cast<std::uint8_t>(StatusError::access_error));
    CHECK(contains(e.what(), "Operating Mode"));
    CHECK(contains(e.what(), "Access Error"));
  }
  CHECK(s.bus.stats().retries == retries_before);

  // Half of a 4-byte item: Data Length Error. A read-only item: Access Error.
  const std::vector<std::uint8_t> two = {0, 8};
  CHECK_THROWS_AS(s.bus.write(1, reg::goal_position.address, two), ServoError);
  CHECK_THROWS_AS(s.bus.write(1, reg::present_position, 100), ServoError);
  // Goal Position beyond the Max Position Limit: Data Limit Error.
  try {
    s.bus.write(1, reg::goal_position, 5000);
    FAIL("goal beyond the position limit accepted");
  } catch (const ServoError& e) {
    CHECK(e.error_number() == static_cast<std::uint8_t>(StatusError::data_limit_error));
    CHECK(contains(e.what(), "Goal Position = 5000"));
  }
  // The XL430 has no Goal Current, and no current-based position mode.
  CHECK_THROWS_AS(s.bus.write(9, reg::goal_current, 10), ServoError);
  CHECK_THROWS_AS(s.bus.write(9, reg::operating_mode, 5), ServoError);
  s.bus.write(9, reg::operating_mode, 16);
  CHECK(s.bus.read(9, reg::operating_mode) == 16);
}

TEST_CASE("bus: a goal moves the simulated servo, honouring a time-based profile") {
  SimBus s;
  s.bus.write(1, reg::drive_mode, drive_mode_bit::time_based);
  s.bus.write(1, reg::profile_velocity, 300);  // ms to the goal
  s.bus.write(1, reg::profile_acceleration, 50);
  s.bus.write(1, reg::torque_enable, 1);
  const auto t0 = std::chrono::steady_clock::now();
  s.bus.write(1, reg::goal_position, 2548);
  std::this_thread::sleep_until(t0 + 150ms);
  const std::int32_t mid = s.bus.read_signed(1, reg::present_position);
  CHECK(mid > 2148);  // well under way...
  CHECK(mid < 2448);  // ...but not there yet
  CHECK(s.bus.read(1, reg::moving) == 1);
  std::this_thread::sleep_until(t0 + 400ms);
  CHECK(s.bus.read_signed(1, reg::present_position) == 2548);
  CHECK(s.bus.read(1, reg::moving) == 0);
}

TEST_CASE("bus: sync read / sync write, shadows follow their primary through the Secondary ID") {
  SimBus s;
  const std::vector<std::pair<std::uint8_t, std::int32_t>> on = {{2, 1}, {4, 1}};
  s.bus.sync_write(reg::torque_enable, on);
  const std::vector<std::pair<std::uint8_t, std::int32_t>> goals = {{2, 2100}, {4, 1990}};
  s.bus.sync_write(reg::goal_position, goals);
  const std::vector<std::uint8_t> ids = {2, 3, 4, 5};
  const auto t = s.bus.sync_read(reg::torque_enable.address, 1, ids);
  for (const auto& d : t) CHECK(d[0] == 1);  // 3 and 5 got torque via IDs 2 and 4
  std::this_thread::sleep_for(100ms);
  const auto pos = s.bus.sync_read_signed(reg::present_position, ids);
  CHECK(pos[0] == 2100);
  CHECK(pos[1] == 2100);
  CHECK(pos[2] == 1990);
  CHECK(pos[3] == 1990);
  const auto log = s.sim.goal_log();
  int shadow_goals = 0;
  for (const auto& g : log) {
    if (g.servo_id == 3 || g.servo_id == 5) {
      ++shadow_goals;
      CHECK(g.addressed_id == g.servo_id - 1);  // reached through the primary's ID, never its own
    }
  }
  CHECK(shadow_goals == 2);
  // Only primaries answer: a sync read of four IDs gave four replies, no duplicates.
  CHECK(s.bus.stats().unexpected_ids == 0);
}

TEST_CASE("bus: bulk read / bulk write, reg write + action") {
  SimBus s;
  const std::vector<BulkWriteItem> w = {{1, reg::led.address, {1}}, {2, reg::profile_velocity.address, le_bytes(700, 4)}};
  s.bus.bulk_write(w);
  const std::vector<BulkReadItem> r = {{1, reg::led.address, 1}, {2, reg::profile_velocity.address, 4}, {9, reg::model_number.address, 2}};
  const auto got = s.bus.bulk_read(r);
  CHECK(got[0][0] == 1);
  CHECK(get_le(got[1]) == 700);
  CHECK(get_le(got[2]) == 1060);

  s.bus.reg_write(6, reg::led.address, std::vector<std::uint8_t>{1});
  CHECK(s.bus.read(6, reg::registered_instruction) == 1);
  CHECK(s.bus.read(6, reg::led) == 0);
  s.bus.action();  // broadcast
  std::this_thread::sleep_for(10ms);
  CHECK(s.bus.read(6, reg::led) == 1);
  CHECK(s.bus.read(6, reg::registered_instruction) == 0);
  try {
    s.bus.action(6);  // nothing registered any more
    FAIL("Action without Reg Write accepted");
  } catch (const ServoError& e) {
    CHECK(e.error_number() == static_cast<std::uint8_t>(StatusError::instruction_error));
  }
}

TEST_CASE("bus: hardware error alert, Hardware Error Status, reboot clears it") {
  SimBus s;
  s.bus.write(4, reg::torque_enable, 1);
  s.sim.set_hardware_error(4, 0x20);  // overload: in the Shutdown mask
  CHECK(s.bus.read(4, reg::hardware_error_status) == 0x20);  // data still returned...
  REQUIRE(s.bus.alerted_ids().size() == 1);                   // ...with the alert flagged
  CHECK(s.bus.alerted_ids()[0] == 4);
  CHECK(s.bus.read(4, reg::torque_enable) == 0);               // the servo shut itself down
  CHECK_THROWS_AS(s.bus.write(4, reg::torque_enable, 1), ServoError);
  s.bus.clear_alerts();
  s.bus.reboot(4);  // its reply still carries the alert: the servo answers, then restarts
  std::this_thread::sleep_for(50ms);
  s.bus.clear_alerts();
  CHECK(s.bus.read(4, reg::hardware_error_status) == 0);
  CHECK(s.bus.alerted_ids().empty());
  s.bus.write(4, reg::torque_enable, 1);
}

TEST_CASE("bus: each injected reply fault is recovered by a retry") {
  for (ReplyFault f : {ReplyFault::drop, ReplyFault::corrupt, ReplyFault::truncate, ReplyFault::wrong_id}) {
    CAPTURE(reply_fault_name(f));
    SimBus s(2);
    s.sim.inject(1, f, 1);
    CHECK(s.bus.read(1, reg::model_number) == 1020);
    CHECK(s.bus.stats().retries == 1);
  }
}

TEST_CASE("bus: faults beyond the retries surface as their specific exception") {
  SUBCASE("drop -> TimeoutError") {
    SimBus s(1);
    s.sim.inject(1, ReplyFault::drop, 2);
    CHECK_THROWS_AS(s.bus.read(1, reg::model_number), TimeoutError);
  }
  SUBCASE("truncate -> TimeoutError (short packet)") {
    SimBus s(1);
    s.sim.inject(1, ReplyFault::truncate, 2);
    try {
      s.bus.read(1, reg::model_number);
      FAIL("no error");
    } catch (const TimeoutError& e) {
      CHECK(e.bytes_seen() > 0);
    }
  }
  SUBCASE("corrupt -> CrcError") {
    SimBus s(1);
    s.sim.inject(1, ReplyFault::corrupt, 2);
    CHECK_THROWS_AS(s.bus.read(1, reg::model_number), ProtocolError);
    CHECK(s.bus.stats().crc_errors + s.bus.stats().malformed + s.bus.stats().timeouts == 2);
  }
  SUBCASE("wrong ID -> UnexpectedIdError") {
    SimBus s(1);
    s.sim.inject(3, ReplyFault::wrong_id, 2);
    try {
      s.bus.read(3, reg::model_number);
      FAIL("no error");
    } catch (const UnexpectedIdError& e) {
      CHECK(e.expected() == 3);
      CHECK(e.received() == 4);
      CHECK(contains(e.what(), "ID 4"));
    }
  }
  SUBCASE("delay -> TimeoutError, and the late reply is not taken for the next answer") {
    SimServoBusOptions so;
    so.fault_delay = 150ms;
    SimBus s(0, so);
    s.sim.inject(1, ReplyFault::delay, 1);
    CHECK_THROWS_AS(s.bus.read(1, reg::model_number), TimeoutError);
    std::this_thread::sleep_for(200ms);  // the late reply arrives meanwhile
    s.bus.write(1, reg::led, 1);
    CHECK(s.bus.read(1, reg::led) == 1);  // a 1-byte answer, not the stale 2-byte model number
  }
}

TEST_CASE("bus: garbage before replies and replies split into pieces need no retry") {
  SimBus s(0);
  s.sim.inject(1, ReplyFault::garbage_prefix, 5);
  s.sim.inject(2, ReplyFault::split, 5);
  for (int i = 0; i < 5; ++i) {
    CHECK(s.bus.read(1, reg::model_number) == 1020);
    CHECK(s.bus.read(2, reg::model_number) == 1020);
  }
  const std::vector<std::uint8_t> ids = {1, 2, 3};
  s.sim.inject(2, ReplyFault::split, 1);
  s.sim.inject(3, ReplyFault::garbage_prefix, 1);
  CHECK(s.bus.sync_read(reg::model_number.address, 2, ids).size() == 3);
  CHECK(s.bus.stats().retries == 0);
}

TEST_CASE("bus: a noisy line (seeded random faults) - every call succeeds or throws a ProtocolError") {
  SimBus s(3);
  RandomFaults rf;
  rf.drop = 0.05;
  rf.corrupt = 0.05;
  rf.garbage_prefix = 0.1;
  rf.split = 0.1;
  rf.seed = 42;
  s.sim.set_random_faults(rf);
  int ok = 0, failed = 0;
  const std::vector<std::uint8_t> ids = {1, 2, 4, 6};
  for (int i = 0; i < 150; ++i) {
    try {
      if (i % 2) {
        CHECK(s.bus.read(static_cast<std::uint8_t>(1 + i % 9), reg::model_number) >= 1020);
      } else {
        const auto r = s.bus.sync_read(reg::model_number.address, 2, ids);
        for (const auto& d : r) CHECK(get_le(d) == 1020);
      }
      ++ok;
    } catch (const ProtocolError&) {
      ++failed;
    }
  }
  MESSAGE("noisy line: " << ok << " ok, " << failed << " failed, " << s.bus.stats().retries << " retries");
  CHECK(ok >= 140);
  CHECK(s.bus.stats().retries > 0);
}

TEST_CASE("bus: the line disappears -> SerialPortError naming the device") {
  SimBus s;
  CHECK(s.bus.ping(1).id == 1);
  s.sim.disconnect();
  try {
    s.bus.ping(1);
    FAIL("ping on a vanished bus succeeded");
  } catch (const SerialPortError& e) {
    CHECK(contains(e.what(), s.sim.device_path()));
    CHECK(e.code().value() == EIO);
  }
}
