#pragma once
// Register-tiled kernels for convolutions over NHWC images, and for the matrix products that are
// 1x1 convolutions (a matrix's columns are the pixels, its rows the channels): Conv2d's forward,
// weight gradient and stride-1 input gradient (nn/conv2d.hpp), and the products of layers whose
// weight is small next to the columns it multiplies (core/gemm.hpp, product_into / product_add).
// Why not (im2col +) GEMM: with 16-64 output rows Eigen's GEMM kernel is load-bound (its 48-row
// micro-kernel leaves one or two packets of rows), and packing the large operand (the im2col
// matrix, the tokens) on every product costs as much again. Here the small operand (the weight,
// a few KB to a few hundred KB, in L1 or L2) is read in place column by column and the large one
// is never copied:
//  - forward: a register tile of R packets of output channels x NR output pixels; per weight
//    column (ky, kx, c) it loads R packets of the weight and broadcasts one input value per pixel;
//  - weight gradient: a register tile of R packets of one kernel row's (kx, c) run (contiguous in
//    NHWC) x NR output channels, summed in registers over every pixel.
// Vectorised with Eigen's packet primitives (SSE2, AVX2 or AVX-512, whatever the build enables).
// Each output sums its terms in a fixed order (the forward in (ky, kx, c) order after the bias or
// the value already there; the weight gradient over the pixels in order), so results depend
// neither on threads nor on tiling; they are not bitwise Eigen's GEMM (which sums in blocks).
#include <algorithm>

#include "packet_code.hpp"
#include "tensor.hpp"

CLAM_PACKET_CODE_BEGIN

namespace clam::detail {

// One direct convolution: source images already zero-padded (channels fastest), windows of
// kernel x kernel pixels every `stride` pixels, out_h x out_w windows per image.
struct ConvGeometry {
  Index padded_h = 0, padded_w = 0, channels = 0;
  Index out_h = 0, out_w = 0, kernel = 0, stride = 1;
  Index pixel_step = 0;  // values between the windows of neighbouring output pixels; 0: stride * channels
  Index image_size() const { return padded_h * padded_w * channels; }
  Index row_stride() const { return padded_w * channels; }
  Index run() const { return kernel * channels; }  // one kernel row of a window, contiguous in memory
  Index pixels_per_image() const { return out_h * out_w; }
  Index step() const { return pixel_step ? pixel_step : stride * channels; }
  // The n columns (k values each, `ld` apart) of a column-major matrix as a 1x1 convolution.
  static ConvGeometry columns(Index k, Index n, Index ld) { return {1, n, k, 1, n, 1, 1, ld}; }
};

// Values the weight-gradient loads may read past the last window (their lanes are discarded):
// a padded buffer ends with this many zeros; a matrix needs rows % kPacketLanes == 0 instead.
template <class T>
inline constexpr Index kConvPadSlack = kPacketLanes<T>;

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

// out[j][0, valid) = start + sum over pixel j's window of w(:, (ky, kx, c)) * x, for R packets of
// output channels; start is the bias (R packets, or zero if null), or with Accumulate the values
// already in out[j] (then valid == R * S). w: column (ky * k + kx) * C + c at w + column * ldw.
template <class T, int R, int NR, bool Accumulate>
inline void conv_tile(const ConvTilePixels<T, NR>& px, const ConvGeometry& g, const T* w, Index ldw, const T* bias, Index valid) {
  namespace ei = Eigen::internal;
  using P = PacketOf<T>;
  constexpr int S = kPacketLanes<T>;
  P acc[NR][R];
  if constexpr (Accumulate) {
    for (int j = 0; j < NR; ++j)
      for (int r = 0; r < R; ++r) acc[j][r] = ei::ploadu<P>(px.out[j] + r * S);
  } else {
    for (int r = 0; r < R; ++r) {
      const P b0 = bias ? ei::ploadu<P>(bias + r * S) : ei::pset1<P>(T(0));
      for (int j = 0; j < NR; ++j) acc[j][r] = b0;
    }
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
// packets and a broadcast; at most 12 (each pixel's window pointer wants a register too; 16 and
// more measured slower).
template <int R>
inline constexpr int kConvTilePixels = std::max(1, std::min(12, (kVectorRegisters - R - 1) / R));

// Output channels [co0, co0 + R * S) (the last ones may be fewer: `valid`) for every pixel of the
// nb images, in (image, y, x) order; pixel p's outputs start at y + p * ldy.
template <class T, int R, bool Accumulate>
void conv_channel_block(const T* src, Index nb, const ConvGeometry& g, const T* w, Index ldw, const T* bias, Index co0, Index valid, T* y,
                        Index ldy) {
  constexpr int NR = kConvTilePixels<R>;
  const Index npix = nb * g.pixels_per_image(), step = g.step(), row_step = g.stride * g.row_stride();
  // Where pixel p's window starts, walking the pixels in order without a division per pixel.
  Index b = 0, oy = 0, ox = 0;
  auto next_window = [&]() {
    const T* at = src + b * g.image_size() + oy * row_step + ox * step;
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
    for (int j = 0; j < NR; ++j) px.window[j] = next_window(), px.out[j] = y + (p + j) * ldy + co0;
    conv_tile<T, R, NR, Accumulate>(px, g, wb, ldw, bb, valid);
  }
  for (; p < npix; ++p) {
    ConvTilePixels<T, 1> px;
    px.window[0] = next_window(), px.out[0] = y + p * ldy + co0;
    conv_tile<T, R, 1, Accumulate>(px, g, wb, ldw, bb, valid);
  }
}

template <class T, bool Accumulate>
void conv_forward_blocks(const T* src, Index nb, const ConvGeometry& g, const T* w, Index ldw, Index cout, const T* bias, T* y, Index ldy) {
  constexpr int S = kPacketLanes<T>;
  for (Index co0 = 0; co0 < cout;) {
    const Index packets = std::min<Index>(4, (cout - co0 + S - 1) / S), valid = std::min<Index>(packets * S, cout - co0);
    switch (packets) {
      case 1: conv_channel_block<T, 1, Accumulate>(src, nb, g, w, ldw, bias, co0, valid, y, ldy); break;
      case 2: conv_channel_block<T, 2, Accumulate>(src, nb, g, w, ldw, bias, co0, valid, y, ldy); break;
      case 3: conv_channel_block<T, 3, Accumulate>(src, nb, g, w, ldw, bias, co0, valid, y, ldy); break;
      default: conv_channel_block<T, 4, Accumulate>(src, nb, g, w, ldw, bias, co0, valid, y, ldy); break;
    }
    co0 += valid;
  }
}

// y(:, p) = bias + the convolution at output pixel p of nb padded images (pixels in (image, y, x)
// order, pixel p's cout outputs at y + p * ldy), or with `accumulate` y(:, p) += the convolution
// (bias ignored; cout a whole number of packets). w: (ldw x kernel^2 * channels), its rows
// readable up to cout rounded up to whole packets (zeros from cout on, or other finite values:
// those lanes are never stored); bias: as many values, or null.
template <class T>
void conv_forward(const T* src, Index nb, const ConvGeometry& g, const T* w, Index ldw, Index cout, const T* bias, T* y, Index ldy,
                  bool accumulate = false) {
  if (accumulate)
    conv_forward_blocks<T, true>(src, nb, g, w, ldw, cout, nullptr, y, ldy);
  else
    conv_forward_blocks<T, false>(src, nb, g, w, ldw, cout, bias, y, ldy);
}

// ---- weight gradient --------------------------------------------------------------------------

// dw(co0 + j, ky * run + r0 + i) (+)= sum over the pixels p of x(window(p) + ky row + r0 + i) *
// dy(co0 + j, p), for i < min(R * S, run - r0) and j < NR; dy's pixel p at dy + p * ldg, dw's
// column c at dw + c * lddw.
template <class T, int R, int NR, bool Accumulate>
void conv_weight_grad_tile(const T* src, Index nb, const ConvGeometry& g, Index ky, Index r0, const T* dy, Index ldg, Index co0, T* dw,
                           Index lddw) {
  namespace ei = Eigen::internal;
  using P = PacketOf<T>;
  constexpr int S = kPacketLanes<T>;
  P acc[NR][R];
  for (int j = 0; j < NR; ++j)
    for (int r = 0; r < R; ++r) acc[j][r] = ei::pset1<P>(T(0));
  const Index step = g.step(), row_step = g.stride * g.row_stride();
  const T* gp = dy + co0;
  for (Index b = 0; b < nb; ++b)
    for (Index oy = 0; oy < g.out_h; ++oy) {
      const T* xp = src + b * g.image_size() + oy * row_step + ky * g.row_stride() + r0;
      for (Index ox = 0; ox < g.out_w; ++ox, xp += step, gp += ldg) {
        P xv[R];
        for (int r = 0; r < R; ++r) xv[r] = ei::ploadu<P>(xp + r * S);
        for (int j = 0; j < NR; ++j) {
          const P gb = ei::pset1<P>(gp[j]);
          for (int r = 0; r < R; ++r) acc[j][r] = ei::pmadd(xv[r], gb, acc[j][r]);
        }
      }
    }
  // Written column by column of dw: NR neighbouring values each (one cache line, not NR).
  const Index valid = std::min<Index>(R * S, g.run() - r0);
  alignas(64) T tmp[NR][R * S];
  for (int j = 0; j < NR; ++j)
    for (int r = 0; r < R; ++r) ei::pstoreu(tmp[j] + r * S, acc[j][r]);
  T* col = dw + co0 + (ky * g.run() + r0) * lddw;
  for (Index i = 0; i < valid; ++i, col += lddw)
    for (int j = 0; j < NR; ++j) {
      if constexpr (Accumulate)
        col[j] += tmp[j][i];
      else
        col[j] = tmp[j][i];
    }
}

// Output channels per weight-gradient tile: the largest power of two (at most 16) the registers
// hold next to R x NR accumulators, R input packets and a broadcast.
template <int R>
inline constexpr int kConvGradChannels = [] {
  int n = 16;
  while (n > 1 && n * R + R + 1 > kVectorRegisters) n /= 2;
  return n;
}();

// The channels left after the full tiles (fewer than a tile): tiles of N, N / 2, ..., 1.
template <class T, int R, int N, bool Accumulate>
void conv_weight_grad_rest(const T* src, Index nb, const ConvGeometry& g, Index ky, Index r0, const T* dy, Index ldg, Index cout, Index& co0,
                           T* dw, Index lddw) {
  if (co0 + N <= cout) conv_weight_grad_tile<T, R, N, Accumulate>(src, nb, g, ky, r0, dy, ldg, co0, dw, lddw), co0 += N;
  if constexpr (N > 1) conv_weight_grad_rest<T, R, N / 2, Accumulate>(src, nb, g, ky, r0, dy, ldg, cout, co0, dw, lddw);
}

template <class T, int R, bool Accumulate>
void conv_weight_grad_block(const T* src, Index nb, const ConvGeometry& g, Index ky, Index r0, const T* dy, Index ldg, Index cout, T* dw,
                            Index lddw) {
  constexpr int N = kConvGradChannels<R>;
  Index co0 = 0;
  for (; co0 + N <= cout; co0 += N) conv_weight_grad_tile<T, R, N, Accumulate>(src, nb, g, ky, r0, dy, ldg, co0, dw, lddw);
  if constexpr (N > 1) conv_weight_grad_rest<T, R, N / 2, Accumulate>(src, nb, g, ky, r0, dy, ldg, cout, co0, dw, lddw);
}

template <class T, bool Accumulate>
void conv_weight_grad_runs(const T* src, Index nb, const ConvGeometry& g, const T* dy, Index ldg, Index cout, T* dw, Index lddw) {
  constexpr int S = kPacketLanes<T>;
  const Index run = g.run();
  for (Index ky = 0; ky < g.kernel; ++ky)
    for (Index r0 = 0; r0 < run;) {
      // Blocks of at most three packets, as even as possible (four packets: 2 + 2, not 3 + 1,
      // whose one-packet tile is load-bound).
      const Index left = (run - r0 + S - 1) / S, packets = left <= 3 ? left : left == 4 ? 2 : 3;
      switch (packets) {
        case 1: conv_weight_grad_block<T, 1, Accumulate>(src, nb, g, ky, r0, dy, ldg, cout, dw, lddw); break;
        case 2: conv_weight_grad_block<T, 2, Accumulate>(src, nb, g, ky, r0, dy, ldg, cout, dw, lddw); break;
        default: conv_weight_grad_block<T, 3, Accumulate>(src, nb, g, ky, r0, dy, ldg, cout, dw, lddw); break;
      }
      r0 += packets * S;
    }
}

// dw (cout x kernel^2 * channels, column c at dw + c * lddw; every value written, or with
// `accumulate` added to) = the weight gradient of the convolution of nb padded images given dy
// (pixel p's cout values at dy + p * ldg). The loads read up to kConvPadSlack values past a
// window's kernel row: a padded buffer ends with that many, a matrix's columns are whole packets.
template <class T>
void conv_weight_grad(const T* src, Index nb, const ConvGeometry& g, const T* dy, Index ldg, Index cout, T* dw, Index lddw,
                      bool accumulate = false) {
  if (accumulate)
    conv_weight_grad_runs<T, true>(src, nb, g, dy, ldg, cout, dw, lddw);
  else
    conv_weight_grad_runs<T, false>(src, nb, g, dy, ldg, cout, dw, lddw);
}

}  // namespace clam::detail

CLAM_PACKET_CODE_END
