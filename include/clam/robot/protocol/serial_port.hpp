// clam/robot/protocol/serial_port.hpp - a POSIX serial port in raw mode (termios), for the U2D2 adapter.
//
// Raw 8N1, no flow control, no echo, non-blocking descriptor with poll() for read time-outs, an
// advisory exclusive lock so two programs never drive the same bus. Every error names the device
// path and the errno text.
#pragma once

#include <clam/robot/errors.hpp>
#include <clam/robot/protocol/transport.hpp>

#include <cerrno>
#include <chrono>
#include <cstdint>
#include <span>
#include <stdexcept>
#include <string>

#include <fcntl.h>
#include <poll.h>
#include <sys/file.h>
#include <sys/ioctl.h>
#include <termios.h>
#include <unistd.h>
#if defined(__linux__)
#include <linux/serial.h>
#endif

namespace clam::robot {

struct SerialPortOptions {
  std::string device = "/dev/ttyUSB0";
  int baud = 1'000'000;  // Dynamixel bus default of the WidowX
  /// Take an flock(LOCK_EX) on the device: a second process opening it fails with EWOULDBLOCK.
  bool exclusive = true;
  /// Ask the USB-serial driver for low latency (FTDI in the U2D2 otherwise batches for 16 ms).
  /// Best effort: devices that do not support it (pseudo-terminals) are left as they are.
  bool low_latency = true;
  /// Bound on how long write() may block on a stuck device.
  std::chrono::milliseconds write_timeout{500};
};

/// termios speed constant for a baud rate; std::invalid_argument for a rate termios does not name.
inline speed_t baud_to_speed(int baud) {
  switch (baud) {
    case 9600: return B9600;
    case 19200: return B19200;
    case 38400: return B38400;
    case 57600: return B57600;
    case 115200: return B115200;
    case 230400: return B230400;
#ifdef B460800
    case 460800: return B460800;
#endif
#ifdef B500000
    case 500000: return B500000;
#endif
#ifdef B576000
    case 576000: return B576000;
#endif
#ifdef B921600
    case 921600: return B921600;
#endif
#ifdef B1000000
    case 1000000: return B1000000;
#endif
#ifdef B2000000
    case 2000000: return B2000000;
#endif
#ifdef B3000000
    case 3000000: return B3000000;
#endif
#ifdef B4000000
    case 4000000: return B4000000;
#endif
    default:
      throw clam::ConfigError("baud rate " + std::to_string(baud) +
                                  " is not supported by termios here (Dynamixel uses 57600 or 1000000..4000000)");
  }
}

class SerialPort final : public Transport {
 public:
  explicit SerialPort(SerialPortOptions options) : opt_(std::move(options)) {
    const speed_t speed = baud_to_speed(opt_.baud);  // validate before touching the device
    fd_ = ::open(opt_.device.c_str(), O_RDWR | O_NOCTTY | O_NONBLOCK | O_CLOEXEC);
    if (fd_ < 0) throw SerialPortError(opt_.device, "open failed", errno);
    try {
      if (opt_.exclusive && ::flock(fd_, LOCK_EX | LOCK_NB) != 0) {
        const int e = errno;
        throw SerialPortError(opt_.device, e == EWOULDBLOCK ? "already in use by another program (flock)" : "flock failed", e);
      }
      configure(speed);
    } catch (...) {
      ::close(fd_);
      fd_ = -1;
      throw;
    }
  }

  explicit SerialPort(const std::string& device, int baud = 1'000'000)
      : SerialPort(SerialPortOptions{device, baud}) {}

  SerialPort(const SerialPort&) = delete;
  SerialPort& operator=(const SerialPort&) = delete;
  ~SerialPort() override {
    if (fd_ >= 0) ::close(fd_);  // closing releases the flock
  }

  void write(std::span<const std::uint8_t> bytes) override {
    using clock = std::chrono::steady_clock;
    const auto deadline = clock::now() + opt_.write_timeout;
    std::size_t done = 0;
    while (done < bytes.size()) {
      const ssize_t n = ::write(fd_, bytes.data() + done, bytes.size() - done);
      if (n > 0) {
        done += static_cast<std::size_t>(n);
        continue;
      }
      if (n < 0 && errno == EINTR) continue;
      if (n < 0 && errno != EAGAIN && errno != EWOULDBLOCK) throw SerialPortError(opt_.device, "write failed", errno);
      // Output buffer full: wait until writable.
      const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(deadline - clock::now());
      if (left.count() <= 0)
        throw SerialPortError(opt_.device, "write timed out after " + std::to_string(opt_.write_timeout.count()) +
                                               " ms with " + std::to_string(bytes.size() - done) + " bytes unsent",
                              ETIMEDOUT);
      pollfd p{fd_, POLLOUT, 0};
      const int r = ::poll(&p, 1, static_cast<int>(left.count()) + 1);
      if (r < 0 && errno != EINTR) throw SerialPortError(opt_.device, "poll for write failed", errno);
      if (r > 0 && (p.revents & (POLLERR | POLLHUP | POLLNVAL)))
        throw SerialPortError(opt_.device, "device hung up or failed during write", EIO);
    }
  }

  std::size_t read(std::span<std::uint8_t> buffer, std::chrono::microseconds timeout) override {
    if (buffer.empty()) return 0;
    using clock = std::chrono::steady_clock;
    const auto deadline = clock::now() + timeout;
    int readable_but_empty = 0;
    for (;;) {
      const ssize_t n = ::read(fd_, buffer.data(), buffer.size());
      if (n > 0) return static_cast<std::size_t>(n);
      if (n < 0) {
        if (errno == EINTR) continue;
        if (errno != EAGAIN && errno != EWOULDBLOCK) throw SerialPortError(opt_.device, "read failed", errno);
      }
      // No data. With VMIN = VTIME = 0 a tty read returns 0 rather than EAGAIN, so 0 is not end of
      // file by itself; it is when poll() has just said "readable" (a hung-up device).
      if (readable_but_empty >= 2)
        throw SerialPortError(opt_.device, "device disconnected (readable but no data: hung up)", EIO);

      const auto left = std::chrono::duration_cast<std::chrono::microseconds>(deadline - clock::now());
      if (left.count() <= 0) return 0;
      // poll() has millisecond resolution; ppoll would be finer but is not POSIX. Round up.
      const int ms = static_cast<int>((left.count() + 999) / 1000);
      pollfd p{fd_, POLLIN, 0};
      const int r = ::poll(&p, 1, ms);
      if (r < 0) {
        if (errno == EINTR) continue;
        throw SerialPortError(opt_.device, "poll for read failed", errno);
      }
      if (r == 0) return 0;
      if (p.revents & (POLLERR | POLLNVAL)) throw SerialPortError(opt_.device, "device error while waiting to read", EIO);
      if ((p.revents & POLLHUP) && !(p.revents & POLLIN))
        throw SerialPortError(opt_.device, "device hung up (USB adapter unplugged?)", EIO);
      if (p.revents & POLLIN) ++readable_but_empty;
    }
  }

  void flush_input() override {
    if (::tcflush(fd_, TCIFLUSH) != 0) throw SerialPortError(opt_.device, "tcflush failed", errno);
  }

  /// Block until all written bytes have been transmitted.
  void drain() {
    while (::tcdrain(fd_) != 0) {
      if (errno != EINTR) throw SerialPortError(opt_.device, "tcdrain failed", errno);
    }
  }

  std::string name() const override { return opt_.device; }
  const std::string& device() const noexcept { return opt_.device; }
  int baud() const noexcept { return opt_.baud; }
  int native_handle() const noexcept { return fd_; }
  /// Whether the driver accepted ASYNC_LOW_LATENCY (false on pseudo-terminals and non-FTDI devices).
  bool low_latency_active() const noexcept { return low_latency_; }

 private:
  void configure(speed_t speed) {
    termios tio{};
    if (::tcgetattr(fd_, &tio) != 0) throw SerialPortError(opt_.device, "tcgetattr failed (not a terminal device?)", errno);
    ::cfmakeraw(&tio);                     // no echo, no line editing, no CR/LF translation, 8 bits
    tio.c_cflag &= ~static_cast<tcflag_t>(CSTOPB | PARENB | CSIZE);
    tio.c_cflag |= CS8 | CLOCAL | CREAD;   // 8N1, ignore modem lines, enable the receiver
#ifdef CRTSCTS
    tio.c_cflag &= ~static_cast<tcflag_t>(CRTSCTS);
#endif
    tio.c_iflag &= ~static_cast<tcflag_t>(IXON | IXOFF | IXANY);
    tio.c_cc[VMIN] = 0;  // reads never block in the kernel: poll() does the waiting
    tio.c_cc[VTIME] = 0;
    if (::cfsetispeed(&tio, speed) != 0 || ::cfsetospeed(&tio, speed) != 0)
      throw SerialPortError(opt_.device, "cfsetspeed(" + std::to_string(opt_.baud) + ") failed", errno);
    if (::tcsetattr(fd_, TCSANOW, &tio) != 0) throw SerialPortError(opt_.device, "tcsetattr failed", errno);

    // tcsetattr succeeds if *any* change was applied: read back and check what matters.
    termios check{};
    if (::tcgetattr(fd_, &check) != 0) throw SerialPortError(opt_.device, "tcgetattr (verify) failed", errno);
    if ((check.c_cflag & CSIZE) != CS8 || (check.c_lflag & (ICANON | ECHO)) != 0)
      throw SerialPortError(opt_.device, "device did not accept raw 8N1 mode", EINVAL);
    if (::cfgetospeed(&check) != speed)
      throw SerialPortError(opt_.device, "device did not accept " + std::to_string(opt_.baud) + " baud", EINVAL);

#if defined(__linux__) && defined(ASYNC_LOW_LATENCY)
    if (opt_.low_latency) {
      serial_struct ss{};
      if (::ioctl(fd_, TIOCGSERIAL, &ss) == 0) {
        ss.flags |= ASYNC_LOW_LATENCY;
        low_latency_ = ::ioctl(fd_, TIOCSSERIAL, &ss) == 0;
      }
    }
#endif
    ::tcflush(fd_, TCIOFLUSH);  // drop whatever was pending before we owned the line
  }

  SerialPortOptions opt_;
  int fd_ = -1;
  bool low_latency_ = false;
};

}  // namespace clam::robot
