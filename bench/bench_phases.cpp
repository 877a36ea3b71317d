// Per-phase breakdown of one call of the training cases of bench/CASES.md: where the time of a
// step goes (GEMMs, element-wise passes, optimizer, clipping, gathering batches). Built with
// CLAM_PHASE_TIMING (bench/CMakeLists.txt), which turns on the CLAM_PHASE scopes in the library
// (core/phase_timer.hpp); every other build compiles them to nothing.
//
//   bench_phases_blas [--threads N] [--samples S] [CASE...]     (default: the training cases)
//
// For each case: warm-up, then S timed calls; per phase the median over the calls of its
// exclusive CPU time of the calling thread (load-independent on a shared machine, as far as a
// shared cache allows), less the calibrated cost of reading the clock at each scope boundary, its
// share of the sum, and the median CPU time of the whole call. Time outside every marked scope is
// "other". Figures are per step (the MLP-CLAM sample, a pair of steps, is halved). With
// --threads N > 1 only the calling thread is seen: worker threads' time is missing.
#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <functional>
#include <map>
#include <string>
#include <vector>

#include "cases.hpp"

#ifndef CLAM_PHASE_TIMING
#error "bench_phases needs CLAM_PHASE_TIMING (bench/CMakeLists.txt defines it for this target)"
#endif

using namespace clam_bench;

namespace {

double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v.empty() ? 0.0 : v[v.size() / 2];
}

// CPU time charged to an empty scope and to its parent per entry (the clock is a system call).
struct Overhead {
  double self = 0, parent = 0;
};
Overhead calibrate() {
  auto& reg = clam::phase::Registry::get();
  constexpr int n = 20000;
  reg.reset();
  {
    CLAM_PHASE("calibration parent");
    for (int i = 0; i < n; ++i) {
      CLAM_PHASE("calibration child");
    }
  }
  Overhead o;
  for (std::size_t p = 0; p < reg.names.size(); ++p) {
    if (reg.names[p] == "calibration child") o.self = reg.seconds[p] / n;
    if (reg.names[p] == "calibration parent") o.parent = reg.seconds[p] / n;
  }
  return o;
}

template <class Case>
void breakdown(const char* name, int samples, const Overhead& oh) {
  auto c = std::make_unique<Case>();
  auto& reg = clam::phase::Registry::get();
  auto call = [&] {
    CLAM_PHASE("other");
    (*c)();
  };
  for (int i = 0; i < 5; ++i) call();  // warm-up: buffers sized, pages touched
  std::vector<std::vector<double>> per_phase;
  std::vector<double> totals;
  for (int s = 0; s < samples; ++s) {
    reg.reset();
    call();
    per_phase.resize(reg.seconds.size());
    double total = 0;
    for (std::size_t p = 0; p < reg.seconds.size(); ++p) {
      const double t = reg.seconds[p] - oh.self * static_cast<double>(reg.entries[p]) - oh.parent * static_cast<double>(reg.children[p]);
      per_phase[p].push_back(t);
      total += t;
    }
    totals.push_back(total);
  }
  const double div = 1e-6 * Case::div;  // seconds -> microseconds per step
  std::vector<std::pair<double, std::string>> rows;
  double sum = 0;
  for (std::size_t p = 0; p < per_phase.size(); ++p) {
    per_phase[p].resize(static_cast<std::size_t>(samples), 0.0);  // phases first seen after sample 0
    const double m = median(per_phase[p]) / div;
    if (m <= 0 || reg.names[p].rfind("calibration", 0) == 0) continue;
    rows.emplace_back(m, reg.names[p]);
    sum += m;
  }
  std::sort(rows.rbegin(), rows.rend());
  std::printf("%s (median of %d calls: %.1f us of CPU per step; sum of the phase medians %.1f us)\n", name, samples,
              median(totals) / div, sum);
  for (const auto& [us, phase] : rows) std::printf("  %-20s %10.1f us %6.1f%%\n", phase.c_str(), us, 100.0 * us / sum);
  std::fflush(stdout);
}

}  // namespace

int main(int argc, char** argv) {
  int threads = 1, samples = 30;
  std::vector<std::string> pick;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--threads" && i + 1 < argc) {
      threads = std::atoi(argv[++i]);
    } else if (a == "--samples" && i + 1 < argc) {
      samples = std::max(1, std::atoi(argv[++i]));
    } else if (a == "-h" || a == "--help") {
      std::printf("usage: %s [--threads N] [--samples S] [CASE...]\n", argv[0]);
      return 0;
    } else {
      pick.push_back(a);
    }
  }
  set_threads(threads);
  const Overhead oh = calibrate();
  std::printf("clock cost per scope: %.2f us charged to it, %.2f us to its parent (subtracted)\n", 1e6 * oh.self, 1e6 * oh.parent);
  const std::map<std::string, std::function<void()>> cases = {
      {"mlp_clam_train_step", [&] { breakdown<MlpClamCase>("mlp_clam_train_step", samples, oh); }},
      {"latent_policy_train_step", [&] { breakdown<LatentPolicyCase>("latent_policy_train_step", samples, oh); }},
      {"encoder_layer_train_step", [&] { breakdown<EncoderLayerCase>("encoder_layer_train_step", samples, oh); }},
      {"layernorm_fwd_bwd", [&] { breakdown<LayerNormCase>("layernorm_fwd_bwd", samples * 20, oh); }},
      {"layernorm_d256_fwd_bwd", [&] { breakdown<LayerNorm256Case>("layernorm_d256_fwd_bwd", samples * 20, oh); }},
      {"linear_fwd_bwd", [&] { breakdown<LinearFwdBwdCase>("linear_fwd_bwd", samples * 5, oh); }},
  };
  if (pick.empty()) pick = {"mlp_clam_train_step", "latent_policy_train_step", "encoder_layer_train_step"};
  for (const auto& p : pick) {
    const auto it = cases.find(p);
    if (it == cases.end()) {
      std::fprintf(stderr, "bench_phases: unknown case %s\n", p.c_str());
      return 2;
    }
    std::printf("threads %d\n", threads);
    it->second();
  }
  return 0;
}
