#pragma once
// Helpers of the finite-difference gradient-check tests (tests/nn, tests/models): random inputs,
// one printed line and the standard thresholds per check, and a checker for two-input modules.
// Every check prints its errors, so a test log is the table of measured gradient errors.
#include <clam/core/network.hpp>
#include <clam/core/rng.hpp>
#include <clam/nn/gradient_check.hpp>
#include <doctest/doctest.h>

#include <cstdint>
#include <cstdio>
#include <string>
#include <vector>

namespace gradcheck {

using clam::Index;
using M = clam::Mat<double>;

inline M random_input(Index rows, Index cols, std::uint64_t seed, double lo = -1, double hi = 1) {
  clam::Rng r(seed);
  M x(rows, cols);
  clam::fill_uniform(x, r, lo, hi);
  return x;
}

// Relative errors of dL/dx and dL/dparams below 1e-6 (double, central differences), and a second
// backward without zero_grad doubles the parameter gradients.
inline void report(const std::string& name, const clam::GradCheckResult& r) {
  std::printf("gradcheck %-44s input %.2e  params %.2e  accumulate %.2e\n", name.c_str(), r.input_error, r.param_error, r.accumulate_error);
  INFO(name << ": " << r.worst);
  CHECK(r.input_error < 1e-6);
  CHECK(r.param_error < 1e-6);
  CHECK(r.accumulate_error < 1e-12);
}

// check_layer on a Network<L> built from `cfg` (seed 7).
template <class L>
void check(const std::string& name, const typename L::Config& cfg, const M& x, clam::GradCheckOptions opt = {}) {
  clam::Network<L> net(cfg, 7);
  report(name, clam::check_layer(net, x, opt));
}

// Two-input modules (cross-attention, decoder layers, MemoryStack): probes over x, memory and the
// parameters, loss = sum(y .* gy) for a fixed random gy. fwd(y) runs the forward; bwd(y, gy, dx,
// dmem) the backward, which must ADD into dmem (passed in empty).
template <class Fwd, class Bwd>
clam::GradCheckResult check_two_inputs(clam::ParameterSet<double>& params, M& x, M& mem, Fwd&& fwd, Bwd&& bwd) {
  M y, gy, dx, dmem;
  fwd(y);
  clam::Rng r(99);
  gy.resize(y.rows(), y.cols());
  clam::fill_uniform(gy, r, -1, 1);
  auto loss = [&]() {
    fwd(y);
    return (y.array() * gy.array()).sum();
  };
  loss();
  params.zero_grad();
  dmem.resize(0, 0);
  bwd(y, gy, dx, dmem);
  const std::vector<double> g(params.grads(), params.grads() + params.buffer_size());
  const M dx1 = dx, dm1 = dmem;
  clam::GradCheckResult res;
  res.input_error = clam::check_probes({{"x", x.data(), dx1.data(), x.size()}, {"memory", mem.data(), dm1.data(), mem.size()}}, loss, 1e-6,
                                       64, &res.worst);
  std::vector<clam::GradProbe> probes;
  for (const auto& e : params.entries()) probes.push_back({e.name, params.values() + e.offset, g.data() + e.offset, e.size()});
  res.param_error = clam::check_probes(probes, loss, 1e-6, 64, &res.worst);
  return res;
}

// Non-trivial LayerNorm affine parameters (init gives ones / zeros, which would hide errors in
// their gradients' use of the normalised input): every tensor whose name contains "norm".
template <class Net>
void perturb_norms(clam::Network<Net>& net) {
  clam::Rng r(77);
  for (const auto& e : net.params().entries())
    if (e.name.find("norm") != std::string::npos)
      for (Index i = 0; i < e.size(); ++i) net.params().values()[e.offset + i] += r.uniform(-0.3, 0.3);
}

}  // namespace gradcheck
