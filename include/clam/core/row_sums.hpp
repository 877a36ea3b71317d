#pragma once
// add_row_sums(dst, m): dst += m.rowwise().sum() (a bias gradient: the sum of dL/dy over the
// batch), bitwise equal to Eigen's own expression but about 5x faster. Eigen 3.4 sums a row
// packet of a column-major matrix by jumping from column to column (one packet per column, a
// strided walk); here the same additions run on blocks of up to 256 rows, column by column, so
// each column is read as one contiguous run. The order of the additions is Eigen's
// (PartialReduxEvaluator.h, packetwise_redux_impl, and the scalar path of the assignment loop):
//   rows Eigen handles with packets:  s = c0 + ((c1 + c2) + (c3 + c4)) + ((c5 + c6) + (c7 + c8)) + ... + tail columns one by one
//   rows before / after them:         s = ((c0 + c1) + c2) + ...
// and dst(i) + s. tests/core checks the equality for many shapes; with another Eigen version, or
// a destination that is not a plain contiguous vector, Eigen's expression is used.
#include <Eigen/Core>
#include <algorithm>
#include <type_traits>

#include "tensor.hpp"

namespace clam {

namespace detail {
#if EIGEN_VERSION_AT_LEAST(3, 4, 0) && !EIGEN_VERSION_AT_LEAST(3, 4, 90)
#define CLAM_ROW_SUMS_FAST 1
#else
#define CLAM_ROW_SUMS_FAST 0
#endif

// Rows [begin, end) of the sums with Eigen's packet order, added to dst.
template <class T, class M>
void add_row_sums_packet_order(T* dst, const M& m, Index begin, Index end) {
  using Block = Eigen::Array<T, Eigen::Dynamic, 1, 0, 256, 1>;
  const Index n = m.cols(), size4 = (n - 1) & ~Index(3);
  for (Index r = begin; r < end; r += 256) {
    const Index len = std::min<Index>(256, end - r);
    auto col = [&](Index j) { return m.col(j).segment(r, len).array(); };
    Block s = col(0);
    Index j = 1;
    for (; j < size4; j += 4) s = s + ((col(j) + col(j + 1)) + (col(j + 2) + col(j + 3)));
    for (; j < n; ++j) s = s + col(j);
    Eigen::Map<Eigen::Array<T, Eigen::Dynamic, 1>> d(dst + r, len);
    d = d + s;
  }
}
// Rows [begin, end) summed column by column from the first, added to dst.
template <class T, class M>
void add_row_sums_sequential(T* dst, const M& m, Index begin, Index end) {
  Eigen::Array<T, Eigen::Dynamic, 1, 0, 256, 1> s;
  for (Index r = begin; r < end; r += 256) {
    const Index l = std::min<Index>(256, end - r);
    s = m.col(0).segment(r, l).array();
    for (Index j = 1; j < m.cols(); ++j) s = s + m.col(j).segment(r, l).array();
    Eigen::Map<Eigen::Array<T, Eigen::Dynamic, 1>> d(dst + r, l);
    d = d + s;
  }
}
}  // namespace detail

// dst += m.rowwise().sum() for a column vector dst (a Map, a column of a matrix or map) and a
// column-major matrix m.
template <class Dst, class M>
void add_row_sums(Dst&& dst, const M& m) {
  using T = typename M::Scalar;
  using D = std::remove_cvref_t<Dst>;
#if CLAM_ROW_SUMS_FAST
  if constexpr (!bool(M::IsRowMajor) && int(D::InnerStrideAtCompileTime) == 1 && int(D::ColsAtCompileTime) == 1 &&
                std::is_same_v<typename D::Scalar, T>) {
    const Index R = m.rows();
    if (m.cols() > 0 && R > 0 && dst.rows() == R) {
      using Packet = typename Eigen::internal::find_best_packet<T, Eigen::Dynamic>::type;
      constexpr Index P = Eigen::internal::unpacket_traits<Packet>::size;
      constexpr int align = Eigen::internal::unpacket_traits<Packet>::alignment;
      // Eigen's split of the destination (AssignEvaluator.h, LinearVectorizedTraversal): a scalar
      // head up to the first element aligned for a packet, whole packets, a scalar tail. Without
      // vectorisation everything is "head".
      Index a0 = R, a1 = R;
      if constexpr (P > 1 && bool(Eigen::internal::packet_traits<T>::Vectorizable)) {
        a0 = Eigen::internal::first_aligned<align>(dst.data(), R);
        a1 = a0 + (R - a0) / P * P;
      }
      T* d = dst.data();
      detail::add_row_sums_sequential(d, m, 0, a0);
      detail::add_row_sums_packet_order(d, m, a0, a1);
      detail::add_row_sums_sequential(d, m, a1, R);
      return;
    }
  }
#endif
  dst += m.rowwise().sum();
}

}  // namespace clam
