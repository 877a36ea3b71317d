// The PNG writer (libpng, examples/common/png.hpp behind clam_mujoco/png.hpp): what it writes
// reads back pixel for pixel through libpng's decoder, for gray, RGB and RGBA at both speed
// settings; the header says the right size and colour type; bad input is refused naming it.
#include <doctest/doctest.h>

#include <clam/core/rng.hpp>

#include <cstdint>
#include <cstring>
#include <filesystem>
#include <string>
#include <unistd.h>
#include <vector>

#include "clam_mujoco/png.hpp"

namespace png = clam::mujoco::png;

namespace {

std::uint32_t be32(const std::uint8_t* p) {
  return (std::uint32_t{p[0]} << 24) | (std::uint32_t{p[1]} << 16) | (std::uint32_t{p[2]} << 8) | p[3];
}

// Smooth ramps plus random speckles: both filters and literals get exercised.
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

}  // namespace

TEST_CASE("PNG files read back pixel for pixel for gray, RGB and RGBA, fast and default compression") {
  for (int channels : {1, 3, 4})
    for (int level : {0, 6}) {
      INFO("channels " << channels << ", level " << level);
      const int w = 37, h = 23;
      const auto img = test_image(w, h, channels, 42 + channels);
      const auto file = png::encode(img, w, h, channels, level);
      const std::uint8_t sig[8] = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1A, '\n'};
      REQUIRE(file.size() > 33);
      CHECK(std::memcmp(file.data(), sig, 8) == 0);
      CHECK(std::string(file.begin() + 12, file.begin() + 16) == "IHDR");
      CHECK(be32(&file[16]) == 37u);
      CHECK(be32(&file[20]) == 23u);
      CHECK(file[24] == 8);  // bit depth
      CHECK(file[25] == (channels == 1 ? 0 : channels == 3 ? 2 : 6));
      const png::Image back = png::decode(file);
      CHECK(back.width == w);
      CHECK(back.height == h);
      CHECK(back.channels == channels);
      CHECK(back.pixels == img);
    }
}

TEST_CASE("PNG compression shrinks redundant images; write and read go through files") {
  const int w = 300, h = 200;
  std::vector<std::uint8_t> flat(static_cast<std::size_t>(w) * h * 3, 200);
  CHECK(png::encode(flat, w, h, 3).size() < flat.size() / 50);
  const auto img = test_image(w, h, 3, 7);
  const auto path = std::filesystem::temp_directory_path() / ("clam_png_test_" + std::to_string(::getpid()) + ".png");
  png::write(path, img, w, h, 3);
  const png::Image back = png::read(path);
  CHECK(back.pixels == img);
  CHECK(png::read(path, 4).pixels.size() == static_cast<std::size_t>(w) * h * 4);  // converted on request
  std::filesystem::remove(path);
}

TEST_CASE("png::encode / decode reject bad arguments and corrupted files with the offending value") {
  std::vector<std::uint8_t> img(12);
  CHECK_THROWS_WITH_AS(png::encode(img, 2, 2, 2), doctest::Contains("channels must be 1, 3 or 4, got 2"), std::invalid_argument);
  CHECK_THROWS_WITH_AS(png::encode(img, 3, 2, 3), doctest::Contains("expected 18 bytes, got 12"), std::invalid_argument);
  CHECK_THROWS_AS(png::encode(img, 0, 2, 3), std::invalid_argument);
  CHECK_THROWS_WITH_AS(png::write("/nonexistent-dir/x.png", img, 2, 2, 3), doctest::Contains("/nonexistent-dir/x.png"), std::runtime_error);
  auto file = png::encode(test_image(16, 16, 3, 1), 16, 16, 3);
  CHECK_THROWS_AS(png::decode(std::vector<std::uint8_t>(file.begin(), file.begin() + 40)), std::runtime_error);  // truncated
  file[0] = 'X';
  CHECK_THROWS_AS(png::decode(file), std::runtime_error);  // not a PNG
  CHECK_THROWS_WITH_AS(png::read("/nonexistent-dir/x.png"), doctest::Contains("/nonexistent-dir/x.png"), std::runtime_error);
}
