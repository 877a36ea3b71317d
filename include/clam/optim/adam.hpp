#pragma once
// Adam and AdamW with PyTorch's exact update order:
//   Adam:  g += wd * p (L2 penalty in the gradient)        AdamW: p *= 1 - lr * wd (decoupled)
//   m = b1 m + (1 - b1) g;  v = b2 v + (1 - b2) g^2
//   p -= (lr / (1 - b1^t)) * m / (sqrt(v) / sqrt(1 - b2^t) + eps)
// State (m, v, t) is saved in checkpoints so training resumes exactly. AdamW's step(p, f, grad_scale)
// updates with the gradients multiplied by grad_scale (a clipping coefficient) in the same sweep,
// without writing the scaled gradients back: the result is bitwise that of scaling, then step().
#include <cmath>
#include <cstdint>
#include <string>
#include <type_traits>
#include <vector>

#if defined(__AVX512F__) || defined(__AVX__)
#include <immintrin.h>
#endif
#include "../core/error.hpp"
#include "../core/parallel.hpp"
#include "../core/parameters.hpp"
#include "../core/phase_timer.hpp"
#include "../io/checkpoint.hpp"
#include "param_groups.hpp"

namespace clam {

namespace detail {
// One Adam / AdamW update of n contiguous elements, in PyTorch's order (see the top of the file).
// The loop is memory-bound (7 floats move per element); the compiler does not vectorise the scalar
// form (std::sqrt may set errno) and Eigen's packet sqrt is an rsqrt approximation under
// EIGEN_FAST_MATH, so float builds with AVX / AVX-512 use explicit intrinsics with the correctly
// rounded sqrt and the same operations in the same order as the scalar tail.
struct AdamCoefficients {
  double decay, b1, b2, step_size, sqrt_bc2, eps, wd, grad_scale;
};
template <class T, bool Decoupled>
inline void adam_update(T* w, const T* g, T* m, T* v, std::size_t n, const AdamCoefficients& k) {
  const T decay = T(k.decay), b1 = T(k.b1), b2 = T(k.b2), c1 = T(1) - b1, c2 = T(1) - b2, step_size = T(k.step_size),
          sqrt_bc2 = T(k.sqrt_bc2), eps = T(k.eps), wd = T(k.wd), scale = T(k.grad_scale);
  std::size_t i = 0;
  if constexpr (std::is_same_v<T, float> && Decoupled) {
#if defined(__AVX512F__)
    const __m512 vdecay = _mm512_set1_ps(decay), vb1 = _mm512_set1_ps(b1), vb2 = _mm512_set1_ps(b2), vc1 = _mm512_set1_ps(c1),
                 vc2 = _mm512_set1_ps(c2), vstep = _mm512_set1_ps(step_size), vbc2 = _mm512_set1_ps(sqrt_bc2),
                 veps = _mm512_set1_ps(eps), vscale = _mm512_set1_ps(scale);
    for (; i + 16 <= n; i += 16) {
      const __m512 gi = _mm512_mul_ps(_mm512_loadu_ps(g + i), vscale);
      const __m512 wi = _mm512_mul_ps(_mm512_loadu_ps(w + i), vdecay);
      const __m512 mi = _mm512_add_ps(_mm512_mul_ps(vb1, _mm512_loadu_ps(m + i)), _mm512_mul_ps(vc1, gi));
      const __m512 vi = _mm512_add_ps(_mm512_mul_ps(vb2, _mm512_loadu_ps(v + i)), _mm512_mul_ps(_mm512_mul_ps(vc2, gi), gi));
      _mm512_storeu_ps(m + i, mi);
      _mm512_storeu_ps(v + i, vi);
      const __m512 den = _mm512_add_ps(_mm512_div_ps(_mm512_sqrt_ps(vi), vbc2), veps);
      _mm512_storeu_ps(w + i, _mm512_sub_ps(wi, _mm512_div_ps(_mm512_mul_ps(vstep, mi), den)));
    }
#elif defined(__AVX__)
    const __m256 vdecay = _mm256_set1_ps(decay), vb1 = _mm256_set1_ps(b1), vb2 = _mm256_set1_ps(b2), vc1 = _mm256_set1_ps(c1),
                 vc2 = _mm256_set1_ps(c2), vstep = _mm256_set1_ps(step_size), vbc2 = _mm256_set1_ps(sqrt_bc2),
                 veps = _mm256_set1_ps(eps), vscale = _mm256_set1_ps(scale);
    for (; i + 8 <= n; i += 8) {
      const __m256 gi = _mm256_mul_ps(_mm256_loadu_ps(g + i), vscale);
      const __m256 wi = _mm256_mul_ps(_mm256_loadu_ps(w + i), vdecay);
      const __m256 mi = _mm256_add_ps(_mm256_mul_ps(vb1, _mm256_loadu_ps(m + i)), _mm256_mul_ps(vc1, gi));
      const __m256 vi = _mm256_add_ps(_mm256_mul_ps(vb2, _mm256_loadu_ps(v + i)), _mm256_mul_ps(_mm256_mul_ps(vc2, gi), gi));
      _mm256_storeu_ps(m + i, mi);
      _mm256_storeu_ps(v + i, vi);
      const __m256 den = _mm256_add_ps(_mm256_div_ps(_mm256_sqrt_ps(vi), vbc2), veps);
      _mm256_storeu_ps(w + i, _mm256_sub_ps(wi, _mm256_div_ps(_mm256_mul_ps(vstep, mi), den)));
    }
#endif
  }
  for (; i < n; ++i) {
    T gi = g[i];
    if constexpr (Decoupled) {
      gi *= scale;
      w[i] *= decay;
    } else {
      gi += wd * w[i];
    }
    m[i] = b1 * m[i] + c1 * gi;
    v[i] = b2 * v[i] + c2 * gi * gi;
    w[i] -= step_size * m[i] / (std::sqrt(v[i]) / sqrt_bc2 + eps);
  }
}

template <class T, bool Decoupled>
class AdamBase {
 public:
  struct Config {
    double lr = 1e-3, beta1 = 0.9, beta2 = 0.999, eps = 1e-8;
    double weight_decay = Decoupled ? 0.01 : 0.0;
  };
  AdamBase() : AdamBase(Config{}) {}
  explicit AdamBase(const Config& c) : cfg_(c) {
    require(c.lr >= 0, "Adam: lr must be >= 0 (got " + std::to_string(c.lr) + ")");
    require(c.beta1 >= 0 && c.beta1 < 1, "Adam: beta1 must be in [0, 1) (got " + std::to_string(c.beta1) + ")");
    require(c.beta2 >= 0 && c.beta2 < 1, "Adam: beta2 must be in [0, 1) (got " + std::to_string(c.beta2) + ")");
    require(c.eps > 0, "Adam: eps must be > 0");
    require(c.weight_decay >= 0, "Adam: weight_decay must be >= 0");
  }
  const Config& config() const { return cfg_; }
  void add_group(GroupRule r) {
    rules_.push_back(std::move(r));
    spans_.clear();
  }
  std::int64_t steps() const { return t_; }

  // One update with learning rate lr * lr_factor (lr_factor comes from a schedule).
  void step(ParameterSet<T>& p, double lr_factor = 1.0) { update(p, lr_factor, T(1)); }
  // The same update with the gradients multiplied by grad_scale (see the top of the file). AdamW
  // only: Adam's g * scale + wd * p would be contracted into one fused multiply-add by the compiler
  // (-ffp-contract=fast), rounding differently from scaling first; optim/scaled_step.hpp scales
  // Adam's gradients in place instead.
  void step(ParameterSet<T>& p, double lr_factor, T grad_scale)
    requires Decoupled
  {
    update(p, lr_factor, grad_scale);
  }

 private:
  void update(ParameterSet<T>& p, double lr_factor, T grad_scale) {
    CLAM_PHASE("adamw");
    prepare(p);
    ++t_;
    const double bc1 = 1.0 - std::pow(cfg_.beta1, static_cast<double>(t_));
    const double bc2 = 1.0 - std::pow(cfg_.beta2, static_cast<double>(t_));
    const T sqrt_bc2 = T(std::sqrt(bc2));
    T* w = p.values();
    const T* g = p.grads();
    // Work items of at most kChunk elements (a span never shares an item), so that OpenMP builds
    // can split large tensors across threads; every element gets the same update either way.
    constexpr std::size_t kChunk = 1 << 15;
    chunks_.clear();
    std::size_t total = 0;
    for (std::size_t k = 0; k < spans_.size(); ++k) {
      for (std::size_t off = 0; off < spans_[k].size; off += kChunk)
        chunks_.push_back({k, spans_[k].offset + off, std::min(kChunk, spans_[k].size - off)});
      total += spans_[k].size;
    }
    const auto run = [&](const Chunk& c) {
      const ResolvedSpan& s = spans_[c.span];
      const double lr = s.lr * lr_factor;
      const AdamCoefficients k{1.0 - lr * s.weight_decay, cfg_.beta1, cfg_.beta2, lr / bc1, sqrt_bc2, cfg_.eps, s.weight_decay,
                               double(grad_scale)};
      adam_update<T, Decoupled>(w + c.offset, g + c.offset, m_.data() + c.offset, v_.data() + c.offset, c.size, k);
    };
    const long nchunks = static_cast<long>(chunks_.size());
#ifdef _OPENMP
#pragma omp parallel for schedule(static) if (parallel::threads_for(total) > 1)
#endif
    for (long c = 0; c < nchunks; ++c) run(chunks_[static_cast<std::size_t>(c)]);
    (void)total;
  }

 public:
  void save(Checkpoint& ck, const std::string& prefix) const {
    ck.put_scalar<std::int64_t>(prefix + "t", t_);
    ck.put<T>(prefix + "m", m_.data(), {m_.size()});
    ck.put<T>(prefix + "v", v_.data(), {v_.size()});
  }
  void load(const Checkpoint& ck, const std::string& prefix, const ParameterSet<T>& p) {
    const auto t = ck.get_scalar<std::int64_t>(prefix + "t");
    if (ck.record(prefix + "m").numel() == 0 && ck.record(prefix + "v").numel() == 0) {  // saved before its first step
      ck.get<T>(prefix + "m", std::span<T>(), {0});  // still checks the dtype (a double optimizer into a float one)
      ck.get<T>(prefix + "v", std::span<T>(), {0});
      m_.clear();
      v_.clear();
      t_ = t;
      spans_.clear();
      return;
    }
    const auto n = static_cast<std::uint64_t>(p.buffer_size());
    std::vector<T> m(n), v(n);
    ck.get<T>(prefix + "m", std::span<T>(m), {n});
    ck.get<T>(prefix + "v", std::span<T>(v), {n});
    m_ = std::move(m);
    v_ = std::move(v);
    t_ = t;
    spans_.clear();
  }

 private:
  void prepare(const ParameterSet<T>& p) {
    if (m_.empty()) {
      m_.assign(p.buffer_size(), T(0));
      v_.assign(p.buffer_size(), T(0));
    } else if (m_.size() != p.buffer_size()) {
      throw ShapeError("Adam: optimizer state was made for " + std::to_string(m_.size()) + " parameters, got " +
                       std::to_string(p.buffer_size()));
    }
    if (spans_.empty()) spans_ = resolve_groups(p, rules_, cfg_.lr, cfg_.weight_decay);
  }

  struct Chunk {
    std::size_t span, offset, size;
  };
  Config cfg_;
  std::vector<GroupRule> rules_;
  std::vector<ResolvedSpan> spans_;
  std::vector<Chunk> chunks_;  // scratch of step(): its capacity is kept, so steady-state steps do not allocate
  std::vector<T> m_, v_;
  std::int64_t t_ = 0;
};
}  // namespace detail

template <class T = float>
using Adam = detail::AdamBase<T, false>;
template <class T = float>
using AdamW = detail::AdamBase<T, true>;

}  // namespace clam
