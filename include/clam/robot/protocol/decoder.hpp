// clam/robot/protocol/decoder.hpp - a streaming decoder for Dynamixel Protocol 2.0 packets.
//
// Bytes arrive from a serial line in arbitrary pieces: a packet may be split across reads, preceded
// by noise, truncated, or corrupted. The decoder buffers bytes and frames packets by header and
// LEN field. On a bad packet it throws (CrcError, MalformedPacketError) *after* dropping only the
// first byte of the bad header, so a genuine packet hidden inside the bad one is still found by the
// next call: the decoder always makes progress and never needs to be reset after an exception.
#pragma once

#include <clam/robot/protocol/packet.hpp>

#include <algorithm>
#include <cstdint>
#include <optional>
#include <span>
#include <vector>

namespace clam::robot {

class PacketDecoder {
 public:
  /// `max_length` bounds the LEN field we accept (a corrupted LEN must not make us wait for 64 KiB).
  explicit PacketDecoder(std::size_t max_length = 1024) : max_length_(max_length) {}

  void feed(std::span<const std::uint8_t> bytes) { buf_.insert(buf_.end(), bytes.begin(), bytes.end()); }

  /// The next complete packet, or nullopt if more bytes are needed.
  /// Throws CrcError or MalformedPacketError for a bad packet; call again to continue after it.
  std::optional<Packet> next() {
    struct Compact {  // drop consumed bytes on every exit path, exceptions included
      PacketDecoder& d;
      ~Compact() { d.compact(); }
    } compact_on_exit{*this};

    const auto begin = buf_.begin() + static_cast<std::ptrdiff_t>(pos_);
    const auto hdr = std::search(begin, buf_.end(), packet_header.begin(), packet_header.end());
    if (hdr == buf_.end()) {
      // No header: everything but a possible header prefix at the end is noise.
      const std::size_t avail = buf_.size() - pos_;
      const std::size_t keep = std::min<std::size_t>(avail, packet_header.size() - 1);
      discarded_ += avail - keep;
      pos_ = buf_.size() - keep;
      return std::nullopt;
    }
    const std::size_t start = static_cast<std::size_t>(hdr - buf_.begin());
    discarded_ += start - pos_;
    pos_ = start;

    const std::size_t avail = buf_.size() - start;
    if (avail < 7) return std::nullopt;
    const std::uint8_t id = buf_[start + 4];
    const std::size_t length = static_cast<std::size_t>(buf_[start + 5]) | (static_cast<std::size_t>(buf_[start + 6]) << 8);
    if (id == 0xFD || id == 0xFF) {
      drop_one();
      throw MalformedPacketError("packet header followed by invalid ID " + detail::hex_byte(id));
    }
    if (length < 3 || length > max_length_) {
      drop_one();
      throw MalformedPacketError("packet from ID " + std::to_string(id) + " has LEN " + std::to_string(length) +
                                 " (valid: 3.." + std::to_string(max_length_) + ")");
    }
    const std::size_t total = 7 + length;
    if (avail < total) return std::nullopt;

    const std::span<const std::uint8_t> whole(buf_.data() + start, total);
    const std::uint16_t computed = crc16(whole.first(total - 2));
    const std::uint16_t received =
        static_cast<std::uint16_t>(whole[total - 2] | (static_cast<std::uint16_t>(whole[total - 1]) << 8));
    if (computed != received) {
      drop_one();
      throw CrcError(id, computed, received);
    }
    // Framing is proven by the CRC: consume the whole packet whatever its body turns out to be.
    std::vector<std::uint8_t> body;
    try {
      body = unstuff(whole.subspan(7, length - 2), id);
    } catch (...) {
      pos_ = start + total;
      throw;
    }
    pos_ = start + total;
    if (body.empty())  // cannot happen for length >= 3 (the instruction byte), kept as a guard
      throw MalformedPacketError("packet from ID " + std::to_string(id) + " has no instruction byte");
    Packet p;
    p.id = id;
    p.instruction = body[0];
    p.params.assign(body.begin() + 1, body.end());
    ++decoded_;
    return p;
  }

  /// True when a header has been seen and the decoder is waiting for the rest of that packet.
  bool has_partial() const noexcept {
    const auto begin = buf_.begin() + static_cast<std::ptrdiff_t>(pos_);
    return std::search(begin, buf_.end(), packet_header.begin(), packet_header.end()) != buf_.end();
  }

  /// Give up on a pending (incomplete) packet: a false header with a plausible LEN would otherwise
  /// swallow the real reply that follows it. Drops the first header byte so next() re-scans.
  void skip_partial() {
    const auto begin = buf_.begin() + static_cast<std::ptrdiff_t>(pos_);
    const auto hdr = std::search(begin, buf_.end(), packet_header.begin(), packet_header.end());
    if (hdr == buf_.end()) return;
    pos_ = static_cast<std::size_t>(hdr - buf_.begin());
    drop_one();
    compact();
  }

  void clear() noexcept {
    buf_.clear();
    pos_ = 0;
  }
  std::size_t buffered() const noexcept { return buf_.size() - pos_; }
  std::size_t discarded_bytes() const noexcept { return discarded_; }
  std::size_t decoded_packets() const noexcept { return decoded_; }
  std::size_t max_length() const noexcept { return max_length_; }

 private:
  void drop_one() {
    ++pos_;
    ++discarded_;
  }
  void compact() {
    if (pos_ == 0) return;
    if (pos_ >= buf_.size()) {
      buf_.clear();
      pos_ = 0;
    } else if (pos_ > 256 || pos_ * 2 > buf_.size()) {
      buf_.erase(buf_.begin(), buf_.begin() + static_cast<std::ptrdiff_t>(pos_));
      pos_ = 0;
    }
  }

  std::vector<std::uint8_t> buf_;
  std::size_t pos_ = 0;
  std::size_t max_length_;
  std::size_t discarded_ = 0;
  std::size_t decoded_ = 0;
};

/// Decode exactly one packet from a complete byte sequence (tests, tools). Throws MalformedPacketError
/// if the bytes hold no complete packet or trailing bytes remain.
inline Packet decode_packet(std::span<const std::uint8_t> bytes) {
  PacketDecoder d(0xFFFF);
  d.feed(bytes);
  auto p = d.next();
  if (!p) throw MalformedPacketError("incomplete packet (" + std::to_string(bytes.size()) + " bytes)");
  if (d.buffered() != 0)
    throw MalformedPacketError(std::to_string(d.buffered()) + " trailing bytes after the packet from ID " +
                               std::to_string(p->id));
  return *p;
}

}  // namespace clam::robot
