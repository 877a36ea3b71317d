// The latent action model on a synthetic linear system with known actions: continuous latents
// with joint training decode actions almost perfectly; gradients of the composed passes are right;
// training resumes exactly from a checkpoint.
#include <clam/models/mlp_variant.hpp>
#include <clam/quant/fsq.hpp>
#include <clam/quant/vector_quantizer.hpp>
#include <clam/nn/gradient_check.hpp>
#include <clam/train/metrics.hpp>
#include <clam/train/stage1_trainer.hpp>
#include <doctest/doctest.h>

#include <cstdio>
#include <filesystem>

#include <clam/data/linear_system.hpp>

using namespace clam;

namespace {
MlpSizes small_sizes() {
  return {.obs_dim = 8, .act_dim = 3, .context = 1, .latent_dim = 8, .idm_hidden = {64, 64}, .fdm_hidden = {64, 64},
          .decoder_embedding = 64, .decoder_hidden = {64}};
}
template <class Lam>
double decoded_r2(Lam& lam, const TrajectoryDataset<float>& d) {
  WindowSampler<float> s(d, lam.context());
  std::vector<Index> ids(static_cast<std::size_t>(s.size()));
  for (Index i = 0; i < s.size(); ++i) ids[static_cast<std::size_t>(i)] = i;
  Mat<float> w, a, pred;
  s.gather(ids, w, &a);
  typename Lam::Cache c;
  lam.encode(w, c, Context::eval());
  lam.decode(c.z, pred, c, Context::eval());
  return regression_score(pred, a).r2;
}
}  // namespace

TEST_CASE("continuous latent + joint training decodes the true actions (R^2 >= 0.95)") {
  LinearSystem sys;
  const auto unl = sys.episodes(60, 50, 1, false);
  const auto lab = sys.episodes(20, 50, 2, true);
  const auto held = sys.episodes(10, 50, 3, true);
  MlpLatentActionModel<float> lam(mlp_clam_config<float>(small_sizes()), 0);
  Stage1Trainer<MlpLatentActionModel<float>>::Config tc;
  tc.steps = 2000;
  tc.batch_size = tc.decoder_batch_size = 64;
  tc.lam_optim.lr = 1e-3;
  tc.log.quiet = true;
  Stage1Trainer<MlpLatentActionModel<float>> tr(lam, unl, lab, tc);
  tr.run();
  const double r2 = decoded_r2(lam, held);
  std::printf("synthetic: continuous + JT decoded-action R^2 on held-out = %.4f (recon %.5f)\n", r2, tr.stats().recon);
  CHECK(r2 >= 0.95);
}

TEST_CASE("gradients of the composed reconstruction and action passes") {
  using Lam = MlpLatentActionModel<double>;
  MlpSizes s = small_sizes();
  s.idm_hidden = s.fdm_hidden = {6};
  s.decoder_embedding = 5;
  s.decoder_hidden = {5};
  s.latent_dim = 3;
  for (bool gaussian : {false, true}) {
    auto cfg = mlp_lam_config<double, Continuous>(s, typename Continuous<double>::Config{.latent_dim = 3, .gaussian = gaussian, .kl_weight = 0.1});
    Lam lam(cfg, 3);
    Rng r(4);
    Mat<double> w(lam.window_rows(), 5), a(3, 5);
    fill_uniform(w, r, -1, 1);
    fill_uniform(a, r, -1, 1);
    typename Lam::Cache c;
    // Training mode with a fixed seed per pass, so the Gaussian sample is the same every time.
    auto loss = [&](bool backward) {
      Rng rr(9);
      const Context ctx = Context::train(rr);
      if (backward) lam.zero_grad();
      double aux = 0;
      double l = backward ? lam.reconstruction_pass(w, c, ctx, 1.0, &aux) : 0;
      if (!backward) {
        lam.encode(w, c, ctx);
        lam.predict_next(w, c, ctx);
        l = MseLoss::value<double>(c.o_hat, Mat<double>(w.bottomRows(8))) + lam.quantizer().net().aux_loss(c.quant);
      } else {
        l += aux;
      }
      Rng rr2(10);
      const Context ctx2 = Context::train(rr2);
      if (backward)
        l += lam.action_pass(w, a, c, ctx2, 0.5, true);
      else {
        lam.encode(w, c, ctx2);
        Mat<double> ah;
        lam.decode(c.z, ah, c, ctx2);
        l += 0.5 * MseLoss::value<double>(ah, a);
      }
      return l;
    };
    loss(true);
    std::vector<GradProbe> probes;
    std::vector<std::vector<double>> keep;
    for (auto* ps : {&lam.idm().params(), &lam.fdm().params(), &lam.decoder().params()}) {
      keep.emplace_back(ps->grads(), ps->grads() + ps->buffer_size());
      for (const auto& e : ps->entries()) probes.push_back({e.name, ps->values() + e.offset, keep.back().data() + e.offset, e.size()});
    }
    std::string worst;
    const double err = check_probes(probes, [&] { return loss(false); }, 1e-6, 40, &worst);
    std::printf("gradcheck LatentActionModel passes (%s)  params %.2e\n", gaussian ? "gaussian latent" : "deterministic latent", err);
    INFO(worst);
    CHECK(err < 1e-6);
  }
}

TEST_CASE("stage 1 resumes exactly from a checkpoint") {
  LinearSystem sys;
  const auto unl = sys.episodes(10, 20, 5, false);
  const auto lab = sys.episodes(5, 20, 6, true);
  using Lam = MlpLatentActionModel<float>;
  Stage1Trainer<Lam>::Config tc;
  tc.steps = 40;
  tc.batch_size = tc.decoder_batch_size = 16;
  tc.warmup_steps = 10;
  tc.log.quiet = true;
  MlpSizes s = small_sizes();
  s.idm_hidden = s.fdm_hidden = {16};
  Lam a(mlp_clam_config<float>(s), 1), b(mlp_clam_config<float>(s), 1);
  Stage1Trainer<Lam> ta(a, unl, lab, tc);
  ta.run();
  const std::string path = (std::filesystem::temp_directory_path() / "clam_stage1_resume.ckpt").string();
  {
    auto half = tc;
    half.steps = 17;  // odd: resumes between a decoder step and a plain one
    Lam c(mlp_clam_config<float>(s), 1);
    Stage1Trainer<Lam> tc1(c, unl, lab, half);
    tc1.run();
    tc1.save(path);
  }
  Stage1Trainer<Lam> tb(b, unl, lab, tc);
  tb.load(path);
  CHECK(tb.step() == 17);
  tb.run();
  for (auto [pa, pb] : {std::pair{&a.idm().params(), &b.idm().params()}, {&a.fdm().params(), &b.fdm().params()},
                        {&a.decoder().params(), &b.decoder().params()}})
    CHECK(std::equal(pa->values(), pa->values() + pa->buffer_size(), pb->values()));
  std::filesystem::remove(path);
}

TEST_CASE("stage 1 with a VQ latent resumes exactly, dead-code restarts included") {
  LinearSystem sys;
  const auto unl = sys.episodes(10, 20, 5, false);
  const auto lab = sys.episodes(5, 20, 6, true);
  using Lam = MlpLatentActionModel<float, VectorQuantizer>;
  Stage1Trainer<Lam>::Config tc;
  tc.steps = 30;
  tc.batch_size = tc.decoder_batch_size = 16;
  tc.log.quiet = true;
  MlpSizes s = small_sizes();
  s.idm_hidden = s.fdm_hidden = {16};
  s.latent_dim = 5;  // odd: restarts draw an odd number of normals per code, leaving a deviate pending
  VectorQuantizer<float>::Config qc;
  qc.latent_dim = s.latent_dim;
  qc.codebook_size = 32;  // 16 columns per batch cannot keep 32 codes above 0.5: restarts every step
  qc.dead_code_threshold = 0.5;
  qc.decay = 0.8;  // unused codes fall below the threshold within a few steps
  qc.seed = 3;
  const auto cfg = mlp_lam_config<float, VectorQuantizer>(s, qc);
  Lam a(cfg, 1), b(cfg, 1);
  Stage1Trainer<Lam> ta(a, unl, lab, tc);
  ta.run();
  const std::string path = (std::filesystem::temp_directory_path() / "clam_stage1_vq_resume.ckpt").string();
  {
    auto half = tc;
    half.steps = 13;
    Lam c(cfg, 1);
    Stage1Trainer<Lam> t1(c, unl, lab, half);
    t1.run();
    t1.save(path);
  }
  Stage1Trainer<Lam> tb(b, unl, lab, tc);
  tb.load(path);
  tb.run();
  CHECK(a.quantizer().net().restarts() > 0);
  CHECK(a.quantizer().params().count() == 0);  // the EMA codebook is a buffer
  for (auto [pa, pb] : {std::pair{&a.idm().params(), &b.idm().params()}, {&a.fdm().params(), &b.fdm().params()},
                        {&a.quantizer().buffers(), &b.quantizer().buffers()}, {&a.decoder().params(), &b.decoder().params()}})
    CHECK(std::equal(pa->values(), pa->values() + pa->buffer_size(), pb->values()));
  // The buffers keep the checkpoint names they had as parameters, and the restart generator is
  // saved by the quantizer's own hook under its earlier name.
  const Checkpoint ck = Checkpoint::read(path);
  for (const char* n : {"lam.quantizer.codebook", "lam.quantizer.ema_cluster_size", "lam.quantizer.ema_embed_sum", "trainer.quantizer_rng"})
    CHECK_MESSAGE(ck.has(n), n);
  std::filesystem::remove(path);
}

namespace {
// A quantizer (identity) that counts its backward calls; NoAux also says it has no auxiliary
// gradient, the other relies on the default (it may have one).
template <class T>
struct CountingLatent : NoParameters {
  using Scalar = T;
  static constexpr bool is_discrete = false;
  struct Config {
    Index latent_dim = 0;
  };
  struct Cache {};
  explicit CountingLatent(const Config& c) : cfg(c) {}
  Index in_features() const { return cfg.latent_dim; }
  Index out_features() const { return cfg.latent_dim; }
  void forward(const Mat<T>& ze, Mat<T>& z, Cache&, const Context&) const { z = ze; }
  void backward(const Mat<T>&, const Mat<T>&, const Mat<T>& dz, Mat<T>* dze, Cache&, const Context&) {
    ++calls;
    if (dze) *dze = dz;
  }
  T aux_loss(const Cache&) const { return T(0); }
  void update(const Mat<T>&, Cache&) {}
  Config cfg;
  static inline int calls = 0;
};
template <class T>
struct CountingLatentNoAux : CountingLatent<T> {
  using CountingLatent<T>::CountingLatent;
  bool has_aux_gradient() const { return false; }
};
}  // namespace

TEST_CASE("the joint action pass back-propagates once through a quantizer without an auxiliary gradient") {
  using Net = MlpNet<double>;
  auto run = [&]<class Q>(Q*) {
    using Lam = LatentActionModel<Net, Net, Q, Net>;
    typename Lam::Config cfg;
    cfg.obs_dim = 4;
    cfg.act_dim = 2;
    cfg.context = 1;
    cfg.quant = {.latent_dim = 3};
    cfg.idm = mlp_config<double>(cfg.idm_inputs(), {8}, 3, 0.2);
    cfg.fdm = mlp_config<double>(cfg.fdm_inputs(3), {8}, 4, 0.2);
    cfg.decoder = mlp_config<double>(3, {8}, 2, 0.2);
    Lam lam(cfg, 1);
    Rng r(2);
    Mat<double> w(lam.window_rows(), 5), a(2, 5);
    fill_uniform(w, r, -1, 1);
    fill_uniform(a, r, -1, 1);
    typename Lam::Cache c;
    lam.zero_grad();
    Q::calls = 0;
    lam.action_pass(w, a, c, Context::eval(), 1.0, true);
    return std::pair{Q::calls, std::vector<double>(lam.idm().params().grads(), lam.idm().params().grads() + lam.idm().params().buffer_size())};
  };
  const auto [slow_calls, slow_grad] = run((CountingLatent<double>*)nullptr);
  const auto [fast_calls, fast_grad] = run((CountingLatentNoAux<double>*)nullptr);
  CHECK(slow_calls == 2);  // the default: backward with a zero upstream gradient is subtracted
  CHECK(fast_calls == 1);
  CHECK(slow_grad == fast_grad);  // and both give the action term's gradient exactly
  CHECK_FALSE(quantizer_has_aux_gradient(Continuous<float>({.latent_dim = 2})));
  CHECK(quantizer_has_aux_gradient(Continuous<float>({.latent_dim = 2, .gaussian = true, .kl_weight = 0.1})));
  CHECK_FALSE(quantizer_has_aux_gradient(Fsq<float>({.levels = {3, 3}})));
  CHECK(quantizer_has_aux_gradient(VectorQuantizer<float>({.latent_dim = 2})));
  CHECK_FALSE(quantizer_has_aux_gradient(VectorQuantizer<float>({.latent_dim = 2, .commitment = 0.0})));
}

TEST_CASE("configuration errors name the mismatch") {
  auto cfg = mlp_clam_config<float>(small_sizes());
  cfg.fdm.in += 1;
  CHECK_THROWS_WITH_AS(MlpLatentActionModel<float>(cfg, 0), doctest::Contains("FDM takes"), ConfigError);
  LinearSystem sys;
  const auto unl = sys.episodes(2, 10, 1, false);
  const auto lab = sys.episodes(2, 10, 2, true);
  MlpLatentActionModel<float> lam(mlp_clam_config<float>(small_sizes()));
  Stage1Trainer<MlpLatentActionModel<float>>::Config tc;
  tc.decoder_every = 0;
  CHECK_THROWS_WITH_AS(Stage1Trainer<MlpLatentActionModel<float>>(lam, unl, lab, tc), doctest::Contains("decoder_every"), ConfigError);
}
