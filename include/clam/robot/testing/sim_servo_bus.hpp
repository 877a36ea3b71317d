// clam/robot/testing/sim_servo_bus.hpp - a simulated Dynamixel bus on a pseudo-terminal.
//
// A test double for the arm: a background thread owns the master side of a pty and speaks Protocol
// 2.0 like a chain of real servos (SimServoChain, sim_servo_chain.hpp); the driver opens the slave
// side (device_path()) with the real SerialPort, so tests exercise termios, poll() time-outs and
// split reads for real.
//
// Fault injection: dropped, delayed, corrupted, truncated, wrong-ID, garbage-prefixed or split
// replies; unresponsive, limp, pushed or self-disabled servos; latched hardware errors; narrower
// limit registers (SimServoConfig); a stalled line; a bus that disappears. Every goal written
// (position, PWM, velocity) and every instruction packet is logged on the simulator's side, so
// tests can prove that nothing beyond the limits was ever sent, whatever the driver believes.
#pragma once

#include <clam/robot/protocol/decoder.hpp>
#include <clam/robot/protocol/packet.hpp>
#include <clam/robot/errors.hpp>
#include <clam/robot/testing/sim_servo.hpp>
#include <clam/robot/testing/sim_servo_chain.hpp>
#include <clam/robot/arm/wx250s_model.hpp>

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

namespace clam::robot::testing {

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

struct SimServoBusOptions {
  std::chrono::milliseconds reboot_time{30};    // a rebooting servo ignores the bus this long
  std::chrono::milliseconds fault_delay{60};    // ReplyFault::delay
  std::chrono::microseconds split_pause{300};   // ReplyFault::split, between pieces
};

class SimServoBus {
 public:
  using clock = std::chrono::steady_clock;

  explicit SimServoBus(const std::vector<SimServoConfig>& servos, SimServoBusOptions options = {})
      : opt_(options), chain_(servos, options.reboot_time) {
    open_pty();
    thread_ = std::thread([this] { run(); });
  }

  /// The nine servos of a wx250s (sim_servo_chain.hpp).
  static std::vector<SimServoConfig> wx250s_servos(const std::array<double, 6>& arm_rad = {}, double gripper_rad = 0.0,
                                                   std::pair<double, double> gripper_stops_rad = {-0.5, 1.4}) {
    return wx250s_sim_servos(arm_rad, gripper_rad, gripper_stops_rad);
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
    chain_.slot(id).faults[static_cast<int>(fault)] += count;
  }
  void set_random_faults(const RandomFaults& f) {
    std::lock_guard lk(m_);
    random_ = f;
    rng_.seed(f.seed);
  }
  /// Latch Hardware Error Status bits on a servo (torque goes off for bits in its Shutdown mask).
  void set_hardware_error(std::uint8_t id, std::uint8_t bits) {
    std::lock_guard lk(m_);
    chain_.slot(id).servo.inject_hardware_error(bits, clock::now());
  }
  /// A servo that neither executes nor answers anything (unplugged cable).
  void set_unresponsive(std::uint8_t id, bool unresponsive) {
    std::lock_guard lk(m_);
    chain_.slot(id).unresponsive = unresponsive;
  }
  void set_present_position(std::uint8_t id, std::int32_t ticks) {
    std::lock_guard lk(m_);
    chain_.slot(id).servo.set_present_position(ticks, clock::now());
  }
  /// The servo goes limp (answers, reads torque on, but no longer follows its goal); with push(),
  /// something moves it meanwhile.
  void set_limp(std::uint8_t id, bool limp) {
    std::lock_guard lk(m_);
    chain_.slot(id).servo.set_limp(limp, clock::now());
  }
  /// Move the horn at `rad_per_s` whenever it does not hold (limp or torque off): a hand pushing.
  void push(std::uint8_t id, double rad_per_s) {
    std::lock_guard lk(m_);
    chain_.slot(id).servo.set_external_velocity(rad_per_s, clock::now());
  }
  /// The servo turns its torque off by itself, with no alert (a brown-out of its motor driver).
  void force_torque_off(std::uint8_t id) {
    std::lock_guard lk(m_);
    chain_.slot(id).servo.force_torque_off(clock::now());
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
    return chain_.goal_log();
  }
  void clear_goal_log() {
    std::lock_guard lk(m_);
    chain_.clear_goal_log();
  }
  /// The instruction packets received (the first SimServoChain::packet_log_capacity after the last clear).
  std::vector<PacketRecord> packet_log() const {
    std::lock_guard lk(m_);
    return chain_.packet_log();
  }
  void clear_packet_log() {
    std::lock_guard lk(m_);
    chain_.clear_packet_log();
  }
  SimServoState state(std::uint8_t id) const {
    std::lock_guard lk(m_);
    return chain_.state(id);
  }
  void reset_position_ranges() {
    std::lock_guard lk(m_);
    chain_.reset_position_ranges();
  }
  std::uint64_t packets_handled() const {
    std::lock_guard lk(m_);
    return chain_.packets_handled();
  }
  std::uint64_t bad_packets() const { return bad_packets_.load(); }
  /// Number of instruction packets seen per instruction byte.
  std::uint64_t instruction_count(Instruction inst) const {
    std::lock_guard lk(m_);
    return chain_.instruction_count(inst);
  }

 private:
  using Slot = SimServoChain::Slot;
  using Reply = SimServoChain::Reply;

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
        chain_.advance(now);
        if (now < stall_until_) decoder.clear();  // a dead line: what was sent is lost
        for (;;) {
          std::optional<Packet> pkt;
          try {
            pkt = decoder.next();
          } catch (const CrcError& e) {
            ++bad_packets_;
            chain_.reply_error(e.id(), StatusError::crc_error, now, replies);
            continue;
          } catch (const ProtocolError&) {
            ++bad_packets_;
            continue;
          }
          if (!pkt) break;
          chain_.handle(*pkt, now, replies);
        }
      }
      for (auto& rep : replies) send(rep);
    }
  }

  // Apply the fault plan of the replying servo, then write.
  void send(Reply& rep) {
    std::vector<std::uint8_t> bytes = std::move(rep.bytes);
    bool split = false, delay = false;
    {
      std::lock_guard lk(m_);
      Slot* s = nullptr;
      for (auto& x : chain_.slots())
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
  SimServoChain chain_;
  std::string path_;
  int master_ = -1, keepalive_ = -1;
  std::mutex fd_m_;
  mutable std::mutex m_;
  std::thread thread_;
  std::atomic<bool> stop_{false};
  std::atomic<std::uint64_t> bad_packets_{0};
  clock::time_point stall_until_{};
  RandomFaults random_;
  std::mt19937_64 rng_{1};
};

}  // namespace clam::robot::testing
