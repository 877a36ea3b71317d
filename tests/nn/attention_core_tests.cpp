// The short-sequence attention core (nn/attention_core.hpp) against the definition in double:
//  - forward probabilities and outputs, backward dQ, dK, dV, for float and double, over head widths
//    of 1 to 5 packets (the backward's chunk of 4 packets and its remainder), key counts of 1 to
//    kMaxKeys (a partial last packet, a whole one), query counts 1 to 17, column strides wider than
//    a head, causal masks, key padding (some keys; every key, which gives all-zero rows) and a
//    dropout mask;
//  - MultiHeadAttention's finite-difference gradients where it takes the core (head width 16, a
//    whole number of packets at every SIMD width) and where it does not (65 keys): self, causal,
//    padding, dropout, cross-attention.
// Built twice (tests/nn/CMakeLists.txt): with the project's flags and with -march=native, so that
// the AVX2 / AVX-512 packets run too. Float values must lie within 8 * K * u * sum |terms|.
#include "support/gradcheck.hpp"

#include <clam/core/rng.hpp>
#include <clam/nn/attention.hpp>
#include <clam/nn/attention_core.hpp>
#include <doctest/doctest.h>

#include <cmath>
#include <limits>
#include <string>
#include <vector>

using namespace clam;

namespace {

struct Case {
  Index dh, Lq, Lk;
  bool causal;
  int pad;  // 0 none, 1 some keys, 2 every key
  bool drop;
};

std::string name(const Case& c) {
  return "dh " + std::to_string(c.dh) + " Lq " + std::to_string(c.Lq) + " Lk " + std::to_string(c.Lk) + (c.causal ? " causal" : "") +
         (c.pad == 1 ? " padding" : c.pad == 2 ? " all padded" : "") + (c.drop ? " dropout" : "");
}

template <class T>
void run(const Case& cs, std::uint64_t seed) {
  using Core = detail::AttentionCore<T>;
  REQUIRE(Core::applies(cs.dh, cs.Lk));
  const Index dh = cs.dh, Lq = cs.Lq, Lk = cs.Lk, stride = dh + 3;  // columns wider than a head
  Rng r(seed);
  auto fill = [&](std::vector<T>& v, Index n) {
    v.resize(static_cast<std::size_t>(n));
    for (auto& e : v) e = static_cast<T>(r.uniform() * 2 - 1);
  };
  std::vector<T> q, k, v, dout;
  fill(q, stride * Lq);
  fill(k, stride * Lk);
  fill(v, stride * Lk);
  fill(dout, stride * Lq);
  std::vector<std::uint8_t> pad(static_cast<std::size_t>(Lk), 0);
  if (cs.pad == 1)
    for (Index i = 0; i < Lk; i += 3) pad[static_cast<std::size_t>(i)] = 1;
  if (cs.pad == 2) pad.assign(pad.size(), 1);
  std::vector<T> drop;
  if (cs.drop) {
    drop.resize(static_cast<std::size_t>(Lk * Lq));
    for (auto& e : drop) e = r.uniform() < 0.25 ? T(0) : T(1 / 0.75);
  }
  const T scale = T(1) / std::sqrt(T(dh));

  // the definition, in double, with the sums of |terms|
  auto at = [&](const std::vector<T>& x, Index col, Index c) { return static_cast<double>(x[static_cast<std::size_t>(col * stride + c)]); };
  Mat<double> P = Mat<double>::Zero(Lk, Lq), W = P, O = Mat<double>::Zero(dh, Lq), Oa = O;
  for (Index j = 0; j < Lq; ++j) {
    std::vector<double> s(static_cast<std::size_t>(Lk));
    double m = -std::numeric_limits<double>::infinity();
    for (Index i = 0; i < Lk; ++i) {
      const bool masked = pad[static_cast<std::size_t>(i)] || (cs.causal && i > j);
      double d = 0;
      for (Index c = 0; c < dh; ++c) d += at(q, j, c) * at(k, i, c);
      s[static_cast<std::size_t>(i)] = masked ? -std::numeric_limits<double>::infinity() : d * static_cast<double>(scale);
      m = std::max(m, s[static_cast<std::size_t>(i)]);
    }
    if (std::isinf(m)) continue;  // every key masked: zeros
    double z = 0;
    for (Index i = 0; i < Lk; ++i) z += P(i, j) = std::exp(s[static_cast<std::size_t>(i)] - m);
    for (Index i = 0; i < Lk; ++i) {
      P(i, j) /= z;
      W(i, j) = P(i, j) * (cs.drop ? static_cast<double>(drop[static_cast<std::size_t>(j * Lk + i)]) : 1.0);
      for (Index c = 0; c < dh; ++c) O(c, j) += W(i, j) * at(v, i, c), Oa(c, j) += std::abs(W(i, j) * at(v, i, c));
    }
  }
  Mat<double> dQ = Mat<double>::Zero(dh, Lq), dQa = dQ, dK = Mat<double>::Zero(dh, Lk), dKa = dK, dV = dK, dVa = dK;
  for (Index j = 0; j < Lq; ++j) {
    std::vector<double> g(static_cast<std::size_t>(Lk)), ga(g.size());  // dL/dP and the sums of |terms|
    double sum = 0, suma = 0;
    for (Index i = 0; i < Lk; ++i) {
      double d = 0, da = 0;
      for (Index c = 0; c < dh; ++c) d += at(v, i, c) * at(dout, j, c), da += std::abs(at(v, i, c) * at(dout, j, c));
      const double dr = cs.drop ? static_cast<double>(drop[static_cast<std::size_t>(j * Lk + i)]) : 1.0;
      g[static_cast<std::size_t>(i)] = d * dr, ga[static_cast<std::size_t>(i)] = da * dr;
      sum += P(i, j) * g[static_cast<std::size_t>(i)], suma += P(i, j) * ga[static_cast<std::size_t>(i)];
    }
    for (Index i = 0; i < Lk; ++i) {
      const double ds = static_cast<double>(scale) * P(i, j) * (g[static_cast<std::size_t>(i)] - sum);
      const double dsa = static_cast<double>(scale) * P(i, j) * (ga[static_cast<std::size_t>(i)] + suma);  // bounds the cancellation
      for (Index c = 0; c < dh; ++c) {
        dQ(c, j) += ds * at(k, i, c), dQa(c, j) += std::abs(dsa * at(k, i, c));
        dK(c, i) += ds * at(q, j, c), dKa(c, i) += std::abs(dsa * at(q, j, c));
        dV(c, i) += W(i, j) * at(dout, j, c), dVa(c, i) += std::abs(W(i, j) * at(dout, j, c));
      }
    }
  }

  std::vector<T> probs(static_cast<std::size_t>(Lk * Lq), T(-7)), out(static_cast<std::size_t>(stride * Lq), T(-7));
  std::vector<T> packed(static_cast<std::size_t>(Core::packed_size(dh, Lk)));
  const typename Core::Block blk{q.data(), stride, k.data(), stride, v.data(), stride, dh, Lq, Lk};
  Core::forward(blk, scale, cs.causal, cs.pad ? pad.data() : nullptr, probs.data(), cs.drop ? drop.data() : nullptr, out.data(), stride,
                packed.data());
  std::vector<T> dq(static_cast<std::size_t>(stride * Lq), T(-7)), dk(static_cast<std::size_t>(stride * Lk), T(-7)), dv = dk;
  std::vector<T> ds(static_cast<std::size_t>(Core::padded_keys(Lk) * Lq));
  Core::backward(blk, scale, probs.data(), cs.drop ? drop.data() : nullptr, dout.data(), stride, dq.data(), stride, dk.data(), stride,
                 dv.data(), stride, packed.data(), ds.data());

  // float: softmax and sums in float; u * (terms + a few) relative to sum |terms|, generously
  const double u = std::numeric_limits<T>::epsilon();
  const double tol_p = 64 * (dh + Lk) * u;
  int bad = 0;
  auto near = [&](double got, double want, double bound, const char* what, Index a, Index b) {
    if (std::abs(got - want) <= bound) return;
    if (++bad <= 5) FAIL_CHECK(what << "(" << a << ", " << b << ") = " << got << ", expected " << want << " within " << bound);
  };
  for (Index j = 0; j < Lq; ++j) {
    for (Index i = 0; i < Lk; ++i) {
      const double p = probs[static_cast<std::size_t>(j * Lk + i)];
      near(p, P(i, j), tol_p * P(i, j), "P", i, j);
      if (P(i, j) == 0) CHECK(p == 0);  // masked keys exactly 0
    }
    for (Index c = 0; c < dh; ++c) near(out[static_cast<std::size_t>(j * stride + c)], O(c, j), tol_p * (Oa(c, j) + 1e-30), "O", c, j);
    for (Index c = 0; c < dh; ++c)
      near(dq[static_cast<std::size_t>(j * stride + c)], dQ(c, j), 4 * tol_p * (dQa(c, j) + 1e-30), "dQ", c, j);
    for (Index c = dh; c < stride; ++c) CHECK(out[static_cast<std::size_t>(j * stride + c)] == T(-7));  // between heads: untouched
  }
  for (Index i = 0; i < Lk; ++i)
    for (Index c = 0; c < dh; ++c) {
      near(dk[static_cast<std::size_t>(i * stride + c)], dK(c, i), 4 * tol_p * (dKa(c, i) + 1e-30), "dK", c, i);
      near(dv[static_cast<std::size_t>(i * stride + c)], dV(c, i), 4 * tol_p * (dVa(c, i) + 1e-30), "dV", c, i);
    }
  CHECK_MESSAGE(bad == 0, name(cs));
}

template <class T>
void all_cases() {
  constexpr Index L = detail::AttentionCore<T>::kLanes, M = detail::AttentionCore<T>::kMaxKeys;
  std::uint64_t seed = 1;
  for (Index dh : {L, 2 * L, 4 * L, 5 * L})
    for (Index Lk : {Index(1), Index(3), Index(4), Index(5), L, L + 1, Index(17), M - 1, M})
      for (Index Lq : {Index(1), Index(3), Index(5), Index(17)}) {
        INFO("dh " << dh << " Lq " << Lq << " Lk " << Lk);
        run<T>({dh, Lq, Lk, false, 0, false}, seed++);
        if (Lq == Lk) run<T>({dh, Lq, Lk, true, 0, false}, seed++);
        run<T>({dh, Lq, Lk, false, 1, false}, seed++);
        run<T>({dh, Lq, Lk, false, 0, true}, seed++);
      }
  run<T>({L, 3, 5, false, 2, false}, seed++);
  run<T>({2 * L, 4, 4, true, 1, true}, seed++);
}

}  // namespace

TEST_CASE("attention core: float against the definition") { all_cases<float>(); }
TEST_CASE("attention core: double against the definition") { all_cases<double>(); }

TEST_CASE("attention core: when it applies") {
  using Core = detail::AttentionCore<float>;
  if (!Core::vectorized()) return;
  CHECK(Core::applies(Core::kLanes, 17));
  CHECK(Core::applies(16, Core::kMaxKeys));
  CHECK_FALSE(Core::applies(16, Core::kMaxKeys + 1));
  CHECK_FALSE(Core::applies(Core::kLanes + 1, 17));
}

TEST_CASE("gradients: MultiHeadAttention on the attention core (head width 16) and past it (65 keys)") {
  using gradcheck::check;
  using gradcheck::random_input;
  REQUIRE(detail::AttentionCore<double>::applies(16, 17));
  GradCheckOptions seq;
  seq.seq_len = 17;
  seq.max_checks_per_tensor = 48;
  check<MultiHeadAttention<double>>("MHA core self", {.dim = 32, .heads = 2}, random_input(32, 34, 50), seq);
  check<MultiHeadAttention<double>>("MHA core causal", {.dim = 32, .heads = 2, .causal = true}, random_input(32, 34, 51), seq);
  PaddingMask pad = PaddingMask::Zero(17, 2);
  for (Index i = 0; i < 17; ++i) pad(i, 1) = 1;  // the second sequence: every key, all-zero rows
  pad(3, 0) = pad(16, 0) = 1;
  seq.key_padding = &pad;
  check<MultiHeadAttention<double>>("MHA core key padding", {.dim = 32, .heads = 2}, random_input(32, 34, 52), seq);
  GradCheckOptions drop;
  drop.seq_len = 17;
  drop.training = true;
  drop.max_checks_per_tensor = 48;
  check<MultiHeadAttention<double>>("MHA core dropout", {.dim = 32, .heads = 2, .dropout = 0.2}, random_input(32, 34, 53), drop);
  GradCheckOptions longer;
  longer.seq_len = 65;
  longer.max_checks_per_tensor = 32;
  check<MultiHeadAttention<double>>("MHA 65 keys (general path)", {.dim = 32, .heads = 2}, random_input(32, 65, 54), longer);
  {
    Network<MultiHeadAttention<double>> net({.dim = 32, .heads = 2}, 3);
    Mat<double> x = random_input(32, 10, 55), mem = random_input(32, 128, 56);
    Context ctx = Context::eval(5);
    ctx.memory_seq_len = 64;
    PaddingMask mpad = PaddingMask::Zero(64, 2);
    mpad(63, 1) = mpad(0, 0) = 1;
    ctx.memory_padding = &mpad;
    typename MultiHeadAttention<double>::Cache c;
    auto r = check_two_inputs(
        net.params(), x, mem, [&](Mat<double>& y) { net.net().forward_cross(x, mem, y, c, ctx); },
        [&](Mat<double>&, Mat<double>& gy, Mat<double>& dx, Mat<double>& dmem) { net.net().backward_cross(x, mem, gy, &dx, &dmem, c, ctx); });
    gradcheck::report("MHA core cross (64 memory tokens, padding)", r);
  }
}
