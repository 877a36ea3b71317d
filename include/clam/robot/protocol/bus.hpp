// clam/robot/protocol/bus.hpp - a Dynamixel Protocol 2.0 bus client over any Transport.
//
// One request, then its status packet(s); failed transactions (CRC error, time-out, reply from the
// wrong ID, malformed bytes, or the servo reporting that *our* packet had a bad CRC) are retried a
// configurable number of times after letting the line go quiet, so a stale reply from a failed
// attempt is never taken for the answer to the next one. A servo that refuses an instruction
// (range, access, ... errors) is not retried: that is a bug or a configuration problem.
//
// Not thread-safe: one thread at a time (the WidowX driver serializes its threads with a mutex).
#pragma once

#include <clam/robot/protocol/control_table.hpp>
#include <clam/robot/protocol/decoder.hpp>
#include <clam/robot/protocol/packet.hpp>
#include <clam/robot/errors.hpp>
#include <clam/robot/protocol/transport.hpp>

#include <algorithm>
#include <array>
#include <chrono>
#include <cstdint>
#include <optional>
#include <span>
#include <string>
#include <utility>
#include <vector>

namespace clam::robot {

/// Transient-error budget of one transaction: it survives up to `retries` bad replies in a row
/// (corrupt, missing, truncated, from the wrong ID), or a dead line for about
/// (retries + 1) x timeout + retries x quiet_time (66 ms with timeout 20 ms, 2 retries). What is
/// left after that is thrown as a ProtocolError; the caller decides how many of those to ride out
/// (clam-widowx-controller: --max-bus-errors failed ticks in a row, docs/widowx.md).
struct BusOptions {
  /// How long to wait for each status packet. At 1 Mbps a reply takes well under 1 ms; the rest is
  /// USB latency (1 ms with low_latency, 16 ms without) and the servo's Return Delay Time.
  std::chrono::microseconds timeout{20'000};
  /// Extra attempts after a failed transaction (0 = no retry).
  int retries = 2;
  /// Longest LEN field accepted from the line.
  std::size_t max_packet_length = 1024;
  /// Before a retry the line must be silent this long (late replies of the failed attempt drain).
  std::chrono::microseconds quiet_time{3'000};
  /// Servos with Status Return Level 2 (the default) answer writes; set false for level 0/1.
  bool expect_write_status = true;
};

struct PingInfo {
  std::uint8_t id = 0;
  std::uint16_t model_number = 0;
  std::uint8_t firmware_version = 0;
};

struct BusStats {
  std::uint64_t transactions = 0;
  std::uint64_t retries = 0;
  std::uint64_t timeouts = 0;
  std::uint64_t crc_errors = 0;
  std::uint64_t malformed = 0;
  std::uint64_t unexpected_ids = 0;
  std::uint64_t servo_errors = 0;
  std::uint64_t alerts = 0;
  std::uint64_t ignored_packets = 0;  // instruction packets on the line (echo, another master)
};

/// Sign-extend a register value of `size` bytes (Present Velocity, Present Current, Goal PWM...).
inline std::int32_t sign_extend(std::uint32_t raw, std::size_t size) noexcept {
  if (size >= 4) return static_cast<std::int32_t>(raw);
  const std::uint32_t sign = 1u << (8 * size - 1);
  const std::uint32_t mask = (1u << (8 * size)) - 1;
  raw &= mask;
  return static_cast<std::int32_t>(raw ^ sign) - static_cast<std::int32_t>(sign);
}

class DynamixelBus {
 public:
  explicit DynamixelBus(Transport& transport, BusOptions options = {})
      : t_(transport), opt_(options), decoder_(options.max_packet_length) {
    if (opt_.retries < 0) throw clam::ConfigError("BusOptions::retries must be >= 0, got " + std::to_string(opt_.retries));
  }

  // ---- single-servo instructions ----------------------------------------------------------------

  PingInfo ping(std::uint8_t id) {
    detail::check_unicast(id, "Ping");
    const auto pkt = make_ping(id);
    return transact("Ping", [&] {
      send(pkt);
      StatusPacket s = receive_status(id, "Ping");
      if (s.params.size() != 3)
        throw MalformedPacketError("Ping reply from servo ID " + std::to_string(id) + " has " +
                                   std::to_string(s.params.size()) + " parameters, expected 3");
      return PingInfo{id, static_cast<std::uint16_t>(get_le(std::span(s.params).first(2))), s.params[2]};
    });
  }

  /// Broadcast Ping: every servo answers, in ID order. Collects replies until `wait` passes with no
  /// new one. Bad packets are counted in stats() and skipped (this is a scan, not a command).
  std::vector<PingInfo> broadcast_ping(std::chrono::microseconds wait = std::chrono::milliseconds(50)) {
    ++stats_.transactions;
    begin_transaction();
    t_.write(make_ping(broadcast_id));
    std::vector<PingInfo> found;
    std::array<std::uint8_t, 256> buf{};
    auto deadline = clock::now() + wait;
    while (clock::now() < deadline) {
      const auto left = std::chrono::duration_cast<std::chrono::microseconds>(deadline - clock::now());
      const std::size_t n = t_.read(buf, left);
      if (n == 0) break;
      decoder_.feed(std::span(buf).first(n));
      for (;;) {
        std::optional<Packet> p;
        try {
          p = next_packet();
        } catch (const ProtocolError&) {
          continue;  // counted; a scan skips it
        }
        if (!p) break;
        if (p->instruction != static_cast<std::uint8_t>(Instruction::status) || p->params.size() != 4) continue;
        note_alert(p->id, p->params[0]);
        found.push_back(PingInfo{p->id, static_cast<std::uint16_t>(p->params[1] | (p->params[2] << 8)), p->params[3]});
        deadline = clock::now() + wait;  // more replies may follow
      }
    }
    std::sort(found.begin(), found.end(), [](const PingInfo& a, const PingInfo& b) { return a.id < b.id; });
    return found;
  }

  std::vector<std::uint8_t> read(std::uint8_t id, std::uint16_t address, std::uint16_t length) {
    detail::check_unicast(id, "Read");
    const auto pkt = make_read(id, address, length);
    const std::string what = "Read of " + std::to_string(length) + " bytes at address " + std::to_string(address);
    return transact(what, [&] {
      send(pkt);
      StatusPacket s = receive_status(id, what);
      if (s.params.size() != length)
        throw MalformedPacketError("servo ID " + std::to_string(id) + " answered the " + what + " with " +
                                   std::to_string(s.params.size()) + " data bytes");
      return std::move(s.params);
    });
  }

  /// Raw (unsigned) value of a register.
  std::uint32_t read(std::uint8_t id, const Register& r) { return get_le(read(id, r.address, r.size)); }
  /// Signed value of a register (positions, velocities, currents, PWM).
  std::int32_t read_signed(std::uint8_t id, const Register& r) { return sign_extend(read(id, r), r.size); }
  std::uint8_t read_u8(std::uint8_t id, std::uint16_t address) { return static_cast<std::uint8_t>(get_le(read(id, address, 1))); }
  std::uint16_t read_u16(std::uint8_t id, std::uint16_t address) { return static_cast<std::uint16_t>(get_le(read(id, address, 2))); }
  std::uint32_t read_u32(std::uint8_t id, std::uint16_t address) { return get_le(read(id, address, 4)); }

  void write(std::uint8_t id, std::uint16_t address, std::span<const std::uint8_t> data) {
    send_acknowledged(id, make_write(id, address, data), "Write of " + std::to_string(data.size()) + " bytes at address " + std::to_string(address));
  }

  void write(std::uint8_t id, const Register& r, std::uint32_t value) {
    const auto bytes = le_bytes(value, r.size);
    try {
      write(id, r.address, bytes);
    } catch (const ServoError& e) {  // add the field name and value to the servo's complaint
      throw ServoError(e.id(), e.error_byte(), std::string("Write of ") + r.name + " = " + std::to_string(static_cast<std::int64_t>(sign_extend(value, r.size))) +
                                                   " (address " + std::to_string(r.address) + ")");
    }
  }
  void write_u8(std::uint8_t id, std::uint16_t address, std::uint8_t v) { write(id, address, le_bytes(v, 1)); }
  void write_u16(std::uint8_t id, std::uint16_t address, std::uint16_t v) { write(id, address, le_bytes(v, 2)); }
  void write_u32(std::uint8_t id, std::uint16_t address, std::uint32_t v) { write(id, address, le_bytes(v, 4)); }

  /// Reg Write: stage a write, executed by action().
  void reg_write(std::uint8_t id, std::uint16_t address, std::span<const std::uint8_t> data) {
    send_acknowledged(id, make_reg_write(id, address, data), "Reg Write at address " + std::to_string(address));
  }

  void action(std::uint8_t id = broadcast_id) { send_acknowledged(id, make_action(id), "Action"); }

  /// Reboot a servo (clears a hardware error; torque comes back off). The servo answers before it
  /// restarts, then ignores the bus for a while: wait before talking to it again.
  void reboot(std::uint8_t id) {
    detail::check_unicast(id, "Reboot");
    const auto pkt = make_reboot(id);
    transact("Reboot", [&] {
      send(pkt);
      receive_status(id, "Reboot");
      return 0;
    });
  }

  // ---- multi-servo instructions -----------------------------------------------------------------

  /// Sync Read: data of each listed servo, in the order of `ids`.
  std::vector<std::vector<std::uint8_t>> sync_read(std::uint16_t address, std::uint16_t length,
                                                   std::span<const std::uint8_t> ids) {
    const auto pkt = make_sync_read(address, length, ids);
    const std::string what = "Sync Read of " + std::to_string(length) + " bytes at address " + std::to_string(address);
    return transact(what, [&] {
      send(pkt);
      std::vector<std::vector<std::uint8_t>> out;
      out.reserve(ids.size());
      for (std::size_t k = 0; k < ids.size(); ++k) {
        const std::uint8_t id = ids[k];
        StatusPacket s = receive_status(id, what, ids.subspan(k + 1));
        if (s.params.size() != length)
          throw MalformedPacketError("servo ID " + std::to_string(id) + " answered the " + what + " with " +
                                     std::to_string(s.params.size()) + " data bytes");
        out.push_back(std::move(s.params));
      }
      return out;
    });
  }

  /// Sync Read of one register: the (signed) value per servo, in the order of `ids`.
  std::vector<std::int32_t> sync_read_signed(const Register& r, std::span<const std::uint8_t> ids) {
    auto raw = sync_read(r.address, r.size, ids);
    std::vector<std::int32_t> out;
    out.reserve(raw.size());
    for (const auto& d : raw) out.push_back(sign_extend(get_le(d), r.size));
    return out;
  }

  /// Sync Write: no status packets, so no retry is possible; the caller reads back what matters.
  void sync_write(std::uint16_t address, std::uint16_t length, std::span<const SyncWriteItem> items) {
    const auto pkt = make_sync_write(address, length, items);
    ++stats_.transactions;
    begin_transaction();
    t_.write(pkt);
  }

  void sync_write(const Register& r, std::span<const std::pair<std::uint8_t, std::int32_t>> values) {
    std::vector<SyncWriteItem> items;
    items.reserve(values.size());
    for (const auto& [id, v] : values) items.push_back({id, le_bytes(static_cast<std::uint32_t>(v), r.size)});
    sync_write(r.address, r.size, items);
  }

  std::vector<std::vector<std::uint8_t>> bulk_read(std::span<const BulkReadItem> items) {
    const auto pkt = make_bulk_read(items);
    return transact("Bulk Read", [&] {
      send(pkt);
      std::vector<std::vector<std::uint8_t>> out;
      std::vector<std::uint8_t> order;
      for (const auto& it : items) order.push_back(it.id);
      for (std::size_t k = 0; k < items.size(); ++k) {
        const auto& it = items[k];
        StatusPacket s = receive_status(it.id, "Bulk Read", std::span<const std::uint8_t>(order).subspan(k + 1));
        if (s.params.size() != it.length)
          throw MalformedPacketError("servo ID " + std::to_string(it.id) + " answered a Bulk Read of " +
                                     std::to_string(it.length) + " bytes with " + std::to_string(s.params.size()));
        out.push_back(std::move(s.params));
      }
      return out;
    });
  }

  void bulk_write(std::span<const BulkWriteItem> items) {
    const auto pkt = make_bulk_write(items);
    ++stats_.transactions;
    begin_transaction();
    t_.write(pkt);
  }

  // ---- hardware alerts --------------------------------------------------------------------------

  /// IDs whose status packets carried the alert bit (a hardware error: overload, overheating, ...)
  /// since the last clear_alerts(). The instruction itself was still executed.
  const std::vector<std::uint8_t>& alerted_ids() const noexcept { return alerted_; }
  void clear_alerts() noexcept { alerted_.clear(); }

  const BusStats& stats() const noexcept { return stats_; }
  const BusOptions& options() const noexcept { return opt_; }
  Transport& transport() noexcept { return t_; }

 private:
  using clock = std::chrono::steady_clock;

  template <class Attempt>
  auto transact(const std::string& /*what*/, Attempt&& attempt) -> decltype(attempt()) {
    ++stats_.transactions;
    for (int n = 0;; ++n) {
      try {
        if (n > 0) {
          ++stats_.retries;
          settle();
        }
        return attempt();
      } catch (const ServoError& e) {
        // Only "your packet had a bad CRC" is transient; a refused instruction will be refused again.
        if (e.error_number() != static_cast<std::uint8_t>(StatusError::crc_error) || n >= opt_.retries) throw;
      } catch (const ProtocolError&) {
        if (n >= opt_.retries) throw;
      }
    }
  }

  /// A write-type instruction: waits for (and retries on) the servo's status packet, except where
  /// none comes back (broadcast, or servos set not to answer writes).
  void send_acknowledged(std::uint8_t id, const std::vector<std::uint8_t>& pkt, const std::string& what) {
    if (id == broadcast_id || !opt_.expect_write_status) {
      ++stats_.transactions;
      begin_transaction();
      t_.write(pkt);
      return;
    }
    transact(what, [&] {
      send(pkt);
      receive_status(id, what);
      return 0;
    });
  }

  /// The next complete packet from the decoder, if any; a CRC or malformed one is counted, then thrown.
  std::optional<Packet> next_packet() {
    try {
      return decoder_.next();
    } catch (const CrcError&) {
      ++stats_.crc_errors;
      throw;
    } catch (const MalformedPacketError&) {
      ++stats_.malformed;
      throw;
    }
  }

  void begin_transaction() {
    decoder_.clear();
    t_.flush_input();
  }

  void send(std::span<const std::uint8_t> pkt) {
    begin_transaction();
    t_.write(pkt);
  }

  /// Wait until the line has been silent for quiet_time (bounded by the reply time-out), discard it all.
  void settle() {
    std::array<std::uint8_t, 256> buf{};
    const auto limit = clock::now() + opt_.timeout + opt_.quiet_time;
    while (clock::now() < limit) {
      if (t_.read(buf, opt_.quiet_time) == 0) break;
    }
    begin_transaction();
  }

  void note_alert(std::uint8_t id, std::uint8_t error) {
    if (!(error & 0x80)) return;
    ++stats_.alerts;
    if (std::find(alerted_.begin(), alerted_.end(), id) == alerted_.end()) alerted_.push_back(id);
  }

  /// The next status packet, which must come from `expected_id`. In a Sync / Bulk Read the servos
  /// answer in list order: a reply from one of `later_ids` means `expected_id` never answered, which
  /// is a time-out of that servo (naming it), not a wrong-ID reply.
  StatusPacket receive_status(std::uint8_t expected_id, const std::string& what, std::span<const std::uint8_t> later_ids = {}) {
    const auto start = clock::now();
    const auto deadline = start + opt_.timeout;
    std::size_t bytes_seen = 0;
    int salvage = 0;
    std::array<std::uint8_t, 256> buf{};
    for (;;) {
      for (;;) {
        std::optional<Packet> p = next_packet();
        if (!p) break;
        if (p->instruction != static_cast<std::uint8_t>(Instruction::status)) {
          ++stats_.ignored_packets;  // our own packet echoed by a half-duplex adapter, or another master
          continue;
        }
        StatusPacket s;
        try {
          s = to_status(std::move(*p));
        } catch (const MalformedPacketError&) {
          ++stats_.malformed;
          throw;
        }
        if (s.id != expected_id) {
          if (std::find(later_ids.begin(), later_ids.end(), s.id) != later_ids.end()) {
            ++stats_.timeouts;
            throw TimeoutError(expected_id, std::chrono::duration<double, std::milli>(clock::now() - start).count(), bytes_seen,
                               what + " (servo ID " + std::to_string(s.id) + ", next in the list, answered first: ID " +
                                   std::to_string(expected_id) + " did not answer)");
          }
          ++stats_.unexpected_ids;
          throw UnexpectedIdError(expected_id, s.id);
        }
        note_alert(s.id, s.error);
        if (s.error_number() != 0) {
          ++stats_.servo_errors;
          throw ServoError(s.id, s.error, what);
        }
        return s;
      }
      const auto now = clock::now();
      if (now >= deadline) {
        // A corrupted byte may have formed a false header whose LEN swallows the real reply:
        // give up on the pending header and re-scan what is buffered before declaring a time-out.
        if (decoder_.has_partial() && salvage++ < 64) {
          decoder_.skip_partial();
          continue;
        }
        ++stats_.timeouts;
        throw TimeoutError(expected_id, std::chrono::duration<double, std::milli>(now - start).count(), bytes_seen, what);
      }
      const std::size_t n = t_.read(buf, std::chrono::duration_cast<std::chrono::microseconds>(deadline - now));
      bytes_seen += n;
      decoder_.feed(std::span(buf).first(n));
    }
  }

  Transport& t_;
  BusOptions opt_;
  PacketDecoder decoder_;
  BusStats stats_;
  std::vector<std::uint8_t> alerted_;
};

}  // namespace clam::robot
