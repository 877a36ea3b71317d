#pragma once
// 2-D convolution (PyTorch nn.Conv2d semantics: square kernel, stride, zero padding, no dilation
// or groups) on channel-fastest (NHWC) images.
//
// Layout (see docs/architecture.md, "Image tensors"):
//   input  (H*W*Cin, B): column b is image b, row (y*W + x)*Cin + c, i.e. the bytes of a row-major
//          (B, H, W, Cin) array such as a uint8 (N, H, W, C) frame array after conversion;
//   output (Ho*Wo*Cout, B), the same layout. Its storage IS the token matrix (Cout, B*Ho*Wo) with
//          column b*Ho*Wo + (y*Wo + x): a feature map flattens to a token sequence for free.
//   weight (Cout, k*k*Cin), column (ky*k + kx)*Cin + c. PyTorch's weight is (Cout, Cin, k, k):
//          ours(o, (ky*k + kx)*Cin + c) = torch[o][c][ky][kx] (from_torch_weight does the copy).
// Computation: direct convolution kernels (core/conv_kernels.hpp) on each chunk of images copied with
// its zero padding: the forward and the weight gradient at every stride, the input gradient at
// stride 1 as the convolution of the padded output gradient with the flipped weight. At stride > 1
// the input gradient is W^T dy as one matrix product per chunk, scattered back (col2im). A 1x1
// convolution with stride 1 and no padding is a plain product on the input (no copy). Chunks of
// about kChunkColumns output pixels keep a chunk's images and gradients in L2.
// With OpenMP the chunks are spread over the threads (Eigen's split of one product with 16-32
// output rows leaves one thread all the rows and both waiting on each other); the weight and bias
// gradients are summed per chunk and the partials added in chunk order, so results do not depend
// on the thread count. Inside a SingleThreadedProducts scope (RuntimePolicy::act) everything stays
// on the calling thread; in EIGEN_USE_BLAS builds the chunks that multiply matrices (the input
// gradient at stride > 1) run in turn (the BLAS threads its products and is never called from a
// parallel region).
#include <algorithm>
#include <cmath>
#include <string>
#include <vector>

#include "../core/conv_kernels.hpp"
#include "../core/error.hpp"
#include "../core/gemm.hpp"
#include "../core/layer.hpp"
#include "../core/parallel.hpp"

namespace clam {

template <class T = float>
class Conv2d {
 public:
  using Scalar = T;
  struct Config {
    Index height = 0, width = 0, in_channels = 0, out_channels = 0;
    Index kernel = 3, stride = 1, padding = 0;
    bool bias = true;
  };
  struct Cache {
    // Per worker thread: the chunk's input images with their zero padding, and (input gradient at
    // stride 1) its output gradient padded for the transposed convolution; at stride > 1 the
    // chunk's W^T dy columns (k*k*Cin, chunk pixels) instead.
    std::vector<Mat<T>> pad, dpad, dcols;
    Mat<T> w, b;  // weight and bias with the output channels padded to whole packets (zeros)
    Mat<T> wflip;  // input gradient at stride 1: w_flip(c, (ky*k + kx)*Cout + o) = w(o, ((k-1-ky)*k + k-1-kx)*Cin + c)
    Mat<T> dw, db;  // backward: the weight (Cout, K) and bias (Cout, 1) gradient of each chunk, side by side
  };
  static constexpr Index kChunkColumns = 4096;

  explicit Conv2d(const Config& c)
      : cfg_(checked(c)), weight_(c.out_channels, c.kernel * c.kernel * c.in_channels), bias_(c.out_channels, c.bias ? 1 : 0) {}

  Index in_features() const { return cfg_.height * cfg_.width * cfg_.in_channels; }
  Index out_features() const { return out_height() * out_width() * cfg_.out_channels; }
  Index out_height() const { return (cfg_.height + 2 * cfg_.padding - cfg_.kernel) / cfg_.stride + 1; }
  Index out_width() const { return (cfg_.width + 2 * cfg_.padding - cfg_.kernel) / cfg_.stride + 1; }
  Index patch_rows() const { return cfg_.kernel * cfg_.kernel * cfg_.in_channels; }  // K of the product
  const Config& config() const { return cfg_; }

  template <class V>
  void visit_params(V&& v) {
    v("weight", weight_);
    if (cfg_.bias) v("bias", bias_);
  }
  // PyTorch's default: kaiming_uniform(a = sqrt 5), i.e. U(-1/sqrt(fan_in), 1/sqrt(fan_in)) for the
  // weight and the bias, fan_in = Cin * k * k.
  void init(Rng& rng) {
    const double bound = 1.0 / std::sqrt(static_cast<double>(patch_rows()));
    fill_uniform(weight_.value(), rng, -bound, bound);
    if (cfg_.bias) fill_uniform(bias_.value(), rng, -bound, bound);
  }

  void forward(const Mat<T>& x, Mat<T>& y, Cache& c, const Context&) const {
    check(x);
    const Index B = x.cols(), npix = out_height() * out_width(), cout = cfg_.out_channels;
    ensure_shape(y, out_features(), B);
    if (pointwise()) {
      MatMap<T> ym(y.data(), cout, B * npix);
      apply(ConstMatMap<T>(x.data(), cfg_.in_channels, B * npix), ym);
      return;
    }
    pack_weight(c);
    const detail::ConvGeometry g = input_geometry();
    for_each_chunk(B, c, [&](Index, Index b0, Index nb, int w) {
      const T* padded = pad_input(x, b0, nb, B, c.pad[static_cast<std::size_t>(w)]);
      detail::conv_forward(padded, nb, g, c.w.data(), c.w.rows(), cout, cfg_.bias ? c.b.data() : nullptr, y.data() + b0 * npix * cout, cout);
    });
  }

  void backward(const Mat<T>& x, const Mat<T>&, const Mat<T>& dy, Mat<T>* dx, Cache& c, const Context&) {
    const Index B = x.cols(), npix = out_height() * out_width(), cout = cfg_.out_channels;
    if (dy.rows() != out_features() || dy.cols() != B)
      throw ShapeError("Conv2d: output gradient is " + detail::shape_str(dy.rows(), dy.cols()) + ", expected " +
                       detail::shape_str(out_features(), B));
    if (dx) ensure_shape(*dx, in_features(), B);
    if (pointwise()) {
      const ConstMatMap<T> g(dy.data(), cout, B * npix), xm(x.data(), cfg_.in_channels, B * npix);
      weight_.grad().noalias() += g * xm.transpose();
      if (cfg_.bias) bias_.grad().col(0) += g.rowwise().sum();
      if (dx) MatMap<T>(dx->data(), cfg_.in_channels, B * npix).noalias() = weight_.value().transpose() * g;
      return;
    }
    const Index K = patch_rows(), nchunks = chunks(B), cin = cfg_.in_channels;
    ensure_shape(c.dw, cout, K * nchunks);
    ensure_shape(c.db, cout, nchunks);
    const bool transposed_conv = dx && cfg_.stride == 1;
    if (transposed_conv) pack_flipped_weight(c);
    const detail::ConvGeometry g = input_geometry(), gt = gradient_geometry();
    for_each_chunk(B, c, [&](Index chunk, Index b0, Index nb, int w) {
      const auto wi = static_cast<std::size_t>(w);
      const T* gc = dy.data() + b0 * npix * cout;
      detail::conv_weight_grad(pad_input(x, b0, nb, B, c.pad[wi]), nb, g, gc, cout, cout, c.dw.data() + chunk * K * cout, cout);
      if (cfg_.bias) c.db.col(chunk) = ConstMatMap<T>(gc, cout, nb * npix).rowwise().sum();
      if (!dx) return;
      if (transposed_conv) {
        Mat<T>& dpad = c.dpad[wi];
        ensure_shape(dpad, std::min(images_per_chunk(), B) * gt.image_size() + detail::kConvPadSlack<T>, 1);
        detail::pad_images(gc, nb, out_height(), out_width(), cout, cfg_.kernel - 1 - cfg_.padding, dpad.data());
        detail::conv_forward(dpad.data(), nb, gt, c.wflip.data(), c.wflip.rows(), cin, static_cast<const T*>(nullptr),
                             dx->data() + b0 * in_features(), cin);
        return;
      }
      Mat<T>& dcols = c.dcols[wi];
      ensure_shape(dcols, K, std::min(images_per_chunk(), B) * npix);
      auto chunk_cols = dcols.leftCols(nb * npix);
      product_into(chunk_cols, weight_.value().transpose(), ConstMatMap<T>(gc, cout, nb * npix));
      col2im(dcols.data(), b0, nb, *dx);
    }, dx && !transposed_conv);
    for (Index chunk = 0; chunk < nchunks; ++chunk) {
      weight_.grad() += c.dw.middleCols(chunk * K, K);
      if (cfg_.bias) bias_.grad().col(0) += c.db.col(chunk);
    }
  }

  Param<T>& weight() { return weight_; }
  Param<T>& bias() { return bias_; }
  const Param<T>& weight() const { return weight_; }
  const Param<T>& bias() const { return bias_; }

  // Copies a PyTorch weight, row-major (Cout, Cin, k, k), into `dst` (Cout, k*k*Cin) (our layout).
  template <class Src, class Dst>
  static void from_torch_weight(const Src* oihw, Index cout, Index cin, Index k, Dst& dst) {
    for (Index o = 0; o < cout; ++o)
      for (Index ci = 0; ci < cin; ++ci)
        for (Index ky = 0; ky < k; ++ky)
          for (Index kx = 0; kx < k; ++kx) dst(o, (ky * k + kx) * cin + ci) = static_cast<T>(oihw[((o * cin + ci) * k + ky) * k + kx]);
  }

 private:
  static const Config& checked(const Config& c) {
    auto need = [](bool ok, const std::string& m) { require(ok, "Conv2d: " + m); };
    need(c.height > 0 && c.width > 0, "height and width must be positive (got " + std::to_string(c.height) + "x" + std::to_string(c.width) + ")");
    need(c.in_channels > 0 && c.out_channels > 0, "in_channels and out_channels must be positive (got " + std::to_string(c.in_channels) +
                                                      ", " + std::to_string(c.out_channels) + ")");
    need(c.kernel > 0 && c.stride > 0 && c.padding >= 0, "kernel and stride must be positive and padding >= 0 (got kernel " +
                                                             std::to_string(c.kernel) + ", stride " + std::to_string(c.stride) +
                                                             ", padding " + std::to_string(c.padding) + ")");
    need(c.padding < c.kernel, "padding " + std::to_string(c.padding) + " must be smaller than the kernel " + std::to_string(c.kernel));
    need(c.height + 2 * c.padding >= c.kernel && c.width + 2 * c.padding >= c.kernel,
         "kernel " + std::to_string(c.kernel) + " is larger than the padded image " + std::to_string(c.height + 2 * c.padding) + "x" +
             std::to_string(c.width + 2 * c.padding));
    return c;
  }
  void check(const Mat<T>& x) const {
    if (x.rows() != in_features())
      throw ShapeError("Conv2d: input has " + std::to_string(x.rows()) + " rows, expected H*W*Cin = " + std::to_string(cfg_.height) + "*" +
                       std::to_string(cfg_.width) + "*" + std::to_string(cfg_.in_channels) + " = " + std::to_string(in_features()));
  }
  bool pointwise() const { return cfg_.kernel == 1 && cfg_.stride == 1 && cfg_.padding == 0; }

  // The 1x1 case: y = W x + b, with y starting as the broadcast bias (saves a pass, as Linear does).
  template <class X, class Y>
  void apply(const X& cols, Y& y) const {
    if (cfg_.bias) {
      y.colwise() = bias_.value().col(0);
      product_add(y, weight_.value(), cols);
    } else {
      product_into(y, weight_.value(), cols);
    }
  }

  Index images_per_chunk() const { return std::max<Index>(1, kChunkColumns / (out_height() * out_width())); }
  Index chunks(Index B) const { return (B + images_per_chunk() - 1) / images_per_chunk(); }

  // The forward's (and weight gradient's) convolution: the input images with their padding.
  detail::ConvGeometry input_geometry() const {
    const Index p = cfg_.padding;
    return {cfg_.height + 2 * p, cfg_.width + 2 * p, cfg_.in_channels, out_height(), out_width(), cfg_.kernel, cfg_.stride};
  }
  // The input gradient's at stride 1: the output gradient padded by k - 1 - p, windows over the input.
  detail::ConvGeometry gradient_geometry() const {
    const Index q = cfg_.kernel - 1 - cfg_.padding;
    return {out_height() + 2 * q, out_width() + 2 * q, cfg_.out_channels, cfg_.height, cfg_.width, cfg_.kernel, 1};
  }
  static Index whole_packets(Index n) {
    constexpr Index S = detail::kPacketLanes<T>;
    return (n + S - 1) / S * S;
  }
  // Images b0 .. b0 + nb of x, zero-padded, into buf (sized for the largest chunk of a batch of B,
  // so that the short last chunk does not reallocate it).
  const T* pad_input(const Mat<T>& x, Index b0, Index nb, Index B, Mat<T>& buf) const {
    ensure_shape(buf, std::min(images_per_chunk(), B) * input_geometry().image_size() + detail::kConvPadSlack<T>, 1);
    detail::pad_images(x.data() + b0 * x.rows(), nb, cfg_.height, cfg_.width, cfg_.in_channels, cfg_.padding, buf.data());
    return buf.data();
  }
  void pack_weight(Cache& c) const {
    const Index cout = cfg_.out_channels, rows = whole_packets(cout);
    ensure_shape(c.w, rows, patch_rows());
    c.w.bottomRows(rows - cout).setZero();
    c.w.topRows(cout) = weight_.value();
    if (!cfg_.bias) return;
    ensure_shape(c.b, rows, 1);
    c.b.bottomRows(rows - cout).setZero();
    c.b.topRows(cout) = bias_.value();
  }
  void pack_flipped_weight(Cache& c) const {
    const Index k = cfg_.kernel, cin = cfg_.in_channels, cout = cfg_.out_channels;
    ensure_shape(c.wflip, whole_packets(cin), k * k * cout);
    c.wflip.setZero();
    for (Index ky = 0; ky < k; ++ky)
      for (Index kx = 0; kx < k; ++kx)
        for (Index o = 0; o < cout; ++o)
          c.wflip.col((ky * k + kx) * cout + o).head(cin) = weight_.value().row(o).segment(((k - 1 - ky) * k + k - 1 - kx) * cin, cin).transpose();
  }

  // f(chunk, first image, images, worker) for every chunk of the batch, on the threads
  // parallel::workers_for gives (one inside a SingleThreadedProducts scope), each chunk's products
  // on its own thread; c's per-worker buffers are made here.
  // `blas` says whether f multiplies matrices (the input gradient at stride > 1): in EIGEN_USE_BLAS
  // builds those chunks run in turn, since the BLAS threads each product itself and is never
  // called from a parallel region.
  template <class F>
  void for_each_chunk(Index B, Cache& c, F&& f, bool blas = false) const {
    const Index per = images_per_chunk(), n = chunks(B);
#ifdef EIGEN_USE_BLAS
    const bool serial = blas || SingleThreadedProducts::active();
#else
    const bool serial = SingleThreadedProducts::active();
    (void)blas;
#endif
    const int workers = serial ? 1 : parallel::workers_for(static_cast<std::size_t>(n));
    for (auto* bufs : {&c.pad, &c.dpad, &c.dcols})
      if (bufs->size() < static_cast<std::size_t>(workers)) bufs->resize(static_cast<std::size_t>(workers));
    parallel::for_tasks(static_cast<std::size_t>(n), workers, [&](std::size_t t, int w) {
      const SingleThreadedProducts one_thread;  // this chunk's products on this thread, from its workspace
      const Index chunk = static_cast<Index>(t), b0 = chunk * per;
      f(chunk, b0, std::min(per, B - b0), w);
    });
  }

  // f(offset in image b's column, offset in the column matrix, run length) for every kernel row
  // that overlaps the image; g(offset in the column matrix, length) for the values that fall on
  // padding (ignored by col2im).
  template <class F, class G>
  void for_each_run(Index nb, F&& f, G&& g) const {
    const Index k = cfg_.kernel, s = cfg_.stride, p = cfg_.padding, H = cfg_.height, W = cfg_.width, C = cfg_.in_channels;
    const Index Ho = out_height(), Wo = out_width(), K = patch_rows();
    for (Index b = 0; b < nb; ++b)
      for (Index oy = 0; oy < Ho; ++oy)
        for (Index ox = 0; ox < Wo; ++ox) {
          const Index col = ((b * Ho + oy) * Wo + ox) * K;
          const Index ix0 = ox * s - p;
          const Index kx_lo = std::max<Index>(0, -ix0), kx_hi = std::min<Index>(k, W - ix0);
          for (Index ky = 0; ky < k; ++ky) {
            const Index iy = oy * s - p + ky, row = col + ky * k * C;
            if (iy < 0 || iy >= H) {
              g(row, k * C);
              continue;
            }
            if (kx_lo > 0) g(row, kx_lo * C);
            f(b, (iy * W + ix0 + kx_lo) * C, row + kx_lo * C, (kx_hi - kx_lo) * C);
            if (kx_hi < k) g(row + kx_hi * C, (k - kx_hi) * C);
          }
        }
  }
  void col2im(const T* src, Index b0, Index nb, Mat<T>& dx) const {
    const Index n = dx.rows();
    T* dst = dx.data() + b0 * n;
    std::fill_n(dst, nb * n, T(0));
    for_each_run(
        nb,
        [&](Index b, Index pix, Index at, Index len) {
          Eigen::Map<Vec<T>>(dst + b * n + pix, len) += Eigen::Map<const Vec<T>>(src + at, len);
        },
        [](Index, Index) {});
  }

  Config cfg_;
  Param<T> weight_, bias_;
};

}  // namespace clam
