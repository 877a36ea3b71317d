// clam/robot/protocol/control_table.hpp - the control table items of X-series servos (XM430 / XL430,
// Protocol 2.0) that the WidowX driver and the simulated bus use.
//
// A Register carries its size and name so that every error message can name the field.
#pragma once

#include <cstdint>

namespace clam::robot {

struct Register {
  std::uint16_t address;
  std::uint8_t size;
  const char* name;
};

namespace reg {
// EEPROM area (writable only with torque off)
inline constexpr Register model_number{0, 2, "Model Number"};
inline constexpr Register firmware_version{6, 1, "Firmware Version"};
inline constexpr Register id{7, 1, "ID"};
inline constexpr Register baud_rate{8, 1, "Baud Rate"};
inline constexpr Register return_delay_time{9, 1, "Return Delay Time"};
inline constexpr Register drive_mode{10, 1, "Drive Mode"};
inline constexpr Register operating_mode{11, 1, "Operating Mode"};
inline constexpr Register secondary_id{12, 1, "Secondary ID"};
inline constexpr Register protocol_type{13, 1, "Protocol Type"};
inline constexpr Register homing_offset{20, 4, "Homing Offset"};
inline constexpr Register moving_threshold{24, 4, "Moving Threshold"};
inline constexpr Register temperature_limit{31, 1, "Temperature Limit"};
inline constexpr Register max_voltage_limit{32, 2, "Max Voltage Limit"};
inline constexpr Register min_voltage_limit{34, 2, "Min Voltage Limit"};
inline constexpr Register pwm_limit{36, 2, "PWM Limit"};
inline constexpr Register current_limit{38, 2, "Current Limit"};
inline constexpr Register velocity_limit{44, 4, "Velocity Limit"};
inline constexpr Register max_position_limit{48, 4, "Max Position Limit"};
inline constexpr Register min_position_limit{52, 4, "Min Position Limit"};
inline constexpr Register shutdown{63, 1, "Shutdown"};
// RAM area
inline constexpr Register torque_enable{64, 1, "Torque Enable"};
inline constexpr Register led{65, 1, "LED"};
inline constexpr Register status_return_level{68, 1, "Status Return Level"};
inline constexpr Register registered_instruction{69, 1, "Registered Instruction"};
inline constexpr Register hardware_error_status{70, 1, "Hardware Error Status"};
inline constexpr Register position_d_gain{80, 2, "Position D Gain"};
inline constexpr Register position_i_gain{82, 2, "Position I Gain"};
inline constexpr Register position_p_gain{84, 2, "Position P Gain"};
inline constexpr Register goal_pwm{100, 2, "Goal PWM"};
inline constexpr Register goal_current{102, 2, "Goal Current"};
inline constexpr Register goal_velocity{104, 4, "Goal Velocity"};
inline constexpr Register profile_acceleration{108, 4, "Profile Acceleration"};
inline constexpr Register profile_velocity{112, 4, "Profile Velocity"};
inline constexpr Register goal_position{116, 4, "Goal Position"};
inline constexpr Register realtime_tick{120, 2, "Realtime Tick"};
inline constexpr Register moving{122, 1, "Moving"};
inline constexpr Register moving_status{123, 1, "Moving Status"};
inline constexpr Register present_pwm{124, 2, "Present PWM"};
inline constexpr Register present_current{126, 2, "Present Current"};
inline constexpr Register present_velocity{128, 4, "Present Velocity"};
inline constexpr Register present_position{132, 4, "Present Position"};
inline constexpr Register present_input_voltage{144, 2, "Present Input Voltage"};
inline constexpr Register present_temperature{146, 1, "Present Temperature"};

inline constexpr std::uint16_t eeprom_end = 64;  // addresses below are EEPROM
}  // namespace reg

/// Operating Mode (address 11) values.
enum class OperatingMode : std::uint8_t {
  current = 0,
  velocity = 1,
  position = 3,
  extended_position = 4,
  current_based_position = 5,
  pwm = 16,
};

inline const char* operating_mode_name(std::uint8_t m) noexcept {
  switch (m) {
    case 0: return "current";
    case 1: return "velocity";
    case 3: return "position";
    case 4: return "extended position";
    case 5: return "current-based position";
    case 16: return "PWM";
    default: return "unknown";
  }
}

/// Drive Mode (address 10) bits.
namespace drive_mode_bit {
inline constexpr std::uint8_t reverse = 0x01;     // bit 0: reverse direction (set on the shadow servos)
inline constexpr std::uint8_t time_based = 0x04;  // bit 2: profile velocity/acceleration are times in ms
}  // namespace drive_mode_bit

/// Model numbers answered by Ping.
namespace model {
inline constexpr std::uint16_t xm430_w350 = 1020;
inline constexpr std::uint16_t xl430_w250 = 1060;
inline const char* name(std::uint16_t m) noexcept {
  switch (m) {
    case xm430_w350: return "XM430-W350";
    case xl430_w250: return "XL430-W250";
    default: return "unknown model";
  }
}
}  // namespace model

/// Position ticks: 4096 per turn, 2048 at the joint zero.
inline constexpr double ticks_per_rad = 4096.0 / (2.0 * 3.14159265358979323846);
inline constexpr std::int32_t tick_center = 2048;

}  // namespace clam::robot
