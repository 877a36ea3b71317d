// clam/robot/testing/sim_servo.hpp - one simulated X-series servo: a control table with the access rules of
// the real one (EEPROM locked while torque is on, read-only items, whole items only, goal inside
// the position limits), and a motion model that moves Present Position toward Goal Position over
// time, honouring the profile roughly (time-based or velocity-based), PWM and velocity modes.
//
// No I/O here: SimServoBus (sim_servo_bus.hpp) puts servos on a pseudo-terminal.
#pragma once

#include <clam/robot/protocol/control_table.hpp>
#include <clam/robot/protocol/packet.hpp>
#include <clam/robot/errors.hpp>

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <optional>
#include <span>
#include <utility>
#include <vector>

namespace clam::robot {

struct SimServoConfig {
  std::uint8_t id = 1;
  std::uint16_t model_number = model::xm430_w350;
  std::uint8_t firmware_version = 45;
  std::uint8_t secondary_id = 255;  // > 252: none
  std::uint8_t drive_mode = 0;
  std::uint8_t operating_mode = static_cast<std::uint8_t>(OperatingMode::position);
  std::int32_t initial_position = tick_center;
  double max_speed_rad_s = 4.8;  // roughly the no-load speed of an XM430-W350 at 12 V
  /// Hard stops (ticks) the horn cannot pass, e.g. the gripper's fingers; none for a free joint.
  std::optional<std::pair<std::int32_t, std::int32_t>> mechanical_stops;
  /// EEPROM limit registers as configured on this servo (factory values by default). A servo set
  /// narrower than the arm's model refuses goals beyond them (Data Limit Error) and moves no faster
  /// than its Velocity Limit.
  std::int32_t min_position_limit = 0;     // Min Position Limit (52), ticks
  std::int32_t max_position_limit = 4095;  // Max Position Limit (48), ticks
  std::uint32_t velocity_limit = 200;      // Velocity Limit (44), 0.229 rpm units
  std::uint32_t pwm_limit = 885;           // PWM Limit (36), 885 = 100 %
  std::uint32_t current_limit = 1193;      // Current Limit (38), 2.69 mA units (XM430 only)
};

class SimServo {
 public:
  using clock = std::chrono::steady_clock;

  SimServo(const SimServoConfig& cfg, clock::time_point now) : cfg_(cfg) {
    factory_defaults();
    set_u8(reg::id, cfg.id);
    set_u8(reg::secondary_id, cfg.secondary_id);
    set_u8(reg::drive_mode, cfg.drive_mode);
    set_u8(reg::operating_mode, cfg.operating_mode);
    pos_ = cfg.initial_position;
    ram_defaults();
    last_ = now;
    reset_position_range();
    update_present();
  }

  std::uint8_t id() const noexcept { return table_[reg::id.address]; }
  std::uint8_t secondary_id() const noexcept { return table_[reg::secondary_id.address]; }
  std::uint16_t model_number() const noexcept { return cfg_.model_number; }
  std::uint8_t firmware_version() const noexcept { return cfg_.firmware_version; }
  std::uint8_t status_return_level() const noexcept { return table_[reg::status_return_level.address]; }
  bool torque_enabled() const noexcept { return table_[reg::torque_enable.address] != 0; }
  std::uint8_t operating_mode() const noexcept { return table_[reg::operating_mode.address]; }
  std::uint8_t drive_mode() const noexcept { return table_[reg::drive_mode.address]; }
  std::uint8_t hardware_error() const noexcept { return table_[reg::hardware_error_status.address]; }
  std::int32_t goal_position() const noexcept { return get_i(reg::goal_position); }
  std::int32_t goal_pwm() const noexcept { return get_i(reg::goal_pwm); }
  std::int32_t present_position() const noexcept { return static_cast<std::int32_t>(std::lround(pos_)); }
  double present_position_exact() const noexcept { return pos_; }
  double present_velocity_ticks() const noexcept { return vel_; }
  bool registered() const noexcept { return pending_.has_value(); }

  /// Error byte of every status packet: the alert bit while a hardware error is latched.
  std::uint8_t status_error_bits() const noexcept { return hardware_error() ? 0x80 : 0x00; }

  /// Latch hardware error bits (fault injection). Errors in the Shutdown mask turn torque off, as on
  /// the real servo; only a reboot clears them.
  void inject_hardware_error(std::uint8_t bits, clock::time_point now) {
    advance(now);
    table_[reg::hardware_error_status.address] |= bits;
    if (bits & table_[reg::shutdown.address]) torque_off();
  }

  /// Force the horn to a position (the arm pushed by hand, or a test setting up a pose).
  void set_present_position(std::int32_t ticks, clock::time_point now) {
    advance(now);
    pos_ = ticks;
    traj_.reset();
    update_present();
  }

  /// A limp servo (broken gear, motor power lost) still answers and still reads Torque Enable = 1,
  /// but its horn no longer follows the goal.
  void set_limp(bool limp, clock::time_point now) {
    advance(now);
    limp_ = limp;
    traj_.reset();
  }
  /// Something outside moves the horn at this speed (rad/s) while it does not hold: limp or torque off.
  void set_external_velocity(double rad_per_s, clock::time_point now) {
    advance(now);
    external_velocity_ = rad_per_s * ticks_per_rad;
  }
  /// Torque off without any instruction (a brown-out reset of the motor driver, say).
  void force_torque_off(clock::time_point now) {
    advance(now);
    torque_off();
    update_present();
  }

  // ---- instructions ------------------------------------------------------------------------------

  /// Read: returns the error number (0 = ok) and fills `out`.
  std::uint8_t read(std::uint16_t address, std::uint16_t length, std::vector<std::uint8_t>& out, clock::time_point now) {
    advance(now);
    out.clear();
    if (length == 0 || static_cast<std::size_t>(address) + length > table_.size())
      return static_cast<std::uint8_t>(StatusError::access_error);
    out.assign(table_.begin() + address, table_.begin() + address + length);
    return 0;
  }

  /// Write: checks every rule, applies atomically (all or nothing), returns the error number.
  std::uint8_t write(std::uint16_t address, std::span<const std::uint8_t> data, clock::time_point now) {
    advance(now);
    if (const std::uint8_t e = check_write(address, data)) return e;
    apply_write(address, data, now);
    return 0;
  }

  std::uint8_t reg_write(std::uint16_t address, std::span<const std::uint8_t> data, clock::time_point now) {
    advance(now);
    if (const std::uint8_t e = check_write(address, data)) return e;
    pending_ = Pending{address, std::vector<std::uint8_t>(data.begin(), data.end())};
    table_[reg::registered_instruction.address] = 1;
    return 0;
  }

  std::uint8_t action(clock::time_point now) {
    advance(now);
    if (!pending_) return static_cast<std::uint8_t>(StatusError::instruction_error);  // Action without Reg Write
    Pending p = std::move(*pending_);
    pending_.reset();
    table_[reg::registered_instruction.address] = 0;
    if (const std::uint8_t e = check_write(p.address, p.data)) return e;  // rules may have changed meanwhile
    apply_write(p.address, p.data, now);
    return 0;
  }

  /// Reboot: RAM back to defaults (torque off), hardware error cleared, EEPROM kept.
  void reboot(clock::time_point now) {
    advance(now);
    table_[reg::hardware_error_status.address] = 0;
    pending_.reset();
    ram_defaults();
    update_present();
  }

  /// Move the simulated horn up to `now`.
  void advance(clock::time_point now) {
    if (now <= last_) return;
    const double dt = std::chrono::duration<double>(now - last_).count();
    last_ = now;
    const double prev = pos_;
    const double vmax = max_speed_ticks();
    const std::uint8_t mode = operating_mode();
    if (!torque_enabled() || limp_) {
      traj_.reset();
      pos_ += external_velocity_ * dt;  // not holding: whatever pushes it moves it
    } else if (mode == static_cast<std::uint8_t>(OperatingMode::pwm)) {
      const double limit = std::max<std::int32_t>(1, get_i(reg::pwm_limit));
      pos_ += std::clamp(get_i(reg::goal_pwm) / limit, -1.0, 1.0) * vmax * dt;
    } else if (mode == static_cast<std::uint8_t>(OperatingMode::velocity)) {
      pos_ += std::clamp(velocity_units_to_ticks(get_i(reg::goal_velocity)), -vmax, vmax) * dt;
    } else if (mode == static_cast<std::uint8_t>(OperatingMode::current)) {
      // no load model: current mode holds still in the simulation
    } else if (traj_) {
      const double t = std::chrono::duration<double>(now - traj_->t0).count();
      const double s = traj_->duration <= 0 ? 1.0 : std::clamp(t / traj_->duration, 0.0, 1.0);
      const double smooth = s * s * (3.0 - 2.0 * s);  // zero velocity at both ends, like a profile
      pos_ = traj_->from + (traj_->to - traj_->from) * smooth;
      if (s >= 1.0) traj_.reset();
    }
    if (cfg_.mechanical_stops) pos_ = std::clamp<double>(pos_, cfg_.mechanical_stops->first, cfg_.mechanical_stops->second);
    vel_ = (pos_ - prev) / dt;
    min_seen_ = std::min(min_seen_, pos_);
    max_seen_ = std::max(max_seen_, pos_);
    update_present();
  }

  double min_position_seen() const noexcept { return min_seen_; }
  double max_position_seen() const noexcept { return max_seen_; }
  void reset_position_range() noexcept { min_seen_ = max_seen_ = pos_; }

 private:
  struct Item {
    std::uint16_t address;
    std::uint8_t size;
    bool writable;
  };
  struct Trajectory {
    double from, to;
    clock::time_point t0;
    double duration;
  };
  struct Pending {
    std::uint16_t address;
    std::vector<std::uint8_t> data;
  };

  bool is_xl() const noexcept { return cfg_.model_number == model::xl430_w250; }

  // The X-series items the simulation knows; bytes outside any item are undefined (Access Error).
  std::optional<Item> item_at(std::uint16_t addr) const {
    static constexpr Item items[] = {
        {0, 2, false},  {2, 4, false},  {6, 1, false},  {7, 1, true},    {8, 1, true},    {9, 1, true},
        {10, 1, true},  {11, 1, true},  {12, 1, true},  {13, 1, true},   {20, 4, true},   {24, 4, true},
        {31, 1, true},  {32, 2, true},  {34, 2, true},  {36, 2, true},   {38, 2, true},   {44, 4, true},
        {48, 4, true},  {52, 4, true},  {63, 1, true},  {64, 1, true},   {65, 1, true},   {68, 1, true},
        {69, 1, false}, {70, 1, false}, {76, 2, true},  {78, 2, true},   {80, 2, true},   {82, 2, true},
        {84, 2, true},  {88, 2, true},  {90, 2, true},  {98, 1, true},   {100, 2, true},  {102, 2, true},
        {104, 4, true}, {108, 4, true}, {112, 4, true}, {116, 4, true},  {120, 2, false}, {122, 1, false},
        {123, 1, false}, {124, 2, false}, {126, 2, false}, {128, 4, false}, {132, 4, false}, {136, 4, false},
        {140, 4, false}, {144, 2, false}, {146, 1, false}};
    for (const Item& it : items) {
      if (addr < it.address || addr >= it.address + it.size) continue;
      // The XL430 has no current sensing: no Current Limit, no Goal Current.
      if (is_xl() && (it.address == 38 || it.address == 102)) return std::nullopt;
      return it;
    }
    return std::nullopt;
  }

  std::uint8_t check_write(std::uint16_t address, std::span<const std::uint8_t> data) const {
    using E = StatusError;
    if (data.empty() || static_cast<std::size_t>(address) + data.size() > table_.size())
      return static_cast<std::uint8_t>(E::access_error);
    std::uint16_t a = address;
    const std::uint16_t end = static_cast<std::uint16_t>(address + data.size());
    while (a < end) {
      const auto it = item_at(a);
      if (!it || !it->writable) return static_cast<std::uint8_t>(E::access_error);
      if (it->address != a || a + it->size > end) return static_cast<std::uint8_t>(E::data_length_error);
      if (a < reg::eeprom_end && torque_enabled()) return static_cast<std::uint8_t>(E::access_error);  // ROM lock
      const std::uint32_t raw = get_le(data.subspan(static_cast<std::size_t>(a - address), it->size));
      if (const std::uint8_t e = check_value(a, raw, data, address)) return e;
      a = static_cast<std::uint16_t>(a + it->size);
    }
    return 0;
  }

  std::uint8_t check_value(std::uint16_t a, std::uint32_t raw, std::span<const std::uint8_t> data,
                           std::uint16_t start) const {
    using E = StatusError;
    // Values written in the same packet take effect together: look up a mode in the packet first.
    auto value_in_packet_or_table = [&](const Register& r) -> std::int32_t {
      if (r.address >= start && r.address + r.size <= start + data.size())
        return sign_extend_local(get_le(data.subspan(static_cast<std::size_t>(r.address - start), r.size)), r.size);
      return get_i(r);
    };
    switch (a) {
      case 11: {
        const bool ok = raw == 1 || raw == 3 || raw == 4 || raw == 16 || (!is_xl() && (raw == 0 || raw == 5));
        return ok ? 0 : static_cast<std::uint8_t>(E::data_range_error);
      }
      case 64:
        if (raw > 1) return static_cast<std::uint8_t>(E::data_range_error);
        if (raw == 1 && hardware_error()) return static_cast<std::uint8_t>(E::result_fail);  // reboot first
        return 0;
      case 7:
      case 12:
        return raw <= 252 || (a == 12 && raw == 255) ? 0 : static_cast<std::uint8_t>(E::data_range_error);
      case 100: {
        const std::int32_t v = sign_extend_local(raw, 2);
        const std::int32_t lim = value_in_packet_or_table(reg::pwm_limit);
        return std::abs(v) <= lim ? 0 : static_cast<std::uint8_t>(E::data_limit_error);
      }
      case 116: {
        const std::int32_t mode = value_in_packet_or_table(reg::operating_mode);
        const std::int32_t v = static_cast<std::int32_t>(raw);
        if (mode == 3 || mode == 5) {
          if (v < get_i(reg::min_position_limit) || v > get_i(reg::max_position_limit))
            return static_cast<std::uint8_t>(E::data_limit_error);
        } else if (mode == 4) {
          if (v < -1'048'575 || v > 1'048'575) return static_cast<std::uint8_t>(E::data_limit_error);
        }
        return 0;
      }
      default:
        return 0;
    }
  }

  void apply_write(std::uint16_t address, std::span<const std::uint8_t> data, clock::time_point now) {
    const bool torque_before = torque_enabled();
    std::copy(data.begin(), data.end(), table_.begin() + address);
    const auto touches = [&](const Register& r) {
      return address < r.address + r.size && r.address < address + data.size();
    };
    if (touches(reg::torque_enable)) {
      if (!torque_enabled()) {
        torque_off();
      } else if (!torque_before) {
        start_trajectory(now);  // torque on: drive to the goal register as it stands
      }
    }
    if (touches(reg::goal_position) && torque_enabled()) start_trajectory(now);
  }

  void start_trajectory(clock::time_point now) {
    const std::uint8_t mode = operating_mode();
    if (mode != 3 && mode != 4 && mode != 5) return;
    const double from = pos_;
    const double to = goal_position();
    const double vmax = max_speed_ticks();
    const double dist = std::abs(to - from);
    double duration = dist / vmax;  // fastest possible
    const std::int32_t pv = get_i(reg::profile_velocity);
    if (drive_mode() & drive_mode_bit::time_based) {
      duration = std::max(duration, pv / 1000.0);  // Profile Velocity = time to reach the goal, ms
    } else if (pv > 0) {
      duration = std::max(duration, dist / std::max(1e-9, velocity_units_to_ticks(pv)));
    }
    traj_ = Trajectory{from, to, now, duration};
  }

  void torque_off() {
    table_[reg::torque_enable.address] = 0;
    traj_.reset();
    vel_ = 0;
  }

  static double velocity_units_to_ticks(std::int32_t v) {
    return v * 0.229 / 60.0 * 4096.0;  // 0.229 rpm per unit
  }
  /// Top speed in ticks/s: the motor's, or the Velocity Limit register if that is lower.
  double max_speed_ticks() const {
    return std::min(cfg_.max_speed_rad_s * ticks_per_rad, velocity_units_to_ticks(get_i(reg::velocity_limit)));
  }

  void factory_defaults() {
    table_.fill(0);
    set_le(reg::model_number, cfg_.model_number);
    set_u8(reg::firmware_version, cfg_.firmware_version);
    set_u8(reg::baud_rate, 3);           // 1 Mbps
    set_u8(reg::return_delay_time, 0);
    set_u8(reg::protocol_type, 2);
    set_le(reg::moving_threshold, 10);
    set_u8(reg::temperature_limit, 80);
    set_le(reg::max_voltage_limit, 160);
    set_le(reg::min_voltage_limit, 95);
    set_le(reg::pwm_limit, cfg_.pwm_limit);
    if (!is_xl()) set_le(reg::current_limit, cfg_.current_limit);
    set_le(reg::velocity_limit, cfg_.velocity_limit);
    set_le(reg::max_position_limit, static_cast<std::uint32_t>(cfg_.max_position_limit));
    set_le(reg::min_position_limit, static_cast<std::uint32_t>(cfg_.min_position_limit));
    set_u8(reg::shutdown, 0x34);  // overheating, electrical shock, overload
  }

  void ram_defaults() {
    for (std::size_t a = reg::eeprom_end; a < table_.size(); ++a)
      if (a != reg::hardware_error_status.address) table_[a] = 0;
    set_u8(reg::status_return_level, 2);
    set_le(reg::position_p_gain, 640);
    set_le(reg::goal_position, static_cast<std::uint32_t>(present_position()));
    traj_.reset();
    vel_ = 0;
  }

  void update_present() {
    set_le(reg::present_position, static_cast<std::uint32_t>(present_position()));
    const double rpm_units = vel_ / 4096.0 * 60.0 / 0.229;
    set_le(reg::present_velocity, static_cast<std::uint32_t>(static_cast<std::int32_t>(std::lround(rpm_units))));
    const bool moving = torque_enabled() && (traj_.has_value() || std::abs(vel_) > 1.0);
    set_u8(reg::moving, moving ? 1 : 0);
    set_le(reg::present_input_voltage, 120);
    set_u8(reg::present_temperature, 32);
  }

  static std::int32_t sign_extend_local(std::uint32_t raw, std::size_t size) {
    if (size >= 4) return static_cast<std::int32_t>(raw);
    const std::uint32_t sign = 1u << (8 * size - 1), mask = (1u << (8 * size)) - 1;
    return static_cast<std::int32_t>((raw & mask) ^ sign) - static_cast<std::int32_t>(sign);
  }
  std::int32_t get_i(const Register& r) const {
    return sign_extend_local(get_le(std::span(table_).subspan(r.address, r.size)), r.size);
  }
  void set_le(const Register& r, std::uint32_t v) {
    for (std::size_t i = 0; i < r.size; ++i) table_[r.address + i] = static_cast<std::uint8_t>((v >> (8 * i)) & 0xFF);
  }
  void set_u8(const Register& r, std::uint8_t v) { table_[r.address] = v; }

  SimServoConfig cfg_;
  std::array<std::uint8_t, 256> table_{};
  double pos_ = tick_center;
  double vel_ = 0;
  double min_seen_ = 1e300, max_seen_ = -1e300;
  std::optional<Trajectory> traj_;
  std::optional<Pending> pending_;
  bool limp_ = false;
  double external_velocity_ = 0;  // ticks/s
  clock::time_point last_{};
};

}  // namespace clam::robot
