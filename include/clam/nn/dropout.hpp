#pragma once
// Inverted dropout (PyTorch semantics): in training, zero each element with probability p and
// scale survivors by 1/(1-p); in evaluation, the identity.
#include <bit>
#include <cmath>
#include <cstdint>
#include <string>
#include <type_traits>

#include "../core/error.hpp"
#include "../core/layer.hpp"
#include "../core/phase_timer.hpp"

namespace clam {

namespace detail {
// out[i] = 0 with probability p, else keep, for i in [0, n): exactly the values and the random
// stream of `out[i] = rng.uniform() < p ? 0 : keep` (one draw per element, in order), about 2-6x
// faster. uniform() is k * 2^-53 with k the top 53 bits of a draw, so uniform() < p is
// k < ceil(p * 2^53), an integer comparison; the select is done on the bits (a data-dependent
// branch mispredicts on a fraction p of the elements); the generator is worked on in registers.
template <class T>
void fill_dropout_mask(Rng& rng, T* out, Index n, double p, T keep) {
  static_assert(std::is_floating_point_v<T> && (sizeof(T) == 4 || sizeof(T) == 8));
  using Bits = std::conditional_t<sizeof(T) == 4, std::uint32_t, std::uint64_t>;
  const double t = std::ceil(p * 0x1.0p53);
  const std::uint64_t threshold = t >= 0x1.0p53 ? (std::uint64_t(1) << 53) : static_cast<std::uint64_t>(t);
  const Bits keep_bits = std::bit_cast<Bits>(keep);
  Rng r = rng;
  for (Index i = 0; i < n; ++i) {
    const Bits mask = Bits(0) - static_cast<Bits>((r() >> 11) >= threshold);
    out[i] = std::bit_cast<T>(static_cast<Bits>(mask & keep_bits));
  }
  rng = r;
}
}  // namespace detail

template <class T = float>
class Dropout : public NoParameters {
 public:
  using Scalar = T;
  struct Config {
    double p = 0.1;
    Index features = 0;
  };
  struct Cache {
    Mat<T> mask;  // 0 or 1/(1-p); empty when the last forward was in eval mode
  };

  explicit Dropout(const Config& c) : cfg_(c) {
    require(c.p >= 0.0 && c.p < 1.0, "Dropout: p must be in [0, 1) (got " + std::to_string(c.p) + ")");
  }
  Index in_features() const { return cfg_.features; }
  Index out_features() const { return cfg_.features; }
  void set_features(Index f) { cfg_.features = f; }
  double p() const { return cfg_.p; }

  void forward(const Mat<T>& x, Mat<T>& y, Cache& c, const Context& ctx) const {
    CLAM_PHASE("dropout");
    ensure_shape(y, x.rows(), x.cols());
    if (!ctx.training || cfg_.p == 0.0) {
      c.mask.resize(0, 0);
      y = x;
      return;
    }
    if (!ctx.rng) throw ConfigError("Dropout: training mode needs Context::rng");
    ensure_shape(c.mask, x.rows(), x.cols());
    const T scale = T(1.0 / (1.0 - cfg_.p));
    detail::fill_dropout_mask(*ctx.rng, c.mask.data(), c.mask.size(), cfg_.p, scale);
    y.array() = x.array() * c.mask.array();
  }
  // forward() without the copy where nothing is dropped (evaluation, p = 0): returns the output,
  // y (written) when it drops, else x itself. The owner keeps using what it returned.
  const Mat<T>& apply(const Mat<T>& x, Mat<T>& y, Cache& c, const Context& ctx) const {
    if (ctx.training && cfg_.p > 0.0) {
      forward(x, y, c, ctx);
      return y;
    }
    c.mask.resize(0, 0);
    return x;
  }
  // backward() of apply(): dx (written) when the last forward dropped, else dy itself.
  const Mat<T>& apply_backward(const Mat<T>& dy, Mat<T>& dx, const Cache& c) const {
    if (!dropped(c)) return dy;
    CLAM_PHASE("dropout");
    ensure_shape(dx, dy.rows(), dy.cols());
    dx.array() = dy.array() * c.mask.array();
    return dx;
  }
  static bool dropped(const Cache& c) { return c.mask.size() > 0; }

  void backward(const Mat<T>&, const Mat<T>&, const Mat<T>& dy, Mat<T>* dx, Cache& c, const Context&) {
    CLAM_PHASE("dropout");
    if (!dx) return;
    ensure_shape(*dx, dy.rows(), dy.cols());
    if (c.mask.size() == 0)
      *dx = dy;
    else
      dx->array() = dy.array() * c.mask.array();
  }

 private:
  Config cfg_;
};

}  // namespace clam
