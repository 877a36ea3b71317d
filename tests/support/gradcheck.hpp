#pragma once
// Helpers of the finite-difference gradient-check tests (tests/nn, tests/models): random inputs,
// one printed line and the standard thresholds per check, non-trivial parameters. Every check
// prints its errors, so a test log is the table of measured gradient errors. Two-input modules
// use clam::check_two_inputs (nn/gradient_check.hpp).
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

// Random parameters everywhere, LayerNorm gains near 1 (after init they are constants, which
// would hide errors in their gradients), so every parameter influences the output.
template <class L>
void randomise(clam::Network<L>& net, std::uint64_t seed) {
  clam::Rng r(seed);
  clam::fill_uniform(net.params().value_vector(), r, -0.5, 0.5);
  for (const auto& e : net.params().entries())
    if (e.name.find("norm") != std::string::npos && e.name.find("weight") != std::string::npos)
      for (Index i = 0; i < e.size(); ++i) net.params().values()[e.offset + i] += 1.0;
}

// check_layer on a Network<L> built from `cfg` (seed 7), optionally with randomised parameters.
template <class L>
void check(const std::string& name, const typename L::Config& cfg, const M& x, clam::GradCheckOptions opt = {}, bool random_params = false) {
  clam::Network<L> net(cfg, 7);
  if (random_params) randomise(net, 8);
  report(name, clam::check_layer(net, x, opt));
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
