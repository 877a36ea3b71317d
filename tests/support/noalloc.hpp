#pragma once
// Counting allocation hooks for the no-allocation tests. Include this header FIRST, in exactly one
// source file of a test executable: it defines EIGEN_RUNTIME_NO_MALLOC and an eigen_assert that
// records instead of aborting (so an Eigen heap allocation in a guarded region is reported even
// in Release builds, where NDEBUG turns eigen_assert off), and it replaces the global operator
// new / delete and, outside sanitizer builds, malloc / calloc / realloc / free (Eigen allocates
// with std::malloc, not with new). noalloc::guarded(f) runs f with all of them armed.
#include <algorithm>
#include <atomic>
#include <cerrno>
#include <cstdio>
#include <cstring>
#include <cstdlib>
#include <vector>
#include <new>
#include <string>

namespace noalloc {
std::atomic<bool> counting{false};
std::atomic<long> news{0}, mallocs{0}, eigen_mallocs{0};
const char* last_eigen_failure = nullptr;
// Only called for failed Eigen assertions: the "heap allocation is forbidden" one while guarded,
// any other one is a real bug and aborts.
inline void eigen_assert_failed(const char* cond, const char* file, int line) {
  if (counting.load() && std::strstr(cond, "heap allocation is forbidden") != nullptr) {
    ++eigen_mallocs;
    last_eigen_failure = cond;
    return;
  }
  std::fprintf(stderr, "Eigen assertion failed: %s (%s:%d)\n", cond, file, line);
  std::abort();
}
}  // namespace noalloc

#define EIGEN_RUNTIME_NO_MALLOC
#define eigen_assert(x)                                                       \
  do {                                                                        \
    if (!static_cast<bool>(x)) ::noalloc::eigen_assert_failed(#x, __FILE__, __LINE__); \
  } while (false)
#include <Eigen/Core>  // after the two macros above, so that Eigen uses them

// ---- counting global allocation functions (replaceable per [replacement.functions]) ----
namespace {
void* counted_new(std::size_t n) {
  if (noalloc::counting.load(std::memory_order_relaxed)) ++noalloc::news;
  if (n == 0) n = 1;
  if (void* p = std::malloc(n)) return p;
  throw std::bad_alloc();
}
void* counted_new_aligned(std::size_t n, std::align_val_t al) {
  if (noalloc::counting.load(std::memory_order_relaxed)) ++noalloc::news;
  const std::size_t a = std::max(static_cast<std::size_t>(al), sizeof(void*));
  void* p = nullptr;
  if (::posix_memalign(&p, a, n == 0 ? a : n) != 0) throw std::bad_alloc();
  return p;
}
}  // namespace
void* operator new(std::size_t n) { return counted_new(n); }
void* operator new[](std::size_t n) { return counted_new(n); }
void* operator new(std::size_t n, const std::nothrow_t&) noexcept {
  try {
    return counted_new(n);
  } catch (...) {
    return nullptr;
  }
}
void* operator new[](std::size_t n, const std::nothrow_t&) noexcept {
  try {
    return counted_new(n);
  } catch (...) {
    return nullptr;
  }
}
void* operator new(std::size_t n, std::align_val_t a) { return counted_new_aligned(n, a); }
void* operator new[](std::size_t n, std::align_val_t a) { return counted_new_aligned(n, a); }
void operator delete(void* p) noexcept { std::free(p); }
void operator delete[](void* p) noexcept { std::free(p); }
void operator delete(void* p, std::size_t) noexcept { std::free(p); }
void operator delete[](void* p, std::size_t) noexcept { std::free(p); }
void operator delete(void* p, std::align_val_t) noexcept { std::free(p); }
void operator delete[](void* p, std::align_val_t) noexcept { std::free(p); }
void operator delete(void* p, std::size_t, std::align_val_t) noexcept { std::free(p); }
void operator delete[](void* p, std::size_t, std::align_val_t) noexcept { std::free(p); }

// malloc interposition (glibc): not with ASan / TSan, whose runtimes own malloc.
#if defined(__SANITIZE_ADDRESS__) || defined(__SANITIZE_THREAD__)
#define CLAM_NOALLOC_MALLOC_HOOK 0
#else
#define CLAM_NOALLOC_MALLOC_HOOK 1
extern "C" {
void* __libc_malloc(std::size_t);
void* __libc_calloc(std::size_t, std::size_t);
void* __libc_realloc(void*, std::size_t);
void* __libc_memalign(std::size_t, std::size_t);
void __libc_free(void*);
void* malloc(std::size_t n) noexcept {
  if (noalloc::counting.load(std::memory_order_relaxed)) ++noalloc::mallocs;
  return __libc_malloc(n);
}
void* calloc(std::size_t n, std::size_t s) noexcept {
  if (noalloc::counting.load(std::memory_order_relaxed)) ++noalloc::mallocs;
  return __libc_calloc(n, s);
}
void* realloc(void* p, std::size_t n) noexcept {
  if (noalloc::counting.load(std::memory_order_relaxed)) ++noalloc::mallocs;
  return __libc_realloc(p, n);
}
void* aligned_alloc(std::size_t a, std::size_t n) noexcept {
  if (noalloc::counting.load(std::memory_order_relaxed)) ++noalloc::mallocs;
  return __libc_memalign(a, n);
}
int posix_memalign(void** out, std::size_t a, std::size_t n) noexcept {
  if (noalloc::counting.load(std::memory_order_relaxed)) ++noalloc::mallocs;
  void* p = __libc_memalign(a, n);
  if (!p) return ENOMEM;
  *out = p;
  return 0;
}
void free(void* p) noexcept { __libc_free(p); }
}
#endif

namespace noalloc {
struct Counts {
  long news, mallocs, eigen;
};
// Runs f with counting on and Eigen's allocation guard armed; returns what was allocated.
template <class F>
Counts guarded(F&& f) {
  news = 0;
  mallocs = 0;
  eigen_mallocs = 0;
  last_eigen_failure = nullptr;
  Eigen::internal::set_is_malloc_allowed(false);
  counting = true;
  f();
  counting = false;
  Eigen::internal::set_is_malloc_allowed(true);
  return {news.load(), mallocs.load(), eigen_mallocs.load()};
}
}  // namespace noalloc
