// clam/robot/protocol/crc.hpp - the CRC-16 of Dynamixel Protocol 2.0.
//
// CRC-16/BUYPASS: polynomial 0x8005, initial value 0, no reflection, no final xor.
// Check value: crc16("123456789") == 0xFEE8.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <span>

namespace clam::robot {

namespace detail {
constexpr std::array<std::uint16_t, 256> make_crc16_table() {
  std::array<std::uint16_t, 256> table{};
  for (unsigned i = 0; i < 256; ++i) {
    std::uint16_t crc = static_cast<std::uint16_t>(i << 8);
    for (int bit = 0; bit < 8; ++bit)
      crc = static_cast<std::uint16_t>((crc & 0x8000u) ? ((crc << 1) ^ 0x8005u) : (crc << 1));
    table[i] = crc;
  }
  return table;
}
inline constexpr std::array<std::uint16_t, 256> crc16_table = make_crc16_table();
}  // namespace detail

/// Continue a CRC over more bytes (so a packet can be checked without copying it).
constexpr std::uint16_t crc16_update(std::uint16_t crc, std::span<const std::uint8_t> bytes) noexcept {
  for (std::uint8_t b : bytes)
    crc = static_cast<std::uint16_t>((crc << 8) ^ detail::crc16_table[((crc >> 8) ^ b) & 0xFFu]);
  return crc;
}

/// CRC-16 of a whole byte range, as carried (low byte first) at the end of every packet.
constexpr std::uint16_t crc16(std::span<const std::uint8_t> bytes) noexcept { return crc16_update(0, bytes); }

}  // namespace clam::robot
