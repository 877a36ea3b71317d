#pragma once
// Fixed (parameter-free) sinusoidal position embeddings, beside the learned PositionalEmbedding.
//   1-D (Vaswani et al. 2017): column `pos`, rows 2i and 2i+1 = sin / cos(pos / 10000^(2i / d)).
//   2-D (as DETR / ACT use for feature maps): the first d/2 rows are the 1-D embedding (width d/2)
//        of the row index, the last d/2 rows that of the column index; position p of a grid of
//        width w is (row p / w, column p % w), raster order as PatchEmbedding and Conv2d tokens.
// An odd d leaves the last row 0 (1-D); 2-D needs d divisible by 4 so each half has sin/cos pairs
// (d/2 even), rows 0-based. Tables are computed in double and rounded once.
#include <cmath>
#include <string>

#include "../core/error.hpp"
#include "../core/layer.hpp"

namespace clam {

// (dim, len) table, column = position.
template <class T>
Mat<T> sinusoidal_table(Index dim, Index len) {
  require(dim > 0 && len > 0, "sinusoidal_table: dim and len must be positive (got " + std::to_string(dim) + ", " + std::to_string(len) + ")");
  Mat<T> t = Mat<T>::Zero(dim, len);
  for (Index pos = 0; pos < len; ++pos)
    for (Index i = 0; 2 * i < dim; ++i) {
      const double angle = static_cast<double>(pos) / std::pow(10000.0, 2.0 * static_cast<double>(i) / static_cast<double>(dim));
      t(2 * i, pos) = static_cast<T>(std::sin(angle));
      if (2 * i + 1 < dim) t(2 * i + 1, pos) = static_cast<T>(std::cos(angle));
    }
  return t;
}

// (dim, rows * cols) table for a rows x cols grid in raster order.
template <class T>
Mat<T> sinusoidal_table_2d(Index dim, Index rows, Index cols) {
  require(dim > 0 && dim % 4 == 0, "sinusoidal_table_2d: dim must be a positive multiple of 4 (got " + std::to_string(dim) + ")");
  require(rows > 0 && cols > 0, "sinusoidal_table_2d: grid must be positive (got " + std::to_string(rows) + "x" + std::to_string(cols) + ")");
  const Mat<T> ry = sinusoidal_table<T>(dim / 2, rows), rx = sinusoidal_table<T>(dim / 2, cols);
  Mat<T> t(dim, rows * cols);
  for (Index p = 0; p < rows * cols; ++p) {
    t.col(p).head(dim / 2) = ry.col(p / cols);
    t.col(p).tail(dim / 2) = rx.col(p % cols);
  }
  return t;
}

// Adds the fixed table column t to token t of every sequence (ctx.seq_len tokens each), a Layer
// without parameters. grid_width > 0 selects the 2-D table over max_len / grid_width rows.
template <class T = float>
class SinusoidalPositionalEmbedding : public NoParameters {
 public:
  using Scalar = T;
  struct Config {
    Index features = 0, max_len = 0;
    Index grid_width = 0;  // 0: 1-D positions; > 0: a grid of this width (max_len a multiple of it)
  };
  struct Cache {};

  explicit SinusoidalPositionalEmbedding(const Config& c) : cfg_(c), table_(make(c)) {}
  Index in_features() const { return cfg_.features; }
  Index out_features() const { return cfg_.features; }
  const Mat<T>& table() const { return table_; }

  void forward(const Mat<T>& x, Mat<T>& y, Cache&, const Context& ctx) const {
    const Index L = ctx.seq_len;
    if (x.rows() != cfg_.features || L <= 0 || L > cfg_.max_len || x.cols() % L != 0)
      throw ShapeError("SinusoidalPositionalEmbedding: input " + detail::shape_str(x.rows(), x.cols()) + " with sequence length " +
                       std::to_string(L) + " (features " + std::to_string(cfg_.features) + ", max " + std::to_string(cfg_.max_len) + ")");
    ensure_shape(y, x.rows(), x.cols());
    for (Index b = 0; b < x.cols() / L; ++b) y.middleCols(b * L, L) = x.middleCols(b * L, L) + table_.leftCols(L);
  }
  void backward(const Mat<T>&, const Mat<T>&, const Mat<T>& dy, Mat<T>* dx, Cache&, const Context&) {
    if (dx) *dx = dy;
  }

 private:
  static Mat<T> make(const Config& c) {
    require(c.features > 0 && c.max_len > 0, "SinusoidalPositionalEmbedding: features and max_len must be positive");
    if (c.grid_width <= 0) return sinusoidal_table<T>(c.features, c.max_len);
    require(c.max_len % c.grid_width == 0, "SinusoidalPositionalEmbedding: max_len " + std::to_string(c.max_len) +
                                               " is not a whole number of grid rows of width " + std::to_string(c.grid_width));
    return sinusoidal_table_2d<T>(c.features, c.max_len / c.grid_width, c.grid_width);
  }
  Config cfg_;
  Mat<T> table_;
};

}  // namespace clam
