#pragma once
// NormedResidual: the skip connection, dropout and LayerNorm around one transformer sublayer f,
//   post-norm (norm_first = false, PyTorch's default and the paper's): y = norm(x + dropout(f(x)))
//   pre-norm  (norm_first = true):                                    y = x + dropout(f(norm(x)))
// The sublayer is passed as callables, so one implementation serves self-, temporal- and
// cross-attention and the feed-forward block of the space-time layers:
//   forward(x, y, cache, ctx, f)        with f(in, out) computing out = f(in);
//   backward(x, y, dy, dx, cache, ctx, g) with g(in, out, dout, din) WRITING din and ADDING the
//   sublayer's parameter gradients; `in`/`out` are the tensors f saw and produced.
// Its only parameters are the norm's (norm().visit_params, named by the owner: "norm1", ...).
#include "../core/layer.hpp"
#include "dropout.hpp"
#include "layer_norm.hpp"

namespace clam {

template <class T = float>
class NormedResidual {
 public:
  using Scalar = T;
  struct Config {
    Index dim = 0;
    double dropout = 0.1;
    bool norm_first = false;
    double norm_eps = 1e-5;
  };
  struct Cache {
    typename LayerNorm<T>::Cache norm;
    typename Dropout<T>::Cache drop;
    Mat<T> u;         // pre-norm: norm(x), the sublayer's input
    Mat<T> f, fd, s;  // sublayer output, after dropout (only when it drops), post-norm sum x + fd
    Mat<T> g, df, din;
  };

  explicit NormedResidual(const Config& c)
      : cfg_(c), norm_(typename LayerNorm<T>::Config{c.dim, c.norm_eps}), drop_(typename Dropout<T>::Config{c.dropout, c.dim}) {}
  LayerNorm<T>& norm() { return norm_; }
  bool norm_first() const { return cfg_.norm_first; }

  template <class F>
  void forward(const Mat<T>& x, Mat<T>& y, Cache& c, const Context& ctx, F&& sublayer) const {
    if (cfg_.norm_first) {
      norm_.forward(x, c.u, c.norm, ctx);
      sublayer(static_cast<const Mat<T>&>(c.u), c.f);
      const Mat<T>& fd = drop_.apply(c.f, c.fd, c.drop, ctx);  // c.f itself when nothing is dropped
      ensure_shape(y, x.rows(), x.cols());
      y = x + fd;
    } else {
      sublayer(x, c.f);
      const Mat<T>& fd = drop_.apply(c.f, c.fd, c.drop, ctx);
      ensure_shape(c.s, x.rows(), x.cols());
      c.s = x + fd;
      norm_.forward(c.s, y, c.norm, ctx);
    }
  }

  template <class G>
  void backward(const Mat<T>& x, const Mat<T>& y, const Mat<T>& dy, Mat<T>& dx, Cache& c, const Context& ctx, G&& sublayer_backward) {
    if (cfg_.norm_first) {
      const Mat<T>& df = drop_.apply_backward(dy, c.df, c.drop);
      sublayer_backward(static_cast<const Mat<T>&>(c.u), static_cast<const Mat<T>&>(c.f), df, c.din);
      norm_.backward(x, c.u, c.din, &c.g, c.norm, ctx);
      ensure_shape(dx, x.rows(), x.cols());
      dx = dy + c.g;
    } else {
      norm_.backward(c.s, y, dy, &c.g, c.norm, ctx);  // dL/d(x + fd)
      const Mat<T>& df = drop_.apply_backward(c.g, c.df, c.drop);
      sublayer_backward(x, static_cast<const Mat<T>&>(c.f), df, c.din);
      ensure_shape(dx, x.rows(), x.cols());
      dx = c.g + c.din;
    }
  }

 private:
  Config cfg_;
  LayerNorm<T> norm_;
  Dropout<T> drop_;
};

}  // namespace clam
