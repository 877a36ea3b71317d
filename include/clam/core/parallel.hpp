#pragma once
// OpenMP helpers for the memory-bound sweeps of a training step (optimizer updates, gradient
// norms, zeroing, element-wise passes). Without OpenMP (the default build: clam::clam adds no
// flags) everything runs serially, exactly as before. With -fopenmp:
//  - a sweep is split over omp_get_max_threads() threads only when it is large enough to pay
//    for waking them, and never inside a parallel region (one level only: no nested teams, no
//    oversubscription; Eigen's own GEMM runs single-threaded inside a parallel region);
//  - work is cut into fixed chunks independent of the thread count, and reductions combine the
//    per-chunk results in chunk order, so results are deterministic and, for element-wise work,
//    bitwise those of the serial loop.
// for_chunks' callable must not throw (an exception cannot leave an OpenMP region); for_tasks rethrows.
#include <algorithm>
#include <cstddef>
#include <exception>

#ifdef _OPENMP
#include <omp.h>
#endif

namespace clam::parallel {

// Elements below which a sweep stays on the calling thread (~1 MB of floats: waking a sleeping
// OpenMP team costs tens of microseconds, a 1 MB sweep about 20 us).
inline constexpr std::size_t kMinParallelElements = std::size_t(1) << 18;

// Threads a sweep of n elements would use here (1 without OpenMP, inside a parallel region, or
// when n is small).
inline int threads_for(std::size_t n, std::size_t min_elements = kMinParallelElements) {
#ifdef _OPENMP
  if (n >= min_elements && !omp_in_parallel()) return std::max(1, omp_get_max_threads());
#else
  (void)n;
  (void)min_elements;
#endif
  return 1;
}

// Calls f(begin, end) for consecutive chunks [begin, end) of [0, n), chunk elements each (the
// last may be shorter), spread over threads_for(n) threads with a static schedule.
template <class F>
void for_chunks(std::size_t n, std::size_t chunk, F&& f, std::size_t min_elements = kMinParallelElements) {
  if (n == 0) return;
  chunk = std::max<std::size_t>(chunk, 1);
  const long nchunks = static_cast<long>((n + chunk - 1) / chunk);
#ifdef _OPENMP
  if (nchunks > 1 && threads_for(n, min_elements) > 1) {
#pragma omp parallel for schedule(static)
    for (long c = 0; c < nchunks; ++c) {
      const std::size_t b = static_cast<std::size_t>(c) * chunk;
      f(b, std::min(n, b + chunk));
    }
    return;
  }
#endif
  for (long c = 0; c < nchunks; ++c) {
    const std::size_t b = static_cast<std::size_t>(c) * chunk;
    f(b, std::min(n, b + chunk));
  }
}

// Threads for `tasks` independent tasks of substantial work each (a chunk of a convolution): up
// to omp_get_max_threads(), 1 without OpenMP, inside a parallel region, or when there is one task.
inline int workers_for(std::size_t tasks) {
#ifdef _OPENMP
  if (tasks > 1 && !omp_in_parallel()) return static_cast<int>(std::min<std::size_t>(tasks, static_cast<std::size_t>(std::max(1, omp_get_max_threads()))));
#else
  (void)tasks;
#endif
  return 1;
}

// Calls f(task, worker) for every task in [0, tasks) on `workers` threads (static schedule;
// worker in [0, workers) indexes the caller's per-thread scratch). f may throw: an exception
// cannot leave an OpenMP region, so on threads the first one caught is rethrown here once every
// task has run (the other tasks' results are then not to be used).
template <class F>
void for_tasks(std::size_t tasks, int workers, F&& f) {
#ifdef _OPENMP
  if (workers > 1) {
    std::exception_ptr error;
#pragma omp parallel num_threads(workers)
    {
      const int w = omp_get_thread_num();
#pragma omp for schedule(static)
      for (long t = 0; t < static_cast<long>(tasks); ++t) {
        try {
          f(static_cast<std::size_t>(t), w);
        } catch (...) {
#pragma omp critical(clam_for_tasks_error)
          if (!error) error = std::current_exception();
        }
      }
    }
    if (error) std::rethrow_exception(error);
    return;
  }
#else
  (void)workers;
#endif
  for (std::size_t t = 0; t < tasks; ++t) f(t, 0);
}

}  // namespace clam::parallel
