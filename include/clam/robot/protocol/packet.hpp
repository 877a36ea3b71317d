// clam/robot/protocol/packet.hpp - Dynamixel Protocol 2.0 packet encoding and instruction builders.
//
// Wire format:  FF FF FD 00 | ID | LEN_L LEN_H | INST | params... | CRC_L CRC_H
//   LEN = (stuffed) instruction + params + 2 CRC bytes.
//   Byte stuffing: inside INST..params, every "FF FF FD" is followed by an extra FD, so the header
//   pattern never appears inside a packet. The CRC covers the stuffed bytes from the header on.
#pragma once

#include <clam/robot/protocol/crc.hpp>
#include <clam/robot/errors.hpp>

#include <algorithm>
#include <array>
#include <cstdint>
#include <span>
#include <stdexcept>
#include <string>
#include <vector>

namespace clam::robot {

inline constexpr std::uint8_t broadcast_id = 0xFE;
inline constexpr std::uint8_t max_unicast_id = 0xFC;  // 253 (0xFD) and 255 (0xFF) would look like a header
inline constexpr std::array<std::uint8_t, 4> packet_header = {0xFF, 0xFF, 0xFD, 0x00};
inline constexpr std::size_t packet_overhead = 10;  // header 4 + id 1 + len 2 + inst 1 + crc 2

/// Instruction byte values (ROBOTIS Protocol 2.0).
enum class Instruction : std::uint8_t {
  ping = 0x01,
  read = 0x02,
  write = 0x03,
  reg_write = 0x04,
  action = 0x05,
  factory_reset = 0x06,
  reboot = 0x08,
  clear = 0x10,
  status = 0x55,
  sync_read = 0x82,
  sync_write = 0x83,
  bulk_read = 0x92,
  bulk_write = 0x93,
};

inline const char* instruction_name(std::uint8_t inst) noexcept {
  switch (inst) {
    case 0x01: return "Ping";
    case 0x02: return "Read";
    case 0x03: return "Write";
    case 0x04: return "Reg Write";
    case 0x05: return "Action";
    case 0x06: return "Factory Reset";
    case 0x08: return "Reboot";
    case 0x10: return "Clear";
    case 0x55: return "Status";
    case 0x82: return "Sync Read";
    case 0x83: return "Sync Write";
    case 0x92: return "Bulk Read";
    case 0x93: return "Bulk Write";
    default: return "unknown instruction";
  }
}

/// A decoded packet: ID, instruction byte and the *unstuffed* parameters.
/// For a status packet (instruction 0x55) params[0] is the error byte.
struct Packet {
  std::uint8_t id = 0;
  std::uint8_t instruction = 0;
  std::vector<std::uint8_t> params;
  bool operator==(const Packet&) const = default;
};

/// A status packet split into its fields.
struct StatusPacket {
  std::uint8_t id = 0;
  std::uint8_t error = 0;            // bit 7: hardware alert; bits 0-6: error number
  std::vector<std::uint8_t> params;  // data after the error byte
  bool alert() const noexcept { return (error & 0x80) != 0; }
  std::uint8_t error_number() const noexcept { return error & 0x7F; }
};

/// Interpret a decoded packet as a status packet; MalformedPacketError if it is not one.
inline StatusPacket to_status(Packet p) {
  if (p.instruction != static_cast<std::uint8_t>(Instruction::status))
    throw MalformedPacketError("expected a Status packet (instruction 0x55) from ID " + std::to_string(p.id) +
                               ", got instruction " + detail::hex_byte(p.instruction) + " (" +
                               instruction_name(p.instruction) + ")");
  if (p.params.empty())
    throw MalformedPacketError("status packet from ID " + std::to_string(p.id) +
                               " has no error byte (LEN 3, minimum for a status packet is 4)");
  StatusPacket s;
  s.id = p.id;
  s.error = p.params[0];
  s.params.assign(p.params.begin() + 1, p.params.end());
  return s;
}

/// Byte-stuff the instruction+parameter section: append FD after every FF FF FD.
inline void stuff_into(std::vector<std::uint8_t>& out, std::span<const std::uint8_t> body) {
  for (std::size_t i = 0; i < body.size(); ++i) {
    out.push_back(body[i]);
    if (i >= 2 && body[i] == 0xFD && body[i - 1] == 0xFF && body[i - 2] == 0xFF) out.push_back(0xFD);
  }
}

inline std::vector<std::uint8_t> stuff(std::span<const std::uint8_t> body) {
  std::vector<std::uint8_t> out;
  out.reserve(body.size() + body.size() / 3 + 1);
  stuff_into(out, body);
  return out;
}

/// Undo byte stuffing. Throws MalformedPacketError when an "FF FF FD" is not followed by the stuffed FD
/// (a sender bug or corruption the CRC happened to miss).
inline std::vector<std::uint8_t> unstuff(std::span<const std::uint8_t> stuffed, std::uint8_t id_for_messages = 0) {
  std::vector<std::uint8_t> out;
  out.reserve(stuffed.size());
  for (std::size_t i = 0; i < stuffed.size(); ++i) {
    out.push_back(stuffed[i]);
    const std::size_t n = out.size();
    if (n >= 3 && out[n - 1] == 0xFD && out[n - 2] == 0xFF && out[n - 3] == 0xFF) {
      if (i + 1 >= stuffed.size() || stuffed[i + 1] != 0xFD)
        throw MalformedPacketError("packet from ID " + std::to_string(id_for_messages) +
                                   ": FF FF FD inside the body at byte " + std::to_string(i - 2) +
                                   " is not followed by the stuffing byte FD");
      ++i;  // skip the stuffing byte; out now ends in "FF FD" + next byte, so this cannot re-trigger
    }
  }
  return out;
}

/// Encode a complete packet (any instruction, including Status for the simulator).
inline std::vector<std::uint8_t> encode_packet(std::uint8_t id, std::uint8_t instruction,
                                               std::span<const std::uint8_t> params) {
  if (id > max_unicast_id && id != broadcast_id)
    throw clam::ConfigError("Dynamixel ID " + std::to_string(id) + " is not valid (0-252 or 254 broadcast)");
  std::vector<std::uint8_t> body;
  body.reserve(params.size() + 1);
  body.push_back(instruction);
  body.insert(body.end(), params.begin(), params.end());

  std::vector<std::uint8_t> out;
  out.reserve(packet_overhead + params.size() + params.size() / 3);
  out.insert(out.end(), packet_header.begin(), packet_header.end());
  out.push_back(id);
  out.push_back(0);
  out.push_back(0);  // length, patched below
  stuff_into(out, body);
  const std::size_t length = out.size() - 7 + 2;
  if (length > 0xFFFF)
    throw clam::ConfigError("Dynamixel packet for ID " + std::to_string(id) + " too long (" +
                                std::to_string(length) + " > 65535)");
  out[5] = static_cast<std::uint8_t>(length & 0xFF);
  out[6] = static_cast<std::uint8_t>(length >> 8);
  const std::uint16_t crc = crc16(out);
  out.push_back(static_cast<std::uint8_t>(crc & 0xFF));
  out.push_back(static_cast<std::uint8_t>(crc >> 8));
  return out;
}

inline std::vector<std::uint8_t> encode_packet(std::uint8_t id, Instruction inst, std::span<const std::uint8_t> params) {
  return encode_packet(id, static_cast<std::uint8_t>(inst), params);
}

/// Status packet, as a servo (or the simulator) sends it.
inline std::vector<std::uint8_t> encode_status(std::uint8_t id, std::uint8_t error, std::span<const std::uint8_t> params) {
  std::vector<std::uint8_t> p;
  p.reserve(params.size() + 1);
  p.push_back(error);
  p.insert(p.end(), params.begin(), params.end());
  return encode_packet(id, Instruction::status, p);
}

// ---- little-endian helpers ---------------------------------------------------------------------

inline void put_u16(std::vector<std::uint8_t>& v, std::uint16_t x) {
  v.push_back(static_cast<std::uint8_t>(x & 0xFF));
  v.push_back(static_cast<std::uint8_t>(x >> 8));
}
inline void put_u32(std::vector<std::uint8_t>& v, std::uint32_t x) {
  for (int i = 0; i < 4; ++i) v.push_back(static_cast<std::uint8_t>((x >> (8 * i)) & 0xFF));
}
/// Little-endian value of 1, 2 or 4 bytes.
inline std::uint32_t get_le(std::span<const std::uint8_t> b) noexcept {
  std::uint32_t x = 0;
  for (std::size_t i = 0; i < b.size() && i < 4; ++i) x |= static_cast<std::uint32_t>(b[i]) << (8 * i);
  return x;
}
/// Value bytes of an integer written to a register of `size` bytes.
inline std::vector<std::uint8_t> le_bytes(std::uint32_t value, std::size_t size) {
  std::vector<std::uint8_t> v;
  for (std::size_t i = 0; i < size; ++i) v.push_back(static_cast<std::uint8_t>((value >> (8 * i)) & 0xFF));
  return v;
}

// ---- instruction builders ----------------------------------------------------------------------

namespace detail {
inline void check_unicast(std::uint8_t id, const char* what) {
  if (id > max_unicast_id)
    throw clam::ConfigError(std::string(what) + ": servo ID " + std::to_string(id) +
                                " is not a unicast ID (0-252)");
}
inline void check_unique(std::span<const std::uint8_t> ids, const char* what) {
  for (std::size_t i = 0; i < ids.size(); ++i) {
    check_unicast(ids[i], what);
    for (std::size_t j = 0; j < i; ++j)
      if (ids[i] == ids[j])
        throw clam::ConfigError(std::string(what) + ": servo ID " + std::to_string(ids[i]) + " listed twice");
  }
}
}  // namespace detail

inline std::vector<std::uint8_t> make_ping(std::uint8_t id) { return encode_packet(id, Instruction::ping, {}); }

inline std::vector<std::uint8_t> make_read(std::uint8_t id, std::uint16_t address, std::uint16_t length) {
  std::vector<std::uint8_t> p;
  put_u16(p, address);
  put_u16(p, length);
  return encode_packet(id, Instruction::read, p);
}

inline std::vector<std::uint8_t> make_write(std::uint8_t id, std::uint16_t address, std::span<const std::uint8_t> data) {
  std::vector<std::uint8_t> p;
  put_u16(p, address);
  p.insert(p.end(), data.begin(), data.end());
  return encode_packet(id, Instruction::write, p);
}

inline std::vector<std::uint8_t> make_reg_write(std::uint8_t id, std::uint16_t address,
                                                std::span<const std::uint8_t> data) {
  std::vector<std::uint8_t> p;
  put_u16(p, address);
  p.insert(p.end(), data.begin(), data.end());
  return encode_packet(id, Instruction::reg_write, p);
}

inline std::vector<std::uint8_t> make_action(std::uint8_t id) { return encode_packet(id, Instruction::action, {}); }
inline std::vector<std::uint8_t> make_reboot(std::uint8_t id) { return encode_packet(id, Instruction::reboot, {}); }

/// Sync Read: one request to the broadcast ID, each listed servo answers in list order.
inline std::vector<std::uint8_t> make_sync_read(std::uint16_t address, std::uint16_t length,
                                                std::span<const std::uint8_t> ids) {
  detail::check_unique(ids, "Sync Read");
  std::vector<std::uint8_t> p;
  put_u16(p, address);
  put_u16(p, length);
  p.insert(p.end(), ids.begin(), ids.end());
  return encode_packet(broadcast_id, Instruction::sync_read, p);
}

struct SyncWriteItem {
  std::uint8_t id;
  std::vector<std::uint8_t> data;  // exactly `length` bytes
};

/// Sync Write: same address and length for every servo, no status packets.
inline std::vector<std::uint8_t> make_sync_write(std::uint16_t address, std::uint16_t length,
                                                 std::span<const SyncWriteItem> items) {
  std::vector<std::uint8_t> ids;
  for (const auto& it : items) ids.push_back(it.id);
  detail::check_unique(ids, "Sync Write");
  std::vector<std::uint8_t> p;
  put_u16(p, address);
  put_u16(p, length);
  for (const auto& it : items) {
    if (it.data.size() != length)
      throw clam::ConfigError("Sync Write at address " + std::to_string(address) + ": servo ID " +
                                  std::to_string(it.id) + " has " + std::to_string(it.data.size()) +
                                  " data bytes, the length is " + std::to_string(length));
    p.push_back(it.id);
    p.insert(p.end(), it.data.begin(), it.data.end());
  }
  return encode_packet(broadcast_id, Instruction::sync_write, p);
}

struct BulkReadItem {
  std::uint8_t id;
  std::uint16_t address;
  std::uint16_t length;
};

inline std::vector<std::uint8_t> make_bulk_read(std::span<const BulkReadItem> items) {
  std::vector<std::uint8_t> ids;
  for (const auto& it : items) ids.push_back(it.id);
  detail::check_unique(ids, "Bulk Read");
  std::vector<std::uint8_t> p;
  for (const auto& it : items) {
    p.push_back(it.id);
    put_u16(p, it.address);
    put_u16(p, it.length);
  }
  return encode_packet(broadcast_id, Instruction::bulk_read, p);
}

struct BulkWriteItem {
  std::uint8_t id;
  std::uint16_t address;
  std::vector<std::uint8_t> data;
};

inline std::vector<std::uint8_t> make_bulk_write(std::span<const BulkWriteItem> items) {
  std::vector<std::uint8_t> ids;
  for (const auto& it : items) ids.push_back(it.id);
  detail::check_unique(ids, "Bulk Write");
  std::vector<std::uint8_t> p;
  for (const auto& it : items) {
    if (it.data.size() > 0xFFFF) throw clam::ConfigError("Bulk Write: data too long for ID " + std::to_string(it.id));
    p.push_back(it.id);
    put_u16(p, it.address);
    put_u16(p, static_cast<std::uint16_t>(it.data.size()));
    p.insert(p.end(), it.data.begin(), it.data.end());
  }
  return encode_packet(broadcast_id, Instruction::bulk_write, p);
}

}  // namespace clam::robot
