#pragma once
// Global-norm gradient clipping over one or more parameter sets (torch.nn.utils.clip_grad_norm_):
// scales all gradients by max_norm / (norm + 1e-6) when the norm exceeds max_norm. Returns the
// norm before clipping. grad_norm() and clip_coefficient() are the two halves, for trainers that
// fold the scaling into the optimizer's sweep instead (optim/scaled_step.hpp).
#include <cmath>
#include <cstddef>

#include "../core/parallel.hpp"
#include "../core/parameters.hpp"
#include "../core/phase_timer.hpp"

namespace clam {

namespace detail {
// Sum of squares of g[0, n) in double, in 16 independent partial sums so that the compiler
// vectorises the loop (a single running sum is a serial dependency chain, ~8x slower on these
// multi-MB buffers); the partial sums are added to `sq` in order.
template <class T>
void add_sum_squares(const T* g, std::size_t n, double& sq) {
  double part[16] = {};
  std::size_t i = 0;
  for (; i + 16 <= n; i += 16)
    for (std::size_t k = 0; k < 16; ++k) part[k] += double(g[i + k]) * double(g[i + k]);
  for (; i < n; ++i) part[0] += double(g[i]) * double(g[i]);
  for (double s : part) sq += s;
}

// The same over several threads (OpenMP): at most kBlocks blocks of a size fixed by n, each
// summed as above, combined in block order. The result depends on n only, not on the number
// of threads; it differs from the serial order in the last bits of the double sum (the float
// norm computed from it almost never changes).
template <class T>
void add_sum_squares_parallel(const T* g, std::size_t n, double& sq) {
  constexpr std::size_t kBlocks = 64;
  const std::size_t block = ((n + kBlocks - 1) / kBlocks + 15) / 16 * 16;
  double partial[kBlocks] = {};
  parallel::for_chunks(n, block, [&](std::size_t b, std::size_t e) { add_sum_squares(g + b, e - b, partial[b / block]); }, 0);
  for (double s : partial) sq += s;
}
}  // namespace detail

// The global L2 norm of the gradients of all the sets (summed in double).
template <class T, class... Sets>
T grad_norm(const ParameterSet<T>& first, const Sets&... rest) {
  CLAM_PHASE("clip");
  double sq = 0;
  auto acc = [&](const ParameterSet<T>& p) {
    if (parallel::threads_for(p.buffer_size()) > 1)
      detail::add_sum_squares_parallel(p.grads(), p.buffer_size(), sq);
    else
      detail::add_sum_squares(p.grads(), p.buffer_size(), sq);
  };
  acc(first);
  (acc(rest), ...);
  return T(std::sqrt(sq));
}

// The factor clip_grad_norm scales the gradients by: max_norm / (norm + 1e-6) when that is
// below 1, else exactly 1.
template <class T>
T clip_coefficient(T max_norm, T norm) {
  const T coef = max_norm / (norm + T(1e-6));
  return coef < T(1) ? coef : T(1);
}

template <class T, class... Sets>
T clip_grad_norm(T max_norm, ParameterSet<T>& first, Sets&... rest) {
  CLAM_PHASE("clip");
  const T norm = grad_norm(first, rest...);
  const T coef = clip_coefficient(max_norm, norm);
  if (coef < T(1)) {
    auto scale = [&](ParameterSet<T>& p) {
      T* g = p.grads();
      parallel::for_chunks(p.buffer_size(), std::size_t(1) << 15, [&](std::size_t b, std::size_t e) {
        for (std::size_t i = b; i < e; ++i) g[i] *= coef;
      });
    };
    scale(first);
    (scale(rest), ...);
  }
  return norm;
}

}  // namespace clam
