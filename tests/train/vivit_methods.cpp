// The image methods of the registry (clam-vivit: continuous latent + joint training on the
// ST-ViViT backbone; lapo-vivit: VQ latent, decoder trained afterwards) train end to end on a
// tiny synthetic video, and clam-annotate's loader rebuilds the saved ST-ViViT model from
// lam.ckpt alone (ConfigIO, io/st_vivit_config_io.hpp): same latents and actions, the stored
// configuration field by field, a broken stored value refused by name. An image method given
// states, and a state method given frames, are named errors.
#include <clam/data/linear_system.hpp>
#include <clam/train/methods.hpp>
#include <doctest/doctest.h>

#include <cstring>
#include <filesystem>
#include <numeric>

#include "support/tiny_image_methods.hpp"

using namespace clam;

namespace {
using Video = test::TinyVideo;  // support/tiny_image_methods.hpp, shared with image_baselines.cpp
MethodConfig tiny(const std::string& m) { return test::tiny_image_method(m); }
}  // namespace

TEST_CASE("clam-vivit and lapo-vivit: ST-ViViT backbone in the registry, lam.ckpt round trip") {
  CHECK(method_info("clam-vivit").props.backbone == Backbone::st_vivit);
  CHECK(method_info("clam-vivit").props.joint);
  CHECK_FALSE(method_info("clam-vivit").props.quantised());
  CHECK(method_info("lapo-vivit").props.backbone == Backbone::st_vivit);
  CHECK(method_info("lapo-vivit").props.quantised());
  CHECK_FALSE(method_info("lapo-vivit").props.joint);
  const Video d;
  for (const char* m : {"clam-vivit", "lapo-vivit"}) {
    INFO(m);
    auto t = train_method(tiny(m), d.view());
    REQUIRE(t.save_model);
    REQUIRE(t.report.expert_actions);
    // The run-time policy (ACT image policy on uint8 frames, MLP decoder) round-trips through its
    // file and acts bitwise alike.
    const std::string ppath = (std::filesystem::temp_directory_path() / (std::string("clam_vivit_policy_") + m + ".ckpt")).string();
    t.save(ppath);
    auto loaded = load_method_policy(ppath);
    std::filesystem::remove(ppath);
    REQUIRE(loaded->obs_dim() == 16 * 16 * 3);
    REQUIRE(loaded->takes_frames());
    std::vector<float> a1(2), a2(2);
    const std::span<const std::uint8_t> frame(d.expert.frames().frame(3), std::size_t(16 * 16 * 3));
    t.policy->act(frame, std::span<float>(a1));
    loaded->act(frame, std::span<float>(a2));
    for (float v : a1) CHECK(std::isfinite(v));
    CHECK(std::memcmp(a1.data(), a2.data(), sizeof(float) * a1.size()) == 0);
    const std::string path = (std::filesystem::temp_directory_path() / (std::string("clam_vivit_") + m + ".ckpt")).string();
    t.save_model(path);
    const auto annot = load_latent_annotator(path);
    CHECK(annot->variant() == "st_vivit");
    CHECK(annot->quantizer() == (std::string(m) == "lapo-vivit" ? "vq" : "continuous"));
    CHECK(annot->obs_dim() == 16 * 16 * 3);
    Mat<float> z, a;
    annot->annotate(d.expert, z, a);
    CHECK(z.cols() == d.expert.num_transitions());
    // The reloaded IDM + decoder score the expert set as the trained model did.
    WindowSampler<float> ws(d.expert, 1);
    std::vector<Index> ids(static_cast<std::size_t>(ws.size()));
    std::iota(ids.begin(), ids.end(), Index(0));
    Mat<float> w, truth;
    ws.gather(ids, w, &truth);
    CHECK(regression_score(a, truth).r2 == doctest::Approx(t.report.expert_actions->r2).epsilon(1e-5));
    // The stored configuration, field by field.
    const Checkpoint ck = Checkpoint::read(path);
    CHECK(ck.meta("lam.config.idm.type") == "st_vivit_idm");
    CHECK(ck.meta("lam.config.fdm.type") == "st_vivit_fdm");
    CHECK(ck.meta("lam.config.idm.height") == "16");
    CHECK(ck.meta("lam.config.idm.patch") == "8");
    CHECK(ck.meta("lam.config.fdm.dim") == "16");
    CHECK(ck.meta("sizes.type") == "st_vivit_sizes");
    CHECK(ck.meta("sizes.shared.latent_dim") == "4");
    auto rewrite = [&](const std::string& key, const std::string& value) {
      Checkpoint bad = Checkpoint::read(path);
      bad.set_meta(key, value);
      const std::string p2 = path + ".bad";
      bad.write(p2);
      return p2;
    };
    CHECK_THROWS_WITH_AS(load_latent_annotator(rewrite("lam.config.idm.patch", "x")), doctest::Contains("lam.config.idm.patch"),
                         CheckpointError);
    CHECK_THROWS_WITH_AS(load_latent_annotator(rewrite("lam.config.fdm.patch", "7")), doctest::Contains("patch size 7 must divide"),
                         CheckpointError);  // 16 is not a multiple of 7
    CHECK_THROWS_WITH_AS(load_latent_annotator(rewrite("lam.config.idm.type", "transformer_idm")), doctest::Contains("expected st_vivit_idm"),
                         CheckpointError);
    std::filesystem::remove(path + ".bad");
    std::filesystem::remove(path);
  }
}

TEST_CASE("the annotator converts frames with the model's channel normalisation, whatever the data's; mismatched data is refused by name") {
  // Train on frames normalised per channel (statistics of D_unlabeled, as fit_obs records them).
  Video d;
  std::vector<double> mean, sd;
  d.unl.frames().channel_statistics(mean, sd);
  for (auto* s : {&d.unl, &d.lab, &d.held, &d.expert}) s->frames().set_channel_normalization(mean, sd);
  auto t = train_method(tiny("clam-vivit"), d.view());
  REQUIRE(t.report.expert_actions);
  const std::string path = (std::filesystem::temp_directory_path() / "clam_vivit_channel_norm.ckpt").string();
  t.save_model(path);
  const auto annot = load_latent_annotator(path);
  std::filesystem::remove(path);
  CHECK(annot->frame_shape() == FrameShape{16, 16, 3});
  // The same frames as loaded from disk (plain u / 255), and with some other normalisation.
  TrajectoryDataset<float> raw = d.expert, other = d.expert;
  raw.frames().clear_channel_normalization();
  other.frames().set_channel_normalization({0.1, 0.2, 0.3}, {2, 3, 4});
  Mat<float> z, a, z_raw, a_raw, z_other, a_other;
  annot->annotate(d.expert, z, a);
  annot->annotate(raw, z_raw, a_raw);
  annot->annotate(other, z_other, a_other);
  CHECK(z_raw == z);
  CHECK(z_other == z);
  CHECK(a_raw == a);
  // ... and the decoded actions score as the trained model's did in-process.
  WindowSampler<float> ws(d.expert, 1);
  std::vector<Index> ids(static_cast<std::size_t>(ws.size()));
  std::iota(ids.begin(), ids.end(), Index(0));
  Mat<float> w, truth;
  ws.gather(ids, w, &truth);
  CHECK(regression_score(a_raw, truth).r2 == doctest::Approx(t.report.expert_actions->r2).epsilon(1e-5));
  // Data the model does not read: state vectors (even of H*W*C features), frames of another
  // shape with the same H*W*C.
  TrajectoryDataset<float> states({16 * 16 * 3}, 0);
  states.add_episode(Mat<float>::Zero(16 * 16 * 3, 4));
  CHECK_THROWS_WITH_AS(annot->annotate(states, z, a), doctest::Contains("768 state features, but the model reads 16x16x3 uint8 frames"),
                       DataError);
  TrajectoryDataset<float> tall({32, 8, 3}, 0);
  tall.add_episode_frames(FrameMat::Zero(32 * 8 * 3, 4));
  CHECK_THROWS_WITH_AS(annot->annotate(tall, z, a), doctest::Contains("32x8x3 uint8 frames, but the model reads 16x16x3"), DataError);
}

TEST_CASE("lapa-vivit: LAPA's recipe on the ST-ViViT backbone with the ACT image policy; its file acts bitwise alike") {
  const MethodInfo& info = method_info("lapa-vivit");
  CHECK(info.props.backbone == Backbone::st_vivit);
  CHECK(info.props.quantised());
  CHECK_FALSE(info.props.joint);
  CHECK_FALSE(info.props.saves_lam);  // LAPA's result is the fine-tuned policy; its LAM is not a product
  CHECK((info.train == method_info("lapa").train));
  const Video d;
  auto t = train_method(tiny("lapa-vivit"), d.view());
  REQUIRE(t.policy);
  CHECK_FALSE(t.save_model);
  REQUIRE(t.policy->takes_frames());
  const std::string path = (std::filesystem::temp_directory_path() / "clam_lapa_vivit_policy.ckpt").string();
  t.save(path);
  const Checkpoint ck = Checkpoint::read(path);
  CHECK(ck.meta("has_decoder") == "0");  // a direct policy o -> a, as LAPA's is
  CHECK(ck.meta("policy.config.0.type") == "impala_encoder");
  CHECK(ck.meta("frame_height") == "16");
  auto loaded = load_method_policy(path);
  std::filesystem::remove(path);
  REQUIRE(loaded->takes_frames());
  std::vector<float> a1(2), a2(2);
  for (Index i : {0, 5, 17}) {
    const std::span<const std::uint8_t> frame(d.expert.frames().frame(i), std::size_t(16 * 16 * 3));
    t.policy->act(frame, std::span<float>(a1));
    loaded->act(frame, std::span<float>(a2));
    for (float v : a1) CHECK(std::isfinite(v));
    CHECK(std::memcmp(a1.data(), a2.data(), sizeof(float) * a1.size()) == 0);
  }
  // The same seed trains the same policy.
  auto again = train_method(tiny("lapa-vivit"), d.view());
  const std::span<const std::uint8_t> frame(d.expert.frames().frame(9), std::size_t(16 * 16 * 3));
  t.policy->act(frame, std::span<float>(a1));
  again.policy->act(frame, std::span<float>(a2));
  CHECK(std::memcmp(a1.data(), a2.data(), sizeof(float) * a1.size()) == 0);
}

TEST_CASE("image methods refuse state data and state methods refuse frames, by name") {
  const Video d;
  LinearSystem sys{1};
  const auto unl = sys.episodes(4, 10, 1, false), lab = sys.episodes(4, 10, 2, true), ex = sys.episodes(2, 10, 3, true, true);
  CHECK_THROWS_WITH_AS(train_method(tiny("clam-vivit"), MethodData{&unl, &lab, &ex, nullptr}),
                       doctest::Contains("clam-vivit: the ST-ViViT backbone needs image frames"), DataError);
  CHECK_THROWS_WITH_AS(train_method(tiny("lapa-vivit"), MethodData{&unl, &lab, &ex, nullptr}),
                       doctest::Contains("lapa-vivit: the ST-ViViT backbone needs image frames"), DataError);
  CHECK_THROWS_WITH_AS(train_method(tiny("clam-mlp"), d.view()), doctest::Contains("16x16x3 uint8 frames"), DataError);
}
