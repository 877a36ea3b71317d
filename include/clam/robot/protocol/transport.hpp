// clam/robot/protocol/transport.hpp - the byte transport a Dynamixel bus runs over.
//
// SerialPort implements it for a real U2D2 (or the simulator's pseudo-terminal); anything else that
// moves bytes (a TCP bridge, a recorded log) can plug into DynamixelBus the same way.
#pragma once

#include <chrono>
#include <cstddef>
#include <cstdint>
#include <span>
#include <string>

namespace clam::robot {

class Transport {
 public:
  virtual ~Transport() = default;

  /// Write all bytes (blocking until they are handed to the device). Throws on failure.
  virtual void write(std::span<const std::uint8_t> bytes) = 0;

  /// Read up to buffer.size() bytes, waiting at most `timeout` for the first one.
  /// Returns the number read; 0 means the time-out passed with nothing to read. Throws on failure.
  virtual std::size_t read(std::span<std::uint8_t> buffer, std::chrono::microseconds timeout) = 0;

  /// Discard bytes received but not yet read (stale replies from an earlier, failed transaction).
  virtual void flush_input() = 0;

  /// A short human-readable name for messages, e.g. the device path.
  virtual std::string name() const = 0;
};

}  // namespace clam::robot
