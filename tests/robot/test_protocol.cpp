// Dynamixel Protocol 2.0: CRC, encoding, byte stuffing, decoding, against the example packets of
// the ROBOTIS e-manual (emanual.robotis.com/docs/en/dxl/protocol2/, "Instruction Details").
#include <clam/robot/protocol.hpp>

#include <doctest/doctest.h>

#include <cerrno>
#include <string>
#include <system_error>
#include <type_traits>
#include <vector>

using namespace clam::robot;
using Bytes = std::vector<std::uint8_t>;

namespace {
std::string hex(const Bytes& b) {
  std::string s;
  char buf[4];
  for (auto x : b) {
    std::snprintf(buf, sizeof buf, "%02X ", x);
    s += buf;
  }
  return s;
}
// Decode a status packet vector and check its fields.
StatusPacket status_of(const Bytes& b) { return to_status(decode_packet(b)); }
}  // namespace

TEST_CASE("CRC-16/BUYPASS check value") {
  const std::string s = "123456789";
  const Bytes b(s.begin(), s.end());
  CHECK(crc16(b) == 0xFEE8);
  CHECK(crc16(Bytes{}) == 0x0000);
  // Incremental update equals the one-shot CRC.
  CHECK(crc16_update(crc16(std::span(b).first(4)), std::span(b).subspan(4)) == 0xFEE8);
}

TEST_CASE("ROBOTIS e-manual instruction packets") {
  SUBCASE("Ping ID 1") {
    CHECK(hex(make_ping(1)) == hex({0xFF, 0xFF, 0xFD, 0x00, 0x01, 0x03, 0x00, 0x01, 0x19, 0x4E}));
  }
  SUBCASE("Ping broadcast") {
    CHECK(hex(make_ping(broadcast_id)) == hex({0xFF, 0xFF, 0xFD, 0x00, 0xFE, 0x03, 0x00, 0x01, 0x31, 0x42}));
  }
  SUBCASE("Read ID 1, Present Position (132), 4 bytes") {
    CHECK(hex(make_read(1, 132, 4)) ==
          hex({0xFF, 0xFF, 0xFD, 0x00, 0x01, 0x07, 0x00, 0x02, 0x84, 0x00, 0x04, 0x00, 0x1D, 0x15}));
  }
  SUBCASE("Write ID 1, Goal Position (116) = 512") {
    CHECK(hex(make_write(1, 116, le_bytes(512, 4))) ==
          hex({0xFF, 0xFF, 0xFD, 0x00, 0x01, 0x09, 0x00, 0x03, 0x74, 0x00, 0x00, 0x02, 0x00, 0x00, 0xCA, 0x89}));
  }
  SUBCASE("Reg Write ID 1, Goal Velocity (104) = 200") {
    CHECK(hex(make_reg_write(1, 104, le_bytes(200, 4))) ==
          hex({0xFF, 0xFF, 0xFD, 0x00, 0x01, 0x09, 0x00, 0x04, 0x68, 0x00, 0xC8, 0x00, 0x00, 0x00, 0xAE, 0x8E}));
  }
  SUBCASE("Action ID 1") {
    CHECK(hex(make_action(1)) == hex({0xFF, 0xFF, 0xFD, 0x00, 0x01, 0x03, 0x00, 0x05, 0x02, 0xCE}));
  }
  SUBCASE("Reboot ID 1") {
    CHECK(hex(make_reboot(1)) == hex({0xFF, 0xFF, 0xFD, 0x00, 0x01, 0x03, 0x00, 0x08, 0x2F, 0x4E}));
  }
  SUBCASE("Factory Reset and Clear (generic encoder)") {
    const Bytes fr = {0x01};
    CHECK(hex(encode_packet(1, Instruction::factory_reset, fr)) ==
          hex({0xFF, 0xFF, 0xFD, 0x00, 0x01, 0x04, 0x00, 0x06, 0x01, 0xA1, 0xE6}));
    const Bytes clear = {0x01, 0x44, 0x58, 0x4C, 0x22};
    CHECK(hex(encode_packet(1, Instruction::clear, clear)) ==
          hex({0xFF, 0xFF, 0xFD, 0x00, 0x01, 0x08, 0x00, 0x10, 0x01, 0x44, 0x58, 0x4C, 0x22, 0xB1, 0xDC}));
  }
  SUBCASE("Sync Read Present Position of IDs 1 and 2") {
    const Bytes ids = {1, 2};
    CHECK(hex(make_sync_read(132, 4, ids)) ==
          hex({0xFF, 0xFF, 0xFD, 0x00, 0xFE, 0x09, 0x00, 0x82, 0x84, 0x00, 0x04, 0x00, 0x01, 0x02, 0xCE, 0xFA}));
  }
  SUBCASE("Sync Write Goal Position: ID 1 = 150, ID 2 = 170") {
    const std::vector<SyncWriteItem> items = {{1, le_bytes(150, 4)}, {2, le_bytes(170, 4)}};
    CHECK(hex(make_sync_write(116, 4, items)) ==
          hex({0xFF, 0xFF, 0xFD, 0x00, 0xFE, 0x11, 0x00, 0x83, 0x74, 0x00, 0x04, 0x00, 0x01, 0x96, 0x00, 0x00, 0x00,
               0x02, 0xAA, 0x00, 0x00, 0x00, 0x82, 0x87}));
  }
  SUBCASE("Bulk Read: ID 1 voltage (144, 2 B), ID 2 temperature (146, 1 B)") {
    const std::vector<BulkReadItem> items = {{1, 144, 2}, {2, 146, 1}};
    CHECK(hex(make_bulk_read(items)) == hex({0xFF, 0xFF, 0xFD, 0x00, 0xFE, 0x0D, 0x00, 0x92, 0x01, 0x90, 0x00, 0x02,
                                             0x00, 0x02, 0x92, 0x00, 0x01, 0x00, 0x1A, 0x05}));
  }
  SUBCASE("Bulk Write: ID 1 Max Voltage Limit = 160, ID 2 Temperature Limit = 80") {
    const std::vector<BulkWriteItem> items = {{1, 32, le_bytes(160, 2)}, {2, 31, le_bytes(80, 1)}};
    CHECK(hex(make_bulk_write(items)) == hex({0xFF, 0xFF, 0xFD, 0x00, 0xFE, 0x10, 0x00, 0x93, 0x01, 0x20, 0x00, 0x02,
                                              0x00, 0xA0, 0x00, 0x02, 0x1F, 0x00, 0x01, 0x00, 0x50, 0xB7, 0x68}));
  }
}

TEST_CASE("ROBOTIS e-manual status packets decode, and encode back byte for byte") {
  struct Vec {
    const char* what;
    Bytes bytes;
    std::uint8_t id;
    Bytes params;
  };
  const std::vector<Vec> vectors = {
      {"Ping reply ID 1 (model 1030, fw 38)",
       {0xFF, 0xFF, 0xFD, 0x00, 0x01, 0x07, 0x00, 0x55, 0x00, 0x06, 0x04, 0x26, 0x65, 0x5D}, 1, {0x06, 0x04, 0x26}},
      {"Ping reply ID 2", {0xFF, 0xFF, 0xFD, 0x00, 0x02, 0x07, 0x00, 0x55, 0x00, 0x06, 0x04, 0x26, 0x6F, 0x6D}, 2, {0x06, 0x04, 0x26}},
      {"Read reply ID 1 (166)", {0xFF, 0xFF, 0xFD, 0x00, 0x01, 0x08, 0x00, 0x55, 0x00, 0xA6, 0x00, 0x00, 0x00, 0x8C, 0xC0}, 1, {0xA6, 0, 0, 0}},
      {"Sync Read reply ID 2 (2079)", {0xFF, 0xFF, 0xFD, 0x00, 0x02, 0x08, 0x00, 0x55, 0x00, 0x1F, 0x08, 0x00, 0x00, 0xBA, 0xBE}, 2, {0x1F, 0x08, 0, 0}},
      {"Write reply ID 1", {0xFF, 0xFF, 0xFD, 0x00, 0x01, 0x04, 0x00, 0x55, 0x00, 0xA1, 0x0C}, 1, {}},
      {"Bulk Read reply ID 1 (119)", {0xFF, 0xFF, 0xFD, 0x00, 0x01, 0x06, 0x00, 0x55, 0x00, 0x77, 0x00, 0xC3, 0x69}, 1, {0x77, 0x00}},
      {"Bulk Read reply ID 2 (36)", {0xFF, 0xFF, 0xFD, 0x00, 0x02, 0x05, 0x00, 0x55, 0x00, 0x24, 0x8B, 0xA9}, 2, {0x24}},
  };
  for (const auto& v : vectors) {
    CAPTURE(v.what);
    const StatusPacket s = status_of(v.bytes);
    CHECK(s.id == v.id);
    CHECK(s.error == 0);
    CHECK(s.params == v.params);
    CHECK(hex(encode_status(v.id, 0, v.params)) == hex(v.bytes));
  }
  const StatusPacket ping = status_of(vectors[0].bytes);
  CHECK(get_le(std::span(ping.params).first(2)) == 1030);
  CHECK(get_le(status_of(vectors[3].bytes).params) == 2079);
}

TEST_CASE("byte stuffing") {
  SUBCASE("FF FF FD in the parameters gets an extra FD, counted in LEN, undone on decode") {
    const Bytes data = {0xFF, 0xFF, 0xFD, 0x10};
    const Bytes pkt = make_write(7, 100, data);
    // header(4) id len(2) inst addr(2) FF FF FD FD 10 crc(2)
    REQUIRE(pkt.size() == 17);
    CHECK(pkt[5] == 10);  // LEN = inst 1 + addr 2 + 5 stuffed data + crc 2
    CHECK(pkt[10] == 0xFF);
    CHECK(pkt[11] == 0xFF);
    CHECK(pkt[12] == 0xFD);
    CHECK(pkt[13] == 0xFD);
    CHECK(pkt[14] == 0x10);
    const Packet p = decode_packet(pkt);
    CHECK(p.id == 7);
    CHECK(p.instruction == static_cast<std::uint8_t>(Instruction::write));
    const Bytes expected = {100, 0, 0xFF, 0xFF, 0xFD, 0x10};
    CHECK(p.params == expected);
  }
  SUBCASE("round trip of nasty patterns") {
    const std::vector<Bytes> cases = {
        {0xFF, 0xFF, 0xFD},
        {0xFF, 0xFF, 0xFD, 0xFD},
        {0xFF, 0xFF, 0xFF, 0xFD},
        {0xFF, 0xFF, 0xFD, 0xFF, 0xFF, 0xFD},
        {0xFD, 0xFD, 0xFF, 0xFF},
        {0xFF, 0xFF, 0xFD, 0x00},  // a complete header inside the parameters
    };
    for (const auto& c : cases) {
      CAPTURE(hex(c));
      CHECK(unstuff(stuff(c)) == c);
      const Packet p = decode_packet(encode_packet(1, Instruction::write, c));
      CHECK(p.params == c);
    }
    CHECK(stuff(Bytes{0xFF, 0xFF, 0xFD, 0xFF, 0xFF, 0xFD}) == Bytes{0xFF, 0xFF, 0xFD, 0xFD, 0xFF, 0xFF, 0xFD, 0xFD});
    CHECK(stuff(Bytes{0xFF, 0xFF, 0xFF, 0xFD}) == Bytes{0xFF, 0xFF, 0xFF, 0xFD, 0xFD});
  }
  SUBCASE("a header pattern inside a packet never resynchronizes the decoder") {
    const Bytes data = {0xFF, 0xFF, 0xFD, 0x00, 0x05, 0x03, 0x00};
    PacketDecoder d;
    d.feed(encode_packet(3, Instruction::write, data));
    auto p = d.next();
    REQUIRE(p);
    CHECK(p->id == 3);
    CHECK(p->params == data);
    CHECK(!d.next());
  }
  SUBCASE("missing stuffing byte is a MalformedPacketError") {
    CHECK_THROWS_AS(unstuff(Bytes{0x03, 0xFF, 0xFF, 0xFD, 0x01}), MalformedPacketError);
    CHECK_THROWS_AS(unstuff(Bytes{0x03, 0xFF, 0xFF, 0xFD}), MalformedPacketError);
  }
}

TEST_CASE("streaming decoder") {
  const Bytes a = encode_status(1, 0, Bytes{0xA6, 0, 0, 0});
  const Bytes b = encode_status(2, 0, Bytes{0x1F, 0x08, 0, 0});

  SUBCASE("split into single bytes") {
    PacketDecoder d;
    int got = 0;
    for (std::uint8_t x : a) {
      d.feed(std::span(&x, 1));
      if (auto p = d.next()) {
        ++got;
        CHECK(p->id == 1);
      }
    }
    CHECK(got == 1);
  }
  SUBCASE("garbage before the header is skipped and counted") {
    Bytes s = {0x00, 0x12, 0xFF, 0xFF, 0xFD, 0x55, 0xFF, 0xFF};
    s.insert(s.end(), a.begin(), a.end());
    PacketDecoder d;
    d.feed(s);
    auto p = d.next();
    REQUIRE(p);
    CHECK(p->id == 1);
    CHECK(d.discarded_bytes() == 8);
  }
  SUBCASE("two packets in one read") {
    Bytes s = a;
    s.insert(s.end(), b.begin(), b.end());
    PacketDecoder d;
    d.feed(s);
    CHECK(d.next()->id == 1);
    CHECK(d.next()->id == 2);
    CHECK(!d.next());
  }
  SUBCASE("wrong CRC throws CrcError naming ID and both CRCs, then the next packet is found") {
    Bytes bad = a;
    bad.back() ^= 0x01;
    Bytes s = bad;
    s.insert(s.end(), b.begin(), b.end());
    PacketDecoder d;
    d.feed(s);
    try {
      d.next();
      FAIL("no CrcError");
    } catch (const CrcError& e) {
      CHECK(e.id() == 1);
      CHECK(e.expected() == 0xC08C);
      CHECK(e.received() == 0xC18C);
      CHECK(std::string(e.what()).find("ID 1") != std::string::npos);
      CHECK(std::string(e.what()).find("0xC08C") != std::string::npos);
    }
    std::optional<Packet> p;
    while (!p) p = d.next();  // resynchronizes
    CHECK(p->id == 2);
  }
  SUBCASE("a truncated packet followed by a complete one: CRC error, then recovery") {
    Bytes s(a.begin(), a.begin() + 9);  // first 9 bytes only
    s.insert(s.end(), b.begin(), b.end());
    PacketDecoder d;
    d.feed(s);
    bool crc_seen = false;
    std::optional<Packet> p;
    for (int i = 0; i < 10 && !p; ++i) {
      try {
        p = d.next();
      } catch (const CrcError&) {
        crc_seen = true;
      }
    }
    CHECK(crc_seen);
    REQUIRE(p);
    CHECK(p->id == 2);
  }
  SUBCASE("a false header with a plausible LEN can be skipped at a time-out") {
    Bytes s = {0xFF, 0xFF, 0xFD, 0x00, 0x01, 0x40, 0x00};  // LEN 64: would swallow b
    s.insert(s.end(), b.begin(), b.end());
    PacketDecoder d;
    d.feed(s);
    CHECK(!d.next());  // waiting for 64 bytes
    CHECK(d.has_partial());
    d.skip_partial();
    auto p = d.next();
    REQUIRE(p);
    CHECK(p->id == 2);
  }
  SUBCASE("bad LEN and bad ID are MalformedPacketError") {
    PacketDecoder d(64);
    d.feed(Bytes{0xFF, 0xFF, 0xFD, 0x00, 0x01, 0x02, 0x00});  // LEN 2 < 3
    CHECK_THROWS_AS(d.next(), MalformedPacketError);
    d.clear();
    d.feed(Bytes{0xFF, 0xFF, 0xFD, 0x00, 0x01, 0x00, 0x10});  // LEN 4096 > 64
    try {
      d.next();
      FAIL("no error");
    } catch (const MalformedPacketError& e) {
      CHECK(std::string(e.what()).find("LEN 4096") != std::string::npos);
    }
    d.clear();
    d.feed(Bytes{0xFF, 0xFF, 0xFD, 0x00, 0xFF, 0x03, 0x00, 0x01, 0x00, 0x00});
    CHECK_THROWS_AS(d.next(), MalformedPacketError);
  }
  SUBCASE("a status packet without error byte") {
    const Bytes s = encode_packet(4, Instruction::status, {});
    CHECK_THROWS_AS(status_of(s), MalformedPacketError);
  }
  SUBCASE("an instruction packet is not a status packet") {
    CHECK_THROWS_AS(status_of(make_ping(1)), MalformedPacketError);
  }
  SUBCASE("noise without a header does not grow the buffer") {
    PacketDecoder d;
    Bytes noise(10000, 0x42);
    d.feed(noise);
    CHECK(!d.next());
    CHECK(d.buffered() <= 3);
  }
  SUBCASE("ProtocolError is the common base") {
    Bytes bad = a;
    bad[9] ^= 0x80;
    CHECK_THROWS_AS(decode_packet(bad), ProtocolError);
    CHECK_THROWS_AS(decode_packet(bad), std::runtime_error);
  }
}

TEST_CASE("every robot error is a clam::Error; a bad robot configuration value is a clam::ConfigError") {
  static_assert(std::is_base_of_v<clam::Error, ProtocolError>);
  static_assert(std::is_base_of_v<clam::Error, SerialPortError>);
  static_assert(std::is_base_of_v<clam::Error, ServoConfigError>);
  static_assert(std::is_base_of_v<clam::Error, SafetyViolation>);
  static_assert(std::is_base_of_v<clam::Error, RobotFault>);
  static_assert(std::is_base_of_v<clam::Error, TorqueOffError>);
  try {
    make_ping(0xFD);
    FAIL("a reserved ID was accepted");
  } catch (const clam::Error& e) {  // one handler for the library's and the robot's boundary errors
    CHECK(std::string(e.what()).find("253") != std::string::npos);
  }
  const SerialPortError port("/dev/ttyX", "open failed", ENOENT);
  CHECK(port.code().value() == ENOENT);
  CHECK(std::string(port.what()) == "serial port /dev/ttyX: open failed: " + std::error_code(ENOENT, std::generic_category()).message());
}

TEST_CASE("servo error byte") {
  const StatusPacket s = status_of(encode_status(4, 0x86, {}));
  CHECK(s.alert());
  CHECK(s.error_number() == 0x06);
  const ServoError e(4, 0x86, "Write of Goal Position");
  CHECK(e.id() == 4);
  CHECK(e.alert());
  CHECK(e.error_number() == 6);
  const std::string w = e.what();
  CHECK(w.find("servo ID 4") != std::string::npos);
  CHECK(w.find("Data Limit Error") != std::string::npos);
  CHECK(w.find("0x86") != std::string::npos);
  CHECK(w.find("hardware alert") != std::string::npos);
  CHECK(describe_hardware_error(0x24) == "Overheating Error, Overload Error");
  CHECK(describe_hardware_error(0) == "none");
}

TEST_CASE("builders validate their arguments") {
  CHECK_THROWS_AS(make_ping(0xFD), clam::ConfigError);
  CHECK_THROWS_AS(make_ping(0xFF), clam::ConfigError);
  const Bytes dup = {1, 2, 1};
  CHECK_THROWS_AS(make_sync_read(132, 4, dup), clam::ConfigError);
  const std::vector<SyncWriteItem> wrong = {{1, Bytes{1, 2}}};
  CHECK_THROWS_AS(make_sync_write(116, 4, wrong), clam::ConfigError);
  const Bytes bcast = {1, broadcast_id};
  CHECK_THROWS_AS(make_sync_read(132, 4, bcast), clam::ConfigError);
}
