#pragma once
// product_into(dst, lhs, rhs): dst = lhs * rhs, and product_add: dst += lhs * rhs, for
// column-major operands, computed by Eigen's own GEMM kernel with its packing buffers taken from a
// per-thread workspace that only grows. Why: Eigen 3.4 packs the operands of a large product into
// blocks it allocates on the heap whenever a block exceeds EIGEN_STACK_ALLOCATION_LIMIT (128 KB),
// e.g. a 512 x 128 weight times 200 tokens, so inference with transformer- or CNN-sized layers
// would allocate on every call. Here the blocks come from the workspace: after the first call of
// the largest size in a thread, nothing is allocated.
// The results are bitwise those of `dst.noalias() = lhs * rhs`: the same kernel with the same
// blocking sizes (computeProductBlockingSizes, one thread). Every other case is handed to Eigen
// unchanged: small products (Eigen's coefficient-based path), matrix-vector products (GEMV, which
// needs no blocks), operands that are not plain column-major storage, Eigen running its GEMM on
// several OpenMP threads, and EIGEN_USE_BLAS builds (the BLAS manages its own buffers).
// Relies on Eigen 3.4's internal GEMM interface (level3_blocking, general_matrix_matrix_product);
// other Eigen versions take the plain path.
#include <Eigen/Core>
#include <cstddef>
#include <new>
#include <type_traits>

#include "tensor.hpp"

#if EIGEN_VERSION_AT_LEAST(3, 4, 0) && !EIGEN_VERSION_AT_LEAST(3, 4, 90) && !defined(EIGEN_USE_BLAS)
#define CLAM_GEMM_WORKSPACE 1
#else
#define CLAM_GEMM_WORKSPACE 0
#endif

namespace clam {

namespace detail {

// Two 64-byte aligned buffers (Eigen's packed lhs and rhs blocks) per thread and scalar type.
template <class T>
class GemmWorkspace {
 public:
  GemmWorkspace() = default;
  GemmWorkspace(const GemmWorkspace&) = delete;
  GemmWorkspace& operator=(const GemmWorkspace&) = delete;
  ~GemmWorkspace() {
    release(a_);
    release(b_);
  }
  T* lhs(std::size_t n) { return grow(a_, na_, n); }
  T* rhs(std::size_t n) { return grow(b_, nb_, n); }
  static GemmWorkspace& of_this_thread() {
    static thread_local GemmWorkspace w;
    return w;
  }

 private:
  static constexpr std::align_val_t kAlign{64};
  static void release(T* p) {
    if (p) ::operator delete(p, kAlign);
  }
  static T* grow(T*& p, std::size_t& capacity, std::size_t n) {
    if (n > capacity) {
      release(p);
      p = nullptr;
      p = static_cast<T*>(::operator new(n * sizeof(T), kAlign));
      capacity = n;
    }
    return p;
  }
  T* a_ = nullptr;
  T* b_ = nullptr;
  std::size_t na_ = 0, nb_ = 0;
};

template <class X>
concept ColumnMajorStorage = requires(const X& x) {
  x.data();
  x.outerStride();
} && !bool(X::IsRowMajor) && int(X::InnerStrideAtCompileTime) == 1;

#if CLAM_GEMM_WORKSPACE
// Eigen's blocking with the buffers of the thread's workspace.
template <class T>
class WorkspaceBlocking : public Eigen::internal::level3_blocking<T, T> {
 public:
  WorkspaceBlocking(Index rows, Index cols, Index depth) {
    this->m_mc = rows;
    this->m_nc = cols;
    this->m_kc = depth;
    Eigen::internal::computeProductBlockingSizes<T, T, 1>(this->m_kc, this->m_mc, this->m_nc, Index(1));
    auto& w = GemmWorkspace<T>::of_this_thread();
    this->m_blockA = w.lhs(static_cast<std::size_t>(this->m_kc * this->m_mc));
    this->m_blockB = w.rhs(static_cast<std::size_t>(this->m_kc * this->m_nc));
  }
};
#endif

template <class Dst, class Lhs, class Rhs>
constexpr bool workspace_types() {
#if CLAM_GEMM_WORKSPACE
  using T = typename Dst::Scalar;
  return (std::is_same_v<T, float> || std::is_same_v<T, double>)&&std::is_same_v<typename Lhs::Scalar, T> &&
         std::is_same_v<typename Rhs::Scalar, T> && ColumnMajorStorage<Dst> && ColumnMajorStorage<Lhs> && ColumnMajorStorage<Rhs>;
#else
  return false;
#endif
}
// Eigen's own dispatch (GeneralMatrixMatrix.h, scaleAndAddTo): coefficient-based below the
// threshold, GEMV for a single row or column, several threads when it may use them.
inline bool workspace_sizes(Index m, Index n, Index k) {
  return k + m + n >= EIGEN_GEMM_TO_COEFFBASED_THRESHOLD && m > 1 && n > 1 && k > 0 && Eigen::nbThreads() == 1;
}
// dst += lhs * rhs through the workspace (only called when workspace_types and workspace_sizes hold).
template <class Dst, class Lhs, class Rhs>
void workspace_gemm_add(Dst& dst, const Lhs& lhs, const Rhs& rhs) {
#if CLAM_GEMM_WORKSPACE
  using T = typename Dst::Scalar;
  const Index m = dst.rows(), n = dst.cols(), k = lhs.cols();
  WorkspaceBlocking<T> blocking(m, n, k);
  Eigen::internal::general_matrix_matrix_product<Index, T, Eigen::ColMajor, false, T, Eigen::ColMajor, false, Eigen::ColMajor, 1>::run(
      m, n, k, lhs.data(), lhs.outerStride(), rhs.data(), rhs.outerStride(), dst.data(), 1, dst.outerStride(), T(1), blocking);
#else
  (void)dst;
  (void)lhs;
  (void)rhs;
#endif
}

}  // namespace detail

// dst = lhs * rhs (dst already has the right shape and does not alias the operands).
template <class Dst, class Lhs, class Rhs>
void product_into(Dst&& dst, const Lhs& lhs, const Rhs& rhs) {
  using D = std::remove_reference_t<Dst>;
  if constexpr (detail::workspace_types<D, Lhs, Rhs>()) {
    if (detail::workspace_sizes(dst.rows(), dst.cols(), lhs.cols())) {
      dst.setZero();
      detail::workspace_gemm_add(dst, lhs, rhs);
      return;
    }
  }
  dst.noalias() = lhs * rhs;
}

// dst += lhs * rhs.
template <class Dst, class Lhs, class Rhs>
void product_add(Dst&& dst, const Lhs& lhs, const Rhs& rhs) {
  using D = std::remove_reference_t<Dst>;
  if constexpr (detail::workspace_types<D, Lhs, Rhs>()) {
    if (detail::workspace_sizes(dst.rows(), dst.cols(), lhs.cols())) {
      detail::workspace_gemm_add(dst, lhs, rhs);
      return;
    }
  }
  dst.noalias() += lhs * rhs;
}

}  // namespace clam
