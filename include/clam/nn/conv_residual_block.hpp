#pragma once
// The IMPALA residual block (Espeholt et al. 2018) on NHWC images (layout: conv2d.hpp):
//   y = x + conv1(relu(conv0(relu(x)))), both convolutions 3x3, stride 1, padding 1, C -> C.
// Parameter names: conv0.weight, conv0.bias, conv1.weight, conv1.bias.
#include "../core/layer.hpp"
#include "conv2d.hpp"

namespace clam {

template <class T = float>
class ConvResidualBlock {
 public:
  using Scalar = T;
  struct Config {
    Index height = 0, width = 0, channels = 0;
  };
  struct Cache {
    typename Conv2d<T>::Cache c0, c1;
    Mat<T> a, h, r, f;  // relu(x), conv0(a), relu(h), conv1(r)
    Mat<T> g0, g1;      // backward scratch
  };

  explicit ConvResidualBlock(const Config& c) : conv0_(conv_config(c)), conv1_(conv_config(c)) {}
  Index in_features() const { return conv0_.in_features(); }
  Index out_features() const { return conv1_.out_features(); }

  template <class V>
  void visit_params(V&& v) {
    visit_scoped(conv0_, "conv0", v);
    visit_scoped(conv1_, "conv1", v);
  }
  void init(Rng& rng) {
    conv0_.init(rng);
    conv1_.init(rng);
  }

  void forward(const Mat<T>& x, Mat<T>& y, Cache& c, const Context& ctx) const {
    ensure_shape(c.a, x.rows(), x.cols());
    c.a.array() = x.array().max(T(0));
    conv0_.forward(c.a, c.h, c.c0, ctx);
    ensure_shape(c.r, c.h.rows(), c.h.cols());
    c.r.array() = c.h.array().max(T(0));
    conv1_.forward(c.r, c.f, c.c1, ctx);
    ensure_shape(y, x.rows(), x.cols());
    y = x + c.f;
  }
  void backward(const Mat<T>& x, const Mat<T>&, const Mat<T>& dy, Mat<T>* dx, Cache& c, const Context& ctx) {
    conv1_.backward(c.r, c.f, dy, &c.g0, c.c1, ctx);                                  // dL/dr
    c.g0.array() *= (c.h.array() > T(0)).template cast<T>();                           // dL/dh
    conv0_.backward(c.a, c.h, c.g0, dx ? &c.g1 : nullptr, c.c0, ctx);                 // dL/da
    if (!dx) return;
    ensure_shape(*dx, x.rows(), x.cols());
    dx->array() = dy.array() + c.g1.array() * (x.array() > T(0)).template cast<T>();  // skip + relu'
  }

 private:
  static typename Conv2d<T>::Config conv_config(const Config& c) {
    return typename Conv2d<T>::Config{c.height, c.width, c.channels, c.channels, 3, 1, 1, true};
  }
  Conv2d<T> conv0_, conv1_;
};

}  // namespace clam
