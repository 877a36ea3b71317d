#pragma once
// product_into(dst, lhs, rhs): dst = lhs * rhs, and product_add: dst += lhs * rhs, for operands
// in column-major storage or transposes of such (the backward products dW = g x^T, dx = W^T g),
// computed by Eigen's own GEMM kernel with its packing buffers taken from a per-thread workspace
// that only grows. Why: Eigen 3.4 packs the operands of a large product into blocks it allocates
// on the heap whenever a block exceeds EIGEN_STACK_ALLOCATION_LIMIT (128 KB), e.g. a 512 x 128
// weight times 200 tokens, so inference with transformer- or CNN-sized layers would allocate on
// every call. Here the blocks come from the workspace: after the first call of the largest size
// in a thread, nothing is allocated. The results are bitwise those of `dst.noalias() = lhs * rhs`
// on one thread: the same kernel with the same blocking sizes (computeProductBlockingSizes).
//
// Handed to Eigen unchanged: small products (its coefficient-based path), matrix-vector products
// (GEMV, which needs no blocks), other operand expressions, and products that Eigen may thread
// (an OpenMP build with Eigen::nbThreads() > 1) and that are large enough to be worth it
// (kMinThreadedProductWork). Threads or not, the caller decides with a SingleThreadedProducts
// scope: inside one (RuntimePolicy::act opens one) every product runs on the calling thread from
// the workspace -- Eigen's threaded GEMM allocates its shared packed block on every call -- and
// a product of 2-8 columns with a lhs of at least 64 x 64 goes to the few-columns kernel
// (few_column_product.hpp: the lhs streamed once instead of packed on every call; ACT's 5 queries
// at run time; not bitwise Eigen's).
// In EIGEN_USE_BLAS builds the workspace path is the BLAS (one sgemm/dgemm call through the same
// entry point, threaded by the BLAS itself, which keeps its own buffers).
// Relies on Eigen 3.4's internal GEMM interface (level3_blocking, general_matrix_matrix_product);
// other Eigen versions take the plain path.
#include <Eigen/Core>
#include <cstddef>
#include <new>
#include <type_traits>

#include "few_column_product.hpp"
#include "tensor.hpp"

#if EIGEN_VERSION_AT_LEAST(3, 4, 0) && !EIGEN_VERSION_AT_LEAST(3, 4, 90)
#define CLAM_GEMM_DIRECT 1  // Eigen 3.4's general_matrix_matrix_product entry point is used
#else
#define CLAM_GEMM_DIRECT 0
#endif
#if CLAM_GEMM_DIRECT && !defined(EIGEN_USE_BLAS)
#define CLAM_GEMM_WORKSPACE 1  // ... with Eigen's own kernel, whose packing blocks need a workspace
#else
#define CLAM_GEMM_WORKSPACE 0
#endif

namespace clam {

namespace detail {
inline bool& single_threaded_products_flag() {
  static thread_local bool on = false;
  return on;
}
}  // namespace detail

// While an instance lives, the products that product_into / product_add take on this thread run
// on this thread alone, allocation-free, even where Eigen may thread its GEMM (an OpenMP build
// with Eigen::nbThreads() > 1). For the control loop: act() must not allocate, nor wait for an
// OpenMP team. Scopes nest; each restores the state it found.
class SingleThreadedProducts {
 public:
  SingleThreadedProducts() : was_(detail::single_threaded_products_flag()) { detail::single_threaded_products_flag() = true; }
  ~SingleThreadedProducts() { detail::single_threaded_products_flag() = was_; }
  SingleThreadedProducts(const SingleThreadedProducts&) = delete;
  SingleThreadedProducts& operator=(const SingleThreadedProducts&) = delete;
  static bool active() { return detail::single_threaded_products_flag(); }

 private:
  bool was_;
};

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

#if CLAM_GEMM_DIRECT
// Eigen's blocking with the buffers of the thread's workspace (none in BLAS builds: the BLAS
// entry point ignores the blocking).
template <class T>
class WorkspaceBlocking : public Eigen::internal::level3_blocking<T, T> {
 public:
  WorkspaceBlocking(Index rows, Index cols, Index depth) {
#if CLAM_GEMM_WORKSPACE
    this->m_mc = rows;
    this->m_nc = cols;
    this->m_kc = depth;
    Eigen::internal::computeProductBlockingSizes<T, T, 1>(this->m_kc, this->m_mc, this->m_nc, Index(1));
    auto& w = GemmWorkspace<T>::of_this_thread();
    this->m_blockA = w.lhs(static_cast<std::size_t>(this->m_kc * this->m_mc));
    this->m_blockB = w.rhs(static_cast<std::size_t>(this->m_kc * this->m_nc));
#else
    (void)rows;
    (void)cols;
    (void)depth;
#endif
  }
};
#endif

// An operand as the GEMM entry point takes it: column-major storage, or the transpose of one
// (passed as row-major storage of the nested matrix, as Eigen's own blas_traits do).
template <class X>
struct GemmOperand {
  static constexpr bool ok = ColumnMajorStorage<X>;
  static constexpr int order = Eigen::ColMajor;
  static const auto* data(const X& x) { return x.data(); }
  static Index stride(const X& x) { return x.outerStride(); }
};
template <class X>
  requires ColumnMajorStorage<std::remove_const_t<X>>
struct GemmOperand<Eigen::Transpose<X>> {
  static constexpr bool ok = true;
  static constexpr int order = Eigen::RowMajor;
  static const auto* data(const Eigen::Transpose<X>& x) { return x.nestedExpression().data(); }
  static Index stride(const Eigen::Transpose<X>& x) { return x.nestedExpression().outerStride(); }
};

template <class Dst, class Lhs, class Rhs>
constexpr bool same_real_scalars() {
  using T = typename Dst::Scalar;
  return (std::is_same_v<T, float> || std::is_same_v<T, double>)&&std::is_same_v<typename Lhs::Scalar, T> &&
         std::is_same_v<typename Rhs::Scalar, T>;
}
template <class Dst, class Lhs, class Rhs>
constexpr bool column_major_types() {
  return same_real_scalars<Dst, Lhs, Rhs>() && ColumnMajorStorage<Dst> && ColumnMajorStorage<Lhs> && ColumnMajorStorage<Rhs>;
}
template <class Dst, class Lhs, class Rhs>
constexpr bool workspace_types() {
  return CLAM_GEMM_DIRECT && same_real_scalars<Dst, Lhs, Rhs>() && ColumnMajorStorage<Dst> && GemmOperand<Lhs>::ok && GemmOperand<Rhs>::ok;
}
// dst += lhs * rhs by the few-columns kernel (core/few_column_product.hpp).
template <class Dst, class Lhs, class Rhs>
void few_columns_add(Dst& dst, const Lhs& lhs, const Rhs& rhs) {
  few_columns_product_add(dst.rows(), dst.cols(), lhs.cols(), lhs.data(), lhs.outerStride(), rhs.data(), rhs.outerStride(), dst.data(),
                          dst.outerStride());
}
// Eigen's own dispatch (GeneralMatrixMatrix.h, scaleAndAddTo): coefficient-based below the
// threshold, GEMV for a single row or column, several threads when it may use them (left to
// Eigen outside a SingleThreadedProducts scope).
// Multiply-adds below which a product stays on the calling thread although Eigen may thread it.
// Eigen splits anything above 50,000 per thread, but each split wakes the sleeping OpenMP team
// and waits for it (tens of microseconds, more on a VM) and allocates the shared packed block:
// the space-time blocks' products (d 64, ~1,600 tokens: ~20 M multiply-adds) made the small
// ST-ViViT step slower on two threads than on one (measured 50 -> 45 ms at 2 threads with this
// bound; the MLP and encoder-layer steps, whose products are larger, unchanged).
inline constexpr double kMinThreadedProductWork = double(1 << 25);
inline bool workspace_sizes(Index m, Index n, Index k) {
  return k + m + n >= EIGEN_GEMM_TO_COEFFBASED_THRESHOLD && m > 1 && n > 1 && k > 0 &&
         (Eigen::nbThreads() == 1 || SingleThreadedProducts::active() || double(m) * double(n) * double(k) < kMinThreadedProductWork);
}
// dst += lhs * rhs through the workspace (only called when workspace_types and workspace_sizes hold).
template <class Dst, class Lhs, class Rhs>
void workspace_gemm_add(Dst& dst, const Lhs& lhs, const Rhs& rhs) {
#if CLAM_GEMM_DIRECT
  using T = typename Dst::Scalar;
  const Index m = dst.rows(), n = dst.cols(), k = lhs.cols();
  WorkspaceBlocking<T> blocking(m, n, k);
  using L = GemmOperand<Lhs>;
  using R = GemmOperand<Rhs>;
  Eigen::internal::general_matrix_matrix_product<Index, T, L::order, false, T, R::order, false, Eigen::ColMajor, 1>::run(
      m, n, k, L::data(lhs), L::stride(lhs), R::data(rhs), R::stride(rhs), dst.data(), 1, dst.outerStride(), T(1), blocking, nullptr);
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
  if constexpr (detail::column_major_types<D, Lhs, Rhs>()) {
    if (SingleThreadedProducts::active() && detail::few_columns_sizes(dst.rows(), dst.cols(), lhs.cols())) {
      dst.setZero();
      detail::few_columns_add(dst, lhs, rhs);
      return;
    }
  }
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
  if constexpr (detail::column_major_types<D, Lhs, Rhs>()) {
    if (SingleThreadedProducts::active() && detail::few_columns_sizes(dst.rows(), dst.cols(), lhs.cols())) {
      detail::few_columns_add(dst, lhs, rhs);
      return;
    }
  }
  if constexpr (detail::workspace_types<D, Lhs, Rhs>()) {
    if (detail::workspace_sizes(dst.rows(), dst.cols(), lhs.cols())) {
      detail::workspace_gemm_add(dst, lhs, rhs);
      return;
    }
  }
  dst.noalias() += lhs * rhs;
}

}  // namespace clam
