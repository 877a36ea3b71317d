// clam/robot/arm/torque.hpp - turning the whole wx250s chain's torque off, in the order that cannot
// be held up: one broadcast Sync Write first (no reply awaited, so a silent or garbled servo cannot
// delay it), then verification, resending to servos still on.
#pragma once

#include <clam/robot/arm/wx250s_model.hpp>
#include <clam/robot/errors.hpp>
#include <clam/robot/protocol/bus.hpp>
#include <clam/robot/protocol/control_table.hpp>

#include <cstdint>
#include <optional>
#include <string>
#include <utility>
#include <vector>

namespace clam::robot {

/// Torque Enable = 0 to all nine servos (shadows too: off is always safe) in one broadcast Sync
/// Write, then the PWM gripper's Goal PWM = 0 (also a Sync Write). TorqueOffError with sent() false
/// if the port could not send it.
inline void send_torque_off(DynamixelBus& bus, bool stop_pwm_gripper) {
  std::vector<std::pair<std::uint8_t, std::int32_t>> off;
  for (std::uint8_t id : wx250s_all_ids) off.emplace_back(id, 0);
  try {
    bus.sync_write(reg::torque_enable, off);
    if (stop_pwm_gripper) {
      const std::pair<std::uint8_t, std::int32_t> stop[] = {{wx250s_gripper_joint.id, 0}};
      bus.sync_write(reg::goal_pwm, stop);
    }
  } catch (const std::exception& e) {
    throw TorqueOffError(false, {wx250s_all_ids.begin(), wx250s_all_ids.end()}, std::string("WidowX: torque off could not be sent: ") + e.what());
  }
}

/// Torque Enable of each servo: one Sync Read, or, when that fails, one Read per servo so that a
/// single silent servo does not hide the others. No value where a servo did not answer (the first
/// such error is kept in `why_silent`).
inline std::vector<std::pair<std::uint8_t, std::optional<std::uint32_t>>> read_torque_enable(DynamixelBus& bus, const std::vector<std::uint8_t>& ids,
                                                                                             std::string& why_silent) {
  std::vector<std::pair<std::uint8_t, std::optional<std::uint32_t>>> out;
  try {
    const auto t = bus.sync_read(reg::torque_enable.address, 1, ids);
    for (std::size_t k = 0; k < ids.size(); ++k) out.emplace_back(ids[k], t[k][0]);
    return out;
  } catch (const ProtocolError&) {
  }
  for (std::uint8_t id : ids) {
    try {
      out.emplace_back(id, bus.read(id, reg::torque_enable));
    } catch (const ProtocolError& e) {
      if (why_silent.empty()) why_silent = e.what();
      out.emplace_back(id, std::nullopt);
    }
  }
  return out;
}

/// After send_torque_off(): read Torque Enable back, resending the broadcast (up to twice more) while
/// a servo still reads on. A servo that does not answer is read once (with the bus's retries), not
/// again. TorqueOffError with sent() true naming every servo not verified off.
inline void verify_torque_off(DynamixelBus& bus) {
  std::vector<std::uint8_t> silent, on, check(wx250s_all_ids.begin(), wx250s_all_ids.end());
  std::string why_silent;
  for (int round = 0; round < 3 && !check.empty(); ++round) {
    if (round > 0) send_torque_off(bus, false);
    on.clear();
    for (const auto& [id, value] : read_torque_enable(bus, check, why_silent)) {
      if (!value) silent.push_back(id);
      else if (*value != 0) on.push_back(id);
    }
    check = on;
  }
  if (silent.empty() && on.empty()) return;
  auto list = [](const std::vector<std::uint8_t>& ids) {
    std::string out;
    for (std::uint8_t id : ids) out += (out.empty() ? "" : ", ") + ("servo ID " + std::to_string(id) + " (" + wx250s_servo_name(id) + ")");
    return out;
  };
  std::string what = "WidowX: torque off was sent to every servo (broadcast Sync Write), but";
  if (!silent.empty()) what += " could not be verified on " + list(silent) + " (" + why_silent + ")";
  if (!on.empty()) what += std::string(silent.empty() ? "" : ", and") + " " + list(on) + " still read Torque Enable = 1 after 3 broadcasts";
  std::vector<std::uint8_t> ids = silent;
  ids.insert(ids.end(), on.begin(), on.end());
  throw TorqueOffError(true, ids, what);
}

}  // namespace clam::robot
