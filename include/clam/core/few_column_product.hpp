#pragma once
// C += A B for a large column-major A (m x k) and a B of only a few columns (2 <= n <= 8): the
// products of an ACT head at run time (5 action queries against 512 x 512 and 2048 x 512 weights).
// Why not Eigen's GEMM: it packs A into blocks on every call, so a weight that is used for five
// columns is read from memory, written packed and read again (measured: 44 % of image act() in
// gemm_pack_lhs). Here A is streamed once: a block of rows of A is multiplied into register
// accumulators for all n columns, one column of A at a time, and C is touched once per block.
// Vectorised with Eigen's packet primitives (SSE2, AVX2 or AVX-512, whatever the build enables).
// Each output is sum_k a(i, k) b(k, j) accumulated in k order (one multiply-add per k), so the
// result does not depend on the thread count or on where the row block starts; it is not bitwise
// Eigen's GEMM (which sums in blocks of k).
#include <Eigen/Core>
#include <algorithm>

#include "packet_code.hpp"
#include "tensor.hpp"

CLAM_PACKET_CODE_BEGIN

namespace clam::detail {

inline constexpr Index kFewColumnsMax = 8;

// One block of R packets of rows [i, i + R * S) for all N columns.
template <class T, int N, int R>
inline void few_columns_block(Index i, Index k, const T* a, Index lda, const T* b, Index ldb, T* c, Index ldc) {
  namespace ei = Eigen::internal;
  using P = PacketOf<T>;
  constexpr int S = kPacketLanes<T>;
  P acc[N][R];
  for (int j = 0; j < N; ++j)
    for (int r = 0; r < R; ++r) acc[j][r] = ei::pset1<P>(T(0));
  const T* col = a + i;
  for (Index p = 0; p < k; ++p, col += lda) {
    P w[R];
    for (int r = 0; r < R; ++r) w[r] = ei::ploadu<P>(col + r * S);
    for (int j = 0; j < N; ++j) {
      const P x = ei::pset1<P>(b[p + j * ldb]);
      for (int r = 0; r < R; ++r) acc[j][r] = ei::pmadd(w[r], x, acc[j][r]);
    }
  }
  for (int j = 0; j < N; ++j)
    for (int r = 0; r < R; ++r) {
      T* out = c + j * ldc + i + r * S;
      ei::pstoreu(out, ei::padd(ei::ploadu<P>(out), acc[j][r]));
    }
}

template <class T, int N>
void few_columns_add(Index m, Index k, const T* a, Index lda, const T* b, Index ldb, T* c, Index ldc) {
  constexpr int S = kPacketLanes<T>;
  // Row packets per block: as many as the registers hold next to N x R accumulators, R loads and
  // one broadcast (16 registers with SSE / AVX2, 32 with AVX-512).
  constexpr int kRegs = kVectorRegisters;
  constexpr int R = std::max(1, std::min(4, (kRegs - 1) / (N + 1)));
  Index i = 0;
  for (; i + R * S <= m; i += R * S) few_columns_block<T, N, R>(i, k, a, lda, b, ldb, c, ldc);
  for (; i + S <= m; i += S) few_columns_block<T, N, 1>(i, k, a, lda, b, ldb, c, ldc);
  for (; i < m; ++i)  // the last rows (fewer than a packet), in the same k order
    for (int j = 0; j < N; ++j) {
      T s = T(0);
      for (Index p = 0; p < k; ++p) s += a[i + p * lda] * b[p + j * ldb];
      c[i + j * ldc] += s;
    }
}

// Dispatch on n (2 .. kFewColumnsMax).
template <class T>
void few_columns_product_add(Index m, Index n, Index k, const T* a, Index lda, const T* b, Index ldb, T* c, Index ldc) {
  switch (n) {
    case 2: return few_columns_add<T, 2>(m, k, a, lda, b, ldb, c, ldc);
    case 3: return few_columns_add<T, 3>(m, k, a, lda, b, ldb, c, ldc);
    case 4: return few_columns_add<T, 4>(m, k, a, lda, b, ldb, c, ldc);
    case 5: return few_columns_add<T, 5>(m, k, a, lda, b, ldb, c, ldc);
    case 6: return few_columns_add<T, 6>(m, k, a, lda, b, ldb, c, ldc);
    case 7: return few_columns_add<T, 7>(m, k, a, lda, b, ldb, c, ldc);
    default: return few_columns_add<T, 8>(m, k, a, lda, b, ldb, c, ldc);
  }
}

// Worth it where packing A costs more than the product itself: few columns, an A of at least
// 64 x 64 (smaller ones stay in cache and Eigen's path is as fast).
inline bool few_columns_sizes(Index m, Index n, Index k) { return n >= 2 && n <= kFewColumnsMax && m >= 64 && k >= 64; }

}  // namespace clam::detail

CLAM_PACKET_CODE_END
