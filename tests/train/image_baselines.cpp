// The baselines on image frames: VPT with the ST-ViViT IDM that clam-vivit uses and DynaMo with
// the IMPALA encoder of the ACT image policy, both ending with the ACT policy family, train on a
// tiny synthetic video (support/tiny_image_methods.hpp); their run-time policies act on a uint8
// frame and reload from their files acting bitwise alike; VPT's IDM learns the video's actions
// from pixels. The batch sources underneath: WindowBatches (windows gathered per batch, random
// shift moving a window's frames together) and predict_windows (scores and labels batch by
// batch, state results bitwise those of one pass). DynaMo's composed run-time policies (its
// encoder, then the ACT state policy) act without allocating.
#include "support/noalloc.hpp"  // first: it sets up Eigen's allocation guard

#include <clam/data/linear_system.hpp>
#include <clam/train/methods.hpp>
#include <doctest/doctest.h>

#include <chrono>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <numeric>

#include "support/tiny_image_methods.hpp"

using namespace clam;

namespace {
std::vector<Index> first_ids(Index n) {
  std::vector<Index> ids(static_cast<std::size_t>(n));
  std::iota(ids.begin(), ids.end(), Index(0));
  return ids;
}
}  // namespace

TEST_CASE("WindowBatches gathers WindowSampler's windows and actions; a random shift moves all frames of a window alike") {
  const test::TinyVideo d;
  const FrameShape f = d.lab.frame_shape();
  const Index D = f.size();
  const WindowBatches<float> plain(d.lab, 1);
  const WindowSampler<float> ws(d.lab, 1);
  REQUIRE(plain.size() == ws.size());
  CHECK(plain.input_rows() == 3 * D);
  CHECK(plain.target_rows() == 2);
  CHECK_FALSE(plain.masked());
  const std::vector<Index> ids{0, 5, 17, 40};
  Mat<float> x, y, wx, wa;
  plain.gather(ids, x, y, nullptr);
  ws.gather(ids, wx, &wa);
  CHECK(x == wx);
  CHECK(y == wa);

  const RandomShift shift{2};
  const WindowBatches<float> s1(d.lab, 1, shift, 9), s2(d.lab, 1, shift, 9);
  // Batch k's window j is x's window j with every pixel (r, c) read from (clamp(r + dy), clamp(c + dx)).
  auto check_shifted = [&](const Mat<float>& xs, std::int64_t k) {
    bool moved = false;
    for (std::size_t j = 0; j < ids.size(); ++j) {
      const FrameShift s = shift.draw(9, k, static_cast<std::int64_t>(j));
      moved = moved || s.dy != 0 || s.dx != 0;
      Index wrong = 0;
      for (Index fr = 0; fr < 3; ++fr)
        for (Index r = 0; r < f.height; ++r)
          for (Index c = 0; c < f.width; ++c)
            for (Index ch = 0; ch < f.channels; ++ch) {
              const Index from = ((std::clamp<Index>(r + s.dy, 0, f.height - 1)) * f.width + std::clamp<Index>(c + s.dx, 0, f.width - 1)) *
                                     f.channels + ch;
              wrong += xs(fr * D + (r * f.width + c) * f.channels + ch, Index(j)) != x(fr * D + from, Index(j));
            }
      CHECK(wrong == 0);
    }
    return moved;
  };
  Mat<float> xs, ys, xs2, ys2;
  s1.gather(ids, xs, ys, nullptr);
  s2.gather(ids, xs2, ys2, nullptr);
  CHECK(xs == xs2);  // same seed, same batch
  CHECK(ys == y);    // actions are never shifted
  CHECK(xs != x);
  CHECK(check_shifted(xs, 0));
  s1.gather(ids, xs, ys, nullptr);  // the next batch draws new shifts
  CHECK(check_shifted(xs, 1));
  CHECK(xs != xs2);

  LinearSystem sys(3);
  const auto states = sys.episodes(2, 5, 1, true);
  CHECK_THROWS_WITH_AS(WindowBatches<float>(states, 1, shift), doctest::Contains("needs image frames"), ConfigError);
  CHECK_THROWS_WITH_AS(WindowBatches<float>(d.unl, 1), doctest::Contains("no actions"), DataError);
}

TEST_CASE("predict_windows: image windows batch by batch give one pass's result; state results are bitwise predict()'s") {
  const test::TinyVideo d;  // d.unl: 12 episodes of 11 transitions, more than one image batch
  const WindowSampler<float> ws(d.unl, 1);
  REQUIRE(ws.size() > detail::eval_batch(d.unl));
  Mat<float> all;
  ws.gather(first_ids(ws.size()), all);
  Index calls = 0, widest = 0;
  auto summary = [&](const Mat<float>& w) {  // per column, so independent of the batch
    ++calls;
    widest = std::max(widest, w.cols());
    Mat<float> out(2, w.cols());
    out.row(0) = w.colwise().sum();
    out.row(1) = w.colwise().maxCoeff();
    return out;
  };
  const Mat<float> batched = detail::predict_windows(d.unl, 1, summary);
  CHECK(calls == 2);
  CHECK(widest == detail::eval_batch(d.unl));
  CHECK(batched == summary(all));
  Mat<float> acts;
  detail::predict_windows(d.lab, 1, summary, &acts);
  Mat<float> lab_windows, lab_actions;
  WindowSampler<float>(d.lab, 1).gather(first_ids(d.lab.num_transitions()), lab_windows, &lab_actions);
  CHECK(acts == lab_actions);

  LinearSystem sys(42);
  const auto states = sys.episodes(40, 30, 1, false);  // 1160 windows: two state batches
  Network<MlpNet<float>> net(mlp_config<float>(3 * states.obs_dim(), {32}, 3, 0.2), 1);
  Mat<float> sw;
  WindowSampler<float>(states, 1).gather(first_ids(states.num_transitions()), sw);
  const Mat<float> one_pass = predict(net, sw);
  const Mat<float> by_batch = detail::predict_windows(states, 1, [&](const Mat<float>& w) { return predict(net, w); });
  REQUIRE(by_batch.cols() == one_pass.cols());
  CHECK(std::memcmp(by_batch.data(), one_pass.data(), sizeof(float) * std::size_t(one_pass.size())) == 0);
}

TEST_CASE("DynamoPretrainer draws frame pairs per batch for an image encoder; an encoder of the wrong width is a DataError naming the data") {
  const test::TinyVideo d;
  using Enc = ImpalaEncoder<float>;
  using Net = MlpNet<float>;
  Enc::Config ec;
  ec.height = ec.width = 16;
  ec.stage_channels = {4};
  ec.blocks = 0;
  ec.out = 8;
  Network<Enc> enc(ec, 1);
  Network<Net> idm(mlp_config<float>(16, {8}, 2, 0.2), 2), fdm(mlp_config<float>(10, {8}, 8, 0.2), 3);
  DynamoPretrainer<Enc, Net, Net>::Config dc;
  dc.steps = 3;
  dc.batch_size = 4;
  dc.log.quiet = true;
  const Vec<float> before = enc.params().value_vector();  // a copy
  CHECK(std::isfinite(DynamoPretrainer<Enc, Net, Net>(enc, idm, fdm, d.unl, dc).run()));
  CHECK(enc.params().value_vector() != before);  // the CNN was trained from the frames
  Network<Net> state_enc(mlp_config<float>(8, {8}, 8, 0.2), 4);
  DynamoPretrainer<Net, Net, Net>::Config sc;
  sc.log.quiet = true;
  CHECK_THROWS_WITH_AS((DynamoPretrainer<Net, Net, Net>(state_enc, idm, fdm, d.unl, sc)),
                       doctest::Contains("the encoder reads 8 inputs, the unlabelled set holds 16x16x3 uint8 frames"), DataError);
}

namespace {
// Trains m, checks that its run-time policy takes frames and that the file reloads acting
// bitwise alike on a few frames; returns the checkpoint's metadata.
Checkpoint train_and_round_trip(TrainedPolicy& t, const test::TinyVideo& d, const std::string& m) {
  REQUIRE(t.policy);
  REQUIRE(t.policy->takes_frames());
  const std::string path = (std::filesystem::temp_directory_path() / ("clam_image_baseline_" + m + ".ckpt")).string();
  t.save(path);
  const Checkpoint ck = Checkpoint::read(path);
  const auto loaded = load_method_policy(path);
  std::filesystem::remove(path);
  REQUIRE(loaded->takes_frames());
  REQUIRE(loaded->obs_dim() == 16 * 16 * 3);
  std::vector<float> a1(2), a2(2);
  for (Index i : {Index(0), Index(3), Index(20)}) {
    const std::span<const std::uint8_t> frame(d.expert.frames().frame(i), std::size_t(16 * 16 * 3));
    t.policy->act(frame, std::span<float>(a1));
    loaded->act(frame, std::span<float>(a2));
    for (float v : a1) CHECK(std::isfinite(v));
    CHECK(std::memcmp(a1.data(), a2.data(), sizeof(float) * a1.size()) == 0);
  }
  return ck;
}
}  // namespace

TEST_CASE("vpt and dynamo on frames train with the ACT image policy family, act on a uint8 frame, and reload bitwise") {
  const test::TinyVideo d;
  {
    INFO("vpt");
    auto t = train_method(test::tiny_image_method("vpt"), d.view());
    REQUIRE(t.report.holdout_actions);
    REQUIRE(t.report.expert_actions);
    CHECK(std::isfinite(t.report.holdout_actions->r2));
    const Checkpoint ck = train_and_round_trip(t, d, "vpt");
    CHECK(ck.meta("policy.config.0.type") == "impala_encoder");
    CHECK(ck.meta("policy.config.1.type") == "act_policy_head");
  }
  {
    INFO("vpt with bounded actions: the ST-ViViT IDM ends with a tanh");
    auto c = test::tiny_image_method("vpt");
    c.sizes.tanh_actions = true;
    auto t = train_method(c, d.view());
    REQUIRE(t.report.expert_actions);
    CHECK(std::isfinite(t.report.expert_actions->mse));
    train_and_round_trip(t, d, "vpt-tanh");
  }
  {
    INFO("dynamo");
    auto t = train_method(test::tiny_image_method("dynamo"), d.view());
    const Checkpoint ck = train_and_round_trip(t, d, "dynamo");
    // The frozen IMPALA encoder (flat embedding), then the state ACT policy on the embedding.
    CHECK(ck.meta("policy.config.0.type") == "impala_encoder");
    CHECK(ck.meta("policy.config.0.tokens") == "0");
    CHECK(ck.meta("policy.config.0.out") == "16");
    CHECK(ck.meta("policy.config.1.type") == "sequential/2");
    CHECK(ck.meta("policy.config.1.0.type") == "state_tokens");
    CHECK(ck.meta("policy.config.1.0.features") == "16");
    CHECK(ck.meta("policy.config.1.1.type") == "act_policy_head");
    CHECK(ck.meta("chunk") == "5");
  }
  {
    // train_method gives image data the ACT family only; the trainer itself also composes the
    // encoder with the MLP head (library use).
    INFO("dynamo, MLP head, trainer called directly");
    auto c = test::tiny_image_method("dynamo");
    c.policy = PolicyKind::mlp;
    c.sizes.obs_dim = d.lab.obs_dim();
    c.sizes.act_dim = d.lab.act_dim();
    auto t = train_dynamo(method_info("dynamo"), c, d.view());
    const Checkpoint ck = train_and_round_trip(t, d, "dynamo-mlp");
    CHECK(ck.meta("policy.config.0.type") == "impala_encoder");
    CHECK(ck.meta("policy.config.1.type").rfind("mlp/", 0) == 0);
  }
}

TEST_CASE("VPT's ST-ViViT IDM recovers the moving square's actions from pixels (held-out R^2)") {
  test::MovingSquareVideo v{.size = 16, .square = 5, .speed = 2, .distractor = 0, .length = 12};
  Rng rng(7);
  const auto lab = v.make(40, rng), held = v.make(8, rng), expert = v.make(2, rng);
  MethodConfig c = test::tiny_image_method("vpt");
  c.vivit.dim = 32;
  c.vivit.heads = 4;
  c.vivit.ff_dim = 64;
  c.idm_steps = 700;  // about 1.4 s in Release; 300 steps reach only 0.6 - 0.9 depending on the data seed
  c.batch_size = 16;
  c.policy_lr = 1e-3;
  c.policy_steps = 1;  // the policy is not what this test measures
  const auto t0 = std::chrono::steady_clock::now();
  auto t = train_method(c, {nullptr, &lab, &expert, &held});
  const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  REQUIRE(t.report.holdout_actions);
  std::printf("vpt on 16x16x3 frames: ST-ViViT IDM held-out R^2 %.3f (%lld steps of batch %lld, %.1f s)\n", t.report.holdout_actions->r2,
              static_cast<long long>(c.idm_steps), static_cast<long long>(c.batch_size), secs);
  CHECK(t.report.holdout_actions->r2 > 0.85);  // 0.941 - 0.967 measured over data seeds 1, 2, 3, 5, 6, 7
}

TEST_CASE("DynaMo's composed run-time policies (encoder, then the state ACT policy) act without allocating") {
  const test::TinyVideo d;
  auto image = train_method(test::tiny_image_method("dynamo"), d.view());
  LinearSystem sys(42);
  const auto unl = sys.episodes(10, 20, 1, false), lab = sys.episodes(4, 20, 2, true);
  auto sc = test::tiny_image_method("dynamo");
  sc.sizes.idm_hidden = sc.sizes.fdm_hidden = {16};
  auto state = train_method(sc, {&unl, &lab, nullptr, nullptr});
  REQUIRE_FALSE(state.policy->takes_frames());
  std::vector<std::uint8_t> frame(d.expert.frames().frame(0), d.expert.frames().frame(0) + 16 * 16 * 3);
  std::vector<float> o(8, 0.5f), a(2), b(3);
  image.policy->act(std::span<const std::uint8_t>(frame), std::span<float>(a));
  state.policy->act(std::span<const float>(o), std::span<float>(b));
  const noalloc::Counts c = noalloc::guarded([&] {
    for (int k = 0; k < 12; ++k) {
      frame[static_cast<std::size_t>(k * 31) % frame.size()] ^= 0x5a;
      o[static_cast<std::size_t>(k % 8)] += 0.25f;
      image.policy->act(std::span<const std::uint8_t>(frame), std::span<float>(a));
      state.policy->act(std::span<const float>(o), std::span<float>(b));
    }
  });
  CHECK(c.news == 0);
  CHECK(c.mallocs == 0);
  CHECK(c.eigen == 0);
  CHECK(std::isfinite(a[0]));
  CHECK(std::isfinite(b[0]));
}
