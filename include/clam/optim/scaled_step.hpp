#pragma once
// step_scaled(opt, params, lr_factor, grad_scale): one optimizer update on the gradients times
// grad_scale, i.e. clip_grad_norm followed by opt.step() with the clipping folded into the update:
//   const T coef = clip_coefficient(max_norm, grad_norm(a, b));
//   step_scaled(opt_a, a, f, coef);  step_scaled(opt_b, b, f, coef);
// Optimizers with step(p, lr_factor, grad_scale) (AdamW) multiply while they update, which
// saves a read and a write of every gradient whenever the clip scales, and leave the gradient
// buffer unscaled; any other optimizer gets its gradients scaled in place first, exactly as
// clip_grad_norm does. The parameters come out bitwise the same either way.
#include "../core/parallel.hpp"
#include "../core/parameters.hpp"

namespace clam {

template <class Opt, class T>
void step_scaled(Opt& opt, ParameterSet<T>& p, double lr_factor, T grad_scale) {
  if constexpr (requires { opt.step(p, lr_factor, grad_scale); }) {
    opt.step(p, lr_factor, grad_scale);
  } else {
    if (grad_scale != T(1)) {
      T* g = p.grads();
      parallel::for_chunks(p.buffer_size(), std::size_t(1) << 15, [&](std::size_t b, std::size_t e) {
        for (std::size_t i = b; i < e; ++i) g[i] *= grad_scale;
      });
    }
    opt.step(p, lr_factor);
  }
}

}  // namespace clam
