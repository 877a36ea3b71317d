#pragma once
// The attention core of one (sequence, head) block in SIMD registers, for short sequences:
//   forward   P = softmax(mask(scale * K^T Q)) column by column, O = V (P o D)
//   backward  dV = dO (P o D)^T, dS = P o (D o (V^T dO) - colsum(P o D o (V^T dO))),
//             dQ = scale * K dS, dK = scale * Q dS^T
// (D the dropout mask, or none). It applies when the head width is a whole number of packets and
// there are at most kMaxKeys keys: the space-time blocks' 17-token frames and 3-frame positions,
// the ACT head's 64 memory tokens. There each block's four (forward) or six (backward) products are
// a few hundred fused multiply-adds, so a library product per block costs more in its call,
// packing and (OpenBLAS) locking than in its arithmetic; here the keys (or values) are laid out
// key by key across the lanes once per block (kLanes x kLanes tiles transposed in registers), and
// every score column, soft-max and output column stays in registers; with at most kFewKeys keys
// each score is a dot product of two head columns instead. Results equal MultiHeadAttention's
// general path up to float rounding (tests/nn/attention_core_tests.cpp); masked keys still get
// probability exactly 0.
//
// Layout (MultiHeadAttention's): a block's query j is the dh contiguous values at q + j * qs,
// likewise keys, values and the gradients; probabilities (and the dropout mask) are Lk x Lq,
// column-major with leading dimension Lk.
#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>

#include "../core/tensor.hpp"

namespace clam::detail {

template <class T>
struct AttentionCore {
  using Packet = typename Eigen::internal::packet_traits<T>::type;
  static constexpr Index kLanes = Eigen::internal::unpacket_traits<Packet>::size;
  static constexpr Index kMaxKeys = 64;
  static constexpr Index kMaxPackets = (kMaxKeys + kLanes - 1) / kLanes;
  // Up to this many keys (the temporal attention's frames), each score is a dot product of two
  // head columns: laying the keys across the lanes would leave most lanes empty.
  static constexpr Index kFewKeys = 4;

  static constexpr bool vectorized() { return Eigen::internal::packet_traits<T>::Vectorizable && kLanes > 1; }
  static bool applies(Index head_dim, Index keys) { return vectorized() && head_dim % kLanes == 0 && keys > 0 && keys <= kMaxKeys; }
  static Index padded_keys(Index keys) { return (keys + kLanes - 1) / kLanes * kLanes; }
  // Scratch values per block: the lane-major keys (forward) or values (backward).
  static Index packed_size(Index head_dim, Index keys) { return head_dim * padded_keys(keys); }

  struct Block {
    const T* q;  // dh x Lq, column stride qs
    Index qs;
    const T* k;  // dh x Lk, column stride ks
    Index ks;
    const T* v;  // dh x Lk, column stride vs
    Index vs;
    Index dh, Lq, Lk;
  };

  // probs (Lk x Lq) and out (dh x Lq, column stride os) are written; drop (Lk x Lq) is the mask
  // already drawn, or null; key_pad (Lk flags, nonzero = padding) or null; causal: key i > query j
  // is masked. packed: packed_size(dh, Lk) values of scratch.
  static void forward(const Block& a, T scale, bool causal, const std::uint8_t* key_pad, T* probs, const T* drop, T* out, Index os,
                      T* packed) {
    if (a.Lk <= kFewKeys) return forward_few(a, scale, causal, key_pad, probs, drop, out, os);
    switch (padded_keys(a.Lk) / kLanes) {  // the score column in as many registers
      case 1: return forward_n<1>(a, scale, causal, key_pad, probs, drop, out, os, packed);
      case 2: return forward_n<2>(a, scale, causal, key_pad, probs, drop, out, os, packed);
      case 3: return forward_n<3>(a, scale, causal, key_pad, probs, drop, out, os, packed);
      case 4: return forward_n<4>(a, scale, causal, key_pad, probs, drop, out, os, packed);
      default: return forward_n<0>(a, scale, causal, key_pad, probs, drop, out, os, packed);
    }
  }

  // dq, dk, dv (column strides dqs, dks, dvs) are written. dout: dh x Lq (column stride dos).
  // packed: packed_size(dh, Lk); dscores: Lkp x Lq of scratch (leading dimension padded_keys(Lk)).
  static void backward(const Block& a, T scale, const T* probs, const T* drop, const T* dout, Index dos, T* dq, Index dqs, T* dk,
                       Index dks, T* dv, Index dvs, T* packed, T* dscores) {
    if (a.Lk <= kFewKeys) backward_scores_few(a, scale, probs, drop, dout, dos, dq, dqs, dscores);
    else switch (padded_keys(a.Lk) / kLanes) {
      case 1: backward_scores<1>(a, scale, probs, drop, dout, dos, dq, dqs, packed, dscores); break;
      case 2: backward_scores<2>(a, scale, probs, drop, dout, dos, dq, dqs, packed, dscores); break;
      case 3: backward_scores<3>(a, scale, probs, drop, dout, dos, dq, dqs, packed, dscores); break;
      case 4: backward_scores<4>(a, scale, probs, drop, dout, dos, dq, dqs, packed, dscores); break;
      default: backward_scores<0>(a, scale, probs, drop, dout, dos, dq, dqs, packed, dscores); break;
    }
    // dK_i = sum_j (scale dS)_ij q_j, dV_i = sum_j (P o D)_ij dO_j, in chunks of up to 4 packets
    for (Index c0 = 0; c0 < a.dh; c0 += 4 * kLanes) switch (std::min<Index>(4, (a.dh - c0) / kLanes)) {
        case 1: key_gradients<1>(a, c0, probs, drop, dout, dos, dk, dks, dv, dvs, dscores); break;
        case 2: key_gradients<2>(a, c0, probs, drop, dout, dos, dk, dks, dv, dvs, dscores); break;
        case 3: key_gradients<3>(a, c0, probs, drop, dout, dos, dk, dks, dv, dvs, dscores); break;
        default: key_gradients<4>(a, c0, probs, drop, dout, dos, dk, dks, dv, dvs, dscores); break;
      }
  }

 private:
  // NP: packets per score column (0: any number, held in memory; the switches above pick 1 to 4).
  template <int NP>
  static void forward_n(const Block& a, T scale, bool causal, const std::uint8_t* key_pad, T* probs, const T* drop, T* out, Index os,
                        T* packed) {
    using namespace Eigen::internal;
    const Index Lk = a.Lk, Lkp = padded_keys(Lk), np = NP ? NP : Lkp / kLanes, dh = a.dh;
    pack_lanes(a.k, a.ks, dh, Lk, scale, packed);
    // 0 for a key that may be attended, -inf for padding and the lanes past Lk
    alignas(64) T bias[kMaxPackets * kLanes];
    const T ninf = -std::numeric_limits<T>::infinity();
    for (Index i = 0; i < Lkp; ++i) bias[i] = (i < Lk && !(key_pad && key_pad[i])) ? T(0) : ninf;
    alignas(64) T col[2][kMaxPackets * kLanes];
    for (Index j0 = 0; j0 < a.Lq; j0 += 2) {
      const Index nq = std::min<Index>(2, a.Lq - j0);
      const T* q0 = a.q + j0 * a.qs;
      lane_products<NP>(q0, nq > 1 ? q0 + a.qs : q0, dh, packed, np, bias, col[0], col[1]);  // the scores, -inf where masked
      for (Index t = 0; t < nq; ++t) softmax_column<NP>(col[t], j0 + t, np, causal, drop, probs, a, out, os);
    }
  }

  // out_t = init + sum_c x_t[c] * (row c of packed), t = 0, 1, lanes over keys (np packets; init
  // null: zeros): two columns at a time, twice the independent chains
  template <int NP>
  static void lane_products(const T* x0, const T* x1, Index dh, const T* packed, Index np_runtime, const T* init, T* out0, T* out1) {
    using namespace Eigen::internal;
    const Index np = NP ? NP : np_runtime, Lkp = np * kLanes;
    Packet s0[NP ? NP : kMaxPackets], s1[NP ? NP : kMaxPackets];
    for (Index p = 0; p < np; ++p) s0[p] = s1[p] = init ? pload<Packet>(init + p * kLanes) : pset1<Packet>(T(0));
    for (Index c = 0; c < dh; ++c) {
      const Packet b0 = pset1<Packet>(x0[c]), b1 = pset1<Packet>(x1[c]);
      const T* row = packed + c * Lkp;
      for (Index p = 0; p < np; ++p) {
        const Packet k = ploadu<Packet>(row + p * kLanes);
        s0[p] = pmadd(b0, k, s0[p]);
        s1[p] = pmadd(b1, k, s1[p]);
      }
    }
    for (Index p = 0; p < np; ++p) pstore(out0 + p * kLanes, s0[p]), pstore(out1 + p * kLanes, s1[p]);
  }

  // Column j's scores in col (Lkp values, -inf where masked) -> its probabilities, then the output column.
  template <int NP>
  static void softmax_column(T* col, Index j, Index np_runtime, bool causal, const T* drop, T* probs, const Block& a, T* out, Index os) {
    using namespace Eigen::internal;
    const Index Lk = a.Lk, np = NP ? NP : np_runtime, Lkp = np * kLanes;
    const T ninf = -std::numeric_limits<T>::infinity();
    if (causal)  // keys after the query
      for (Index i = j + 1; i < Lkp; ++i) col[i] = ninf;
    Packet x[NP ? NP : kMaxPackets];
    for (Index p = 0; p < np; ++p) x[p] = pload<Packet>(col + p * kLanes);
    Packet mx = x[0];
    for (Index p = 1; p < np; ++p) mx = pmax(mx, x[p]);
    const T m = predux_max(mx);
    T* pj = probs + j * Lk;
    T* oj = out + j * os;
    if (m == ninf) {  // every key masked: an all-zero row, as the general path
      for (Index i = 0; i < Lk; ++i) pj[i] = T(0);
      for (Index c = 0; c < a.dh; ++c) oj[c] = T(0);
      return;
    }
    const Packet mp = pset1<Packet>(m), pninf = pset1<Packet>(ninf), zero = pzero(mp);
    Packet sum = zero;
    for (Index p = 0; p < np; ++p) {
      x[p] = pselect(pcmp_lt(pninf, x[p]), pexp(psub(x[p], mp)), zero);  // exactly 0 where masked
      sum = padd(sum, x[p]);
    }
    const Packet total = pset1<Packet>(predux(sum));
    for (Index p = 0; p < np; ++p) pstore(col + p * kLanes, pdiv(x[p], total));
    for (Index i = 0; i < Lk; ++i) pj[i] = col[i];
    if (drop)
      for (Index i = 0; i < Lk; ++i) col[i] *= drop[j * Lk + i];
    weighted_sum(a.v, a.vs, a.dh, Lk, col, oj);
  }

  // scale * dS into dscores (zero in the padded lanes) and dQ = K (scale dS)
  template <int NP>
  static void backward_scores(const Block& a, T scale, const T* probs, const T* drop, const T* dout, Index dos, T* dq, Index dqs,
                              T* packed, T* dscores) {
    using namespace Eigen::internal;
    const Index Lk = a.Lk, Lkp = padded_keys(Lk), np = NP ? NP : Lkp / kLanes, dh = a.dh, Lq = a.Lq;
    pack_lanes(a.v, a.vs, dh, Lk, T(1), packed);
    alignas(64) T pcol[kMaxPackets * kLanes], gcol[2][kMaxPackets * kLanes];
    for (Index i = Lk; i < Lkp; ++i) pcol[i] = T(0);  // P is 0 past Lk, so is scale * dS
    const Packet sc = pset1<Packet>(scale);
    for (Index j0 = 0; j0 < Lq; j0 += 2) {
      const Index nq = std::min<Index>(2, Lq - j0);
      const T* g0 = dout + j0 * dos;
      lane_products<NP>(g0, nq > 1 ? g0 + dos : g0, dh, packed, np, nullptr, gcol[0], gcol[1]);  // V^T dO_j
      for (Index t = 0; t < nq; ++t) {
        const Index j = j0 + t;
        for (Index i = 0; i < Lk; ++i) pcol[i] = probs[j * Lk + i];
        if (drop)
          for (Index i = 0; i < Lk; ++i) gcol[t][i] *= drop[j * Lk + i];
        Packet gp[NP ? NP : kMaxPackets], dot = pzero(sc);
        for (Index p = 0; p < np; ++p) gp[p] = pload<Packet>(gcol[t] + p * kLanes), dot = pmadd(pload<Packet>(pcol + p * kLanes), gp[p], dot);
        const Packet sp = pset1<Packet>(predux(dot));
        T* dsj = dscores + j * Lkp;
        for (Index p = 0; p < np; ++p) pstoreu(dsj + p * kLanes, pmul(sc, pmul(pload<Packet>(pcol + p * kLanes), psub(gp[p], sp))));
        weighted_sum(a.k, a.ks, dh, Lk, dsj, dq + j * dqs);
      }
    }
  }

  // NC packets of dK and dV from head value c0 on, two keys at a time (the second one repeats the
  // first when Lk is odd, and is not stored), every accumulator in a register
  template <int NC>
  static void key_gradients(const Block& a, Index c0, const T* probs, const T* drop, const T* dout, Index dos, T* dk, Index dks, T* dv,
                            Index dvs, const T* dscores) {
    using namespace Eigen::internal;
    const Index Lk = a.Lk, Lkp = padded_keys(Lk);
    for (Index i0 = 0; i0 < Lk; i0 += 2) {
      const Index i1 = i0 + 1 < Lk ? i0 + 1 : i0;
      Packet k0[NC], k1[NC], v0[NC], v1[NC];
      for (int t = 0; t < NC; ++t) k0[t] = k1[t] = v0[t] = v1[t] = pzero(Packet{});
      for (Index j = 0; j < a.Lq; ++j) {
        const T* qj = a.q + j * a.qs + c0;
        const T* gj = dout + j * dos + c0;
        const T* pj = probs + j * Lk;
        T w0 = pj[i0], w1 = pj[i1];
        if (drop) w0 *= drop[j * Lk + i0], w1 *= drop[j * Lk + i1];
        const Packet s0 = pset1<Packet>(dscores[j * Lkp + i0]), s1 = pset1<Packet>(dscores[j * Lkp + i1]);
        const Packet p0 = pset1<Packet>(w0), p1 = pset1<Packet>(w1);
        for (int t = 0; t < NC; ++t) {
          const Packet qp = ploadu<Packet>(qj + t * kLanes), gp = ploadu<Packet>(gj + t * kLanes);
          k0[t] = pmadd(s0, qp, k0[t]);
          k1[t] = pmadd(s1, qp, k1[t]);
          v0[t] = pmadd(p0, gp, v0[t]);
          v1[t] = pmadd(p1, gp, v1[t]);
        }
      }
      for (int t = 0; t < NC; ++t) {
        pstoreu(dk + i0 * dks + c0 + t * kLanes, k0[t]);
        pstoreu(dv + i0 * dvs + c0 + t * kLanes, v0[t]);
        if (i1 != i0) {
          pstoreu(dk + i1 * dks + c0 + t * kLanes, k1[t]);
          pstoreu(dv + i1 * dvs + c0 + t * kLanes, v1[t]);
        }
      }
    }
  }

  // Scores as dot products, soft-max on at most kFewKeys values.
  static void forward_few(const Block& a, T scale, bool causal, const std::uint8_t* key_pad, T* probs, const T* drop, T* out, Index os) {
    const Index Lk = a.Lk;
    const T ninf = -std::numeric_limits<T>::infinity();
    T w[kFewKeys];
    for (Index j = 0; j < a.Lq; ++j) {
      const T* qj = a.q + j * a.qs;
      T m = ninf;
      for (Index i = 0; i < Lk; ++i) {
        const bool masked = (key_pad && key_pad[i]) || (causal && i > j);
        w[i] = masked ? ninf : scale * dot(qj, a.k + i * a.ks, a.dh);
        m = std::max(m, w[i]);
      }
      T* pj = probs + j * Lk;
      T* oj = out + j * os;
      if (m == ninf) {
        for (Index i = 0; i < Lk; ++i) pj[i] = T(0);
        for (Index c = 0; c < a.dh; ++c) oj[c] = T(0);
        continue;
      }
      T sum = 0;
      for (Index i = 0; i < Lk; ++i) sum += w[i] = w[i] == ninf ? T(0) : std::exp(w[i] - m);
      for (Index i = 0; i < Lk; ++i) {
        pj[i] = w[i] / sum;
        w[i] = drop ? pj[i] * drop[j * Lk + i] : pj[i];
      }
      weighted_sum(a.v, a.vs, a.dh, Lk, w, oj);
    }
  }

  static void backward_scores_few(const Block& a, T scale, const T* probs, const T* drop, const T* dout, Index dos, T* dq, Index dqs,
                                  T* dscores) {
    const Index Lk = a.Lk, Lkp = padded_keys(Lk);
    for (Index j = 0; j < a.Lq; ++j) {
      const T* gj = dout + j * dos;
      const T* pj = probs + j * Lk;
      T g[kFewKeys], s = 0;
      for (Index i = 0; i < Lk; ++i) {
        g[i] = dot(a.v + i * a.vs, gj, a.dh);
        if (drop) g[i] *= drop[j * Lk + i];
        s += pj[i] * g[i];
      }
      T* dsj = dscores + j * Lkp;
      for (Index i = 0; i < Lk; ++i) dsj[i] = scale * (pj[i] * (g[i] - s));
      weighted_sum(a.k, a.ks, a.dh, Lk, dsj, dq + j * dqs);
    }
  }

  // x . y over dh (a whole number of packets) values
  static T dot(const T* x, const T* y, Index dh) {
    using namespace Eigen::internal;
    Packet acc = pmul(ploadu<Packet>(x), ploadu<Packet>(y));
    for (Index c = kLanes; c < dh; c += kLanes) acc = pmadd(ploadu<Packet>(x + c), ploadu<Packet>(y + c), acc);
    return predux(acc);
  }

  // packed[c * Lkp + i] = scale * x_i[c], zero in the lanes i >= n: kLanes x kLanes tiles
  // transposed in registers, or element by element for a few keys (a tile would be mostly zeros)
  static void pack_lanes(const T* x, Index xs, Index dh, Index n, T scale, T* packed) {
    using namespace Eigen::internal;
    const Index Lkp = padded_keys(n);
    const Packet sc = pset1<Packet>(scale);
    if (2 * n < kLanes) {  // one packet per row
      for (Index c = 0; c < dh; ++c) pstoreu(packed + c * Lkp, pzero(sc));
      for (Index i = 0; i < n; ++i)
        for (Index c = 0; c < dh; ++c) packed[c * Lkp + i] = scale * x[i * xs + c];
      return;
    }
    for (Index i0 = 0; i0 < Lkp; i0 += kLanes)
      for (Index c0 = 0; c0 < dh; c0 += kLanes) {
#if defined(__GNUC__)
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wignored-attributes"  // a SIMD vector type as template argument, as in Eigen's kernels
#endif
        PacketBlock<Packet, kLanes> tile;
#if defined(__GNUC__)
#pragma GCC diagnostic pop
#endif
        for (Index r = 0; r < kLanes; ++r) tile.packet[r] = i0 + r < n ? pmul(sc, ploadu<Packet>(x + (i0 + r) * xs + c0)) : pzero(sc);
        ptranspose(tile);
        for (Index r = 0; r < kLanes; ++r) pstoreu(packed + (c0 + r) * Lkp + i0, tile.packet[r]);
      }
  }
  // out (dh values) = sum_i w[i] x_i, two accumulator chains per packet
  static void weighted_sum(const T* x, Index xs, Index dh, Index n, const T* w, T* out) {
    using namespace Eigen::internal;
    for (Index c = 0; c < dh; c += kLanes) {
      Packet a0 = pzero(Packet{}), a1 = pzero(Packet{});
      Index i = 0;
      for (; i + 1 < n; i += 2) {
        a0 = pmadd(pset1<Packet>(w[i]), ploadu<Packet>(x + i * xs + c), a0);
        a1 = pmadd(pset1<Packet>(w[i + 1]), ploadu<Packet>(x + (i + 1) * xs + c), a1);
      }
      if (i < n) a0 = pmadd(pset1<Packet>(w[i]), ploadu<Packet>(x + i * xs + c), a0);
      pstoreu(out + c, padd(a0, a1));
    }
  }
};

}  // namespace clam::detail
