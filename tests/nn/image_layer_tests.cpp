// Behaviour of the image and space-time layers beyond their gradients: the causal temporal mask
// does not leak later frames (with a non-causal negative control), layouts (NHWC feature maps as
// tokens, patch round trips, token transposes, chunk order of the ACT head, its folded deployed
// forward against the plain one), sinusoidal tables,
// PyTorch's initialisation bounds, and named errors for bad configurations and shapes.
#include <clam/clam.hpp>
#include <clam/nn/act_policy_head.hpp>
#include <clam/nn/cls_tokens.hpp>
#include <clam/nn/conv2d.hpp>
#include <clam/nn/impala_encoder.hpp>
#include <clam/nn/max_pool2d.hpp>
#include <clam/nn/patch_unembedding.hpp>
#include <clam/nn/sinusoidal_embedding.hpp>
#include <clam/nn/space_time_block.hpp>
#include <clam/nn/space_time_decoder_block.hpp>
#include <clam/nn/state_tokens.hpp>
#include <clam/nn/token_transpose.hpp>
#include <doctest/doctest.h>

#include <cmath>
#include <string>
#include <tuple>
#include <type_traits>

using namespace clam;
using M = Mat<double>;

namespace {
M random_input(Index rows, Index cols, std::uint64_t seed) {
  Rng r(seed);
  M x(rows, cols);
  fill_uniform(x, r, -1, 1);
  return x;
}
template <class F>
std::string error_of(F&& f) {
  try {
    f();
  } catch (const Error& e) {
    return e.what();
  }
  return "";
}
constexpr Index kB = 2, kT = 4, kS = 5, kD = 8;  // samples, frames, tokens per frame, width
// Largest change of frame t's tokens (all samples) between two outputs.
double frame_change(const M& a, const M& b, Index t) {
  double m = 0;
  for (Index s = 0; s < kB; ++s) m = std::max(m, (a.middleCols((s * kT + t) * kS, kS) - b.middleCols((s * kT + t) * kS, kS)).cwiseAbs().maxCoeff());
  return m;
}
// Changes frame `t` of every sample in x.
void perturb_frame(M& x, Index t) {
  for (Index s = 0; s < kB; ++s) x.middleCols((s * kT + t) * kS, kS).array() += 0.5;
}
}  // namespace

TEST_CASE("causal space-time block: frames <= t do not change when frame t+1 changes; non-causal does") {
  for (bool causal : {true, false}) {
    using S = SpaceTimeBlock<double>;
    Network<S> net(S::Config{kD, 2, 16, kS, 0.0, FfnActivation::gelu, false, causal}, 3);
    M x = random_input(kD, kB * kT * kS, 4), y0, y1;
    S::Cache c;
    const Context ctx = Context::eval(kT * kS);
    net.forward(x, y0, c, ctx);
    for (Index t = 0; t + 1 < kT; ++t) {
      M xp = x;
      perturb_frame(xp, t + 1);
      net.forward(xp, y1, c, ctx);
      INFO("causal " << causal << ", frame " << t + 1 << " changed");
      for (Index u = 0; u <= t; ++u) {
        if (causal)
          CHECK(frame_change(y0, y1, u) == 0.0);  // exactly: masked keys get probability 0
        else
          CHECK(frame_change(y0, y1, u) > 1e-3);  // the control: without the mask the change reaches earlier frames
      }
      CHECK(frame_change(y0, y1, t + 1) > 1e-3);  // the changed frame itself does change
    }
  }
}

TEST_CASE("causal space-time decoder block (a stack of two): no leak from later frames, memory still reaches them") {
  using D = SpaceTimeDecoderBlock<double>;
  for (bool causal : {true, false}) {
    Network<D> a(D::Config{kD, 2, 16, kS, 0.0, FfnActivation::gelu, false, causal}, 5);
    Network<D> b(D::Config{kD, 2, 16, kS, 0.0, FfnActivation::gelu, true, causal}, 6);  // pre-norm second block
    M x = random_input(kD, kB * kT * kS, 7), mem = random_input(kD, kB * kT, 8);     // one latent per frame
    Context ctx = Context::eval(kT * kS);
    ctx.memory_seq_len = 1;
    D::Cache ca, cb;
    M h, y0, y1;
    auto run = [&](const M& in, const M& m, M& y) {
      a.net().forward(in, m, h, ca, ctx);
      b.net().forward(h, m, y, cb, ctx);
    };
    run(x, mem, y0);
    M xp = x;
    perturb_frame(xp, kT - 1);  // the last frame
    run(xp, mem, y1);
    for (Index u = 0; u + 1 < kT; ++u) {
      INFO("causal " << causal << ", frame " << u);
      if (causal)
        CHECK(frame_change(y0, y1, u) == 0.0);
      else
        CHECK(frame_change(y0, y1, u) > 1e-3);
    }
    // Changing the latent of frame 0 changes frame 0's output (the cross-attention is used).
    M mp = mem;
    mp.col(0).array() += 0.5;
    run(x, mp, y1);
    CHECK((y1.middleCols(0, kS) - y0.middleCols(0, kS)).cwiseAbs().maxCoeff() > 1e-3);
  }
}

TEST_CASE("transpose_tokens: frame-major <-> position-major, and back") {
  M x(2, kB * kT * kS), y, z;
  for (Index j = 0; j < x.cols(); ++j) x.col(j).setConstant(static_cast<double>(j));
  transpose_tokens(x, y, kT, kS);
  for (Index b = 0; b < kB; ++b)
    for (Index t = 0; t < kT; ++t)
      for (Index s = 0; s < kS; ++s) CHECK(y(0, (b * kS + s) * kT + t) == static_cast<double>((b * kT + t) * kS + s));
  transpose_tokens(y, z, kS, kT);
  CHECK(z == x);
  CHECK(error_of([&] { transpose_tokens(x, y, 3, kS); }).find("token grids") != std::string::npos);
}

TEST_CASE("Conv2d: NHWC layout, the output is the token matrix, PyTorch's init bounds, named errors") {
  // A 1x1 convolution with identity weight copies channels: checks the (h, w, c) pixel order.
  Network<Conv2d<double>> id(Conv2d<double>::Config{2, 3, 2, 2, 1, 1, 0, false}, 1);
  id.net().weight().value().setIdentity();
  M x = random_input(2 * 3 * 2, 2, 2), y;
  Conv2d<double>::Cache c;
  id.forward(x, y, c, Context::eval());
  CHECK(y == x);
  // A 3x3 / stride 1 / padding 1 convolution: pixel (y, x) of image b, channel o, is row (y*W + x)*C + o
  // of column b, and the same value is token b*H*W + y*W + x, feature o, of the reinterpreted output.
  Network<Conv2d<double>> conv(Conv2d<double>::Config{4, 5, 3, 6, 3, 1, 1}, 3);
  M img = random_input(4 * 5 * 3, 2, 4), out;
  conv.forward(img, out, c, Context::eval());
  const Eigen::Map<const M> tokens(out.data(), 6, 2 * 4 * 5);
  const auto& w = conv.net().weight().value();
  for (Index b = 0; b < 2; ++b)
    for (Index py = 0; py < 4; ++py)
      for (Index px = 0; px < 5; ++px)
        for (Index o = 0; o < 6; ++o) {
          double ref = conv.net().bias().value()(o, 0);
          for (Index ky = 0; ky < 3; ++ky)
            for (Index kx = 0; kx < 3; ++kx) {
              const Index iy = py - 1 + ky, ix = px - 1 + kx;
              if (iy < 0 || iy >= 4 || ix < 0 || ix >= 5) continue;
              for (Index ci = 0; ci < 3; ++ci) ref += w(o, (ky * 3 + kx) * 3 + ci) * img((iy * 5 + ix) * 3 + ci, b);
            }
          CHECK(std::abs(out((py * 5 + px) * 6 + o, b) - ref) < 1e-12);
          CHECK(tokens(o, b * 20 + py * 5 + px) == out((py * 5 + px) * 6 + o, b));
        }
  // kaiming_uniform(a = sqrt 5): |w|, |b| <= 1 / sqrt(Cin * k * k), and the bound is nearly reached.
  const double bound = 1.0 / std::sqrt(27.0);
  CHECK(w.cwiseAbs().maxCoeff() <= bound);
  CHECK(w.cwiseAbs().maxCoeff() > 0.9 * bound);
  CHECK(conv.net().bias().value().cwiseAbs().maxCoeff() <= bound);
  CHECK(conv.net().out_height() == 4);
  CHECK(Conv2d<double>(Conv2d<double>::Config{64, 64, 3, 16, 8, 4, 0}).out_height() == 15);  // Nature-DQN's first layer
  CHECK(error_of([] { Conv2d<double>(Conv2d<double>::Config{4, 4, 3, 2, 3, 1, 3}); }).find("padding 3") != std::string::npos);
  CHECK(error_of([] { Conv2d<double>(Conv2d<double>::Config{2, 2, 3, 2, 5, 1, 1}); }).find("larger than the padded image") !=
        std::string::npos);
  CHECK(error_of([&] { conv.forward(M::Zero(10, 2), out, c, Context::eval()); }).find("H*W*Cin = 4*5*3 = 60") != std::string::npos);
}

TEST_CASE("MaxPool2d: PyTorch's padding and output size, first maximum wins a tie") {
  MaxPool2d<double> pool({5, 5, 1, 3, 2, 1});
  CHECK(pool.out_height() == 3);
  M x = M::Zero(25, 1), y, dx;
  x(0, 0) = -5;  // a corner window sees only padding (-inf) and real pixels: the max is a pixel
  MaxPool2d<double>::Cache c;
  pool.forward(x, y, c, Context::eval());
  CHECK(y(0, 0) == 0.0);  // pixels (0,1), (1,0), (1,1) are 0 > -5
  M dy = M::Zero(9, 1);
  dy(0, 0) = 1;  // only the corner window
  pool.backward(x, y, dy, &dx, c, Context::eval());
  CHECK(dx(1, 0) == 1.0);  // the tie among its zeros goes to the first in (ky, kx) order: pixel (0, 1)
  CHECK(dx.sum() == 1.0);
  CHECK(error_of([] { MaxPool2d<double>({5, 5, 1, 3, 2, 2}); }).find("padding 2 must be in [0, kernel / 2]") != std::string::npos);
}

TEST_CASE("ImpalaEncoder: 64x64x3 -> 8x8 map; tokens are the relu'd feature map; flat embedding") {
  using E = ImpalaEncoder<double>;
  E::Config cfg;  // defaults: 64x64x3, channels 16, 32, 32, two blocks per stage
  cfg.output = E::Output::tokens;
  cfg.out = 0;
  Network<E> tok(cfg, 1);
  CHECK(tok.net().map_height() == 8);
  CHECK(tok.net().tokens() == 64);
  CHECK(tok.net().out_features() == 32);
  CHECK(tok.params().find("stages.2.res1.conv1.weight") != nullptr);
  M x(64 * 64 * 3, 2), y;
  Rng r(2);
  fill_uniform(x, r, 0, 1);
  E::Cache c;
  tok.forward(x, y, c, Context::eval());
  CHECK(y.rows() == 32);
  CHECK(y.cols() == 2 * 64);
  CHECK(y.minCoeff() >= 0.0);
  cfg.output = E::Output::flat;
  cfg.out = 7;
  Network<E> flat(cfg, 1);  // the same seed: the same convolution weights
  M z;
  flat.forward(x, z, c, Context::eval());
  CHECK(z.rows() == 7);
  CHECK(z.cols() == 2);
  CHECK(flat.params().find("head.weight")->cols == 8 * 8 * 32);
  CHECK(error_of([] {
          E::Config bad;
          bad.stage_channels = {};
          E e(bad);
        }).find("at least one stage") != std::string::npos);
}

TEST_CASE("PatchUnembedding inverts PatchEmbedding's layout") {
  // With proj = identity (dim = P*P*C), embedding then un-embedding gives the image back.
  Network<PatchEmbedding<double>> emb(PatchEmbedding<double>::Config{8, 12, 2, 4, 32}, 1);
  Network<PatchUnembedding<double>> un(PatchUnembedding<double>::Config{8, 12, 2, 4, 32}, 1);
  for (auto* p : {&emb.params(), &un.params()}) {
    p->value_vector().setZero();
    Eigen::Map<M>(p->values() + p->entries()[0].offset, 32, 32).setIdentity();
  }
  M img = random_input(8 * 12 * 2, 3, 5), tokens, back;
  PatchEmbedding<double>::Cache ce;
  PatchUnembedding<double>::Cache cu;
  emb.forward(img, tokens, ce, Context::eval());
  CHECK(tokens.cols() == 3 * 6);
  un.forward(tokens, back, cu, Context::eval());
  CHECK(back == img);
  // Token 4 of image 1 is patch (row 1, col 1): its first value is pixel (4, 4), channel 0.
  CHECK(tokens(0, 6 + 4) == img((4 * 12 + 4) * 2, 1));
  CHECK(error_of([] { PatchUnembedding<double>({8, 12, 2, 5, 4}); }).find("patch size 5 must divide") != std::string::npos);
}

TEST_CASE("sinusoidal tables: known values, 2-D halves, and the Layer adds them per sequence") {
  const M t = sinusoidal_table<double>(6, 4);
  CHECK(t(0, 0) == 0.0);
  CHECK(t(1, 0) == 1.0);
  CHECK(std::abs(t(0, 3) - std::sin(3.0)) < 1e-15);
  CHECK(std::abs(t(3, 2) - std::cos(2.0 / std::pow(10000.0, 2.0 / 6.0))) < 1e-15);
  const M g = sinusoidal_table_2d<double>(8, 2, 3);
  const M r = sinusoidal_table<double>(4, 3);
  CHECK(g.col(5).head(4) == r.col(1));  // position 5 = row 1, column 2
  CHECK(g.col(5).tail(4) == r.col(2));
  SinusoidalPositionalEmbedding<double> pe({6, 4});
  M x = M::Zero(6, 8), y;
  SinusoidalPositionalEmbedding<double>::Cache c;
  pe.forward(x, y, c, Context::eval(4));
  CHECK(y.middleCols(4, 4) == t);
  CHECK(error_of([] { sinusoidal_table_2d<double>(6, 2, 2); }).find("multiple of 4") != std::string::npos);
}

TEST_CASE("StateTokens: token i is W_i x + b_i; ActPolicyHead: chunk-major (chunk * out, B) output, named errors") {
  Network<StateTokens<double>> st(StateTokens<double>::Config{4, 3, 5}, 1);
  M s = random_input(4, 2, 9), tok;
  StateTokens<double>::Cache sc;
  st.forward(s, tok, sc, Context::eval());
  const auto* w = st.params().find("proj.weight");
  const Eigen::Map<const M> W(st.params().values() + w->offset, 15, 4);
  CHECK((tok.col(1 * 3 + 2) - (W.middleRows(2 * 5, 5) * s.col(1) +
                               Eigen::Map<const Vec<double>>(st.params().values() + st.params().find("proj.bias")->offset + 10, 5)))
            .cwiseAbs()
            .maxCoeff() < 1e-14);

  using H = ActPolicyHead<double>;
  H::Config cfg;
  cfg.in_dim = 5;
  cfg.memory_tokens = 3;
  cfg.chunk = 4;
  cfg.out = 2;
  cfg.dim = 8;
  cfg.heads = 2;
  cfg.ff_dim = 16;
  cfg.layers = 1;
  cfg.memory_positions = false;
  using Policy = Sequential<StateTokens<double>, H>;
  Network<Policy> pol(Policy::Config({4, 3, 5}, cfg), 2);
  CHECK(pol.net().out_features() == 8);
  M a, a1;
  Policy::Cache pc;
  pol.forward(s, a, pc, Context::eval());
  CHECK(a.rows() == 8);
  CHECK(a.cols() == 2);
  // Samples are independent (each attends to its own memory tokens): sample 1 alone gives column 1.
  M s1 = s.col(1);
  pol.forward(s1, a1, pc, Context::eval());
  CHECK((a1.col(0) - a.col(1)).cwiseAbs().maxCoeff() < 1e-12);
  cfg.grid_width = 2;  // 3 tokens are not a whole number of rows of 2
  CHECK(error_of([&] { H h(cfg); }).find("whole number of grid rows") != std::string::npos);
  cfg.grid_width = 0;
  H h(cfg);
  H::Cache hc;
  CHECK(error_of([&] { h.forward(M::Zero(5, 4), a, hc, Context::eval()); }).find("multiple of memory_tokens 3") != std::string::npos);
}

TEST_CASE("ActPolicyHead with fixed weights (Context::inference, the folded memory) gives the eval forward's values") {
  using H = ActPolicyHead<double>;
  using E = ImpalaEncoder<double>;
  using ImagePolicy = Sequential<E, H>;
  using StatePolicy = Sequential<StateTokens<double>, H>;
  // Compares the folded forward with the plain one on the same weights for batches 1 and 3; the
  // folded cache is reused across inputs and batch sizes (its tables depend on the weights only).
  auto compare = [](auto& net, Index in_rows, const char* what) {
    INFO(what);
    typename std::decay_t<decltype(net.net())>::Cache plain, folded;
    for (Index b : {Index(1), Index(3), Index(1)}) {
      const M x = random_input(in_rows, b, 40 + std::uint64_t(b));
      M y0, y1;
      net.forward(x, y0, plain, Context::eval());
      net.forward(x, y1, folded, Context::inference());
      REQUIRE(y1.rows() == y0.rows());
      REQUIRE(y1.cols() == y0.cols());
      CHECK((y1 - y0).cwiseAbs().maxCoeff() < 1e-11 * (1 + y0.cwiseAbs().maxCoeff()));
      CHECK(y0.cwiseAbs().maxCoeff() > 1e-3);  // not a trivially zero output
    }
    const auto& head_cache = std::get<1>(folded.layers);
    CHECK(head_cache.folded);  // the folded path ran (the plain one leaves it unset)
    CHECK_FALSE(std::get<1>(plain.layers).folded);
    // The folded forward keeps no activations: a backward after it is refused by name.
    const M x = random_input(in_rows, 1, 50);
    M y, dy = M::Ones(net.net().out_features(), 1);
    net.forward(x, y, folded, Context::inference());
    CHECK(error_of([&] { net.net().backward(x, y, dy, nullptr, folded, Context::eval()); }).find("Context::inference") != std::string::npos);
  };
  H::Config h;
  h.dim = 16;
  h.heads = 2;
  h.ff_dim = 32;
  h.layers = 3;
  h.chunk = 3;
  h.out = 2;
  h.dropout = 0.1;  // off in eval, both ways
  {
    E::Config e;
    e.height = e.width = 16;
    e.stage_channels = {4, 8, 8};
    e.blocks = 1;
    e.output = E::Output::tokens;
    e.out = 0;
    const E shape_only(e);
    h.in_dim = shape_only.out_features();
    h.memory_tokens = shape_only.tokens();
    h.grid_width = shape_only.map_width();  // 2-D positions on the memory
    Network<ImagePolicy> img(ImagePolicy::Config(e, h), 3);
    compare(img, 16 * 16 * 3, "image tokens, 2-D memory positions, post-norm, causal");
  }
  h.in_dim = 16;
  h.memory_tokens = 4;
  h.grid_width = 0;
  h.memory_positions = false;
  h.norm_first = true;
  h.causal = false;
  h.layers = 1;
  Network<StatePolicy> st(StatePolicy::Config({5, 4, 16}, h), 4);
  compare(st, 5, "state tokens, no positions, pre-norm, one layer");
}

TEST_CASE("space-time layers: named shape errors") {
  using S = SpaceTimeBlock<double>;
  S block(S::Config{kD, 2, 16, kS, 0.0});
  S::Cache c;
  M y;
  CHECK(error_of([&] { block.forward(M::Zero(kD, 20), y, c, Context::eval(7)); }).find("tokens_per_frame (5)") != std::string::npos);
  using D = SpaceTimeDecoderBlock<double>;
  Network<D> dec(D::Config{kD, 2, 16, kS, 0.0}, 1);
  D::Cache dc;
  Context ctx = Context::eval(kT * kS);
  ctx.memory_seq_len = 1;
  CHECK(error_of([&] { dec.net().forward(M::Zero(kD, kB * kT * kS), M::Zero(kD, 3), y, dc, ctx); })
            .find("one per sample (2) or one per frame (8)") != std::string::npos);
  CHECK(error_of([] { SpaceTimeBlock<double>(SpaceTimeBlock<double>::Config{kD, 3, 16, kS}); }).find("multiple of heads") !=
        std::string::npos);
}

TEST_CASE("composition: window of frames -> patch tokens + a CLS token per frame -> space-time block") {
  // The front end of an ST-ViViT IDM: a window column holds T frames of H*W*C pixels one after the
  // other, which is the (H*W*C, B*T) matrix of frames (column b*T + t), so PatchEmbedding yields
  // frame-major patch tokens without a copy of the window; ClsTokens appends one token per frame.
  const Index T = 3, B = 2, D = 8;
  Network<PatchEmbedding<double>> emb(PatchEmbedding<double>::Config{8, 8, 3, 4, D}, 1);  // 4 patches
  Network<ClsTokens<double>> cls(ClsTokens<double>::Config{D, 4, 1}, 2);
  Network<SpaceTimeBlock<double>> block(SpaceTimeBlock<double>::Config{D, 2, 16, 5, 0.0}, 3);
  const M window = random_input(T * 8 * 8 * 3, B, 30);
  const M frames = Eigen::Map<const M>(window.data(), 8 * 8 * 3, B * T);
  M patches, tokens, y;
  PatchEmbedding<double>::Cache ce;
  ClsTokens<double>::Cache cc;
  SpaceTimeBlock<double>::Cache cb;
  emb.forward(frames, patches, ce, Context::eval());
  cls.forward(patches, tokens, cc, Context::eval());
  CHECK(tokens.cols() == B * T * 5);
  const Eigen::Map<const Vec<double>> cls_token(cls.params().values(), D);
  for (Index f = 0; f < B * T; ++f) {
    CHECK(tokens.col(f * 5 + 4) == cls_token);                // the CLS token closes every frame
    CHECK(tokens.col(f * 5 + 1) == patches.col(f * 4 + 1));  // patches keep their order
  }
  block.forward(tokens, y, cb, Context::eval(T * 5));
  CHECK(y.cols() == B * T * 5);
  CHECK(error_of([&] { cls.forward(M::Zero(D, 6), tokens, cc, Context::eval()); }).find("multiple of 4 tokens") != std::string::npos);
}
