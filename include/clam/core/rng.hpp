#pragma once
// Deterministic, portable random numbers: xoshiro256** seeded through splitmix64, and our own
// uniform / normal transforms (std::normal_distribution differs between standard libraries).
#include "tensor.hpp"

#include <array>
#include <bit>
#include <cmath>
#include <cstdint>
#include <limits>

namespace clam {

class Rng {
 public:
  using result_type = std::uint64_t;
  explicit Rng(std::uint64_t seed = 0) { reseed(seed); }

  void reseed(std::uint64_t seed) {
    std::uint64_t x = seed;
    for (auto& s : s_) s = splitmix64(x);
    has_spare_ = false;
  }
  static constexpr result_type min() { return 0; }
  static constexpr result_type max() { return std::numeric_limits<result_type>::max(); }

  result_type operator()() {
    const std::uint64_t result = rotl(s_[1] * 5, 7) * 9;
    const std::uint64_t t = s_[1] << 17;
    s_[2] ^= s_[0];
    s_[3] ^= s_[1];
    s_[1] ^= s_[2];
    s_[0] ^= s_[3];
    s_[2] ^= t;
    s_[3] = rotl(s_[3], 45);
    return result;
  }
  // Uniform in [0, 1) with 53 random bits.
  double uniform() { return static_cast<double>((*this)() >> 11) * 0x1.0p-53; }
  double uniform(double lo, double hi) { return lo + (hi - lo) * uniform(); }
  // Uniform integer in [0, n).
  std::uint64_t below(std::uint64_t n) {
    // Lemire's nearly-divisionless method would be faster; rejection keeps it exact and simple.
    const std::uint64_t limit = max() - max() % n;
    std::uint64_t r;
    do r = (*this)(); while (r >= limit);
    return r % n;
  }
  double normal() {
    if (has_spare_) {
      has_spare_ = false;
      return spare_;
    }
    double u1;
    do u1 = uniform(); while (u1 <= 0.0);
    const double u2 = uniform();
    const double r = std::sqrt(-2.0 * std::log(u1));
    spare_ = r * std::sin(2.0 * M_PI * u2);
    has_spare_ = true;
    return r * std::cos(2.0 * M_PI * u2);
  }
  double normal(double mean, double stddev) { return mean + stddev * normal(); }

  // A child generator with an independent stream (for per-episode / per-thread seeding).
  Rng split() { return Rng((*this)() ^ 0x9E3779B97F4A7C15ull); }

  // State access, so training can be checkpointed and resumed exactly: the four xoshiro256**
  // words, then whether normal() holds the second deviate of its last Box-Muller pair (0 / 1)
  // and that deviate's bits. Without the last two, a resume after an odd number of normal()
  // calls would continue the stream differently.
  static constexpr std::size_t kStateWords = 6;
  using State = std::array<std::uint64_t, kStateWords>;
  State state() const { return {s_[0], s_[1], s_[2], s_[3], has_spare_ ? 1u : 0u, std::bit_cast<std::uint64_t>(spare_)}; }
  void set_state(const State& s) {
    for (int i = 0; i < 4; ++i) s_[i] = s[static_cast<std::size_t>(i)];
    has_spare_ = s[4] != 0;
    spare_ = std::bit_cast<double>(s[5]);
  }

 private:
  static std::uint64_t rotl(std::uint64_t x, int k) { return (x << k) | (x >> (64 - k)); }
  static std::uint64_t splitmix64(std::uint64_t& x) {
    std::uint64_t z = (x += 0x9E3779B97F4A7C15ull);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    return z ^ (z >> 31);
  }
  std::uint64_t s_[4];
  bool has_spare_ = false;
  double spare_ = 0.0;
};

// Fill helpers used by the PyTorch-compatible initialisers.
template <class Derived>
void fill_uniform(Eigen::MatrixBase<Derived>&& m, Rng& rng, double lo, double hi) {
  for (Eigen::Index j = 0; j < m.cols(); ++j)
    for (Eigen::Index i = 0; i < m.rows(); ++i) m(i, j) = static_cast<typename Derived::Scalar>(rng.uniform(lo, hi));
}
template <class Derived>
void fill_uniform(Eigen::MatrixBase<Derived>& m, Rng& rng, double lo, double hi) {
  fill_uniform(std::move(m), rng, lo, hi);
}
template <class Derived>
void fill_normal(Eigen::MatrixBase<Derived>& m, Rng& rng, double mean, double stddev) {
  for (Eigen::Index j = 0; j < m.cols(); ++j)
    for (Eigen::Index i = 0; i < m.rows(); ++i) m(i, j) = static_cast<typename Derived::Scalar>(rng.normal(mean, stddev));
}

}  // namespace clam
