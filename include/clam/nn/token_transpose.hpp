#pragma once
// Reorders token columns between (outer, inner) and (inner, outer) order within each sample:
// per sample the input holds outer * inner columns, column i * inner + j (then sample b adds
// b * outer * inner); the output gets that column at j * outer + i. Space-time attention uses it
// to go from frame-major (b, t, s) tokens (spatial sequences of one frame are contiguous) to
// position-major (b, s, t) tokens (temporal sequences of one patch position are contiguous) and
// back: transpose_tokens(x, y, T, S) and transpose_tokens(y, x, S, T). The destination is
// resized with ensure_shape, so a caller-owned buffer makes it allocation-free.
#include <algorithm>
#include <string>

#include "../core/error.hpp"
#include "../core/tensor.hpp"

namespace clam {

template <class T>
void transpose_tokens(const Mat<T>& src, Mat<T>& dst, Index outer, Index inner) {
  const Index per = outer * inner;
  if (outer <= 0 || inner <= 0 || src.cols() % per != 0)
    throw ShapeError("transpose_tokens: " + std::to_string(src.cols()) + " columns are not a whole number of " + std::to_string(outer) +
                     " x " + std::to_string(inner) + " token grids");
  ensure_shape(dst, src.rows(), src.cols());
  const Index d = src.rows();
  for (Index b = 0; b < src.cols() / per; ++b) {
    const T* s = src.data() + b * per * d;
    T* o = dst.data() + b * per * d;
    for (Index i = 0; i < outer; ++i)
      for (Index j = 0; j < inner; ++j) std::copy_n(s + (i * inner + j) * d, d, o + (j * outer + i) * d);
  }
}

}  // namespace clam
