// Every method trains end to end on the synthetic linear system (tiny budgets), and the paper's
// ablation holds: with the same budget, the vector-quantised latent without joint training
// decodes actions clearly worse than the continuous latent with joint training.
#include <clam/data/linear_system.hpp>
#include <clam/train/methods.hpp>
#include <doctest/doctest.h>

#include <cstdio>
#include <cstring>
#include <filesystem>
#include <numeric>

using namespace clam;

namespace {
struct Data {
  LinearSystem sys{42};
  TrajectoryDataset<float> unl = sys.episodes(80, 40, 1, false), lab = sys.episodes(20, 40, 2, true),
                           held = sys.episodes(5, 40, 3, true), expert = sys.episodes(10, 40, 4, true, true);
  MethodData view() const { return {&unl, &lab, &expert, &held}; }
};
MethodConfig small(const std::string& m, std::int64_t lam_steps = 300) {
  MethodConfig c;
  c.method = m;
  c.sizes.latent_dim = 8;
  c.sizes.idm_hidden = c.sizes.fdm_hidden = {64, 64};
  c.sizes.decoder_embedding = c.sizes.policy_embedding = 64;
  c.sizes.decoder_hidden = {64};
  c.sizes.policy_hidden = {64};
  c.transformer.dim = 32;
  c.transformer.heads = 4;
  c.transformer.ff_dim = 64;
  c.transformer.encoder_layers = c.transformer.decoder_layers = 1;
  c.transformer.dropout = 0.0;
  c.lam_steps = lam_steps;
  c.idm_steps = c.policy_steps = 200;
  c.batch_size = 64;
  c.lam_lr = 1e-3;
  c.log.quiet = true;
  return c;
}
}  // namespace

// Loads any run-time policy train_method writes: latent (with a decoder), direct, or DynaMo's
// encoder + head.
std::unique_ptr<ActionPolicy<float>> load_any_policy(const std::string& path) {
  using Net = MlpNet<float>;
  const Checkpoint ck = Checkpoint::read(path);
  if (ck.meta("has_decoder") == "1") return std::make_unique<RuntimePolicy<Net, Net>>(RuntimePolicy<Net, Net>::load(path));
  if (ck.meta("policy.config.type").rfind("sequential/", 0) == 0)
    return std::make_unique<RuntimePolicy<Sequential<Net, Net>>>(RuntimePolicy<Sequential<Net, Net>>::load(path));
  return std::make_unique<RuntimePolicy<Net>>(RuntimePolicy<Net>::load(path));
}

TEST_CASE("every method trains and its run-time policy acts and round-trips through a file") {
  const Data d;
  Normalizer<float> unlabeled_stats;
  unlabeled_stats.fit(d.unl.observations());
  for (const auto& info : method_list()) {
    INFO(info.name);
    if (info.props.uses_lam() && info.props.backbone == Backbone::st_vivit) continue;  // image data: tests/train/vivit_methods.cpp
    auto t = train_method(small(info.name, 200), d.view());
    REQUIRE(t.policy);
    CHECK(t.report.method == info.name);
    const std::string path = (std::filesystem::temp_directory_path() / ("clam_method_" + info.name + ".ckpt")).string();
    t.save(path);
    const auto loaded = load_any_policy(path);
    REQUIRE(loaded->obs_dim() == 8);
    REQUIRE(loaded->act_dim() == 3);
    // Equal conditions: every method z-scores observations with D_unlabeled's statistics (the
    // supervised baselines too, not their own training set's), and stores them in its policy.
    {
      const Checkpoint ck = Checkpoint::read(path);
      Normalizer<float> stored;
      stored.load(ck, "obs_norm.", 8);
      CHECK(stored.mean() == unlabeled_stats.mean());
      CHECK(stored.stddev() == unlabeled_stats.stddev());
    }
    std::filesystem::remove(path);
    // The loaded policy acts bitwise like the trained one, observation after observation.
    Rng r(5);
    std::vector<float> o(8), a(3), b(3);
    for (int k = 0; k < 6; ++k) {
      for (auto& v : o) v = float(r.normal(0, 2));
      t.policy->act(o, a);
      loaded->act(o, b);
      for (float v : a) CHECK(std::isfinite(v));
      CHECK(std::memcmp(a.data(), b.data(), sizeof(float) * a.size()) == 0);
    }
    CHECK(bool(t.save_model) == info.props.saves_lam);
  }
  CHECK_THROWS_WITH_AS(method_info("no-such-method"), doctest::Contains("known: bc"), ConfigError);
}

TEST_CASE("the registry's properties describe what each method needs and does") {
  const Data d;
  for (const auto& info : method_list()) {
    INFO(info.name);
    CHECK(bool(info.train));
    CHECK_FALSE(info.description.empty());
    // A LAM is trained on D_unlabeled with D_labeled's actions, and its latents label D_expert.
    if (info.props.uses_lam()) CHECK((info.props.needs_unlabeled && info.props.needs_labeled && info.props.needs_expert));
    CHECK(info.props.saves_lam <= info.props.uses_lam());
  }
  CHECK(method_info("clam-mlp").props.joint);
  CHECK_FALSE(method_info("lapo").props.joint);
  CHECK(method_info("lapo").props.quantised());
  CHECK(method_info("clam-transformer").props.backbone == Backbone::transformer);
  CHECK(method_info("bc-expert").props.needs_expert_actions);
  // A method refuses data its properties say it needs, naming it.
  MethodData no_unlabeled = d.view();
  no_unlabeled.unlabeled = nullptr;
  CHECK_THROWS_WITH_AS(train_method(small("clam-mlp"), no_unlabeled), doctest::Contains("clam-mlp: needs the unlabelled data set"), ConfigError);
  const auto unlabelled_expert = d.expert.without_actions();
  MethodData no_expert_actions = d.view();
  no_expert_actions.expert = &unlabelled_expert;
  CHECK_THROWS_WITH_AS(train_method(small("bc-expert"), no_expert_actions), doctest::Contains("WITH actions"), ConfigError);
}

TEST_CASE("ablation: continuous + joint training beats VQ without joint training (same budget)") {
  const Data d;
  auto cont = train_method(small("clam-mlp", 1500), d.view());
  auto lapo = train_method(small("lapo", 1500), d.view());
  const double rc = cont.report.expert_actions->r2, rl = lapo.report.expert_actions->r2;
  std::printf("synthetic expert-set decoded R^2: continuous+JT %.3f, VQ no-JT %.3f (held-out labelled %.3f vs %.3f)\n", rc, rl,
              cont.report.holdout_actions->r2, lapo.report.holdout_actions->r2);
  CHECK(rc >= 0.9);
  CHECK(rc - rl >= 0.2);
}

TEST_CASE("clam-annotate's loader rebuilds the model that clam-train saved, for every variant and quantizer") {
  const Data d;
  for (const char* m : {"clam-mlp", "clam-transformer", "lapo"}) {
    INFO(m);
    auto t = train_method(small(m, 100), d.view());
    REQUIRE(t.save_model);
    const std::string path = (std::filesystem::temp_directory_path() / (std::string("clam_lam_annot_") + m + ".ckpt")).string();
    t.save_model(path);
    auto annot = load_latent_annotator(path);
    CHECK(annot->variant() == (std::string(m) == "clam-transformer" ? "transformer" : "mlp"));
    CHECK(annot->quantizer() == (std::string(m) == "lapo" ? "vq" : "continuous"));  // each quantizer under its own name
    Mat<float> z, a;
    annot->annotate(d.expert, z, a);
    CHECK(z.rows() == 8);
    CHECK(z.cols() == d.expert.num_transitions());
    REQUIRE(a.rows() == 3);
    // The reloaded IDM + decoder decode the expert set's actions as well as the trained model did.
    WindowSampler<float> ws(d.expert, 1);
    std::vector<Index> ids(static_cast<std::size_t>(ws.size()));
    std::iota(ids.begin(), ids.end(), Index(0));
    Mat<float> w, truth;
    ws.gather(ids, w, &truth);
    CHECK(regression_score(a, truth).r2 == doctest::Approx(t.report.expert_actions->r2).epsilon(1e-5));
    std::filesystem::remove(path);
    // A state model reads no frames, and refuses them by name (even frames of 8 values).
    CHECK(annot->frame_shape() == FrameShape{});
    TrajectoryDataset<float> frames({2, 2, 2}, 0);
    frames.add_episode_frames(FrameMat::Zero(8, 4));
    CHECK_THROWS_WITH_AS(annot->annotate(frames, z, a), doctest::Contains("2x2x2 uint8 frames, but the model reads 8 state features"),
                         DataError);
  }
}

TEST_CASE("lam.ckpt: an FSQ model round-trips; unknown or broken metadata is a CheckpointError naming it") {
  using Annot = LamAnnotator<LamVariant<Backbone::mlp>, Fsq>;
  MlpSizes s{.obs_dim = 8, .act_dim = 3, .context = 1, .latent_dim = 3, .idm_hidden = {16}, .fdm_hidden = {16}, .decoder_embedding = 8,
             .decoder_hidden = {8}};
  const Fsq<float>::Config qc{.levels = {5, 4, 3}};
  auto lam = std::make_shared<Annot::Lam>(mlp_lam_config<float, Fsq>(s, qc), 4);
  const Data d;
  Normalizer<float> on, an;
  on.fit(d.unl.observations());
  an.fit(d.lab.actions());
  const Annot original(lam, s, on, an, true);
  const std::string path = (std::filesystem::temp_directory_path() / "clam_lam_fsq.ckpt").string();
  original.save(path, "custom-fsq");
  const auto loaded = load_latent_annotator(path);
  CHECK(loaded->quantizer() == "fsq");
  Mat<float> z1, a1, z2, a2;
  original.annotate(d.expert, z1, a1);
  loaded->annotate(d.expert, z2, a2);
  CHECK(z1 == z2);
  CHECK(a1 == a2);
  // The stored configuration is the one of the model, field by field.
  Checkpoint ck = Checkpoint::read(path);
  CHECK(ck.meta("lam.config.quantizer.levels") == "5,4,3");
  CHECK(ck.meta("lam.config.idm.hidden") == "16");
  CHECK(ck.meta("sizes.latent_dim") == "3");
  auto rewrite = [&](const std::string& key, const std::string& value) {
    Checkpoint bad = Checkpoint::read(path);
    bad.set_meta(key, value);
    const std::string p2 = path + ".bad";
    bad.write(p2);
    return p2;
  };
  CHECK_THROWS_WITH_AS(load_latent_annotator(rewrite("variant", "vivit")), doctest::Contains("unknown latent action model variant 'vivit'"),
                       CheckpointError);
  CHECK_THROWS_WITH_AS(load_latent_annotator(rewrite("quantizer", "rvq")), doctest::Contains("unknown quantizer 'rvq'"), CheckpointError);
  CHECK_THROWS_WITH_AS(load_latent_annotator(rewrite("lam.config.idm.hidden", "16,x")), doctest::Contains("lam.config.idm.hidden"),
                       CheckpointError);
  CHECK_THROWS_WITH_AS(load_latent_annotator(rewrite("lam.config.obs_dim", "99999999999")), doctest::Contains("lam.config.obs_dim"),
                       CheckpointError);
  CHECK_THROWS_WITH_AS(load_latent_annotator(rewrite("lam.config.fdm.out", "7")), doctest::Contains("'lam.fdm."), CheckpointError);
  CHECK_THROWS_WITH_AS(load_latent_annotator(rewrite("lam.config.obs_dim", "7")), doctest::Contains("inconsistent latent action model"),
                       CheckpointError);
  // Widths a file cannot back are refused before anything of that size is allocated.
  CHECK_THROWS_WITH_AS(load_latent_annotator(rewrite("lam.config.idm.hidden", "16777216,16777216")),
                       doctest::Contains("lam.idm.0.weight' has shape"), CheckpointError);
  std::filesystem::remove(path);
  std::filesystem::remove(path + ".bad");
}

TEST_CASE("regression_score: uniform and variance-weighted R^2 against hand-computed values") {
  Mat<double> target(2, 4), pred(2, 4);
  target << 0, 1, 2, 3,  //
      1, 1, 1, 1.001;    // a dimension that barely varies (SST 7.5e-7)
  pred << 0, 1, 2, 4,    // SSE 1, SST 5: R^2 0.8
      1, 1, 1, 1;        // SSE 1e-6: R^2 -1/3
  const auto s = regression_score(pred, target);
  CHECK(s.r2 == doctest::Approx((0.8 + (1.0 - 1e-6 / 7.5e-7)) / 2).epsilon(1e-9));
  CHECK(s.r2_weighted == doctest::Approx(1.0 - (1.0 + 1e-6) / (5.0 + 7.5e-7)).epsilon(1e-9));
  CHECK(s.mse == doctest::Approx((1.0 + 1e-6) / 8).epsilon(1e-9));
  CHECK_THROWS_AS(regression_score(pred, Mat<double>(2, 3)), ShapeError);
}

TEST_CASE("action chunks are a latent-policy option: direct-action methods ignore them, CLAM executes them") {
  const Data d;
  for (const char* m : {"bc", "vpt", "lapa", "clam-mlp"}) {
    INFO(m);
    auto c = small(m, 100);
    c.sizes.chunk = 3;
    auto t = train_method(c, d.view());
    std::vector<float> o(8, 0.3f), a(3);
    for (int k = 0; k < 4; ++k) {
      t.policy->act(o, a);
      for (float v : a) CHECK(std::isfinite(v));
    }
  }
}
