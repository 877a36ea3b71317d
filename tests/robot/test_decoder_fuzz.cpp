// Fuzz the streaming decoder with random and mutated byte streams (seeded, bounded). The only
// acceptable outcomes are: a packet, "need more bytes", CrcError, MalformedPacketError. Run under
// ASan/UBSan as well (CLAM_SANITIZE=ON).
#include <clam/robot/protocol.hpp>

#include <doctest/doctest.h>

#include <chrono>
#include <random>
#include <vector>

using namespace clam::robot;
using Bytes = std::vector<std::uint8_t>;

namespace {

// Bytes biased toward the ones that matter for framing (FF, FD, 00, 55).
std::uint8_t nasty_byte(std::mt19937_64& rng) {
  static constexpr std::uint8_t special[] = {0xFF, 0xFF, 0xFD, 0x00, 0x55, 0xFE};
  if (std::uniform_int_distribution<int>(0, 2)(rng) == 0)
    return special[std::uniform_int_distribution<std::size_t>(0, std::size(special) - 1)(rng)];
  return static_cast<std::uint8_t>(std::uniform_int_distribution<int>(0, 255)(rng));
}

Packet random_packet(std::mt19937_64& rng) {
  Packet p;
  p.id = static_cast<std::uint8_t>(std::uniform_int_distribution<int>(0, 252)(rng));
  p.instruction = std::uniform_int_distribution<int>(0, 1)(rng) ? 0x55 : nasty_byte(rng);
  const int n = std::uniform_int_distribution<int>(0, 40)(rng);
  for (int i = 0; i < n; ++i) p.params.push_back(nasty_byte(rng));
  return p;
}

struct Outcome {
  std::vector<Packet> packets;
  std::size_t crc_errors = 0, malformed = 0;
};

// Feed `stream` in random chunks, draining the decoder after each; only the allowed exceptions may
// escape next() (anything else fails the test through doctest's exception reporting).
Outcome run(const Bytes& stream, std::mt19937_64& rng, std::size_t max_length = 1024) {
  Outcome out;
  PacketDecoder d(max_length);
  std::size_t i = 0;
  while (i < stream.size()) {
    const std::size_t n = std::min<std::size_t>(stream.size() - i, std::uniform_int_distribution<std::size_t>(1, 64)(rng));
    d.feed(std::span(stream).subspan(i, n));
    i += n;
    for (int guard = 0; guard < 100000; ++guard) {
      try {
        auto p = d.next();
        if (!p) break;
        out.packets.push_back(std::move(*p));
      } catch (const CrcError&) {
        ++out.crc_errors;
      } catch (const MalformedPacketError&) {
        ++out.malformed;
      }
    }
    // Bounded memory: the decoder never holds more than one maximal packet plus one chunk.
    REQUIRE(d.buffered() <= max_length + 7 + 64);
  }
  // End of stream = the bus's time-out: give up pending headers and salvage what follows them.
  for (int guard = 0; guard < 100000 && d.has_partial(); ++guard) {
    d.skip_partial();
    for (;;) {
      try {
        auto p = d.next();
        if (!p) break;
        out.packets.push_back(std::move(*p));
      } catch (const CrcError&) {
        ++out.crc_errors;
      } catch (const MalformedPacketError&) {
        ++out.malformed;
      }
    }
  }
  return out;
}

}  // namespace

TEST_CASE("fuzz: random byte streams never crash the decoder") {
  std::mt19937_64 rng(20240611);
  const auto t0 = std::chrono::steady_clock::now();
  std::size_t total = 0, packets = 0, errors = 0;
  for (int iter = 0; iter < 3000; ++iter) {
    Bytes s(std::uniform_int_distribution<std::size_t>(0, 400)(rng));
    for (auto& b : s) b = nasty_byte(rng);
    // Plant real headers now and then so the length/CRC paths get exercised.
    if (s.size() > 12 && iter % 3 == 0) {
      const std::size_t at = std::uniform_int_distribution<std::size_t>(0, s.size() - 8)(rng);
      std::copy(packet_header.begin(), packet_header.end(), s.begin() + static_cast<std::ptrdiff_t>(at));
    }
    const Outcome o = run(s, rng, 256);
    total += s.size();
    packets += o.packets.size();
    errors += o.crc_errors + o.malformed;
    for (const auto& p : o.packets) CHECK(p.id != 0xFD);  // returned packets are structurally valid
  }
  MESSAGE("random streams: " << total << " bytes, " << packets << " packets accepted, " << errors << " errors");
  CHECK(errors > 0);  // the planted headers really were rejected somewhere
  CHECK(std::chrono::steady_clock::now() - t0 < std::chrono::seconds(10));
}

TEST_CASE("fuzz: valid packets separated by header-free noise are all recovered, in order") {
  std::mt19937_64 rng(7);
  for (int iter = 0; iter < 300; ++iter) {
    std::vector<Packet> sent;
    Bytes s;
    const int n = std::uniform_int_distribution<int>(1, 10)(rng);
    for (int k = 0; k < n; ++k) {
      // noise that cannot contain FF FF FD 00 (no 0xFF at all)
      const int g = std::uniform_int_distribution<int>(0, 12)(rng);
      for (int i = 0; i < g; ++i) s.push_back(static_cast<std::uint8_t>(std::uniform_int_distribution<int>(0, 0xFE)(rng)));
      Packet p = random_packet(rng);
      const Bytes enc = encode_packet(p.id, p.instruction, p.params);
      s.insert(s.end(), enc.begin(), enc.end());
      sent.push_back(std::move(p));
    }
    const Outcome o = run(s, rng);
    REQUIRE(o.packets.size() == sent.size());
    for (std::size_t k = 0; k < sent.size(); ++k) CHECK(o.packets[k] == sent[k]);
    CHECK(o.crc_errors == 0);
  }
}

TEST_CASE("fuzz: mutated packet streams give only the specific errors, and clean packets survive") {
  std::mt19937_64 rng(99);
  std::size_t recovered = 0, clean_total = 0, crc = 0, malformed = 0;
  for (int iter = 0; iter < 1500; ++iter) {
    Bytes s;
    std::vector<Packet> clean;
    const int n = std::uniform_int_distribution<int>(2, 8)(rng);
    for (int k = 0; k < n; ++k) {
      Packet p = random_packet(rng);
      Bytes enc = encode_packet(p.id, p.instruction, p.params);
      const int mutation = std::uniform_int_distribution<int>(0, 6)(rng);
      switch (mutation) {
        case 0: enc[std::uniform_int_distribution<std::size_t>(0, enc.size() - 1)(rng)] ^= static_cast<std::uint8_t>(1u << std::uniform_int_distribution<int>(0, 7)(rng)); break;
        case 1: enc.erase(enc.begin() + static_cast<std::ptrdiff_t>(std::uniform_int_distribution<std::size_t>(0, enc.size() - 1)(rng))); break;
        case 2: enc.insert(enc.begin() + static_cast<std::ptrdiff_t>(std::uniform_int_distribution<std::size_t>(0, enc.size())(rng)), nasty_byte(rng)); break;
        case 3: enc.resize(std::uniform_int_distribution<std::size_t>(0, enc.size() - 1)(rng)); break;  // truncated
        case 4: enc[5] = nasty_byte(rng); enc[6] = nasty_byte(rng); break;                                 // LEN scrambled
        default: clean.push_back(p); break;                                                                // untouched
      }
      s.insert(s.end(), enc.begin(), enc.end());
    }
    const Outcome o = run(s, rng);
    crc += o.crc_errors;
    malformed += o.malformed;
    clean_total += clean.size();
    // Each clean packet comes out (a mutated neighbour may only add false packets if its CRC
    // happened to match, which the 16-bit CRC makes rare; count, do not require exactness).
    std::size_t j = 0;
    for (const auto& p : o.packets)
      if (j < clean.size() && p == clean[j]) ++j;
    recovered += j;
  }
  MESSAGE("mutated streams: " << recovered << "/" << clean_total << " clean packets recovered, " << crc << " CRC errors, "
                              << malformed << " malformed");
  CHECK(crc > 0);
  // A truncated packet or a scrambled LEN can legitimately hide the packet behind it until more
  // bytes arrive (the bus then salvages at its time-out); almost all must still be recovered.
  CHECK(static_cast<double>(recovered) >= 0.9 * static_cast<double>(clean_total));
}

TEST_CASE("fuzz: bounded decoder state under long noise") {
  std::mt19937_64 rng(5);
  PacketDecoder d(1024);
  for (int i = 0; i < 2000; ++i) {
    Bytes chunk(64);
    for (auto& b : chunk) b = nasty_byte(rng);
    d.feed(chunk);
    for (int k = 0; k < 1000; ++k) {
      try {
        if (!d.next()) break;
      } catch (const ProtocolError&) {
      }
    }
    REQUIRE(d.buffered() <= 1024 + 7 + 64);
  }
}
