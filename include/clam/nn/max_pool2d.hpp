#pragma once
// 2-D max pooling on channel-fastest (NHWC) images, PyTorch nn.MaxPool2d semantics: square
// kernel, stride, implicit -inf padding (padding <= kernel / 2, so every window holds a pixel),
// floor output size. Input (H*W*C, B), output (Ho*Wo*C, B) (layout: conv2d.hpp). Ties go to the
// first maximum in (ky, kx) order, as PyTorch's CPU kernel. The cache keeps the winning input row
// of every output so that backward routes each gradient to it.
#include <cstdint>
#include <limits>
#include <string>

#include "../core/error.hpp"
#include "../core/layer.hpp"

namespace clam {

template <class T = float>
class MaxPool2d : public NoParameters {
 public:
  using Scalar = T;
  struct Config {
    Index height = 0, width = 0, channels = 0;
    Index kernel = 3, stride = 2, padding = 1;
  };
  struct Cache {
    Eigen::Matrix<std::int32_t, Eigen::Dynamic, Eigen::Dynamic> argmax;  // (Ho*Wo*C, B): input row of each maximum
  };

  explicit MaxPool2d(const Config& c) : cfg_(checked(c)) {}
  Index in_features() const { return cfg_.height * cfg_.width * cfg_.channels; }
  Index out_features() const { return out_height() * out_width() * cfg_.channels; }
  Index out_height() const { return (cfg_.height + 2 * cfg_.padding - cfg_.kernel) / cfg_.stride + 1; }
  Index out_width() const { return (cfg_.width + 2 * cfg_.padding - cfg_.kernel) / cfg_.stride + 1; }
  const Config& config() const { return cfg_; }

  void forward(const Mat<T>& x, Mat<T>& y, Cache& c, const Context&) const {
    if (x.rows() != in_features())
      throw ShapeError("MaxPool2d: input has " + std::to_string(x.rows()) + " rows, expected H*W*C = " + std::to_string(in_features()));
    const Index B = x.cols(), C = cfg_.channels, k = cfg_.kernel, s = cfg_.stride, p = cfg_.padding;
    const Index H = cfg_.height, W = cfg_.width, Ho = out_height(), Wo = out_width();
    ensure_shape(y, out_features(), B);
    ensure_shape(c.argmax, out_features(), B);
    for (Index b = 0; b < B; ++b) {
      const T* in = x.data() + b * x.rows();
      T* out = y.data() + b * y.rows();
      std::int32_t* arg = c.argmax.data() + b * y.rows();
      for (Index oy = 0; oy < Ho; ++oy)
        for (Index ox = 0; ox < Wo; ++ox) {
          T* o = out + (oy * Wo + ox) * C;
          std::int32_t* a = arg + (oy * Wo + ox) * C;
          for (Index ch = 0; ch < C; ++ch) o[ch] = -std::numeric_limits<T>::infinity();
          for (Index ky = 0; ky < k; ++ky) {
            const Index iy = oy * s - p + ky;
            if (iy < 0 || iy >= H) continue;
            for (Index kx = 0; kx < k; ++kx) {
              const Index ix = ox * s - p + kx;
              if (ix < 0 || ix >= W) continue;
              const Index row = (iy * W + ix) * C;
              for (Index ch = 0; ch < C; ++ch)
                if (in[row + ch] > o[ch]) {
                  o[ch] = in[row + ch];
                  a[ch] = static_cast<std::int32_t>(row + ch);
                }
            }
          }
        }
    }
  }
  void backward(const Mat<T>&, const Mat<T>&, const Mat<T>& dy, Mat<T>* dx, Cache& c, const Context&) {
    if (!dx) return;
    ensure_shape(*dx, in_features(), dy.cols());
    dx->setZero();
    for (Index b = 0; b < dy.cols(); ++b)
      for (Index i = 0; i < dy.rows(); ++i) (*dx)(c.argmax(i, b), b) += dy(i, b);
  }

 private:
  static const Config& checked(const Config& c) {
    auto need = [](bool ok, const std::string& m) { require(ok, "MaxPool2d: " + m); };
    need(c.height > 0 && c.width > 0 && c.channels > 0, "height, width and channels must be positive");
    need(c.kernel > 0 && c.stride > 0, "kernel and stride must be positive (got kernel " + std::to_string(c.kernel) + ", stride " +
                                           std::to_string(c.stride) + ")");
    need(c.padding >= 0 && 2 * c.padding <= c.kernel,
         "padding " + std::to_string(c.padding) + " must be in [0, kernel / 2] (kernel " + std::to_string(c.kernel) + ")");
    need(c.height + 2 * c.padding >= c.kernel && c.width + 2 * c.padding >= c.kernel, "kernel is larger than the padded image");
    need(c.height * c.width * c.channels < (Index(1) << 31), "image too large for 32-bit argmax indices");
    return c;
  }
  Config cfg_;
};

}  // namespace clam
