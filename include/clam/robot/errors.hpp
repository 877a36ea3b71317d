// clam/robot/errors.hpp - the exception types of the robot layer.
//
// Every failure at a boundary (serial bytes, servos, limits) is a distinct type so a controller can
// react to the kind of failure (retry a CRC error, stop on a servo fault) without parsing strings,
// and every message names the servo ID, field and value involved. All derive from clam::Error
// (core/error.hpp), like the library's other boundary errors; a bad robot configuration value is a
// clam::ConfigError.
#pragma once

#include <clam/core/error.hpp>

#include <cstdint>
#include <cstdio>
#include <stdexcept>
#include <string>
#include <system_error>
#include <utility>
#include <vector>

namespace clam::robot {

namespace detail {
// "0x1F" - used in messages so byte values read the same as in the ROBOTIS manuals.
inline std::string hex_byte(std::uint8_t b) {
  char buf[8];
  std::snprintf(buf, sizeof buf, "0x%02X", static_cast<unsigned>(b));
  return buf;
}
inline std::string hex_u16(std::uint16_t v) {
  char buf[8];
  std::snprintf(buf, sizeof buf, "0x%04X", static_cast<unsigned>(v));
  return buf;
}
}  // namespace detail

/// Base of every Dynamixel protocol failure (bad bytes, missing replies, servo-reported errors).
class ProtocolError : public clam::Error {
 public:
  using clam::Error::Error;
};

/// A packet whose CRC-16 does not match its contents.
class CrcError : public ProtocolError {
 public:
  CrcError(std::uint8_t id, std::uint16_t expected, std::uint16_t received)
      : ProtocolError("Dynamixel packet from ID " + std::to_string(id) + ": CRC mismatch (computed " +
                      detail::hex_u16(expected) + ", packet carries " + detail::hex_u16(received) + ")"),
        id_(id), expected_(expected), received_(received) {}
  std::uint8_t id() const noexcept { return id_; }
  std::uint16_t expected() const noexcept { return expected_; }
  std::uint16_t received() const noexcept { return received_; }

 private:
  std::uint8_t id_;
  std::uint16_t expected_, received_;
};

/// No (complete) status packet arrived from a servo before the deadline.
class TimeoutError : public ProtocolError {
 public:
  TimeoutError(std::uint8_t id, double waited_ms, std::size_t bytes_seen, const std::string& what_for)
      : ProtocolError("no status packet from servo ID " + std::to_string(id) + " for " + what_for + " within " +
                      std::to_string(waited_ms) + " ms (" + std::to_string(bytes_seen) + " bytes received)"),
        id_(id), bytes_seen_(bytes_seen) {}
  std::uint8_t id() const noexcept { return id_; }
  std::size_t bytes_seen() const noexcept { return bytes_seen_; }

 private:
  std::uint8_t id_;
  std::size_t bytes_seen_;
};

/// A well-formed status packet arrived, but from a servo other than the one addressed.
class UnexpectedIdError : public ProtocolError {
 public:
  UnexpectedIdError(std::uint8_t expected, std::uint8_t received)
      : ProtocolError("expected a status packet from servo ID " + std::to_string(expected) + ", got one from ID " +
                      std::to_string(received)),
        expected_(expected), received_(received) {}
  std::uint8_t expected() const noexcept { return expected_; }
  std::uint8_t received() const noexcept { return received_; }

 private:
  std::uint8_t expected_, received_;
};

/// Bytes that cannot be a valid packet: bad length field, bad byte stuffing, wrong parameter count...
class MalformedPacketError : public ProtocolError {
 public:
  using ProtocolError::ProtocolError;
};

/// Error number of a status packet (bits 0-6 of its error byte), ROBOTIS Protocol 2.0.
enum class StatusError : std::uint8_t {
  none = 0x00,
  result_fail = 0x01,
  instruction_error = 0x02,
  crc_error = 0x03,
  data_range_error = 0x04,
  data_length_error = 0x05,
  data_limit_error = 0x06,
  access_error = 0x07,
};

inline const char* status_error_name(std::uint8_t error_number) noexcept {
  switch (error_number) {
    case 0x00: return "no error";
    case 0x01: return "Result Fail";
    case 0x02: return "Instruction Error";
    case 0x03: return "CRC Error (the servo rejected our packet)";
    case 0x04: return "Data Range Error";
    case 0x05: return "Data Length Error";
    case 0x06: return "Data Limit Error";
    case 0x07: return "Access Error";
    default: return "unknown error number";
  }
}

/// Names of the bits of Hardware Error Status (address 70) on X-series servos.
inline std::string describe_hardware_error(std::uint8_t bits) {
  static constexpr const char* names[8] = {"Input Voltage Error", "Motor Hall Sensor Error", "Overheating Error",
                                           "Motor Encoder Error", "Electrical Shock Error",  "Overload Error",
                                           "bit 6",               "bit 7"};
  if (bits == 0) return "none";
  std::string out;
  for (int b = 0; b < 8; ++b) {
    if (bits & (1u << b)) {
      if (!out.empty()) out += ", ";
      out += names[b];
    }
  }
  return out;
}

/// A servo answered with a non-zero error number: it refused or failed the instruction.
/// (The alert bit alone - a hardware fault - is reported separately, see DynamixelBus::alerts().)
class ServoError : public ProtocolError {
 public:
  ServoError(std::uint8_t id, std::uint8_t error_byte, const std::string& context)
      : ProtocolError("servo ID " + std::to_string(id) + " reported " + status_error_name(error_byte & 0x7F) + " (" +
                      detail::hex_byte(error_byte) + ")" + ((error_byte & 0x80) ? " with hardware alert" : "") +
                      " for " + context),
        id_(id), error_byte_(error_byte) {}
  std::uint8_t id() const noexcept { return id_; }
  std::uint8_t error_byte() const noexcept { return error_byte_; }
  std::uint8_t error_number() const noexcept { return error_byte_ & 0x7F; }
  bool alert() const noexcept { return (error_byte_ & 0x80) != 0; }

 private:
  std::uint8_t id_;
  std::uint8_t error_byte_;
};

/// Opening, configuring, reading or writing the serial device failed. Names the path and errno text
/// ("serial port /dev/ttyUSB0: open failed: No such file or directory"); code() is the errno.
class SerialPortError : public clam::Error {
 public:
  SerialPortError(const std::string& device, const std::string& operation, int err)
      : clam::Error("serial port " + device + ": " + operation + ": " + std::error_code(err, std::generic_category()).message()),
        code_(err, std::generic_category()), device_(device) {}
  const std::error_code& code() const noexcept { return code_; }
  const std::string& device() const noexcept { return device_; }

 private:
  std::error_code code_;
  std::string device_;
};

/// The servos on the bus do not match what the driver expects (missing servo, wrong model, shadow
/// servo not configured as a shadow, pose outside the limits at start-up...).
class ServoConfigError : public clam::Error {
 public:
  using clam::Error::Error;
};

/// A commanded goal was outside a safety limit and the safety policy is to refuse it. Nothing was sent.
class SafetyViolation : public clam::Error {
 public:
  using clam::Error::Error;
};

/// The driver is in a fault state (watchdog, hardware error, shutdown) and refuses to command motion
/// until the fault is cleared.
class RobotFault : public clam::Error {
 public:
  using clam::Error::Error;
};

/// Torque off did not complete: either the broadcast could not be sent at all (sent() false: the
/// port failed), or it was sent but some servos could not be verified (no answer) or still read
/// torque on (ids() lists them).
class TorqueOffError : public clam::Error {
 public:
  TorqueOffError(bool sent, std::vector<std::uint8_t> ids, const std::string& what)
      : clam::Error(what), sent_(sent), ids_(std::move(ids)) {}
  bool sent() const noexcept { return sent_; }
  const std::vector<std::uint8_t>& ids() const noexcept { return ids_; }

 private:
  bool sent_;
  std::vector<std::uint8_t> ids_;
};

/// Whether a failed bus call is worth riding out: bad or missing replies are (the line may be
/// noisy for a moment); a servo refusing an instruction, a failed port or a safety rule is not.
inline bool is_transient_bus_error(const std::exception& e) noexcept {
  if (const auto* s = dynamic_cast<const ServoError*>(&e)) return s->error_number() == static_cast<std::uint8_t>(StatusError::crc_error);
  return dynamic_cast<const ProtocolError*>(&e) != nullptr;
}

}  // namespace clam::robot
