// clam/robot/sim_servo_bus.hpp - a simulated Dynamixel bus on a pseudo-terminal.
//
// A background thread owns the master side of a pty and speaks Protocol 2.0 like a chain of real
// servos (Secondary ID shadows included); the driver opens the slave side (device_path()) with the
// real SerialPort, so tests exercise termios, poll() time-outs and split reads for real.
//
// Fault injection: dropped, delayed, corrupted, truncated, wrong-ID, garbage-prefixed or split
// replies; unresponsive servos; latched hardware errors; a bus that disappears. Every goal written
// (position, PWM, velocity) is logged on the simulator's side, so tests can prove that nothing
// beyond the limits was ever sent, whatever the driver believes it sent.
#pragma once

#include <clam/robot/dynamixel_decoder.hpp>
#include <clam/robot/dynamixel_packet.hpp>
#include <clam/robot/errors.hpp>
#include <clam/robot/sim_servo.hpp>
#include <clam/robot/wx250s_model.hpp>

#include <algorithm>
#include <atomic>
#include <cerrno>
#include <chrono>
#include <cstdint>
#include <map>
#include <mutex>
#include <random>
#include <span>
#include <string>
#include <thread>
#include <vector>

#include <fcntl.h>
#include <poll.h>
#include <stdlib.h>
#include <termios.h>
#include <unistd.h>

namespace clam::robot {

enum class ReplyFault {
  drop,            // no reply at all
  delay,           // reply late (after the driver's time-out)
  corrupt,         // one bit flipped: CRC mismatch
  truncate,        // only the first half of the packet
  wrong_id,        // a valid packet from another ID
  garbage_prefix,  // noise bytes (including FF / FD) before the packet
  split,           // the packet written in 1-3 byte pieces with pauses
};

inline const char* reply_fault_name(ReplyFault f) noexcept {
  switch (f) {
    case ReplyFault::drop: return "drop";
    case ReplyFault::delay: return "delay";
    case ReplyFault::corrupt: return "corrupt";
    case ReplyFault::truncate: return "truncate";
    case ReplyFault::wrong_id: return "wrong_id";
    case ReplyFault::garbage_prefix: return "garbage_prefix";
    case ReplyFault::split: return "split";
  }
  return "?";
}

/// Probability per reply of each random fault (a noisy line), seeded for reproducibility.
struct RandomFaults {
  double drop = 0, corrupt = 0, garbage_prefix = 0, split = 0;
  std::uint64_t seed = 1;
};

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

struct SimServoBusOptions {
  std::chrono::milliseconds reboot_time{30};    // a rebooting servo ignores the bus this long
  std::chrono::milliseconds fault_delay{60};    // ReplyFault::delay
  std::chrono::microseconds split_pause{300};   // ReplyFault::split, between pieces
};

class SimServoBus {
 public:
  using clock = std::chrono::steady_clock;

  explicit SimServoBus(const std::vector<SimServoConfig>& servos, SimServoBusOptions options = {}) : opt_(options) {
    const auto now = clock::now();
    for (const auto& c : servos) {
      for (const auto& s : servos_)
        if (s.servo.id() == c.id) throw std::invalid_argument("SimServoBus: servo ID " + std::to_string(c.id) + " twice");
      servos_.push_back(Slot{SimServo(c, now)});
    }
    open_pty();
    thread_ = std::thread([this] { run(); });
  }

  /// The nine servos of a wx250s at the given joint angles (rad): XM430-W350 on IDs 1-7, XL430-W250
  /// on 8-9, shadows 3 and 5 with Secondary ID 2 and 4 and reversed Drive Mode; the gripper has
  /// mechanical stops at [gripper_stops_rad].
  static std::vector<SimServoConfig> wx250s_servos(const std::array<double, 6>& arm_rad = {},
                                                   double gripper_rad = 0.0,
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

  SimServoBus(const SimServoBus&) = delete;
  SimServoBus& operator=(const SimServoBus&) = delete;
  ~SimServoBus() {
    stop_.store(true);
    if (thread_.joinable()) thread_.join();
    close_fds();
  }

  /// Path of the slave side: open it with SerialPort.
  const std::string& device_path() const noexcept { return path_; }

  // ---- fault injection ---------------------------------------------------------------------------

  /// The next `count` replies from servo `id` suffer `fault`.
  void inject(std::uint8_t id, ReplyFault fault, int count = 1) {
    std::lock_guard lk(m_);
    slot(id).faults[static_cast<int>(fault)] += count;
  }
  void set_random_faults(const RandomFaults& f) {
    std::lock_guard lk(m_);
    random_ = f;
    rng_.seed(f.seed);
  }
  /// Latch Hardware Error Status bits on a servo (torque goes off for bits in its Shutdown mask).
  void set_hardware_error(std::uint8_t id, std::uint8_t bits) {
    std::lock_guard lk(m_);
    slot(id).servo.inject_hardware_error(bits, clock::now());
  }
  /// A servo that neither executes nor answers anything (unplugged cable).
  void set_unresponsive(std::uint8_t id, bool unresponsive) {
    std::lock_guard lk(m_);
    slot(id).unresponsive = unresponsive;
  }
  void set_present_position(std::uint8_t id, std::int32_t ticks) {
    std::lock_guard lk(m_);
    slot(id).servo.set_present_position(ticks, clock::now());
  }
  /// The servo goes limp (answers, reads torque on, but no longer follows its goal); with push(),
  /// something moves it meanwhile.
  void set_limp(std::uint8_t id, bool limp) {
    std::lock_guard lk(m_);
    slot(id).servo.set_limp(limp, clock::now());
  }
  /// Move the horn at `rad_per_s` whenever it does not hold (limp or torque off): a hand pushing.
  void push(std::uint8_t id, double rad_per_s) {
    std::lock_guard lk(m_);
    slot(id).servo.set_external_velocity(rad_per_s, clock::now());
  }
  /// The servo turns its torque off by itself, with no alert (a brown-out of its motor driver).
  void force_torque_off(std::uint8_t id) {
    std::lock_guard lk(m_);
    slot(id).servo.force_torque_off(clock::now());
  }
  /// The line goes dead for `duration`: every byte in either direction is lost (a USB stall).
  void stall(std::chrono::milliseconds duration) {
    std::lock_guard lk(m_);
    stall_until_ = clock::now() + duration;
  }
  /// The bus vanishes (USB adapter unplugged): the master side is closed.
  void disconnect() {
    stop_.store(true);
    if (thread_.joinable()) thread_.join();
    close_fds();
  }

  // ---- inspection ---------------------------------------------------------------------------------

  std::vector<GoalRecord> goal_log() const {
    std::lock_guard lk(m_);
    return goals_;
  }
  void clear_goal_log() {
    std::lock_guard lk(m_);
    goals_.clear();
  }
  /// The instruction packets received (the first `packet_log_capacity` after the last clear).
  std::vector<PacketRecord> packet_log() const {
    std::lock_guard lk(m_);
    return packets_log_;
  }
  void clear_packet_log() {
    std::lock_guard lk(m_);
    packets_log_.clear();
  }
  static constexpr std::size_t packet_log_capacity = 1u << 16;
  SimServoState state(std::uint8_t id) const {
    std::lock_guard lk(m_);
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
    std::lock_guard lk(m_);
    for (auto& s : servos_) s.servo.reset_position_range();
  }
  std::uint64_t packets_handled() const { return packets_.load(); }
  std::uint64_t bad_packets() const { return bad_packets_.load(); }
  /// Number of instruction packets seen per instruction byte.
  std::uint64_t instruction_count(Instruction inst) const {
    std::lock_guard lk(m_);
    auto it = inst_counts_.find(static_cast<std::uint8_t>(inst));
    return it == inst_counts_.end() ? 0 : it->second;
  }

 private:
  struct Slot {
    SimServo servo;
    bool unresponsive = false;
    clock::time_point busy_until{};
    std::array<int, 7> faults{};
  };
  struct Reply {
    std::uint8_t from;
    std::vector<std::uint8_t> bytes;
  };

  Slot& slot(std::uint8_t id) {
    for (auto& s : servos_)
      if (s.servo.id() == id) return s;
    throw std::invalid_argument("SimServoBus: no simulated servo with ID " + std::to_string(id));
  }
  const Slot& slot(std::uint8_t id) const { return const_cast<SimServoBus*>(this)->slot(id); }

  void open_pty() {
    master_ = ::posix_openpt(O_RDWR | O_NOCTTY);
    if (master_ < 0) throw SerialPortError("pty", "posix_openpt failed", errno);
    char name[128];
    if (::grantpt(master_) != 0 || ::unlockpt(master_) != 0 || ::ptsname_r(master_, name, sizeof name) != 0) {
      const int e = errno;
      close_fds();
      throw SerialPortError("pty", "grantpt/unlockpt/ptsname failed", e);
    }
    path_ = name;
    // Hold the slave open ourselves: the line discipline is set to raw before the driver opens it
    // (no echo of the first packets) and the master never sees EIO while the driver reconnects.
    keepalive_ = ::open(path_.c_str(), O_RDWR | O_NOCTTY | O_CLOEXEC);
    if (keepalive_ < 0) {
      const int e = errno;
      close_fds();
      throw SerialPortError(path_, "open of the pty slave failed", e);
    }
    termios tio{};
    if (::tcgetattr(keepalive_, &tio) == 0) {
      ::cfmakeraw(&tio);
      ::tcsetattr(keepalive_, TCSANOW, &tio);
    }
    ::fcntl(master_, F_SETFL, ::fcntl(master_, F_GETFL) | O_NONBLOCK);
    ::fcntl(master_, F_SETFD, FD_CLOEXEC);
  }

  void close_fds() {
    std::lock_guard lk(fd_m_);
    if (master_ >= 0) ::close(master_);
    if (keepalive_ >= 0) ::close(keepalive_);
    master_ = keepalive_ = -1;
  }

  void run() {
    PacketDecoder decoder(1024);
    std::array<std::uint8_t, 512> buf{};
    std::vector<Reply> replies;
    while (!stop_.load()) {
      pollfd p{master_, POLLIN, 0};
      const int r = ::poll(&p, 1, 1);
      if (r > 0 && (p.revents & POLLIN)) {
        const ssize_t n = ::read(master_, buf.data(), buf.size());
        if (n > 0) decoder.feed(std::span(buf).first(static_cast<std::size_t>(n)));
      }
      replies.clear();
      {
        std::lock_guard lk(m_);
        const auto now = clock::now();
        for (auto& s : servos_) s.servo.advance(now);
        if (now < stall_until_) decoder.clear();  // a dead line: what was sent is lost
        for (;;) {
          std::optional<Packet> pkt;
          try {
            pkt = decoder.next();
          } catch (const CrcError& e) {
            ++bad_packets_;
            reply_error(e.id(), StatusError::crc_error, now, replies);
            continue;
          } catch (const ProtocolError&) {
            ++bad_packets_;
            continue;
          }
          if (!pkt) break;
          handle(*pkt, now, replies);
        }
      }
      for (auto& rep : replies) send(rep);
    }
  }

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

  void reply_error(std::uint8_t id, StatusError e, clock::time_point now, std::vector<Reply>& out) {
    if (id > max_unicast_id) return;
    if (Slot* s = primary(id, now)) status(*s, static_cast<std::uint8_t>(e), {}, out);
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
        s->busy_until = now + opt_.reboot_time;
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

  // Apply the fault plan of the replying servo, then write.
  void send(Reply& rep) {
    std::vector<std::uint8_t> bytes = std::move(rep.bytes);
    bool split = false, delay = false;
    {
      std::lock_guard lk(m_);
      Slot* s = nullptr;
      for (auto& x : servos_)
        if (x.servo.id() == rep.from) s = &x;
      auto take = [&](ReplyFault f) {
        if (!s || s->faults[static_cast<int>(f)] <= 0) return false;
        --s->faults[static_cast<int>(f)];
        return true;
      };
      std::uniform_real_distribution<double> u(0.0, 1.0);
      if (clock::now() < stall_until_) return;  // the line is dead
      if (take(ReplyFault::drop) || (random_.drop > 0 && u(rng_) < random_.drop)) return;
      delay = take(ReplyFault::delay);
      if (take(ReplyFault::wrong_id)) {
        Packet p = decode_packet(bytes);
        bytes = encode_packet(static_cast<std::uint8_t>(p.id == max_unicast_id ? 1 : p.id + 1), p.instruction, p.params);
      }
      if (take(ReplyFault::corrupt) || (random_.corrupt > 0 && u(rng_) < random_.corrupt)) {
        std::uniform_int_distribution<std::size_t> at(4, bytes.size() - 1);
        bytes[at(rng_)] ^= static_cast<std::uint8_t>(1u << std::uniform_int_distribution<int>(0, 7)(rng_));
      }
      if (take(ReplyFault::truncate)) bytes.resize(bytes.size() / 2);
      if (take(ReplyFault::garbage_prefix) || (random_.garbage_prefix > 0 && u(rng_) < random_.garbage_prefix)) {
        std::vector<std::uint8_t> g = {0x00, 0xFF, 0xFF, 0xFD, 0x55, 0xFF};
        const int extra = std::uniform_int_distribution<int>(0, 8)(rng_);
        for (int i = 0; i < extra; ++i) g.push_back(static_cast<std::uint8_t>(std::uniform_int_distribution<int>(0, 255)(rng_)));
        bytes.insert(bytes.begin(), g.begin(), g.end());
      }
      split = take(ReplyFault::split) || (random_.split > 0 && u(rng_) < random_.split);
    }
    if (delay) std::this_thread::sleep_for(opt_.fault_delay);
    if (!split) {
      write_all(bytes);
      return;
    }
    for (std::size_t i = 0; i < bytes.size();) {
      const std::size_t n = std::min<std::size_t>(bytes.size() - i, 1 + (i % 3));
      write_all(std::span(bytes).subspan(i, n));
      i += n;
      std::this_thread::sleep_for(opt_.split_pause);
    }
  }

  void write_all(std::span<const std::uint8_t> b) {
    std::size_t done = 0;
    int spins = 0;
    while (done < b.size() && !stop_.load() && spins < 1000) {
      const ssize_t n = ::write(master_, b.data() + done, b.size() - done);
      if (n > 0) {
        done += static_cast<std::size_t>(n);
        continue;
      }
      if (n < 0 && errno != EAGAIN && errno != EINTR) return;  // nobody listening: the bytes are lost
      ++spins;
      pollfd p{master_, POLLOUT, 0};
      ::poll(&p, 1, 1);
    }
  }

  SimServoBusOptions opt_;
  std::vector<Slot> servos_;
  std::string path_;
  int master_ = -1, keepalive_ = -1;
  std::mutex fd_m_;
  mutable std::mutex m_;
  std::thread thread_;
  std::atomic<bool> stop_{false};
  std::atomic<std::uint64_t> packets_{0}, bad_packets_{0};
  std::map<std::uint8_t, std::uint64_t> inst_counts_;
  std::vector<GoalRecord> goals_;
  std::vector<PacketRecord> packets_log_;
  clock::time_point stall_until_{};
  RandomFaults random_;
  std::mt19937_64 rng_{1};
};

}  // namespace clam::robot
