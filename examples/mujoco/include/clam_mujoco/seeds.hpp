#pragma once
// Seed derivation and stable hashes for the MuJoCo experiment. Random numbers themselves come
// from clam::Rng (clam/core/rng.hpp); these helpers only turn (seed, stream) pairs into
// independent child seeds (per episode, per rollout, per regime) and names into cache keys, so
// every data set and evaluation is a pure function of its configuration.
#include <cstddef>
#include <cstdint>

namespace clam::mujoco {

/// SplitMix64 finaliser: a bijective, well-mixing 64-bit hash.
constexpr std::uint64_t splitmix64(std::uint64_t x) noexcept {
  x += 0x9E3779B97F4A7C15ull;
  x = (x ^ (x >> 30)) * 0xBF58476D1CE4E5B9ull;
  x = (x ^ (x >> 27)) * 0x94D049BB133111EBull;
  return x ^ (x >> 31);
}

/// Derive a child seed from a parent seed and a stream id (order-sensitive, well mixed).
constexpr std::uint64_t mix_seed(std::uint64_t seed, std::uint64_t stream) noexcept {
  return splitmix64(splitmix64(seed) ^ (stream * 0xD1B54A32D192ED03ull + 0x8CB92BA72F3D8DD7ull));
}

/// FNV-1a over bytes: stable string hash for cache keys and stream ids.
constexpr std::uint64_t fnv1a(const char* data, std::size_t n,
                              std::uint64_t h = 0xCBF29CE484222325ull) noexcept {
  for (std::size_t i = 0; i < n; ++i) {
    h ^= static_cast<unsigned char>(data[i]);
    h *= 0x100000001B3ull;
  }
  return h;
}

}  // namespace clam::mujoco
