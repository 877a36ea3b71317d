// The PNG writer: checksums against published check values, chunk structure, and the
// compressed stream decoded by an independent inflater (zlib) and un-filtered back to pixels.
#include <doctest/doctest.h>

#include <cstdint>
#include <cstring>
#include <string>
#include <vector>

#include "clam_mujoco/png.hpp"
#include <clam/core/rng.hpp>

#ifdef CLAM_TEST_HAVE_ZLIB
#include <zlib.h>
#endif

namespace png = clam::mujoco::png;

namespace {

std::vector<std::uint8_t> bytes(const char* s) { return {s, s + std::strlen(s)}; }

std::uint32_t be32(const std::uint8_t* p) {
  return (std::uint32_t{p[0]} << 24) | (std::uint32_t{p[1]} << 16) | (std::uint32_t{p[2]} << 8) | p[3];
}

struct Chunk {
  std::string type;
  std::vector<std::uint8_t> data;
};

// Split a PNG file into chunks, checking each CRC.
std::vector<Chunk> parse(const std::vector<std::uint8_t>& f) {
  const std::uint8_t sig[8] = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1A, '\n'};
  REQUIRE(f.size() > 8);
  REQUIRE(std::memcmp(f.data(), sig, 8) == 0);
  std::vector<Chunk> out;
  std::size_t p = 8;
  while (p < f.size()) {
    REQUIRE(p + 12 <= f.size());
    const std::uint32_t len = be32(&f[p]);
    REQUIRE(p + 12 + len <= f.size());
    Chunk c;
    c.type.assign(reinterpret_cast<const char*>(&f[p + 4]), 4);
    c.data.assign(f.begin() + p + 8, f.begin() + p + 8 + len);
    const std::uint32_t crc = be32(&f[p + 8 + len]);
    CHECK(crc == png::crc32(std::span<const std::uint8_t>(&f[p + 4], len + 4)));
    out.push_back(std::move(c));
    p += 12 + len;
  }
  return out;
}

std::vector<std::uint8_t> test_image(int w, int h, int c, std::uint64_t seed) {
  clam::Rng rng(seed);
  std::vector<std::uint8_t> img(static_cast<std::size_t>(w) * h * c);
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x)
      for (int k = 0; k < c; ++k)
        img[(static_cast<std::size_t>(y) * w + x) * c + k] =
            static_cast<std::uint8_t>((x * 7 + y * 3 + k * 50) + (rng.below(4) == 0 ? rng.below(256) : 0));
  return img;
}

#ifdef CLAM_TEST_HAVE_ZLIB
// Reverse PNG filtering (spec section 9) to get the pixels back.
std::vector<std::uint8_t> unfilter(const std::vector<std::uint8_t>& raw, int w, int h, int c) {
  const std::size_t stride = static_cast<std::size_t>(w) * c;
  REQUIRE(raw.size() == (stride + 1) * h);
  std::vector<std::uint8_t> out(stride * h);
  for (int y = 0; y < h; ++y) {
    const std::uint8_t type = raw[y * (stride + 1)];
    REQUIRE(type <= 4);
    const std::uint8_t* in = &raw[y * (stride + 1) + 1];
    std::uint8_t* row = &out[y * stride];
    const std::uint8_t* up = y > 0 ? row - stride : nullptr;
    for (std::size_t x = 0; x < stride; ++x) {
      const int a = x >= static_cast<std::size_t>(c) ? row[x - c] : 0;
      const int b = up ? up[x] : 0;
      const int cc = (up && x >= static_cast<std::size_t>(c)) ? up[x - c] : 0;
      int pred = 0;
      if (type == 1) pred = a;
      if (type == 2) pred = b;
      if (type == 3) pred = (a + b) / 2;
      if (type == 4) {
        const int p = a + b - cc, pa = std::abs(p - a), pb = std::abs(p - b), pc = std::abs(p - cc);
        pred = (pa <= pb && pa <= pc) ? a : (pb <= pc ? b : cc);
      }
      row[x] = static_cast<std::uint8_t>(in[x] + pred);
    }
  }
  return out;
}
#endif

}  // namespace

TEST_CASE("CRC-32 and Adler-32 match their published check values") {
  CHECK(png::crc32(bytes("123456789")) == 0xCBF43926u);
  CHECK(png::crc32(bytes("")) == 0u);
  CHECK(png::adler32(bytes("Wikipedia")) == 0x11E60398u);
  CHECK(png::adler32(bytes("")) == 1u);
  // Incremental use gives the same result as one call.
  const auto all = bytes("The quick brown fox jumps over the lazy dog");
  const std::uint32_t part = png::crc32(std::span(all).first(10));
  CHECK(png::crc32(std::span(all).subspan(10), part) == png::crc32(all));
  CHECK(png::crc32(all) == 0x414FA339u);
}

TEST_CASE("PNG files have a valid structure for gray, RGB and RGBA at every level") {
  for (int channels : {1, 3, 4}) {
    for (int level : {0, 1, 6, 9}) {
      const int w = 37, h = 23;
      const auto img = test_image(w, h, channels, 42 + channels);
      const auto file = png::encode(img, w, h, channels, level);
      const auto chunks = parse(file);
      REQUIRE(chunks.size() == 3);
      CHECK(chunks[0].type == "IHDR");
      CHECK(chunks[1].type == "IDAT");
      CHECK(chunks[2].type == "IEND");
      REQUIRE(chunks[0].data.size() == 13);
      CHECK(be32(&chunks[0].data[0]) == 37u);
      CHECK(be32(&chunks[0].data[4]) == 23u);
      CHECK(chunks[0].data[8] == 8);
      CHECK(chunks[0].data[9] == (channels == 1 ? 0 : channels == 3 ? 2 : 6));
      const auto& z = chunks[1].data;
      REQUIRE(z.size() >= 6);
      CHECK(((z[0] << 8) | z[1]) % 31 == 0);
      CHECK((z[0] & 0x0F) == 8);
      const auto raw = png::filter_rows(img, w, h, channels);
      CHECK(be32(&z[z.size() - 4]) == png::adler32(raw));
#ifdef CLAM_TEST_HAVE_ZLIB
      std::vector<std::uint8_t> inflated(raw.size() + 16);
      uLongf n = inflated.size();
      REQUIRE(uncompress(inflated.data(), &n, z.data(), z.size()) == Z_OK);
      inflated.resize(n);
      CHECK(inflated == raw);
      CHECK(unfilter(inflated, w, h, channels) == img);
#endif
    }
  }
}

TEST_CASE("deflate compresses redundant data and stays decodable across block limits") {
  // 200 KB: more than three stored blocks, long matches, and distances up to the window size.
  std::vector<std::uint8_t> data(200000);
  clam::Rng rng(7);
  for (std::size_t i = 0; i < data.size(); ++i)
    data[i] = i % 40000 < 1000 ? static_cast<std::uint8_t>(rng.below(256)) : static_cast<std::uint8_t>(i / 97);
  const auto stored = png::zlib_compress(data, 0);
  const auto packed = png::zlib_compress(data, 6);
  CHECK(stored.size() > data.size());
  CHECK(packed.size() < data.size() / 4);
#ifdef CLAM_TEST_HAVE_ZLIB
  for (const auto* z : {&stored, &packed}) {
    std::vector<std::uint8_t> out(data.size());
    uLongf n = out.size();
    REQUIRE(uncompress(out.data(), &n, z->data(), z->size()) == Z_OK);
    CHECK(n == data.size());
    CHECK(out == data);
  }
#endif
}

TEST_CASE("png::encode rejects bad arguments with the offending value") {
  std::vector<std::uint8_t> img(12);
  CHECK_THROWS_WITH_AS(png::encode(img, 2, 2, 2), doctest::Contains("channels must be 1, 3 or 4, got 2"),
                       std::invalid_argument);
  CHECK_THROWS_WITH_AS(png::encode(img, 3, 2, 3), doctest::Contains("expected 18 bytes, got 12"),
                       std::invalid_argument);
  CHECK_THROWS_AS(png::encode(img, 0, 2, 3), std::invalid_argument);
  CHECK_THROWS_WITH_AS(png::write("/nonexistent-dir/x.png", img, 2, 2, 3),
                       doctest::Contains("/nonexistent-dir/x.png"), std::runtime_error);
}
