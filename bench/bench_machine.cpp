// The machine's measured ceilings, for the per-case floors of scripts/bench:
//  - peak float32 matrix product: C(n, n) = A(n, n) B(n, n), n = 2048 by default, with Eigen (this
//    build's flags; threaded when built with OpenMP) and with OpenBLAS (dlopen'ed at run time if
//    present; OPENBLAS_CORETYPE / OPENBLAS_L2_SIZE in the environment select its kernel);
//  - memory bandwidth: a STREAM-like triad a = b + s c on three 64 MiB float arrays (counted as
//    12 bytes per element moved, as STREAM does; write-allocate traffic not counted);
//  - read bandwidth of a working set that stays in cache between calls (a float sum over a
//    buffer of S bytes, repeated), for S = 1.5, 4, 16 and 24 MB: the ceiling for cases whose
//    data fits in the caches (act() reads the same weights every call);
//  - the timing tail of the machine itself: a fixed, allocation-free sum over 1.37 MB (the
//    weights act_controller reads per call), timed call by call as the act_* cases are. Its
//    p99 / median is what the OS and the hypervisor add to any call of that size.
// Output: one `key,threads,value` line per figure (GFLOP/s, GB/s; read_gbs_<bytes>), best of
// several repeats.
//   bench_machine [--threads 1 2] [--n 2048]
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>
#include <vector>

#include <dlfcn.h>

#ifdef _OPENMP
#include <omp.h>
#endif

#include <Eigen/Core>

namespace {
using Clock = std::chrono::steady_clock;
using MatF = Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic>;

template <class F>
double best_seconds(F&& f, int reps, double min_total = 0.0) {
  f();  // warm-up
  double best = 1e30, total = 0;
  for (int r = 0; r < reps || total < min_total; ++r) {
    const auto t0 = Clock::now();
    f();
    const double s = std::chrono::duration<double>(Clock::now() - t0).count();
    best = std::min(best, s);
    total += s;
    if (r > 1000) break;
  }
  return best;
}

using sgemm_t = void (*)(const char*, const char*, const int*, const int*, const int*, const float*, const float*,
                         const int*, const float*, const int*, const float*, float*, const int*);
struct OpenBlas {
  void* h = nullptr;
  sgemm_t sgemm = nullptr;
  void (*set_threads)(int) = nullptr;
  char* (*corename)() = nullptr;
  OpenBlas() {
    for (const char* p : {"libopenblas.so.0", "/usr/lib/x86_64-linux-gnu/openblas-pthread/libopenblas.so.0"}) {
      h = dlopen(p, RTLD_NOW | RTLD_LOCAL);
      if (h) break;
    }
    if (!h) return;
    sgemm = reinterpret_cast<sgemm_t>(dlsym(h, "sgemm_"));
    set_threads = reinterpret_cast<void (*)(int)>(dlsym(h, "openblas_set_num_threads"));
    corename = reinterpret_cast<char* (*)()>(dlsym(h, "openblas_get_corename"));
  }
};
}  // namespace

int main(int argc, char** argv) {
  std::vector<int> threads{1};
  int n = 2048;
  bool explicit_threads = false;
  for (int i = 1; i < argc; ++i) {
    if (!std::strcmp(argv[i], "--n") && i + 1 < argc) {
      n = std::atoi(argv[++i]);
    } else if (!std::strcmp(argv[i], "--threads")) {
      if (!explicit_threads) threads.clear();
      explicit_threads = true;
      while (i + 1 < argc && argv[i + 1][0] != '-') threads.push_back(std::atoi(argv[++i]));
    } else {
      std::fprintf(stderr, "usage: %s [--threads N...] [--n SIZE]\n", argv[0]);
      return 2;
    }
  }
  const MatF A = MatF::Random(n, n), B = MatF::Random(n, n);
  MatF C(n, n);
  const double flops = 2.0 * n * n * double(n);
  OpenBlas ob;
  if (ob.h && ob.corename) std::printf("# openblas core %s\n", ob.corename());
  if (!ob.h) std::printf("# openblas not found (libopenblas.so.0)\n");

  const std::size_t N = std::size_t(64) << 18;  // 16 Mi floats = 64 MiB per array
  std::vector<float> a(N, 0.f), b(N, 1.f), c(N, 2.f);
  for (int t : threads) {
#ifdef _OPENMP
    omp_set_num_threads(t);
    Eigen::setNbThreads(t);
    const bool eigen_ok = true;
#else
    const bool eigen_ok = t == 1;
#endif
    if (ob.set_threads) ob.set_threads(1);
    if (eigen_ok) {
      const double s = best_seconds([&] { C.noalias() = A * B; }, 5);
      std::printf("sgemm_eigen,%d,%.1f\n", t, flops / s * 1e-9);
    }
    if (ob.sgemm) {
      ob.set_threads(t);
      Eigen::setNbThreads(1);
      const float one = 1, zero = 0;
      const double s = best_seconds([&] { ob.sgemm("N", "N", &n, &n, &n, &one, A.data(), &n, B.data(), &n, &zero, C.data(), &n); }, 5);
      std::printf("sgemm_openblas,%d,%.1f\n", t, flops / s * 1e-9);
      ob.set_threads(1);
    }
    if (eigen_ok) {
      const float sc = 3.0f;
      float* pa = a.data();
      const float* pb = b.data();
      const float* pc = c.data();
      const long NN = static_cast<long>(N);
      const double s = best_seconds(
          [&] {
#ifdef _OPENMP
#pragma omp parallel for schedule(static) num_threads(t)
#endif
            for (long i = 0; i < NN; ++i) pa[i] = pb[i] + sc * pc[i];
          },
          10);
      std::printf("triad_gbs,%d,%.1f\n", t, 3.0 * 4.0 * double(N) / s * 1e-9);
      for (const long bytes : {1500000L, 4000000L, 16000000L, 24000000L}) {
        if (t != 1) break;  // the cached cases (act) are single-threaded
        const long ne = bytes / 4;
        float total = 0;
        const Eigen::Map<const Eigen::ArrayXf> buf(pb, ne);
        const double sr = best_seconds([&] { total += buf.sum(); }, 20, 0.2);
        std::printf("read_gbs_%ld,%d,%.1f\n", bytes, t, double(ne) * 4.0 / sr * 1e-9);
        if (total == 1.2345f) std::printf("#\n");
      }
      if (t == 1) {
        const Eigen::Map<const Eigen::ArrayXf> buf(pb, 1370000 / 4);
        float total = 0;
        for (int k = 0; k < 2000; ++k) total += buf.sum();
        std::vector<double> us(20000);
        for (double& u : us) {
          const auto t0 = Clock::now();
          total += buf.sum();
          u = std::chrono::duration<double, std::micro>(Clock::now() - t0).count();
        }
        std::sort(us.begin(), us.end());
        std::printf("tail_median_us,1,%.2f\ntail_p99_us,1,%.2f\n", us[us.size() / 2], us[us.size() * 99 / 100]);
        if (total == 1.2345f) std::printf("#\n");
      }
    }
    std::fflush(stdout);
  }
  volatile float sink = a[12345];  // keep the triad alive
  (void)sink;
  return 0;
}
