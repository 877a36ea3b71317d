// clam/robot/testing/sim_servo_chain.hpp - a chain of simulated X-series servos answering Dynamixel
// Protocol 2.0 instruction packets as real ones do (Secondary ID shadows, Status Return Level,
// rebooting servos, Sync / Bulk instructions), with no I/O: SimServoBus (sim_servo_bus.hpp) feeds it
// the packets from a pseudo-terminal and sends its replies back. A test double: it logs every goal
// and every instruction packet it receives, so tests check what the servos really got.
#pragma once

#include <clam/core/error.hpp>
#include <clam/robot/arm/wx250s_model.hpp>
#include <clam/robot/errors.hpp>
#include <clam/robot/protocol/control_table.hpp>
#include <clam/robot/protocol/packet.hpp>
#include <clam/robot/testing/sim_servo.hpp>

#include <algorithm>
#include <array>
#include <chrono>
#include <cstdint>
#include <map>
#include <span>
#include <string>
#include <utility>
#include <vector>

namespace clam::robot::testing {

/// One goal as applied (or refused) by a simulated servo.
struct GoalRecord {
  std::chrono::steady_clock::time_point time;
  std::uint8_t instruction;   // Write, Reg Write, Sync Write, Bulk Write
  std::uint8_t addressed_id;  // the ID the packet or sync entry named (2 for a shadow driven via ID 2)
  std::uint8_t servo_id;      // the servo that received it
  std::uint16_t address;      // Goal Position 116, Goal PWM 100, Goal Velocity 104, Goal Current 102
  std::int32_t value;
  bool accepted;              // false if the servo refused it with an error status
};

/// One instruction packet as the simulated bus received it, in order (for checks on what the driver
/// sent first). `address` and `length` are those of Read/Write/Sync/Bulk instructions, else 0.
struct PacketRecord {
  std::chrono::steady_clock::time_point time;
  std::uint8_t instruction;
  std::uint8_t id;
  std::uint16_t address;
  std::uint16_t length;
};

/// Snapshot of a simulated servo for assertions.
struct SimServoState {
  std::uint8_t id = 0, secondary_id = 0, operating_mode = 0, drive_mode = 0, hardware_error = 0;
  bool torque = false, registered = false;
  std::int32_t present_position = 0, goal_position = 0, goal_pwm = 0;
  double min_position_seen = 0, max_position_seen = 0;
};

/// The nine servos of a wx250s at the given joint angles (rad): XM430-W350 on IDs 1-7, XL430-W250
/// on 8-9, shadows 3 and 5 with Secondary ID 2 and 4 and reversed Drive Mode; the gripper has
/// mechanical stops at [gripper_stops_rad].
inline std::vector<SimServoConfig> wx250s_sim_servos(const std::array<double, 6>& arm_rad = {}, double gripper_rad = 0.0,
                                                    std::pair<double, double> gripper_stops_rad = {-0.5, 1.4}) {
  std::vector<SimServoConfig> v;
  for (std::size_t j = 0; j < wx250s_arm_joints.size(); ++j) {
    const auto& js = wx250s_arm_joints[j];
    SimServoConfig c;
    c.id = js.id;
    c.model_number = js.id >= 8 ? model::xl430_w250 : model::xm430_w350;
    c.initial_position = rad_to_ticks(arm_rad[j]);
    v.push_back(c);
    if (js.shadow_id > 0) {
      SimServoConfig s = c;
      s.id = static_cast<std::uint8_t>(js.shadow_id);
      s.secondary_id = js.id;
      s.drive_mode = drive_mode_bit::reverse;
      v.push_back(s);
    }
  }
  SimServoConfig g;
  g.id = wx250s_gripper_joint.id;
  g.model_number = model::xl430_w250;
  g.initial_position = rad_to_ticks(gripper_rad);
  g.max_speed_rad_s = 6.0;
  g.velocity_limit = 265;  // 6.36 rad/s: the register does not slow the simulated gripper
  g.mechanical_stops = std::make_pair(rad_to_ticks(gripper_stops_rad.first), rad_to_ticks(gripper_stops_rad.second));
  v.push_back(g);
  std::sort(v.begin(), v.end(), [](const SimServoConfig& a, const SimServoConfig& b) { return a.id < b.id; });
  return v;
}

/// Not thread-safe: SimServoBus guards it with its mutex.
class SimServoChain {
 public:
  using clock = std::chrono::steady_clock;

  /// One servo of the chain, with what the bus's fault injection needs.
  struct Slot {
    SimServo servo;
    bool unresponsive = false;
    clock::time_point busy_until{};
    std::array<int, 7> faults{};  // pending ReplyFault counts (sim_servo_bus.hpp)
  };
  /// A status packet to send back, from servo `from`.
  struct Reply {
    std::uint8_t from;
    std::vector<std::uint8_t> bytes;
  };

  SimServoChain(const std::vector<SimServoConfig>& servos, std::chrono::milliseconds reboot_time) : reboot_time_(reboot_time) {
    const auto now = clock::now();
    for (const auto& c : servos) {
      for (const auto& s : servos_)
        if (s.servo.id() == c.id) throw clam::ConfigError("SimServoChain: servo ID " + std::to_string(c.id) + " twice");
      servos_.push_back(Slot{SimServo(c, now)});
    }
  }

  Slot& slot(std::uint8_t id) {
    for (auto& s : servos_)
      if (s.servo.id() == id) return s;
    throw clam::ConfigError("SimServoChain: no simulated servo with ID " + std::to_string(id));
  }
  const Slot& slot(std::uint8_t id) const { return const_cast<SimServoChain*>(this)->slot(id); }
  std::vector<Slot>& slots() noexcept { return servos_; }

  /// Move every horn up to `now`.
  void advance(clock::time_point now) {
    for (auto& s : servos_) s.servo.advance(now);
  }

  SimServoState state(std::uint8_t id) const {
    const SimServo& s = slot(id).servo;
    SimServoState st;
    st.id = s.id();
    st.secondary_id = s.secondary_id();
    st.operating_mode = s.operating_mode();
    st.drive_mode = s.drive_mode();
    st.hardware_error = s.hardware_error();
    st.torque = s.torque_enabled();
    st.registered = s.registered();
    st.present_position = s.present_position();
    st.goal_position = s.goal_position();
    st.goal_pwm = s.goal_pwm();
    st.min_position_seen = s.min_position_seen();
    st.max_position_seen = s.max_position_seen();
    return st;
  }
  void reset_position_ranges() {
    for (auto& s : servos_) s.servo.reset_position_range();
  }
  const std::vector<GoalRecord>& goal_log() const noexcept { return goals_; }
  void clear_goal_log() { goals_.clear(); }
  const std::vector<PacketRecord>& packet_log() const noexcept { return packets_log_; }
  void clear_packet_log() { packets_log_.clear(); }
  static constexpr std::size_t packet_log_capacity = 1u << 16;
  std::uint64_t packets_handled() const noexcept { return packets_; }
  std::uint64_t instruction_count(Instruction inst) const {
    auto it = inst_counts_.find(static_cast<std::uint8_t>(inst));
    return it == inst_counts_.end() ? 0 : it->second;
  }

  /// A packet whose CRC failed: the addressed servo (if any, and answering) says so.
  void reply_error(std::uint8_t id, StatusError e, clock::time_point now, std::vector<Reply>& out) {
    if (id > max_unicast_id) return;
    if (Slot* s = primary(id, now)) status(*s, static_cast<std::uint8_t>(e), {}, out);
  }

  /// One instruction packet, as the chain executes it; status packets to send go to `out`.
  void handle(const Packet& p, clock::time_point now, std::vector<Reply>& out) {
    ++packets_;
    ++inst_counts_[p.instruction];
    const std::uint8_t inst = p.instruction;
    const auto& prm = p.params;
    const bool unicast = p.id <= max_unicast_id;
    auto u16 = [&](std::size_t i) { return static_cast<std::uint16_t>(prm[i] | (prm[i + 1] << 8)); };
    if (packets_log_.size() < packet_log_capacity) {
      const bool addressed = inst == static_cast<std::uint8_t>(Instruction::read) || inst == static_cast<std::uint8_t>(Instruction::write) ||
                             inst == static_cast<std::uint8_t>(Instruction::reg_write) || inst == static_cast<std::uint8_t>(Instruction::sync_read) ||
                             inst == static_cast<std::uint8_t>(Instruction::sync_write);
      const bool has_length = inst == static_cast<std::uint8_t>(Instruction::read) || inst == static_cast<std::uint8_t>(Instruction::sync_read) ||
                              inst == static_cast<std::uint8_t>(Instruction::sync_write);
      packets_log_.push_back(PacketRecord{now, inst, p.id, addressed && prm.size() >= 2 ? u16(0) : std::uint16_t{0},
                                          has_length && prm.size() >= 4 ? u16(2) : std::uint16_t{0}});
    }
    switch (static_cast<Instruction>(inst)) {
      case Instruction::ping: {
        std::vector<Slot*> who;
        if (p.id == broadcast_id) {
          for (auto& s : servos_)
            if (!s.unresponsive && now >= s.busy_until) who.push_back(&s);
          std::sort(who.begin(), who.end(), [](Slot* a, Slot* b) { return a->servo.id() < b->servo.id(); });
        } else if (Slot* s = primary(p.id, now)) {
          who.push_back(s);
        }
        for (Slot* s : who) {
          const std::uint8_t d[3] = {static_cast<std::uint8_t>(s->servo.model_number() & 0xFF),
                                     static_cast<std::uint8_t>(s->servo.model_number() >> 8), s->servo.firmware_version()};
          status(*s, 0, d, out);  // Ping is answered whatever the Status Return Level
        }
        return;
      }
      case Instruction::read: {
        Slot* s = unicast ? primary(p.id, now) : nullptr;
        if (!s) return;
        if (prm.size() != 4) return status(*s, static_cast<std::uint8_t>(StatusError::data_length_error), {}, out);
        std::vector<std::uint8_t> data;
        const std::uint8_t e = s->servo.read(u16(0), u16(2), data, now);
        if (s->servo.status_return_level() >= 1) status(*s, e, data, out);
        return;
      }
      case Instruction::write:
      case Instruction::reg_write: {
        const bool reg_w = inst == static_cast<std::uint8_t>(Instruction::reg_write);
        if (prm.size() < 3) {
          if (Slot* s = unicast ? primary(p.id, now) : nullptr)
            status(*s, static_cast<std::uint8_t>(StatusError::data_length_error), {}, out);
          return;
        }
        const std::uint16_t addr = u16(0);
        const std::span<const std::uint8_t> data(prm.data() + 2, prm.size() - 2);
        for (Slot* s : targets(p.id, now)) {
          const std::uint8_t e = reg_w ? s->servo.reg_write(addr, data, now) : s->servo.write(addr, data, now);
          log_goals(inst, p.id, *s, addr, data, e == 0, now);
          // Only the servo addressed by its own ID answers; Secondary-ID servos stay silent.
          if (unicast && s->servo.id() == p.id && s->servo.status_return_level() >= 2) status(*s, e, {}, out);
        }
        return;
      }
      case Instruction::action: {
        for (Slot* s : targets(p.id, now)) {
          const std::uint8_t e = s->servo.action(now);
          if (unicast && s->servo.id() == p.id && s->servo.status_return_level() >= 2) status(*s, e, {}, out);
        }
        return;
      }
      case Instruction::reboot: {
        Slot* s = unicast ? primary(p.id, now) : nullptr;
        if (!s) return;
        status(*s, 0, {}, out);  // the real servo answers, then restarts
        s->servo.reboot(now);
        s->busy_until = now + reboot_time_;
        return;
      }
      case Instruction::sync_read: {
        if (p.id != broadcast_id || prm.size() < 5) return;
        const std::uint16_t addr = u16(0), len = u16(2);
        for (std::size_t i = 4; i < prm.size(); ++i) {
          Slot* s = primary(prm[i], now);
          if (!s || s->servo.status_return_level() < 1) continue;
          std::vector<std::uint8_t> data;
          const std::uint8_t e = s->servo.read(addr, len, data, now);
          status(*s, e, data, out);
        }
        return;
      }
      case Instruction::sync_write: {
        if (p.id != broadcast_id || prm.size() < 4) return;
        const std::uint16_t addr = u16(0), len = u16(2);
        if (len == 0 || (prm.size() - 4) % (1u + len) != 0) return;  // malformed: a servo ignores it
        for (std::size_t i = 4; i < prm.size(); i += 1u + len) {
          const std::uint8_t id = prm[i];
          const std::span<const std::uint8_t> data(prm.data() + i + 1, len);
          if (id > max_unicast_id) continue;
          for (Slot* s : targets(id, now)) {
            const std::uint8_t e = s->servo.write(addr, data, now);
            log_goals(inst, id, *s, addr, data, e == 0, now);
          }
        }
        return;
      }
      case Instruction::bulk_read: {
        if (p.id != broadcast_id || prm.size() % 5 != 0) return;
        for (std::size_t i = 0; i + 5 <= prm.size(); i += 5) {
          Slot* s = primary(prm[i], now);
          if (!s || s->servo.status_return_level() < 1) continue;
          std::vector<std::uint8_t> data;
          const std::uint8_t e = s->servo.read(u16(i + 1), u16(i + 3), data, now);
          status(*s, e, data, out);
        }
        return;
      }
      case Instruction::bulk_write: {
        if (p.id != broadcast_id) return;
        std::size_t i = 0;
        while (i + 5 <= prm.size()) {
          const std::uint8_t id = prm[i];
          const std::uint16_t addr = u16(i + 1), len = u16(i + 3);
          if (i + 5 + len > prm.size()) return;
          const std::span<const std::uint8_t> data(prm.data() + i + 5, len);
          if (id <= max_unicast_id)
            for (Slot* s : targets(id, now)) {
              const std::uint8_t e = s->servo.write(addr, data, now);
              log_goals(inst, id, *s, addr, data, e == 0, now);
            }
          i += 5u + len;
        }
        return;
      }
      case Instruction::status:
        return;  // another device's reply: not for us
      default: {
        if (Slot* s = unicast ? primary(p.id, now) : nullptr)
          status(*s, static_cast<std::uint8_t>(StatusError::instruction_error), {}, out);
        return;
      }
    }
  }

 private:
  // Available = present, answering, not rebooting.
  Slot* primary(std::uint8_t id, clock::time_point now) {
    for (auto& s : servos_)
      if (s.servo.id() == id && !s.unresponsive && now >= s.busy_until) return &s;
    return nullptr;
  }
  std::vector<Slot*> targets(std::uint8_t id, clock::time_point now) {
    std::vector<Slot*> t;
    for (auto& s : servos_) {
      if (s.unresponsive || now < s.busy_until) continue;
      if (id == broadcast_id || s.servo.id() == id || s.servo.secondary_id() == id) t.push_back(&s);
    }
    return t;
  }

  void status(Slot& s, std::uint8_t err, std::span<const std::uint8_t> params, std::vector<Reply>& out) {
    out.push_back(Reply{s.servo.id(), encode_status(s.servo.id(), static_cast<std::uint8_t>(err | s.servo.status_error_bits()), params)});
  }

  void log_goals(std::uint8_t inst, std::uint8_t addressed, Slot& s, std::uint16_t address,
                 std::span<const std::uint8_t> data, bool accepted, clock::time_point now) {
    static constexpr Register goal_regs[] = {reg::goal_position, reg::goal_pwm, reg::goal_velocity, reg::goal_current};
    for (const Register& r : goal_regs) {
      if (r.address < address || r.address + r.size > address + data.size()) continue;
      const std::uint32_t raw = get_le(data.subspan(static_cast<std::size_t>(r.address - address), r.size));
      std::int32_t v = static_cast<std::int32_t>(raw);
      if (r.size == 2) v = static_cast<std::int16_t>(raw & 0xFFFF);
      goals_.push_back(GoalRecord{now, inst, addressed, s.servo.id(), r.address, v, accepted});
    }
  }

  std::chrono::milliseconds reboot_time_;
  std::vector<Slot> servos_;
  std::uint64_t packets_ = 0;
  std::map<std::uint8_t, std::uint64_t> inst_counts_;
  std::vector<GoalRecord> goals_;
  std::vector<PacketRecord> packets_log_;
};

}  // namespace clam::robot::testing
