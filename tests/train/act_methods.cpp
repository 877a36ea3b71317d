// The ACT-style policy family of the methods (MethodConfig::policy = act): chunk targets and
// masks at episode ends by hand, the masked loss ignores padded steps, every method trains with it
// (DynaMo: the ACT state policy on its frozen encoder's embedding) and its policy file reloads and
// acts bitwise, a tiny image BC on a synthetic moving-square video learns the expert's actions, and
// random-shift augmentation of the gathered frames (ChunkBatches, MethodConfig::policy_shift) moves
// each frame by its drawn shift, seeded, on image data only.
#include <clam/data/linear_system.hpp>
#include <clam/train/methods.hpp>
#include <doctest/doctest.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <filesystem>

using namespace clam;

TEST_CASE("chunk targets at episode ends repeat the last target and are masked out") {
  // Two episodes: windows (0,0) (0,1) (0,2) | (1,0); per-step target of window j is j + 1.
  const std::vector<WindowRef> w{{0, 0}, {0, 1}, {0, 2}, {1, 0}};
  Mat<float> per(1, 4);
  per << 1, 2, 3, 4;
  Mat<float> t, m;
  chunk_targets_masked(per, w, 3, t, m);
  Mat<float> want_t(3, 4), want_m(3, 4);
  want_t << 1, 2, 3, 4,  //
      2, 3, 3, 4,        //
      3, 3, 3, 4;
  want_m << 1, 1, 1, 1,  //
      1, 1, 0, 0,        //
      1, 0, 0, 0;
  CHECK(t == want_t);
  CHECK(m == want_m);
  // The unmasked chunk targets (the MLP policies') are the same values.
  CHECK(chunk_targets(per, w, 3) == want_t);
}

TEST_CASE("ChunkBatches gathers o_t from its data sets per batch, with the step mask spread over each step's rows") {
  LinearSystem sys(3);
  const auto a = sys.episodes(2, 5, 1, true), b = sys.episodes(1, 4, 2, true);
  ChunkBatches<float> src(3, 2);
  const auto wa = WindowSampler<float>(a, 0).windows(), wb = WindowSampler<float>(b, 0).windows();
  Mat<float> pa(3, Index(wa.size())), pb(3, Index(wb.size()));
  pa.setRandom();
  pb.setRandom();
  src.add(a, wa, pa);
  src.add(b, wb, pb);
  REQUIRE(src.size() == Index(wa.size() + wb.size()));
  const std::vector<Index> ids{0, 3, Index(wa.size()) + 2};  // a's first window, a's episode end, b's last window
  Mat<float> x, y, mask;
  src.gather(ids, x, y, &mask);
  CHECK(x.col(0) == a.observations().col(0));
  CHECK(x.col(1) == a.observations().col(3));
  CHECK(x.col(2) == b.observations().col(2));
  CHECK(y.col(1).head(3) == pa.col(3));
  CHECK(y.col(1).tail(3) == pa.col(3));  // repeated past the end of a's first episode
  CHECK(mask.col(1).head(3).isOnes());
  CHECK(mask.col(1).tail(3).isZero());
  CHECK(mask.col(0).isOnes());
}

TEST_CASE("ChunkBatches with a random shift: each gathered frame is its frame moved by the drawn shift; seeded; images only") {
  // Frames whose every byte is distinct in its neighbourhood: pixel (y, x, c) = 7y + 3x + 50c + 11f.
  constexpr Index H = 6, W = 5, C = 3;
  TrajectoryDataset<float> d({H, W, C}, 0);
  for (Index e = 0; e < 2; ++e) {
    FrameMat f(H * W * C, 6);
    for (Index t = 0; t < 6; ++t)
      for (Index y = 0; y < H; ++y)
        for (Index x = 0; x < W; ++x)
          for (Index c = 0; c < C; ++c) f((y * W + x) * C + c, t) = std::uint8_t(7 * y + 3 * x + 50 * c + 11 * (6 * e + t));
    d.add_episode_frames(f);
  }
  const auto w = WindowSampler<float>(d, 0).windows();
  Mat<float> per(2, Index(w.size()));
  per.setRandom();
  auto make = [&](RandomShift shift, std::uint64_t seed) {
    ChunkBatches<float> b(2, 3);
    b.add(d, w, per);
    b.set_random_shift(shift, seed);
    return b;
  };
  const std::vector<Index> ids{0, 3, 4, 7, 9, 2, 2, 8};
  Mat<float> plain, x1, x2, x3, y0, y1, m0, m1;
  make({}, 5).gather(ids, plain, y0, &m0);
  const RandomShift shift{2};
  ChunkBatches<float> a = make(shift, 5), same = make(shift, 5), other = make(shift, 6);
  a.gather(ids, x1, y1, &m1);
  CHECK(y1 == y0);  // targets and mask are not augmented
  CHECK(m1 == m0);
  same.gather(ids, x2, y1, &m1);
  CHECK(x2 == x1);  // same seed, same batch
  Mat<float> o1;
  other.gather(ids, o1, y1, &m1);
  CHECK(o1 != x1);
  a.gather(ids, x3, y1, &m1);  // the next gather draws new shifts
  CHECK(x3 != x1);
  // Every column is its unshifted frame moved by shift.draw(seed, gather, position), the border
  // replicated, checked pixel by pixel; shifts are drawn in [-2, 2] and not all zero.
  Index moved = 0;
  for (Index j = 0; j < Index(ids.size()); ++j) {
    const FrameShift s = shift.draw(5, 0, j);
    CHECK(std::abs(s.dy) <= 2);
    CHECK(std::abs(s.dx) <= 2);
    if (s.dy != 0 || s.dx != 0) {
      ++moved;
      CHECK(x1.col(j) != plain.col(j));
    }
    for (Index y = 0; y < H; ++y)
      for (Index x = 0; x < W; ++x)
        for (Index c = 0; c < C; ++c) {
          const Index sy = std::clamp<Index>(y + s.dy, 0, H - 1), sx = std::clamp<Index>(x + s.dx, 0, W - 1);
          REQUIRE(x1((y * W + x) * C + c, j) == plain((sy * W + sx) * C + c, j));
        }
  }
  CHECK(moved >= 4);
  // pad 0 is off; a pad as large as the frame, or any shift on state vectors, is a ConfigError naming it.
  Mat<float> again;
  ChunkBatches<float> off = make(RandomShift{0}, 5);
  off.gather(ids, again, y1, &m1);
  CHECK(again == plain);
  CHECK_THROWS_WITH_AS(make(RandomShift{5}, 1), doctest::Contains("pad 5 must be smaller than the frame (6x5x3)"), ConfigError);
  LinearSystem sys(3);
  const auto states = sys.episodes(2, 5, 1, true);
  const auto ws = WindowSampler<float>(states, 0).windows();
  Mat<float> ps(2, Index(ws.size()));
  ps.setZero();
  ChunkBatches<float> sb(2, 3);
  sb.add(states, ws, ps);
  CHECK_THROWS_WITH_AS(sb.set_random_shift(RandomShift{2}, 0), doctest::Contains("augments image frames; the data holds 8 state features"),
                       ConfigError);
  ChunkBatches<float> later(2, 3);
  later.set_random_shift(RandomShift{2}, 0);
  CHECK_THROWS_WITH_AS(later.add(states, ws, ps), doctest::Contains("the data holds 8 state features"), ConfigError);
}

TEST_CASE("the masked loss ignores the padded steps: garbage there changes nothing") {
  LinearSystem sys(4);
  const auto d = sys.episodes(6, 6, 1, true);
  const auto w = WindowSampler<float>(d, 0).windows();
  const Index n = Index(w.size());
  Mat<float> per(2, n);
  per.setRandom();
  ChunkBatches<float> clean(2, 3);
  clean.add(d, w, per);
  using P = StateActPolicy<float>;
  const auto cfg = state_act_policy_config<float>(d.obs_dim(), ActPolicySizes::small(), 2, 3);
  auto fit = [&](const ChunkBatches<float>& src) {
    Network<P> net(cfg, 3);
    SupervisedTrainer<P>::Config c;
    c.steps = 5;
    c.batch_size = 8;
    c.log.quiet = true;
    SupervisedTrainer<P>(net, c).fit(src);
    const auto v = net.params().value_vector();
    return std::vector<float>(v.data(), v.data() + v.size());
  };
  // A source whose padded target entries are 1e3: derived class view through the same gather.
  struct Garbage : ChunkBatches<float> {
    using ChunkBatches<float>::ChunkBatches;
    void gather(std::span<const Index> ids, Mat<float>& x, Mat<float>& y, Mat<float>* m) const {
      ChunkBatches<float>::gather(ids, x, y, m);
      y = (m->array() > 0).select(y, 1e3f);
    }
  };
  Garbage dirty(2, 3);
  dirty.add(d, w, per);
  const auto p_clean = fit(clean), p_dirty = fit(dirty);
  CHECK(std::memcmp(p_clean.data(), p_dirty.data(), sizeof(float) * p_clean.size()) == 0);
}

namespace {
struct Data {
  LinearSystem sys{42};
  TrajectoryDataset<float> unl = sys.episodes(40, 30, 1, false), lab = sys.episodes(10, 30, 2, true),
                           held = sys.episodes(4, 30, 3, true), expert = sys.episodes(8, 30, 4, true, true);
  MethodData view() const { return {&unl, &lab, &expert, &held}; }
};
MethodConfig small_act(const std::string& m) {
  MethodConfig c;
  c.method = m;
  c.policy = PolicyKind::act;
  c.act_policy = ActPolicySizes::small();
  c.act_policy.dim = 32;
  c.sizes.latent_dim = 8;
  c.sizes.idm_hidden = c.sizes.fdm_hidden = {64};
  c.sizes.decoder_embedding = c.sizes.policy_embedding = 64;
  c.sizes.decoder_hidden = {64};
  c.sizes.policy_hidden = {64};
  c.transformer.dim = 32;
  c.transformer.heads = 4;
  c.transformer.ff_dim = 64;
  c.transformer.encoder_layers = c.transformer.decoder_layers = 1;
  c.transformer.dropout = 0.0;
  c.lam_steps = 60;
  c.idm_steps = c.policy_steps = 40;
  c.batch_size = 32;
  c.log.quiet = true;
  return c;
}
}  // namespace

TEST_CASE("policy = act: every method trains an ACT policy whose file reloads and acts bitwise") {
  const Data d;
  for (const auto& info : method_list()) {
    INFO(info.name);
    if (info.props.uses_lam() && info.props.backbone == Backbone::st_vivit) continue;  // image data: tests/train/vivit_methods.cpp
    auto t = train_method(small_act(info.name), d.view());
    REQUIRE(t.policy);
    const std::string path = (std::filesystem::temp_directory_path() / ("clam_act_method_" + info.name + ".ckpt")).string();
    t.save(path);
    const Checkpoint ck = Checkpoint::read(path);
    if (info.name == "dynamo") {  // its frozen MLP encoder, then the state ACT policy on the embedding
      CHECK(ck.meta("policy.config.0.type") == "mlp/leaky_relu");
      CHECK(ck.meta("policy.config.0.out") == std::to_string(small_act(info.name).dynamo_embedding));
      CHECK(ck.meta("policy.config.1.0.type") == "state_tokens");
      CHECK(ck.meta("policy.config.1.1.type") == "act_policy_head");
    } else {
      CHECK(ck.meta("policy.config.0.type") == "state_tokens");
    }
    CHECK(ck.meta("chunk") == "5");
    const auto loaded = load_method_policy(path);
    std::filesystem::remove(path);
    REQUIRE(loaded->obs_dim() == 8);
    Rng r(5);
    std::vector<float> o(8), a(3), b(3);
    for (int k = 0; k < 4; ++k) {
      for (auto& v : o) v = float(r.normal(0, 2));
      t.policy->act(o, a);
      loaded->act(o, b);
      for (float v : a) CHECK(std::isfinite(v));
      CHECK(std::memcmp(a.data(), b.data(), sizeof(float) * a.size()) == 0);
    }
  }
  CHECK(parse_policy_kind("act") == PolicyKind::act);
  CHECK_THROWS_WITH_AS(parse_policy_kind("rnn"), doctest::Contains("known: mlp, act"), ConfigError);
}

namespace {
// A moving-square video: a bright 3x3 square on a dark 16x16 frame; the expert moves it toward
// the centre, a = clamp((8 - position) / 4, -1, 1) per axis, position += 2 a (+ noise). The action
// is a function of the frame, so BC on frames can learn it.
TrajectoryDataset<float> moving_square(Index episodes, Index length, std::uint64_t seed) {
  constexpr Index S = 16;
  TrajectoryDataset<float> d({S, S, 3}, 2);
  Rng r(seed);
  for (Index e = 0; e < episodes; ++e) {
    double y = r.uniform(1, S - 2), x = r.uniform(1, S - 2);
    const double gy = 8, gx = 8;
    FrameMat f(S * S * 3, length);
    Mat<float> a(2, length);
    for (Index t = 0; t < length; ++t) {
      f.col(t).setConstant(20);
      const Index cy = std::clamp<Index>(Index(std::lround(y)), 1, S - 2), cx = std::clamp<Index>(Index(std::lround(x)), 1, S - 2);
      for (Index dy = -1; dy <= 1; ++dy)
        for (Index dx = -1; dx <= 1; ++dx)
          for (Index c = 0; c < 3; ++c) f(((cy + dy) * S + cx + dx) * 3 + c, t) = std::uint8_t(c == 0 ? 250 : 180);
      a(0, t) = float(std::clamp((gy - double(cy)) / 4, -1.0, 1.0));
      a(1, t) = float(std::clamp((gx - double(cx)) / 4, -1.0, 1.0));
      y = std::clamp(y + 2 * a(0, t) + r.normal(0, 0.3), 1.0, S - 2.0);
      x = std::clamp(x + 2 * a(1, t) + r.normal(0, 0.3), 1.0, S - 2.0);
      // the square jumps every 6 steps, so that episodes show many positions and actions
      if (t % 6 == 5) y = r.uniform(1, S - 2), x = r.uniform(1, S - 2);
    }
    d.add_episode_frames(f, &a);
  }
  return d;
}
}  // namespace

TEST_CASE("image BC with the ACT policy learns a moving square's expert actions from uint8 frames") {
  const auto train = moving_square(40, 24, 1), held = moving_square(8, 24, 2);
  MethodConfig c;
  c.method = "bc";
  c.policy = PolicyKind::act;
  c.act_policy = ActPolicySizes::small();
  c.act_policy.dim = 32;
  c.act_policy.ff_dim = 64;
  c.act_policy.encoder_channels = {8, 16};
  c.policy_steps = 200;  // about 2 s in Release on one core
  c.batch_size = 32;
  c.policy_lr = 1e-3;
  c.log.quiet = true;
  const auto t0 = std::chrono::steady_clock::now();
  auto t = train_method(c, {nullptr, &train, nullptr, nullptr});
  const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  REQUIRE(t.policy->takes_frames());
  // R^2 of the first-step actions on held-out episodes.
  Mat<float> pred(2, held.size()), truth = held.actions();
  std::vector<float> a(2);
  for (Index i = 0; i < held.size(); ++i) {
    const std::uint8_t* f = held.frames().frame(i);
    t.policy->reset();
    t.policy->act(std::span<const std::uint8_t>(f, std::size_t(held.obs_dim())), std::span<float>(a));
    pred(0, i) = a[0];
    pred(1, i) = a[1];
  }
  const RegressionScore s = regression_score(pred, truth);
  std::printf("image BC (ACT, 16x16x3 moving square): held-out R^2 %.3f, trained in %.1f s\n", s.r2, secs);
  CHECK(s.r2 > 0.85);  // 0.93 measured
  // The image data set with an MLP policy is refused by name.
  c.policy = PolicyKind::mlp;
  CHECK_THROWS_WITH_AS(train_method(c, {nullptr, &train, nullptr, nullptr}), doctest::Contains("policy = act"), ConfigError);
}

TEST_CASE("MethodConfig::policy_shift reaches the ACT policy fit on frames, and is refused on state data by name") {
  const auto train = moving_square(6, 12, 3);
  MethodConfig c;
  c.method = "bc";
  c.policy = PolicyKind::act;
  c.act_policy = ActPolicySizes::small();
  c.act_policy.dim = 16;
  c.act_policy.ff_dim = 32;
  c.act_policy.encoder_channels = {4, 8};
  c.policy_steps = 6;
  c.batch_size = 16;
  c.log.quiet = true;
  auto act_on = [&](const MethodConfig& m) {
    auto t = train_method(m, {nullptr, &train, nullptr, nullptr});
    std::vector<float> a(2);
    t.policy->act(std::span<const std::uint8_t>(train.frames().frame(5), std::size_t(train.obs_dim())), std::span<float>(a));
    return a;
  };
  MethodConfig shifted = c;
  shifted.policy_shift = RandomShift{3};
  const auto plain = act_on(c), s1 = act_on(shifted), s2 = act_on(shifted);
  CHECK(std::memcmp(s1.data(), s2.data(), sizeof(float) * 2) == 0);  // seeded: the same run twice
  CHECK(std::memcmp(s1.data(), plain.data(), sizeof(float) * 2) != 0);  // the fit saw shifted frames
  shifted.policy_shift = RandomShift{16};
  CHECK_THROWS_WITH_AS(train_method(shifted, {nullptr, &train, nullptr, nullptr}), doctest::Contains("pad 16 must be smaller than the frame"),
                       ConfigError);
  const Data d;
  MethodConfig states = small_act("bc");
  states.policy_shift = RandomShift{2};
  CHECK_THROWS_WITH_AS(train_method(states, d.view()), doctest::Contains("bc: random shift (pad 2) augments image frames; the data holds 8 state features"),
                       ConfigError);
  states.policy = PolicyKind::mlp;  // whichever the policy family
  CHECK_THROWS_AS(train_method(states, d.view()), ConfigError);
}
