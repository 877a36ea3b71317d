#pragma once
// FrameStore: image frames kept as uint8 in memory and converted to floats only when a batch is
// gathered. A 100k-frame corpus of 64x64x3 frames is 1.2 GB as bytes and 4.9 GB as floats.
//   bytes  frame i is frame_size() = H*W*C bytes from i * frame_size(), pixels in (row, column,
//          channel) order, channel fastest: the bytes of a uint8 (N, H, W, C) .npy array, and
//          the row order of an image column (docs/architecture.md, "Image tensors").
//   floats x = u / 255 (in [0, 1]), or per channel (u / 255 - mean[c]) / std[c] once
//          set_channel_normalization is called. The conversion is a 256-entry table per channel
//          built in T's own arithmetic, so float frames are bitwise T(u) / T(255) (what loading
//          used to store) and gathering costs one lookup per byte.
// Copies share the bytes (they are immutable once loaded); append() copies them first when they
// are shared, so a copy never sees another's growth.
#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <memory>
#include <span>
#include <string>
#include <type_traits>
#include <vector>

#include "../core/error.hpp"
#include "../core/tensor.hpp"

namespace clam {

// uint8 frames as columns: (H*W*C, n), column = one frame (the layout FrameStore stores).
using FrameMat = Eigen::Matrix<std::uint8_t, Eigen::Dynamic, Eigen::Dynamic>;

struct FrameShape {
  Index height = 0, width = 0, channels = 0;
  Index size() const { return height * width * channels; }
  bool operator==(const FrameShape&) const = default;
  std::string str() const { return std::to_string(height) + "x" + std::to_string(width) + "x" + std::to_string(channels); }
};

// A frame read with its pixels moved by (dy, dx): output pixel (y, x) is input pixel
// (clamp(y + dy), clamp(x + dx)), i.e. the frame padded by replicating its border and cropped
// back at an offset (random_shift.hpp draws them).
struct FrameShift {
  Index dy = 0, dx = 0;
};

class FrameStore {
 public:
  FrameStore() = default;
  explicit FrameStore(FrameShape s) : shape_(s) {
    require(s.height > 0 && s.width > 0 && s.channels > 0, "FrameStore: frame size must be positive (got " + s.str() + ")");
    require(s.channels <= kMaxChannels, "FrameStore: at most " + std::to_string(kMaxChannels) + " channels (got " + s.str() + ")");
    reset_tables();
  }
  // Takes `bytes` (a whole number of frames) without copying them.
  FrameStore(FrameShape s, std::vector<std::uint8_t> bytes) : FrameStore(s) {
    if (bytes.size() % static_cast<std::size_t>(s.size()) != 0)
      throw ShapeError("FrameStore: " + std::to_string(bytes.size()) + " bytes are not a whole number of " + s.str() + " frames");
    bytes_ = std::make_shared<std::vector<std::uint8_t>>(std::move(bytes));
  }

  static constexpr Index kMaxChannels = 64;

  const FrameShape& shape() const { return shape_; }
  Index frame_size() const { return shape_.size(); }
  Index size() const { return bytes_ ? static_cast<Index>(bytes_->size()) / frame_size() : 0; }
  std::span<const std::uint8_t> bytes() const { return bytes_ ? std::span<const std::uint8_t>(*bytes_) : std::span<const std::uint8_t>(); }
  const std::uint8_t* frame(Index i) const { return bytes_->data() + i * frame_size(); }
  // The frames [first, first + count) as a FrameMat (a copy).
  FrameMat frames(Index first, Index count) const {
    check_range(first, count, "frames");
    return Eigen::Map<const FrameMat>(frame(first), frame_size(), count);
  }

  // Appends `count` frames (count * frame_size() bytes).
  void append(const std::uint8_t* data, Index count) {
    require(count >= 0, "FrameStore::append: count must be >= 0");
    if (!bytes_)
      bytes_ = std::make_shared<std::vector<std::uint8_t>>();
    else if (bytes_.use_count() > 1)
      bytes_ = std::make_shared<std::vector<std::uint8_t>>(*bytes_);
    bytes_->insert(bytes_->end(), data, data + count * frame_size());
  }

  // ---- conversion to floats

  // Per-channel normalisation applied after scaling to [0, 1]: (u / 255 - mean[c]) / stddev[c].
  void set_channel_normalization(const std::vector<double>& mean, const std::vector<double>& stddev) {
    const auto C = static_cast<std::size_t>(shape_.channels);
    if (mean.size() != C || stddev.size() != C)
      throw ConfigError("FrameStore: channel normalisation needs " + std::to_string(C) + " means and standard deviations (got " +
                        std::to_string(mean.size()) + " and " + std::to_string(stddev.size()) + ")");
    for (std::size_t c = 0; c < C; ++c)
      if (!std::isfinite(mean[c]) || !std::isfinite(stddev[c]) || stddev[c] <= 0)
        throw ConfigError("FrameStore: channel " + std::to_string(c) + " has mean " + std::to_string(mean[c]) + " and standard deviation " +
                          std::to_string(stddev[c]) + " (finite, and a positive deviation, required)");
    mean_ = mean;
    std_ = stddev;
    reset_tables();
  }
  void clear_channel_normalization() {
    mean_.clear();
    std_.clear();
    reset_tables();
  }
  bool channel_normalized() const { return !mean_.empty(); }
  const std::vector<double>& channel_mean() const { return mean_; }
  const std::vector<double>& channel_stddev() const { return std_; }

  // Mean and standard deviation of u / 255 per channel over every stored frame (a constant
  // channel gets deviation 1, as Normalizer does), e.g. for set_channel_normalization.
  void channel_statistics(std::vector<double>& mean, std::vector<double>& stddev) const {
    const auto C = static_cast<std::size_t>(shape_.channels);
    std::vector<std::array<std::uint64_t, 256>> hist(C);
    for (auto& h : hist) h.fill(0);
    const auto b = bytes();
    for (std::size_t i = 0; i < b.size(); ++i) ++hist[i % C][b[i]];
    mean.assign(C, 0.0);
    stddev.assign(C, 1.0);
    for (std::size_t c = 0; c < C; ++c) {
      double n = 0, s = 0, s2 = 0;
      for (int u = 0; u < 256; ++u) {
        const double k = double(hist[c][u]), x = u / 255.0;
        n += k;
        s += k * x;
        s2 += k * x * x;
      }
      if (n == 0) continue;
      mean[c] = s / n;
      const double var = std::max(0.0, s2 / n - mean[c] * mean[c]);
      stddev[c] = var > 1e-12 ? std::sqrt(var) : 1.0;
    }
  }

  // Frame i as frame_size() floats at `out`, optionally shifted.
  template <class T>
  void convert(Index i, T* out, FrameShift shift = {}) const {
    const T* lut = table<T>();
    const std::uint8_t* src = frame(i);
    const Index H = shape_.height, W = shape_.width, C = shape_.channels, D = frame_size();
    if (shift.dy == 0 && shift.dx == 0) {
      if (C == 1) {
        for (Index k = 0; k < D; ++k) out[k] = lut[src[k]];
      } else {
        for (Index k = 0, c = 0; k < D; ++k, c = c + 1 == C ? 0 : c + 1) out[k] = lut[c * 256 + src[k]];
      }
      return;
    }
    for (Index y = 0; y < H; ++y) {
      const std::uint8_t* row = src + std::clamp<Index>(y + shift.dy, 0, H - 1) * W * C;
      for (Index x = 0; x < W; ++x) {
        const std::uint8_t* px = row + std::clamp<Index>(x + shift.dx, 0, W - 1) * C;
        for (Index c = 0; c < C; ++c) *out++ = lut[c * 256 + px[c]];
      }
    }
  }
  // The listed frames as columns of `out` (frame_size(), ids.size()): the gatherer an image
  // policy trainer uses for o_t batches (a window sampler gathers whole windows).
  template <class T>
  void gather_frames(std::span<const Index> ids, Mat<T>& out) const {
    ensure_shape(out, frame_size(), static_cast<Index>(ids.size()));
    for (std::size_t j = 0; j < ids.size(); ++j) {
      check_range(ids[j], 1, "gather_frames");
      convert(ids[j], out.col(static_cast<Index>(j)).data());
    }
  }

 private:
  void check_range(Index first, Index count, const char* who) const {
    if (first < 0 || count < 0 || first + count > size())
      throw ShapeError(std::string("FrameStore::") + who + ": frames [" + std::to_string(first) + ", " + std::to_string(first + count) +
                       ") outside the " + std::to_string(size()) + " stored");
  }
  template <class T>
  static T entry(int u, const std::vector<double>& mean, const std::vector<double>& stddev, std::size_t c) {
    const T x = T(u) / T(255);
    return mean.empty() ? x : (x - T(mean[c])) / T(stddev[c]);
  }
  void reset_tables() {
    const auto C = static_cast<std::size_t>(shape_.channels);
    lut_f_.resize(256 * C);
    lut_d_.resize(256 * C);
    for (std::size_t c = 0; c < C; ++c)
      for (int u = 0; u < 256; ++u) {
        lut_f_[c * 256 + static_cast<std::size_t>(u)] = entry<float>(u, mean_, std_, c);
        lut_d_[c * 256 + static_cast<std::size_t>(u)] = entry<double>(u, mean_, std_, c);
      }
  }
  template <class T>
  const T* table() const {
    static_assert(std::is_same_v<T, float> || std::is_same_v<T, double>, "FrameStore converts to float or double");
    if constexpr (std::is_same_v<T, float>)
      return lut_f_.data();
    else
      return lut_d_.data();
  }

  FrameShape shape_{};
  std::shared_ptr<std::vector<std::uint8_t>> bytes_;
  std::vector<double> mean_, std_;
  std::vector<float> lut_f_;
  std::vector<double> lut_d_;
};

}  // namespace clam
