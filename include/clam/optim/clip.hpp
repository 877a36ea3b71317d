#pragma once
// Global-norm gradient clipping over one or more parameter sets (torch.nn.utils.clip_grad_norm_):
// scales all gradients by max_norm / (norm + 1e-6) when the norm exceeds max_norm. Returns the
// norm before clipping.
#include <cmath>

#include "../core/parameters.hpp"
#include "../core/phase_timer.hpp"

namespace clam {

template <class T, class... Sets>
T clip_grad_norm(T max_norm, ParameterSet<T>& first, Sets&... rest) {
  CLAM_PHASE("clip");
  double sq = 0;
  // Sum of squares in double, in 16 independent partial sums so that the compiler vectorises the
  // loop (a single running sum is a serial dependency chain, ~8x slower on these multi-MB buffers).
  auto acc = [&](ParameterSet<T>& p) {
    const T* g = p.grads();
    const std::size_t n = p.buffer_size();
    double part[16] = {};
    std::size_t i = 0;
    for (; i + 16 <= n; i += 16)
      for (std::size_t k = 0; k < 16; ++k) part[k] += double(g[i + k]) * double(g[i + k]);
    for (; i < n; ++i) part[0] += double(g[i]) * double(g[i]);
    for (double s : part) sq += s;
  };
  acc(first);
  (acc(rest), ...);
  const T norm = T(std::sqrt(sq));
  const T coef = max_norm / (norm + T(1e-6));
  if (coef < T(1)) {
    auto scale = [&](ParameterSet<T>& p) { p.grad_vector() *= coef; };
    scale(first);
    (scale(rest), ...);
  }
  return norm;
}

}  // namespace clam
