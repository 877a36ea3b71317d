#pragma once
// product_into(dst, lhs, rhs): dst = lhs * rhs, and product_add: dst += lhs * rhs, for operands
// in column-major storage or transposes of such (the backward products dW = g x^T, dx = W^T g),
// computed by Eigen's own GEMM kernel with its packing buffers taken from a per-thread workspace
// that only grows. Why: Eigen 3.4 packs the operands of a large product into blocks it allocates
// on the heap whenever a block exceeds EIGEN_STACK_ALLOCATION_LIMIT (128 KB), e.g. a 512 x 128
// weight times 200 tokens, so inference with transformer- or CNN-sized layers would allocate on
// every call. Here the blocks come from the workspace: after the first call of the largest size
// in a thread, nothing is allocated. The results of this workspace path are bitwise those of
// `dst.noalias() = lhs * rhs` on one thread: the same kernel with the same blocking sizes.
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
// A product whose lhs is small next to the columns it multiplies (a layer's weight times many
// tokens: lhs at most kDirectMaxLhsBytes, at least kDirectMinColumns columns, rows in whole
// packets) goes to the register-tiled kernels of conv_kernels.hpp instead: the lhs is read in
// place from L1 / L2 and the large operand is never packed (Eigen's kernel is load-bound on
// 16-64-row tiles, and packing the tokens costs as much again; measured 1.4-1.5x faster than
// Eigen's kernel and 1.0-1.1x OpenBLAS's on the ST-ViViT and transformer layer shapes). dx = W^T g
// copies W^T into the workspace first; dW = g x^T takes the kernel that sums over the columns in
// registers when its result is small and the columns many (kDirectMaxSumBytes, kDirectMinDepth).
// These sum in k order, so they are not bitwise Eigen's GEMM. In EIGEN_USE_BLAS builds they run
// only where OpenMP offers no other thread (direct_on_this_thread).
// In EIGEN_USE_BLAS builds the workspace path is the BLAS (one sgemm/dgemm call through the same
// entry point, threaded by the BLAS itself, which keeps its own buffers).
// Relies on Eigen 3.4's internal GEMM interface (level3_blocking, general_matrix_matrix_product);
// other Eigen versions take the plain path.
#include <Eigen/Core>
#include <cstddef>
#include <new>
#include <type_traits>

#include "conv_kernels.hpp"
#include "few_column_product.hpp"
#include "parallel.hpp"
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
// Whether a product of this size runs on the calling thread anyway (Eigen threads only large ones).
inline bool one_thread_product(Index m, Index n, Index k) {
  return Eigen::nbThreads() == 1 || SingleThreadedProducts::active() || double(m) * double(n) * double(k) < kMinThreadedProductWork;
}

// ---- small-lhs products by the register-tiled kernels (conv_kernels.hpp) ----
// The bounds were measured on the layer shapes of the ST-ViViT, transformer and MLP variants
// (one AVX-512 core): with a lhs up to 1 MB the forward kernel ran at 200-230 GFLOP/s, Eigen's
// GEMM at 145-160 and OpenBLAS's at 195-218 (64 x 64 x 1632 tokens: 62 us against 90 and 69).
// The column-summing kernel (dW = g x^T) beat both on a small result (64 x 64 over 1632 columns:
// 58 us against 99 and 78) but lost to OpenBLAS from a 128 x 512 result (256 KB) on, hence its
// own bound.
inline constexpr Index kDirectMinColumns = 32;
inline constexpr Index kDirectMaxLhsBytes = Index(1) << 20;
inline constexpr Index kDirectMinDepth = 128;
inline constexpr Index kDirectMaxSumBytes = Index(1) << 17;
// The kernels run on the calling thread: where the product would have run on one thread anyway.
// In EIGEN_USE_BLAS builds the BLAS threads even small products itself (OpenBLAS on 2 threads
// made the small space-time block 1.4x faster), so there only inside a SingleThreadedProducts
// scope or where OpenMP offers no other thread (one thread, or inside a parallel region).
inline bool direct_on_this_thread(Index m, Index n, Index k) {
#ifdef EIGEN_USE_BLAS
  (void)m, (void)n, (void)k;
  return SingleThreadedProducts::active() || parallel::workers_for(2) == 1;
#else
  return one_thread_product(m, n, k);
#endif
}
template <class T>
bool direct_lhs_sizes(Index m, Index n, Index k) {
  return m % kPacketLanes<T> == 0 && n >= kDirectMinColumns && k > 0 && m * k * Index(sizeof(T)) <= kDirectMaxLhsBytes &&
         direct_on_this_thread(m, n, k);
}
// dst (m x n) = g x^T summed over k columns; x's columns (n values) must be whole packets.
template <class T>
bool direct_sum_sizes(Index m, Index n, Index k) {
  return n % kPacketLanes<T> == 0 && k >= kDirectMinDepth && m * n * Index(sizeof(T)) <= kDirectMaxSumBytes && direct_on_this_thread(m, n, k);
}
template <class X>
struct IsTransposeOf : std::false_type {};
template <class X>
struct IsTransposeOf<Eigen::Transpose<X>> : std::bool_constant<ColumnMajorStorage<std::remove_const_t<X>>> {};

// dst (+)= lhs * rhs by the kernels when the operands and sizes fit; false (nothing done) otherwise.
template <class Dst, class Lhs, class Rhs>
bool direct_product(Dst& dst, const Lhs& lhs, const Rhs& rhs, bool accumulate) {
  using T = typename Dst::Scalar;
  if constexpr (!same_real_scalars<Dst, Lhs, Rhs>() || !ColumnMajorStorage<Dst>) {
    return false;
  } else {
    const Index m = dst.rows(), n = dst.cols(), k = lhs.cols();
    if constexpr (ColumnMajorStorage<Lhs> && ColumnMajorStorage<Rhs>) {  // W x
      if (!direct_lhs_sizes<T>(m, n, k)) return false;
      conv_forward(rhs.data(), 1, ConvGeometry::columns(k, n, rhs.outerStride()), lhs.data(), lhs.outerStride(), m, static_cast<const T*>(nullptr),
                   dst.data(), dst.outerStride(), accumulate);
      return true;
    } else if constexpr (IsTransposeOf<Lhs>::value && ColumnMajorStorage<Rhs>) {  // W^T g: W^T copied, then as above
      if (!direct_lhs_sizes<T>(m, n, k)) return false;
      T* wt = GemmWorkspace<T>::of_this_thread().lhs(static_cast<std::size_t>(m * k));
      MatMap<T>(wt, m, k) = lhs;
      conv_forward(rhs.data(), 1, ConvGeometry::columns(k, n, rhs.outerStride()), static_cast<const T*>(wt), m, m, static_cast<const T*>(nullptr),
                   dst.data(), dst.outerStride(), accumulate);
      return true;
    } else if constexpr (ColumnMajorStorage<Lhs> && IsTransposeOf<Rhs>::value) {  // g x^T: summed over the columns of g and x
      if (!direct_sum_sizes<T>(m, n, k)) return false;
      const auto& x = rhs.nestedExpression();
      conv_weight_grad(x.data(), 1, ConvGeometry::columns(n, k, x.outerStride()), lhs.data(), lhs.outerStride(), m, dst.data(),
                       dst.outerStride(), accumulate);
      return true;
    } else {
      return false;
    }
  }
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
  if (detail::direct_product(dst, lhs, rhs, false)) return;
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
  if (detail::direct_product(dst, lhs, rhs, true)) return;
  if constexpr (detail::workspace_types<D, Lhs, Rhs>()) {
    if (detail::workspace_sizes(dst.rows(), dst.cols(), lhs.cols())) {
      detail::workspace_gemm_add(dst, lhs, rhs);
      return;
    }
  }
  dst.noalias() += lhs * rhs;
}

}  // namespace clam
