// clam/robot/arm/startup.hpp - bringing up a wx250s chain: every servo answers with a known model, no
// latched hardware error, torque off (EEPROM is written only with torque off), the shadows really
// follow their primaries in the opposite direction, the limit registers are read, position mode
// with a time-based profile is set, and the RAM settings are written.
#pragma once

#include <clam/robot/arm/servo_limits.hpp>
#include <clam/robot/arm/widowx_config.hpp>
#include <clam/robot/arm/wx250s_model.hpp>
#include <clam/robot/errors.hpp>
#include <clam/robot/protocol/bus.hpp>
#include <clam/robot/protocol/control_table.hpp>

#include <algorithm>
#include <array>
#include <cstdint>
#include <string>
#include <thread>
#include <vector>

namespace clam::robot {

/// What start-up found: the servos (their Ping answers) and their limit registers.
struct Wx250sChain {
  std::vector<PingInfo> servos;
  std::vector<ServoLimitRegisters> limits;
};

/// RAM settings (lost on reboot): profiles, PWM gripper stopped.
inline void configure_wx250s_ram(DynamixelBus& bus, const WidowXConfig& cfg) {
  for (std::uint8_t id : wx250s_commanded_ids) {  // unicast with status: we know each servo took it
    bus.write(id, reg::profile_velocity, static_cast<std::uint32_t>(cfg.control_profile.velocity.count()));
    bus.write(id, reg::profile_acceleration, static_cast<std::uint32_t>(cfg.control_profile.acceleration.count()));
  }
  if (cfg.gripper.mode == GripperMode::pwm) bus.write(wx250s_gripper_joint.id, reg::goal_pwm, 0);
}


/// Check and configure the chain on `bus` (`dev` names it in messages); ServoConfigError naming the
/// servo and what is wrong. Torque is off on every servo afterwards.
inline Wx250sChain configure_wx250s(DynamixelBus& bus, const WidowXConfig& cfg, const std::string& dev) {
  Wx250sChain chain;
  // 1. Every servo answers, with a model we know.
  for (std::uint8_t id : wx250s_all_ids) {
    PingInfo info;
    try {
      info = bus.ping(id);
    } catch (const ProtocolError& e) {
      throw ServoConfigError("WidowX on " + dev + ": servo ID " + std::to_string(id) + " (" + wx250s_servo_name(id) +
                             ") did not answer Ping: " + e.what());
    }
    if (std::find(cfg.accepted_models.begin(), cfg.accepted_models.end(), info.model_number) == cfg.accepted_models.end()) {
      std::string accepted;
      for (std::uint16_t m : cfg.accepted_models) accepted += (accepted.empty() ? "" : ", ") + std::string(model::name(m)) + " (" + std::to_string(m) + ")";
      throw ServoConfigError("WidowX on " + dev + ": servo ID " + std::to_string(id) + " (" + wx250s_servo_name(id) +
                             ") is model number " + std::to_string(info.model_number) + " (" + model::name(info.model_number) +
                             "), expected one of: " + accepted);
    }
    chain.servos.push_back(info);
  }
  // 2. No latched hardware error.
  for (std::uint8_t id : wx250s_all_ids) {
    const auto err = static_cast<std::uint8_t>(bus.read(id, reg::hardware_error_status));
    if (err == 0) continue;
    if (!cfg.reboot_on_hardware_error)
      throw ServoConfigError("WidowX on " + dev + ": servo ID " + std::to_string(id) + " (" + wx250s_servo_name(id) +
                             ") reports Hardware Error Status " + detail::hex_byte(err) + " (" + describe_hardware_error(err) +
                             "); fix the cause and reboot it (or set reboot_on_hardware_error)");
    bus.reboot(id);
    std::this_thread::sleep_for(cfg.reboot_wait);
  }
  bus.clear_alerts();
  // 3. Torque off everywhere: EEPROM (modes) can only be written with torque off.
  for (std::uint8_t id : wx250s_all_ids) bus.write(id, reg::torque_enable, 0);
  // 4. The shadows really are shadows: Secondary ID = primary, opposite direction.
  for (std::size_t k = 0; k < 2; ++k) {
    const std::uint8_t s = wx250s_shadow_ids[k], p = wx250s_shadow_primaries[k];
    const auto sec = bus.read(s, reg::secondary_id);
    if (sec != p)
      throw ServoConfigError("WidowX on " + dev + ": servo ID " + std::to_string(s) + " (" + wx250s_servo_name(s) +
                             ") has Secondary ID " + std::to_string(sec) + ", expected " + std::to_string(p) +
                             ": it would not follow its primary and the two would fight");
  }
  // 5. The servos' own limit registers (intersected with the model's by the driver).
  chain.limits = read_servo_limits(bus, chain.servos, dev);
  // 6. Operating modes. A write to a primary also reaches its shadow through the Secondary ID.
  const std::uint8_t gripper_mode = cfg.gripper.mode == GripperMode::pwm
                                        ? static_cast<std::uint8_t>(OperatingMode::pwm)
                                        : cfg.gripper.mode == GripperMode::current_based_position
                                              ? static_cast<std::uint8_t>(OperatingMode::current_based_position)
                                              : static_cast<std::uint8_t>(OperatingMode::position);
  for (std::uint8_t id : wx250s_commanded_ids) {
    const std::uint8_t want = id == wx250s_gripper_joint.id ? gripper_mode : static_cast<std::uint8_t>(OperatingMode::position);
    if (bus.read(id, reg::operating_mode) == want) continue;
    try {
      bus.write(id, reg::operating_mode, want);
    } catch (const ServoError& e) {
      throw ServoConfigError("WidowX on " + dev + ": servo ID " + std::to_string(id) + " (" + wx250s_servo_name(id) +
                             ") refused Operating Mode " + std::to_string(want) + " (" + operating_mode_name(want) + "): " + e.what());
    }
  }
  for (std::size_t k = 0; k < 2; ++k) {
    const auto sm = bus.read(wx250s_shadow_ids[k], reg::operating_mode), pm = bus.read(wx250s_shadow_primaries[k], reg::operating_mode);
    if (sm != pm)
      throw ServoConfigError("WidowX on " + dev + ": shadow servo ID " + std::to_string(wx250s_shadow_ids[k]) + " is in Operating Mode " +
                             std::to_string(sm) + " but its primary is in " + std::to_string(pm));
  }
  // 7. Time-based profiles (Drive Mode bit 2), keeping each servo's direction bit. Writing a
  //    primary's Drive Mode overwrites its shadow's too (Secondary ID), reverse bit included:
  //    restore the shadow's own value right after, then verify the pair still runs opposite.
  std::array<std::uint8_t, 2> shadow_dm{};
  for (std::size_t k = 0; k < 2; ++k) shadow_dm[k] = static_cast<std::uint8_t>(bus.read(wx250s_shadow_ids[k], reg::drive_mode));
  for (std::uint8_t id : wx250s_commanded_ids) {
    const auto dm = static_cast<std::uint8_t>(bus.read(id, reg::drive_mode));
    const auto want = static_cast<std::uint8_t>(dm | drive_mode_bit::time_based);
    if (dm == want) continue;
    bus.write(id, reg::drive_mode, want);
    for (std::size_t k = 0; k < 2; ++k)
      if (wx250s_shadow_primaries[k] == id)
        bus.write(wx250s_shadow_ids[k], reg::drive_mode, static_cast<std::uint8_t>(shadow_dm[k] | drive_mode_bit::time_based));
  }
  for (std::size_t k = 0; k < 2; ++k) {
    const auto sdm = bus.read(wx250s_shadow_ids[k], reg::drive_mode), pdm = bus.read(wx250s_shadow_primaries[k], reg::drive_mode);
    if (((sdm ^ pdm) & drive_mode_bit::reverse) == 0)
      throw ServoConfigError("WidowX on " + dev + ": shadow servo ID " + std::to_string(wx250s_shadow_ids[k]) + " and its primary ID " +
                             std::to_string(wx250s_shadow_primaries[k]) + " turn the same way (Drive Mode " + detail::hex_byte(static_cast<std::uint8_t>(sdm)) +
                             " vs " + detail::hex_byte(static_cast<std::uint8_t>(pdm)) + "); the shadow must be reversed");
    if (!(sdm & drive_mode_bit::time_based) || !(pdm & drive_mode_bit::time_based))
      throw ServoConfigError("WidowX on " + dev + ": time-based profile not set on servo ID " + std::to_string(wx250s_shadow_ids[k]) +
                             " or " + std::to_string(wx250s_shadow_primaries[k]));
  }
  configure_wx250s_ram(bus, cfg);
  return chain;
}

}  // namespace clam::robot
