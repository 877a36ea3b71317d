#pragma once
// CLAM_PHASE("name"): marks the enclosing scope as one phase of a training step (a GEMM, an
// element-wise pass, the optimizer, ...) for the per-phase breakdown that bench/bench_phases.cpp
// prints (docs/performance.md). It compiles to nothing unless CLAM_PHASE_TIMING is defined, and
// only that benchmark defines it: library users pay nothing, not even an include.
// Times are the CPU time of the calling thread (on a shared machine wall time mostly measures the
// other processes), exclusive: while a nested phase runs, its parent is not charged. Reading that
// clock is a system call (about 1.4 us in a KVM guest), so the benchmark subtracts a calibrated
// cost per scope entered. Use it on the thread that runs the step, outside parallel regions.
#ifdef CLAM_PHASE_TIMING
#include <time.h>

#include <cstddef>
#include <string>
#include <vector>

namespace clam::phase {

inline double cpu_seconds() {
  timespec t;
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &t);
  return static_cast<double>(t.tv_sec) + 1e-9 * static_cast<double>(t.tv_nsec);
}

struct Registry {
  std::vector<std::string> names;
  std::vector<double> seconds;  // accumulated since the last reset()
  std::vector<long> entries;    // scopes entered since the last reset()
  std::vector<long> children;   // scopes entered while this one was the innermost
  std::vector<int> stack;
  double last = 0;
  static Registry& get() {
    static Registry r;
    return r;
  }
  int id(const char* name) {
    for (std::size_t i = 0; i < names.size(); ++i)
      if (names[i] == name) return static_cast<int>(i);
    names.emplace_back(name);
    seconds.push_back(0.0);
    entries.push_back(0);
    children.push_back(0);
    return static_cast<int>(names.size() - 1);
  }
  void charge(double now) {
    if (!stack.empty()) seconds[static_cast<std::size_t>(stack.back())] += now - last;
    last = now;
  }
  void reset() {
    for (double& s : seconds) s = 0.0;
    for (long& e : entries) e = 0;
    for (long& e : children) e = 0;
  }
};

class Scope {
 public:
  explicit Scope(int id) {
    auto& r = Registry::get();
    r.charge(cpu_seconds());
    if (!r.stack.empty()) ++r.children[static_cast<std::size_t>(r.stack.back())];
    r.stack.push_back(id);
    ++r.entries[static_cast<std::size_t>(id)];
  }
  ~Scope() {
    auto& r = Registry::get();
    r.charge(cpu_seconds());
    r.stack.pop_back();
  }
  Scope(const Scope&) = delete;
  Scope& operator=(const Scope&) = delete;
};

}  // namespace clam::phase

#define CLAM_PHASE_CAT2(a, b) a##b
#define CLAM_PHASE_CAT(a, b) CLAM_PHASE_CAT2(a, b)
#define CLAM_PHASE(name)                                                                              \
  static const int CLAM_PHASE_CAT(clam_phase_id_, __LINE__) = ::clam::phase::Registry::get().id(name); \
  const ::clam::phase::Scope CLAM_PHASE_CAT(clam_phase_scope_, __LINE__)(CLAM_PHASE_CAT(clam_phase_id_, __LINE__))
#else
#define CLAM_PHASE(name) static_cast<void>(0)
#endif
