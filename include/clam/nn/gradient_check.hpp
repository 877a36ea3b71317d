#pragma once
// A public finite-difference gradient checker (central differences) for any clam::Layer, in the
// spirit of dlib's test_layer: users run it on their own layers too.
//   loss = sum(y .* gy) for a fixed random gy; compares backward's dL/dx and dL/dparams with
//   (loss(p + h) - loss(p - h)) / 2h. Also checks that backward ADDS into parameter gradients.
#include <algorithm>
#include <cmath>
#include <functional>
#include <string>

#include "../core/network.hpp"

namespace clam {

struct GradCheckResult {
  double input_error = 0;   // max over checked input elements of |a - n| / max(1, |a|, |n|)
  double param_error = 0;   // same over parameter elements
  double accumulate_error = 0;  // max |g2 - 2 g1| / max(1, |g1|) after two backward calls
  std::string worst;        // where the largest error was seen
  double max() const { return std::max({input_error, param_error, accumulate_error}); }
};

struct GradCheckOptions {
  double step = 1e-6;
  Index max_checks_per_tensor = 64;  // elements checked per tensor (evenly spread) to bound time
  bool training = false;             // run in training mode (dropout uses a fixed seed each pass)
  std::uint64_t seed = 1234;
  Index seq_len = 1;
  const PaddingMask* key_padding = nullptr;
};

namespace detail {
inline double rel_err(double a, double n) { return std::abs(a - n) / std::max({1.0, std::abs(a), std::abs(n)}); }
}  // namespace detail

// Generic form: `loss()` evaluates the scalar loss from the current parameter and input values;
// `grads()` zeroes and fills the analytic gradients. Used by check_layer and by multi-input
// modules (cross-attention, decoder layers, whole models).
struct GradProbe {
  std::string name;
  double* values;        // the numbers to perturb
  const double* grads;   // the analytic gradients for them
  Index size;
};
inline double check_probes(const std::vector<GradProbe>& probes, const std::function<double()>& loss, double h,
                           Index max_checks, std::string* worst) {
  double max_err = 0;
  for (const auto& p : probes) {
    const Index stride = std::max<Index>(1, p.size / std::max<Index>(1, max_checks));
    for (Index i = 0; i < p.size; i += stride) {
      const double orig = p.values[i];
      p.values[i] = orig + h;
      const double lp = loss();
      p.values[i] = orig - h;
      const double lm = loss();
      p.values[i] = orig;
      const double num = (lp - lm) / (2 * h);
      const double e = detail::rel_err(p.grads[i], num);
      if (e > max_err) {
        max_err = e;
        if (worst) *worst = p.name + "[" + std::to_string(i) + "] analytic " + std::to_string(p.grads[i]) + " numeric " + std::to_string(num);
      }
    }
  }
  return max_err;
}

template <class L>
GradCheckResult check_layer(Network<L>& net, Mat<double> x, const GradCheckOptions& opt = {}) {
  static_assert(std::is_same_v<typename L::Scalar, double>, "check_layer needs a double-precision layer");
  typename L::Cache cache;
  Rng gy_rng(opt.seed + 1);
  Mat<double> y, dx, gy;
  auto make_ctx = [&](Rng& r) {
    Context c = opt.training ? Context::train(r, opt.seq_len) : Context::eval(opt.seq_len);
    c.key_padding = opt.key_padding;
    return c;
  };
  auto loss = [&]() {
    Rng r(opt.seed);
    const Context ctx = make_ctx(r);
    net.forward(x, y, cache, ctx);
    return (y.array() * gy.array()).sum();
  };
  {
    Rng r(opt.seed);
    net.forward(x, y, cache, make_ctx(r));
  }
  gy.resize(y.rows(), y.cols());
  fill_uniform(gy, gy_rng, -1.0, 1.0);
  loss();
  net.zero_grad();
  {
    Rng r(opt.seed);
    net.backward(x, y, gy, &dx, cache, make_ctx(r));
  }
  const std::vector<double> g1(net.params().grads(), net.params().grads() + net.params().buffer_size());
  const Mat<double> dx1 = dx;

  GradCheckResult res;
  std::string worst_in, worst_p;
  res.input_error = check_probes({{"input", x.data(), dx1.data(), x.size()}}, loss, opt.step, opt.max_checks_per_tensor, &worst_in);
  std::vector<GradProbe> probes;
  for (const auto& e : net.params().entries())
    probes.push_back({e.name, net.params().values() + e.offset, g1.data() + e.offset, e.size()});
  res.param_error = check_probes(probes, loss, opt.step, opt.max_checks_per_tensor, &worst_p);
  res.worst = res.input_error >= res.param_error ? worst_in : worst_p;

  // Accumulation: a second backward without zeroing must double the parameter gradients.
  loss();
  net.zero_grad();
  for (int k = 0; k < 2; ++k) {
    Rng r(opt.seed);
    net.backward(x, y, gy, &dx, cache, make_ctx(r));
  }
  for (std::size_t i = 0; i < g1.size(); ++i)
    res.accumulate_error = std::max(res.accumulate_error, std::abs(net.params().grads()[i] - 2 * g1[i]) / std::max(1.0, std::abs(g1[i])));
  return res;
}

// Two-input modules (cross-attention, decoder layers and blocks): probes over x, the memory and
// the parameters. fwd(y) runs the forward pass from the current x, memory and parameters;
// bwd(y, gy, dx, dmem) the backward pass, WRITING dx and ADDING into dmem (given empty). The
// accumulation check runs bwd twice without zeroing.
template <class Fwd, class Bwd>
GradCheckResult check_two_inputs(ParameterSet<double>& params, Mat<double>& x, Mat<double>& mem, Fwd&& fwd, Bwd&& bwd, double step = 1e-6,
                                 Index max_checks = 64, std::uint64_t seed = 99) {
  Mat<double> y, gy, dx, dmem;
  fwd(y);
  Rng r(seed);
  gy.resize(y.rows(), y.cols());
  fill_uniform(gy, r, -1, 1);
  auto loss = [&]() {
    fwd(y);
    return (y.array() * gy.array()).sum();
  };
  loss();
  params.zero_grad();
  dmem.resize(0, 0);
  bwd(y, gy, dx, dmem);
  const std::vector<double> g(params.grads(), params.grads() + params.buffer_size());
  const Mat<double> dx1 = dx, dm1 = dmem;
  GradCheckResult res;
  std::string worst_in, worst_p;
  res.input_error = check_probes({{"x", x.data(), dx1.data(), x.size()}, {"memory", mem.data(), dm1.data(), mem.size()}}, loss, step,
                                 max_checks, &worst_in);
  std::vector<GradProbe> probes;
  for (const auto& e : params.entries()) probes.push_back({e.name, params.values() + e.offset, g.data() + e.offset, e.size()});
  res.param_error = check_probes(probes, loss, step, max_checks, &worst_p);
  res.worst = res.input_error >= res.param_error ? worst_in : worst_p;
  loss();
  params.zero_grad();
  for (int k = 0; k < 2; ++k) {
    dmem.resize(0, 0);
    bwd(y, gy, dx, dmem);
  }
  for (std::size_t i = 0; i < g.size(); ++i)
    res.accumulate_error = std::max(res.accumulate_error, std::abs(params.grads()[i] - 2 * g[i]) / std::max(1.0, std::abs(g[i])));
  return res;
}

}  // namespace clam
