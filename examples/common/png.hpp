#pragma once
// PNG encoding and decoding for the examples (renders, charts) with libpng's simplified API
// (libpng 1.6: png_image_*), which reports errors by return value instead of longjmp.
// 8-bit gray, RGB or RGBA; rows top first. Errors are std::invalid_argument (bad sizes) or
// std::runtime_error naming the file or libpng's message.
#include <png.h>

#include <cstdint>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <span>
#include <stdexcept>
#include <string>
#include <vector>

namespace clam::examples::png {

struct Image {
  int width = 0, height = 0, channels = 0;
  std::vector<std::uint8_t> pixels;  // width * height * channels, row-major
};

namespace detail {
inline png_uint_32 format_of(int channels) {
  switch (channels) {
    case 1: return PNG_FORMAT_GRAY;
    case 3: return PNG_FORMAT_RGB;
    case 4: return PNG_FORMAT_RGBA;
    default: throw std::invalid_argument("png: channels must be 1, 3 or 4, got " + std::to_string(channels));
  }
}
}  // namespace detail

/// Encode 8-bit pixels as a PNG file image. level <= 3 asks libpng for fast, larger output
/// (PNG_IMAGE_FLAG_FAST); otherwise libpng's default compression.
inline std::vector<std::uint8_t> encode(std::span<const std::uint8_t> pixels, int width, int height, int channels = 3, int level = 6) {
  if (width < 1 || height < 1) throw std::invalid_argument("png::encode: bad size " + std::to_string(width) + "x" + std::to_string(height));
  const png_uint_32 format = detail::format_of(channels);
  const std::size_t need = static_cast<std::size_t>(width) * static_cast<std::size_t>(height) * static_cast<std::size_t>(channels);
  if (pixels.size() != need)
    throw std::invalid_argument("png::encode: expected " + std::to_string(need) + " bytes, got " + std::to_string(pixels.size()));
  png_image image;
  std::memset(&image, 0, sizeof image);
  image.version = PNG_IMAGE_VERSION;
  image.width = static_cast<png_uint_32>(width);
  image.height = static_cast<png_uint_32>(height);
  image.format = format;
  image.flags = level <= 3 ? PNG_IMAGE_FLAG_FAST : 0;
  png_alloc_size_t size = 0;
  if (!png_image_write_to_memory(&image, nullptr, &size, 0, pixels.data(), 0, nullptr))
    throw std::runtime_error(std::string("png::encode: ") + image.message);
  std::vector<std::uint8_t> out(size);
  if (!png_image_write_to_memory(&image, out.data(), &size, 0, pixels.data(), 0, nullptr))
    throw std::runtime_error(std::string("png::encode: ") + image.message);
  out.resize(size);
  return out;
}

/// Decode a PNG file image to 8-bit pixels with `channels` (1, 3, 4; 0 = the file's own: 1 for
/// gray, 4 with alpha, else 3).
inline Image decode(std::span<const std::uint8_t> file, int channels = 0) {
  png_image image;
  std::memset(&image, 0, sizeof image);
  image.version = PNG_IMAGE_VERSION;
  if (!png_image_begin_read_from_memory(&image, file.data(), file.size()))
    throw std::runtime_error(std::string("png::decode: ") + image.message);
  if (channels == 0) channels = (image.format & PNG_FORMAT_FLAG_ALPHA) ? 4 : (image.format & PNG_FORMAT_FLAG_COLOR) ? 3 : 1;
  image.format = detail::format_of(channels);
  Image out;
  out.width = static_cast<int>(image.width);
  out.height = static_cast<int>(image.height);
  out.channels = channels;
  out.pixels.resize(PNG_IMAGE_SIZE(image));
  if (!png_image_finish_read(&image, nullptr, out.pixels.data(), 0, nullptr)) {
    const std::string msg = image.message;
    png_image_free(&image);
    throw std::runtime_error("png::decode: " + msg);
  }
  return out;
}

/// Write a PNG file; throws std::runtime_error naming the file on I/O failure.
inline void write(const std::filesystem::path& path, std::span<const std::uint8_t> pixels, int width, int height, int channels = 3,
                  int level = 6) {
  const auto bytes = encode(pixels, width, height, channels, level);
  std::ofstream f(path, std::ios::binary | std::ios::trunc);
  if (!f) throw std::runtime_error("png::write: cannot open '" + path.string() + "' for writing");
  f.write(reinterpret_cast<const char*>(bytes.data()), static_cast<std::streamsize>(bytes.size()));
  f.close();
  if (!f) throw std::runtime_error("png::write: write to '" + path.string() + "' failed");
}

/// Read a PNG file (see decode).
inline Image read(const std::filesystem::path& path, int channels = 0) {
  std::ifstream f(path, std::ios::binary);
  if (!f) throw std::runtime_error("png::read: cannot open '" + path.string() + "'");
  const std::vector<std::uint8_t> bytes((std::istreambuf_iterator<char>(f)), std::istreambuf_iterator<char>());
  try {
    return decode(bytes, channels);
  } catch (const std::runtime_error& e) {
    throw std::runtime_error(path.string() + ": " + e.what());
  }
}

}  // namespace clam::examples::png
