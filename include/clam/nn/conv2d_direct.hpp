#pragma once
// Direct convolution kernels behind Conv2d (conv2d.hpp): the forward, the weight gradient and (at
// stride 1) the input gradient computed from zero-padded NHWC images without an im2col matrix.
// Why not im2col + GEMM: with 16-32 output channels the GEMM's rows are one or two packets, which
// leaves Eigen's kernel load-bound (62-68 % of peak measured), and building and packing the column
// matrix cost another quarter of the call. Here the weight is the packed operand (it is small and
// stays in L1) and the image is read in place:
//  - forward: a register tile of R packets of output channels x NR output pixels; per weight
//    column (ky, kx, c) it loads R packets of weights and broadcasts one input value per pixel;
//  - weight gradient: a register tile of R packets of one kernel row's (kx, c) run x NR output
//    channels, summed over every pixel of the chunk in registers; a window's kernel row is
//    contiguous in NHWC, so the run is R plain loads per pixel;
//  - input gradient at stride 1: the forward kernel on the zero-padded output gradient with the
//    flipped, transposed weight (a transposed convolution is a convolution when the stride is 1).
// Vectorised with Eigen's packet primitives (SSE2, AVX2 or AVX-512, whatever the build enables).
// Each output sums its terms in a fixed order (the forward in (ky, kx, c) order; the weight
// gradient over the chunk's pixels in order), so results do not depend on threads or tiling.
#include <algorithm>

#include "../core/packet_code.hpp"
#include "../core/tensor.hpp"

CLAM_PACKET_CODE_BEGIN

namespace clam::detail {

template <class T>
using ConvPacket = typename Eigen::internal::packet_traits<T>::type;
template <class T>
inline constexpr int kConvLanes = Eigen::internal::unpacket_traits<ConvPacket<T>>::size;
inline constexpr int kConvRegisters = static_cast<int>(EIGEN_ARCH_DEFAULT_NUMBER_OF_REGISTERS);  // vector registers

// One direct convolution: source images already zero-padded (channels fastest), windows of
// kernel x kernel pixels every `stride` pixels, out_h x out_w windows per image.
struct ConvGeometry {
  Index padded_h = 0, padded_w = 0, channels = 0;
  Index out_h = 0, out_w = 0, kernel = 0, stride = 1;
  Index image_size() const { return padded_h * padded_w * channels; }
  Index row_stride() const { return padded_w * channels; }
  Index run() const { return kernel * channels; }  // one kernel row of a window, contiguous in memory
  Index pixels_per_image() const { return out_h * out_w; }
};

// Values read past the end of a padded buffer by the weight-gradient loads (their lanes are discarded).
template <class T>
inline constexpr Index kConvPadSlack = kConvLanes<T>;

// nb images (h, w, c) from src into dst, each surrounded by `pad` zero pixels; dst holds
// nb * (h + 2 pad) * (w + 2 pad) * c values, then kConvPadSlack zeros.
template <class T>
void pad_images(const T* src, Index nb, Index h, Index w, Index c, Index pad, T* dst) {
  const Index row = (w + 2 * pad) * c;
  for (Index b = 0; b < nb; ++b, src += h * w * c)
    for (Index y = 0; y < h + 2 * pad; ++y, dst += row) {
      const Index sy = y - pad;
      if (sy < 0 || sy >= h) {
        std::fill_n(dst, row, T(0));
        continue;
      }
      std::fill_n(dst, pad * c, T(0));
      std::copy_n(src + sy * w * c, w * c, dst + pad * c);
      std::fill_n(dst + (pad + w) * c, pad * c, T(0));
    }
  std::fill_n(dst, kConvPadSlack<T>, T(0));
}

// ---- forward ----------------------------------------------------------------------------------

// The NR pixels of a tile: where each window starts and where its output goes.
template <class T, int NR>
struct ConvTilePixels {
  const T* window[NR];
  T* out[NR];
};

// out[j][0, valid) = bias + sum over pixel j's window of w(:, (ky, kx, c)) * x, for R packets of
// output channels. w: column (ky * k + kx) * C + c at w + column * ldw; bias: R packets or null.
template <class T, int R, int NR>
inline void conv_tile(const ConvTilePixels<T, NR>& px, const ConvGeometry& g, const T* w, Index ldw, const T* bias, Index valid) {
  namespace ei = Eigen::internal;
  using P = ConvPacket<T>;
  constexpr int S = kConvLanes<T>;
  P acc[NR][R];
  for (int r = 0; r < R; ++r) {
    const P b0 = bias ? ei::ploadu<P>(bias + r * S) : ei::pset1<P>(T(0));
    for (int j = 0; j < NR; ++j) acc[j][r] = b0;
  }
  const Index run = g.run();
  for (Index ky = 0; ky < g.kernel; ++ky) {
    const T* x[NR];
    for (int j = 0; j < NR; ++j) x[j] = px.window[j] + ky * g.row_stride();
    const T* wk = w + ky * run * ldw;
    for (Index q = 0; q < run; ++q, wk += ldw) {
      P wv[R];
      for (int r = 0; r < R; ++r) wv[r] = ei::ploadu<P>(wk + r * S);
      for (int j = 0; j < NR; ++j) {
        const P xb = ei::pset1<P>(x[j][q]);
        for (int r = 0; r < R; ++r) acc[j][r] = ei::pmadd(wv[r], xb, acc[j][r]);
      }
    }
  }
  if (valid == R * S) {
    for (int j = 0; j < NR; ++j)
      for (int r = 0; r < R; ++r) ei::pstoreu(px.out[j] + r * S, acc[j][r]);
    return;
  }
  alignas(64) T tmp[R * S];
  for (int j = 0; j < NR; ++j) {
    for (int r = 0; r < R; ++r) ei::pstoreu(tmp + r * S, acc[j][r]);
    std::copy_n(tmp, valid, px.out[j]);
  }
}

// Pixels per forward tile: as many as the registers hold next to R x NR accumulators, R weight
// packets and a broadcast; at most 12 (each pixel's window pointer wants a register too).
template <int R>
inline constexpr int kConvTilePixels = std::max(1, std::min(12, (kConvRegisters - R - 1) / R));

// Output channels [co0, co0 + R * S) (the last ones may be fewer: `valid`) for every pixel of the
// nb images, in (image, y, x) order; y has `cout` values per pixel.
template <class T, int R>
void conv_channel_block(const T* src, Index nb, const ConvGeometry& g, const T* w, Index ldw, const T* bias, Index co0, Index valid,
                        Index cout, T* y) {
  constexpr int NR = kConvTilePixels<R>;
  const Index ppi = g.pixels_per_image(), npix = nb * ppi;
  // Where pixel p's window starts, walking the pixels in order without a division per pixel.
  Index b = 0, oy = 0, ox = 0;
  auto next_window = [&]() {
    const T* at = src + b * g.image_size() + (oy * g.row_stride() + ox * g.channels) * g.stride;
    if (++ox == g.out_w) {
      ox = 0;
      if (++oy == g.out_h) oy = 0, ++b;
    }
    return at;
  };
  const T* wb = w + co0;
  const T* bb = bias ? bias + co0 : nullptr;
  Index p = 0;
  for (; p + NR <= npix; p += NR) {
    ConvTilePixels<T, NR> px;
    for (int j = 0; j < NR; ++j) px.window[j] = next_window(), px.out[j] = y + (p + j) * cout + co0;
    conv_tile<T, R, NR>(px, g, wb, ldw, bb, valid);
  }
  for (; p < npix; ++p) {
    ConvTilePixels<T, 1> px;
    px.window[0] = next_window(), px.out[0] = y + p * cout + co0;
    conv_tile<T, R, 1>(px, g, wb, ldw, bb, valid);
  }
}

// y (cout per pixel, pixels in (image, y, x) order) = bias + the convolution of nb padded images.
// w: (ldw x kernel^2 * channels), ldw a whole number of packets >= cout, rows from cout on zero;
// bias: ldw values or null.
template <class T>
void conv_direct(const T* src, Index nb, const ConvGeometry& g, const T* w, Index ldw, Index cout, const T* bias, T* y) {
  constexpr int S = kConvLanes<T>;
  for (Index co0 = 0; co0 < cout;) {
    const Index packets = std::min<Index>(4, (cout - co0 + S - 1) / S), valid = std::min<Index>(packets * S, cout - co0);
    switch (packets) {
      case 1: conv_channel_block<T, 1>(src, nb, g, w, ldw, bias, co0, valid, cout, y); break;
      case 2: conv_channel_block<T, 2>(src, nb, g, w, ldw, bias, co0, valid, cout, y); break;
      case 3: conv_channel_block<T, 3>(src, nb, g, w, ldw, bias, co0, valid, cout, y); break;
      default: conv_channel_block<T, 4>(src, nb, g, w, ldw, bias, co0, valid, cout, y); break;
    }
    co0 += valid;
  }
}

// ---- weight gradient --------------------------------------------------------------------------

// dw(co0 + j, ky * run + r0 + i) = sum over the pixels p of x(window(p) + ky row + r0 + i) *
// dy(p, co0 + j), for i < min(R * S, run - r0) and j < NR; dw is (cout x kernel^2 * channels).
template <class T, int R, int NR>
void conv_weight_grad_tile(const T* src, Index nb, const ConvGeometry& g, Index ky, Index r0, const T* dy, Index cout, Index co0, T* dw) {
  namespace ei = Eigen::internal;
  using P = ConvPacket<T>;
  constexpr int S = kConvLanes<T>;
  P acc[NR][R];
  for (int j = 0; j < NR; ++j)
    for (int r = 0; r < R; ++r) acc[j][r] = ei::pset1<P>(T(0));
  const Index step = g.stride * g.channels;
  const T* gp = dy + co0;
  for (Index b = 0; b < nb; ++b)
    for (Index oy = 0; oy < g.out_h; ++oy) {
      const T* xp = src + b * g.image_size() + (oy * g.stride + ky) * g.row_stride() + r0;
      for (Index ox = 0; ox < g.out_w; ++ox, xp += step, gp += cout) {
        P xv[R];
        for (int r = 0; r < R; ++r) xv[r] = ei::ploadu<P>(xp + r * S);
        for (int j = 0; j < NR; ++j) {
          const P gb = ei::pset1<P>(gp[j]);
          for (int r = 0; r < R; ++r) acc[j][r] = ei::pmadd(xv[r], gb, acc[j][r]);
        }
      }
    }
  const Index valid = std::min<Index>(R * S, g.run() - r0);
  alignas(64) T tmp[R * S];
  for (int j = 0; j < NR; ++j) {
    for (int r = 0; r < R; ++r) ei::pstoreu(tmp + r * S, acc[j][r]);
    T* col = dw + co0 + j + (ky * g.run() + r0) * cout;
    for (Index i = 0; i < valid; ++i) col[i * cout] = tmp[i];
  }
}

// Output channels per weight-gradient tile: the largest power of two (at most 16) the registers
// hold next to R x NR accumulators, R input packets and a broadcast.
template <int R>
inline constexpr int kConvGradChannels = [] {
  int n = 16;
  while (n > 1 && n * R + R + 1 > kConvRegisters) n /= 2;
  return n;
}();

// The channels left after the full tiles (fewer than a tile): tiles of N / 2, N / 4, ..., 1.
template <class T, int R, int N>
void conv_weight_grad_rest(const T* src, Index nb, const ConvGeometry& g, Index ky, Index r0, const T* dy, Index cout, Index& co0, T* dw) {
  if (co0 + N <= cout) conv_weight_grad_tile<T, R, N>(src, nb, g, ky, r0, dy, cout, co0, dw), co0 += N;
  if constexpr (N > 1) conv_weight_grad_rest<T, R, N / 2>(src, nb, g, ky, r0, dy, cout, co0, dw);
}

template <class T, int R>
void conv_weight_grad_block(const T* src, Index nb, const ConvGeometry& g, Index ky, Index r0, const T* dy, Index cout, T* dw) {
  constexpr int N = kConvGradChannels<R>;
  Index co0 = 0;
  for (; co0 + N <= cout; co0 += N) conv_weight_grad_tile<T, R, N>(src, nb, g, ky, r0, dy, cout, co0, dw);
  if constexpr (N > 1) conv_weight_grad_rest<T, R, N / 2>(src, nb, g, ky, r0, dy, cout, co0, dw);
}

// dw (cout x kernel^2 * channels, every value written) = the weight gradient of the convolution
// of nb padded images (kConvPadSlack values after them) given dy (cout per pixel, in order).
template <class T>
void conv_weight_grad(const T* src, Index nb, const ConvGeometry& g, const T* dy, Index cout, T* dw) {
  constexpr int S = kConvLanes<T>;
  const Index run = g.run();
  for (Index ky = 0; ky < g.kernel; ++ky)
    for (Index r0 = 0; r0 < run;) {
      const Index packets = std::min<Index>(3, (run - r0 + S - 1) / S);
      switch (packets) {
        case 1: conv_weight_grad_block<T, 1>(src, nb, g, ky, r0, dy, cout, dw); break;
        case 2: conv_weight_grad_block<T, 2>(src, nb, g, ky, r0, dy, cout, dw); break;
        default: conv_weight_grad_block<T, 3>(src, nb, g, ky, r0, dy, cout, dw); break;
      }
      r0 += packets * S;
    }
}

}  // namespace clam::detail

CLAM_PACKET_CODE_END
