#pragma once
// Size arithmetic that reports overflow instead of wrapping, and the caps on sizes read from
// files. Every product or sum of sizes that came from a file (checkpoint metadata, tensor shapes,
// .npy headers, episode lengths) goes through these before anything is allocated from it.
#include <cstdint>
#include <type_traits>

namespace clam {

// A dimension read from a file (a layer width, an observation, action or latent size, a chunk
// length) is at most 2^24 = 16,777,216. The element count of everything built from a file is
// further bounded by what the file itself holds (checked where the file is read).
inline constexpr std::int64_t kMaxFileDim = std::int64_t(1) << 24;

// out = a * b / a + b; false (and out unspecified) when the exact result does not fit in Int.
template <class Int>
[[nodiscard]] constexpr bool checked_mul(Int a, Int b, Int& out) {
  static_assert(std::is_integral_v<Int>);
  return !__builtin_mul_overflow(a, b, &out);
}
template <class Int>
[[nodiscard]] constexpr bool checked_add(Int a, Int b, Int& out) {
  static_assert(std::is_integral_v<Int>);
  return !__builtin_add_overflow(a, b, &out);
}

}  // namespace clam
