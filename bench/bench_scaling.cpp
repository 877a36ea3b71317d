// Where the second core goes: wall time and the process's CPU time (all threads) per step of the
// training cases of bench/CASES.md at 1 and 2 threads, and the matrix products of one data-parallel
// step on their own. Meant for the OpenMP build (bench_scaling_omp), where Stage1Trainer and
// SupervisedTrainer split a batch's columns over the threads; in the other builds it shows what
// Eigen's or OpenBLAS's own threading does.
//
//   bench_scaling_omp [--steps N] [CASE...]     (default: the training cases)
//
// Per case and thread count: warm-up, then N calls; wall and CPU (getrusage) per step, "idle" =
// threads x wall - CPU (time the threads sat waiting: serial parts, imbalance, wake-ups), and CPU
// against the one-thread CPU ("inflation": the same work costing more per thread, e.g. each
// thread packing the same weight for its products, or two threads sharing memory bandwidth).
// Scaling = one-thread wall / wall. Run it on a quiet machine: it measures wall time.
#include <sys/resource.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <functional>
#include <map>
#include <string>
#include <vector>

#include "cases.hpp"

using namespace clam_bench;

namespace {

double cpu_seconds() {
  rusage u{};
  getrusage(RUSAGE_SELF, &u);
  return double(u.ru_utime.tv_sec + u.ru_stime.tv_sec) + 1e-6 * double(u.ru_utime.tv_usec + u.ru_stime.tv_usec);
}

struct Timing {
  double wall_ms = 0, cpu_ms = 0;
};
template <class F>
Timing measure(F&& call, int calls, int div) {
  const double c0 = cpu_seconds();
  const auto t0 = std::chrono::steady_clock::now();
  for (int i = 0; i < calls; ++i) call();
  const double wall = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
  const double per = 1.0 / (double(calls) * div);
  return {wall * per, (cpu_seconds() - c0) * 1e3 * per};
}

template <class Case>
void scaling(const char* name, int steps) {
  auto c = std::make_unique<Case>();
  Timing one;
  for (const int threads : {1, 2}) {
    set_threads(threads);
    for (int i = 0; i < 3; ++i) (*c)();  // warm-up at this thread count: replicas made, buffers sized
    const Timing t = measure(*c, std::max(1, steps / Case::div), Case::div);
    if (threads == 1) one = t;
    std::printf("%-26s %7d %9.3f %9.3f %9.3f %9.2f %9.2f\n", name, threads, t.wall_ms, t.cpu_ms, std::max(0.0, threads * t.wall_ms - t.cpu_ms),
                t.cpu_ms / one.cpu_ms, one.wall_ms / t.wall_ms);
    std::fflush(stdout);
  }
}

// The products of one 1024 x 1024 Linear layer of MLP-CLAM (forward, dx = W^T g, dW += g x^T) on
// a batch of 128 columns: on one thread, and as the data-parallel step runs them, 64 columns on
// each of two threads against the same W, each with its own dW.
void split_products(int reps) {
  constexpr Index D = 1024;
  const Mat<F> W = randn(D, D, 1);
  struct Part {
    Mat<F> x, g, y, dx, dW;
  };
  auto make = [&](Index n, std::uint64_t seed) {
    return Part{randn(D, n, seed), randn(D, n, seed + 1), Mat<F>(D, n), Mat<F>(D, n), Mat<F>::Zero(D, D)};
  };
  auto layer = [&](Part& p) {
    const SingleThreadedProducts one_thread;
    product_into(p.y, W, p.x);
    product_into(p.dx, W.transpose(), p.g);
    product_add(p.dW, p.g, p.x.transpose());
  };
  Part whole = make(128, 2);
  std::vector<Part> halves = {make(64, 4), make(64, 6)};
  auto median_us = [&](auto&& f) {
    std::vector<double> t;
    for (int i = 0; i < reps; ++i) {
      const auto a = std::chrono::steady_clock::now();
      f();
      t.push_back(std::chrono::duration<double, std::micro>(std::chrono::steady_clock::now() - a).count());
    }
    std::sort(t.begin(), t.end());
    return t[t.size() / 2];
  };
  const double flops = 3 * 2.0 * D * D * 128;
  const double t1 = median_us([&] { layer(whole); });
  const double t64 = median_us([&] {
    layer(halves[0]);
    layer(halves[1]);
  });
  std::printf("\nproducts of one 1024 x 1024 layer, batch 128 (fwd, dx, dW): median us, GFLOP/s\n");
  std::printf("  1 thread, 128 columns           %9.0f us %7.1f\n", t1, flops / t1 * 1e-3);
  std::printf("  1 thread, 2 x 64 columns        %9.0f us %7.1f\n", t64, flops / t64 * 1e-3);
#ifdef _OPENMP
  const double t2 = median_us([&] {
#pragma omp parallel num_threads(2)
    layer(halves[static_cast<std::size_t>(omp_get_thread_num())]);
  });
  std::printf("  2 threads, 64 columns each      %9.0f us %7.1f   (%.2fx the one-thread 128 columns)\n", t2, flops / t2 * 1e-3, t1 / t2);
#else
  std::printf("  2 threads: needs the OpenMP build (bench_scaling_omp)\n");
#endif
}

}  // namespace

int main(int argc, char** argv) {
  int steps = 40;
  std::vector<std::string> pick;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--steps" && i + 1 < argc) {
      steps = std::max(1, std::atoi(argv[++i]));
    } else if (a == "-h" || a == "--help") {
      std::printf("usage: %s [--steps N] [CASE...]\n", argv[0]);
      return 0;
    } else {
      pick.push_back(a);
    }
  }
  const std::map<std::string, std::function<void()>> cases = {
      {"mlp_clam_train_step", [&] { scaling<MlpClamCase>("mlp_clam_train_step", steps); }},
      {"latent_policy_train_step", [&] { scaling<LatentPolicyCase>("latent_policy_train_step", steps); }},
      {"encoder_layer_train_step", [&] { scaling<EncoderLayerCase>("encoder_layer_train_step", steps); }},
      {"split_products", [&] { split_products(std::max(20, steps)); }},
  };
  if (pick.empty()) pick = {"mlp_clam_train_step", "latent_policy_train_step", "encoder_layer_train_step", "split_products"};
  std::printf("%-26s %7s %9s %9s %9s %9s %9s\n", "case", "threads", "wall ms", "CPU ms", "idle ms", "CPU/CPU1", "scaling");
  for (const auto& p : pick) {
    const auto it = cases.find(p);
    if (it == cases.end()) {
      std::fprintf(stderr, "unknown case '%s'; known:", p.c_str());
      for (const auto& [k, v] : cases) std::fprintf(stderr, " %s", k.c_str());
      std::fprintf(stderr, "\n");
      return 2;
    }
    it->second();
  }
}
