// The Transformer variant of CLAM: gradients of the IDM and FDM layers and of the composed latent
// action model passes (central differences, double); checkpoint round trip; joint training on the
// synthetic linear system decodes the true actions; configuration errors name the field.
#include "support/gradcheck.hpp"

#include <clam/data/linear_system.hpp>
#include <clam/models/transformer_variant.hpp>
#include <clam/nn/gradient_check.hpp>
#include <clam/train/metrics.hpp>
#include <clam/train/stage1_trainer.hpp>
#include <clam/train/stage2.hpp>
#include <doctest/doctest.h>

#include <chrono>
#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <type_traits>

using namespace clam;
using M = Mat<double>;

namespace {
using gradcheck::perturb_norms;
using gradcheck::random_input;
using gradcheck::report;

// Tiny sizes for the gradient checks: obs 3, H = 1, dim 8, 2 heads, ff 12, 2 layers.
TransformerSizes tiny_sizes() {
  TransformerSizes s = TransformerSizes::small(3, 2);
  s.shared.latent_dim = 4;
  s.dim = 8;
  s.heads = 2;
  s.ff_dim = 12;
  s.encoder_layers = s.decoder_layers = 2;
  s.shared.decoder_embedding = 5;
  s.shared.decoder_hidden = {5};
  return s;
}

template <class Lam>
double decoded_r2(Lam& lam, const TrajectoryDataset<float>& d, bool shuffle_next = false) {
  WindowSampler<float> s(d, lam.context());
  std::vector<Index> ids(static_cast<std::size_t>(s.size()));
  for (Index i = 0; i < s.size(); ++i) ids[static_cast<std::size_t>(i)] = i;
  Mat<float> w, a, pred;
  s.gather(ids, w, &a);
  if (shuffle_next) {
    // Replace o_{t+1} by another window's (a fixed derangement): an IDM that reads the
    // transition must lose the action; one that ignores o_{t+1} would not notice.
    const Index n = w.cols(), od = lam.obs_dim();
    const Mat<float> next = w.bottomRows(od);
    for (Index j = 0; j < n; ++j) w.bottomRows(od).col(j) = next.col((j * 7 + 13) % n == j ? (j + 1) % n : (j * 7 + 13) % n);
  }
  typename Lam::Cache c;
  lam.encode(w, c, Context::eval());
  lam.decode(c.z, pred, c, Context::eval());
  return regression_score(pred, a).r2;
}
}  // namespace

TEST_CASE("FrameTokens gradients and token layout") {
  using F = FrameTokens<double>;
  for (Index cls : {0, 2}) {
    Network<F> net(F::Config{.frame_dim = 3, .frames = 4, .dim = 5, .cls = cls}, 3);
    report(cls ? "FrameTokens 4 frames + 2 cls" : "FrameTokens 4 frames", check_layer(net, random_input(12, 3, 1)));
  }
  // Token b*L + t of the output is embed(frame t of column b) + pos[t].
  Network<F> net(F::Config{.frame_dim = 3, .frames = 4, .dim = 5, .cls = 1}, 3);
  const M x = random_input(12, 2, 2);
  M y;
  typename F::Cache c;
  net.forward(x, y, c, Context::eval());
  REQUIRE(y.rows() == 5);
  REQUIRE(y.cols() == 10);
  const auto& p = net.params();
  const Eigen::Map<const M> W(p.values() + p.find("embed.weight")->offset, 5, 3);
  const Eigen::Map<const M> bias(p.values() + p.find("embed.bias")->offset, 5, 1);
  const Eigen::Map<const M> pos(p.values() + p.find("pos_embedding")->offset, 5, 5);
  const Eigen::Map<const M> cls(p.values() + p.find("cls_token")->offset, 5, 1);
  for (Index b = 0; b < 2; ++b) {
    for (Index t = 0; t < 4; ++t) CHECK((y.col(b * 5 + t) - (W * x.col(b).segment(t * 3, 3) + bias + pos.col(t))).norm() < 1e-12);
    CHECK((y.col(b * 5 + 4) - (cls + pos.col(4))).norm() < 1e-12);
  }
}

TEST_CASE("gradients: TransformerIdm and TransformerFdm layers") {
  const TransformerSizes s = tiny_sizes();
  const Index B = 3;
  GradCheckOptions eval, train;
  train.training = true;
  for (bool token : {true, false}) {
    for (double dropout : {0.0, 0.1}) {
      TransformerSizes sd = s;
      sd.dropout = dropout;
      sd.idm_cls_token = sd.fdm_query_token = token;
      const std::string tag = std::string(token ? "cls/query token" : "last token") + (dropout > 0 ? ", dropout 0.1" : ", dropout 0");
      {
        Network<TransformerIdm<double>> idm(transformer_idm_config<double>(sd, 4), 11);
        perturb_norms(idm);
        const M x = random_input(idm.in_features(), B, 12);
        report("TransformerIdm eval (" + tag + ")", check_layer(idm, x, eval));
        report("TransformerIdm train (" + tag + ")", check_layer(idm, x, train));
      }
      {
        Network<TransformerFdm<double>> fdm(transformer_fdm_config<double>(sd, 4), 13);
        perturb_norms(fdm);
        const M x = random_input(fdm.in_features(), B, 14);
        report("TransformerFdm eval (" + tag + ")", check_layer(fdm, x, eval));
        report("TransformerFdm train (" + tag + ")", check_layer(fdm, x, train));
      }
    }
  }
}

TEST_CASE("gradients of the composed Transformer LAM reconstruction and action passes") {
  using Lam = TransformerLatentActionModel<double>;
  for (double dropout : {0.0, 0.1}) {
    TransformerSizes s = tiny_sizes();
    s.dropout = dropout;
    Lam lam(transformer_clam_config<double>(s), 3);
    perturb_norms(lam.idm());
    perturb_norms(lam.fdm());
    const Index B = 5;
    M w = random_input(lam.window_rows(), B, 4), a = random_input(s.shared.act_dim, B, 5);
    typename Lam::Cache c;
    // Training mode with a fixed seed per pass, so dropout masks are the same in every evaluation.
    auto loss = [&](bool backward) {
      Rng rr(9);
      const Context ctx = Context::train(rr);
      double l = 0;
      if (backward) {
        lam.zero_grad();
        l = lam.reconstruction_pass(w, c, ctx, 1.0);
      } else {
        lam.encode(w, c, ctx);
        lam.predict_next(w, c, ctx);
        l = MseLoss::value<double>(c.o_hat, M(w.bottomRows(s.shared.obs_dim)));
      }
      Rng rr2(10);
      const Context ctx2 = Context::train(rr2);
      if (backward) {
        l += lam.action_pass(w, a, c, ctx2, 0.5, true);
      } else {
        lam.encode(w, c, ctx2);
        M ah;
        lam.decode(c.z, ah, c, ctx2);
        l += 0.5 * MseLoss::value<double>(ah, a);
      }
      return l;
    };
    loss(true);
    std::vector<GradProbe> probes;
    std::vector<std::vector<double>> keep;
    keep.reserve(3);
    for (auto* ps : {&lam.idm().params(), &lam.fdm().params(), &lam.decoder().params()}) {
      keep.emplace_back(ps->grads(), ps->grads() + ps->buffer_size());
      for (const auto& e : ps->entries()) probes.push_back({e.name, ps->values() + e.offset, keep.back().data() + e.offset, e.size()});
    }
    std::string worst;
    const double err = check_probes(probes, [&] { return loss(false); }, 1e-6, 24, &worst);
    std::printf("gradcheck TransformerLatentActionModel passes (dropout %.1f)  params %.2e\n", dropout, err);
    INFO(worst);
    CHECK(err < 1e-6);
  }
}

TEST_CASE("parameter names are PyTorch-style") {
  TransformerLatentActionModel<float> lam(transformer_clam_config<float>(tiny_sizes()), 0);
  for (const char* n : {"embed.weight", "embed.bias", "cls_token", "pos_embedding", "encoder.layers.0.self_attn.in_proj_weight",
                        "encoder.layers.1.linear2.bias", "encoder.layers.1.norm2.weight", "head.weight"})
    CHECK_MESSAGE(lam.idm().params().find(n) != nullptr, n);
  for (const char* n : {"embed.weight", "cls_token", "pos_embedding", "latent_embed.weight", "decoder.layers.0.multihead_attn.in_proj_weight",
                        "decoder.layers.1.self_attn.out_proj.weight", "decoder.layers.1.norm3.bias", "head.bias"})
    CHECK_MESSAGE(lam.fdm().params().find(n) != nullptr, n);
  CHECK(lam.idm().params().find("encoder.layers.2.linear1.weight") == nullptr);
  // The stage-2 latent policy reuses the MLP variant's configuration.
  const TransformerSizes s = tiny_sizes();
  const auto pc = mlp_policy_config<float>(s.shared, s.shared.latent_dim);
  CHECK(pc.in == s.shared.obs_dim);
  CHECK(pc.out == s.shared.latent_dim);
}

TEST_CASE("Transformer LAM checkpoint round trip is bitwise") {
  using Lam = TransformerLatentActionModel<float>;
  const TransformerSizes s = TransformerSizes::small(8, 3);
  Lam a(transformer_clam_config<float>(s), 1), b(transformer_clam_config<float>(s), 2);
  const std::string path = (std::filesystem::temp_directory_path() / "clam_transformer_lam.ckpt").string();
  {
    Checkpoint ck;
    a.save(ck);
    ck.write(path);
  }
  b.load(Checkpoint::read(path));
  std::filesystem::remove(path);
  for (auto [pa, pb] : {std::pair{&a.idm().params(), &b.idm().params()}, {&a.fdm().params(), &b.fdm().params()},
                        {&a.quantizer().params(), &b.quantizer().params()}, {&a.decoder().params(), &b.decoder().params()}}) {
    REQUIRE(pa->buffer_size() == pb->buffer_size());
    CHECK(std::equal(pa->values(), pa->values() + pa->buffer_size(), pb->values()));
  }
  Rng r(3);
  Mat<float> w(a.window_rows(), 7);
  fill_uniform(w, r, -1, 1);
  typename Lam::Cache ca, cb;
  a.encode(w, ca, Context::eval());
  a.predict_next(w, ca, Context::eval());
  b.encode(w, cb, Context::eval());
  b.predict_next(w, cb, Context::eval());
  CHECK(ca.z == cb.z);
  CHECK(ca.o_hat == cb.o_hat);
  // A model of other sizes refuses the checkpoint and stays as it was.
  TransformerSizes s2 = s;
  s2.dim = 16;
  Lam c(transformer_clam_config<float>(s2), 1);
  Checkpoint ck;
  a.save(ck);
  const std::vector<float> before(c.idm().params().values(), c.idm().params().values() + c.idm().params().buffer_size());
  CHECK_THROWS_AS(c.load(ck), CheckpointError);
  CHECK(std::equal(before.begin(), before.end(), c.idm().params().values()));
}

namespace {
// A deliberately broken IDM for the negative control: it never sees o_{t+1} (its rows are zeroed).
template <class T>
struct BlindIdm : TransformerIdm<T> {
  using Base = TransformerIdm<T>;
  using typename Base::Config;
  struct Cache {
    typename Base::Cache inner;
    Mat<T> x;
  };
  explicit BlindIdm(const Config& c) : Base(c) {}
  void forward(const Mat<T>& x, Mat<T>& y, Cache& c, const Context& ctx) const {
    c.x = x;
    c.x.bottomRows(this->config().obs_dim).setZero();
    Base::forward(c.x, y, c.inner, ctx);
  }
  void backward(const Mat<T>&, const Mat<T>& y, const Mat<T>& dy, Mat<T>* dx, Cache& c, const Context& ctx) {
    Base::backward(c.x, y, dy, dx, c.inner, ctx);
    if (dx) dx->bottomRows(this->config().obs_dim).setZero();
  }
};
// Stage 1 with joint training on the synthetic linear system (random actions, so a_t is
// independent of o_{t-H..t}: only the transition to o_{t+1} carries it); returns held-out R^2.
template <class Lam>
double train_and_score(std::int64_t steps, double* r2_shuffled = nullptr, double* recon = nullptr) {
  LinearSystem sys;
  const auto unl = sys.episodes(60, 50, 1, false);
  const auto lab = sys.episodes(20, 50, 2, true);
  const auto held = sys.episodes(10, 50, 3, true);
  const auto tf = transformer_clam_config<float>(TransformerSizes::small(8, 3));
  typename Lam::Config cfg;
  cfg.obs_dim = tf.obs_dim;
  cfg.act_dim = tf.act_dim;
  cfg.context = tf.context;
  cfg.idm = tf.idm;
  cfg.fdm = tf.fdm;
  cfg.quant = tf.quant;
  cfg.decoder = tf.decoder;
  Lam lam(cfg, 0);
  typename Stage1Trainer<Lam>::Config tc;
  tc.steps = steps;
  tc.batch_size = tc.decoder_batch_size = 64;
  tc.lam_optim.lr = 1e-3;
  tc.log.quiet = true;
  Stage1Trainer<Lam> tr(lam, unl, lab, tc);
  tr.run();
  if constexpr (std::is_same_v<Lam, TransformerLatentActionModel<float>>) {
    // Stage 2's annotate works unchanged, and a window's z does not depend on the rest of the
    // batch (no attention across columns): batches of 37 give the latents of one full batch.
    const Annotation<float> ann = annotate(lam, held, 37);
    WindowSampler<float> ws(held, lam.context());
    std::vector<Index> ids(static_cast<std::size_t>(ws.size()));
    for (Index i = 0; i < ws.size(); ++i) ids[static_cast<std::size_t>(i)] = i;
    Mat<float> w;
    ws.gather(ids, w);
    typename Lam::Cache c;
    lam.encode(w, c, Context::eval());
    REQUIRE(ann.latents.cols() == c.z.cols());
    CHECK((ann.latents - c.z).cwiseAbs().maxCoeff() < 1e-4f);
  }
  if (r2_shuffled) *r2_shuffled = decoded_r2(lam, held, true);
  if (recon) *recon = tr.stats().recon;
  return decoded_r2(lam, held);
}
}  // namespace

// Measured (Release, small preset, dropout 0, AdamW 1e-3, batch 64): R^2 after 400 / 800 / 1500
// steps = 0.89-0.92 / 0.934-0.941 / 0.947-0.955 over trainer seeds 0-2 (dropout 0.1: 0.84-0.87
// at 400 steps); the blind IDM stays at -0.03 .. -0.31. Threshold 0.85 at 800 steps.
TEST_CASE("Transformer CLAM: continuous latent + joint training decodes the true actions (R^2 >= 0.85)") {
  const auto t0 = std::chrono::steady_clock::now();
  const std::int64_t steps = 800;
  double r2_shuffled = 0, recon = 0;
  const double r2 = train_and_score<TransformerLatentActionModel<float>>(steps, &r2_shuffled, &recon);
  const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  std::printf("synthetic: Transformer CLAM (continuous + JT, %lld steps) decoded-action R^2 on held-out = %.4f, with o_{t+1} "
              "shuffled %.4f (recon %.5f, %.1f s)\n",
              static_cast<long long>(steps), r2, r2_shuffled, recon, secs);
  CHECK(r2 >= 0.85);
  // The latent comes from the transition: with another window's o_{t+1} the action is gone.
  CHECK(r2_shuffled < 0.2);
}

TEST_CASE("negative control: an IDM blind to o_{t+1} cannot pass the R^2 threshold") {
  using Blind = LatentActionModel<BlindIdm<float>, TransformerFdm<float>, Continuous<float>, MlpNet<float>>;
  const double r2 = train_and_score<Blind>(800);
  std::printf("synthetic: blind IDM (o_{t+1} zeroed), same training: decoded-action R^2 = %.4f\n", r2);
  CHECK(r2 < 0.2);
}

TEST_CASE("Transformer configuration errors name the field") {
  TransformerSizes s = TransformerSizes::small(8, 3);
  {
    auto c = transformer_idm_config<float>(s, 8);
    c.heads = 5;
    CHECK_THROWS_WITH_AS(TransformerIdm<float>{c}, doctest::Contains("TransformerIdm: dim (32) must be a multiple of heads (5)"), ConfigError);
    c.heads = 4;
    c.layers = 0;
    CHECK_THROWS_WITH_AS(TransformerIdm<float>{c}, doctest::Contains("TransformerIdm: layers must be at least 1"), ConfigError);
    c.layers = 1;
    c.dropout = 1.0;
    CHECK_THROWS_WITH_AS(TransformerIdm<float>{c}, doctest::Contains("dropout"), ConfigError);
    c.dropout = 0;
    c.out = 0;
    CHECK_THROWS_WITH_AS(TransformerIdm<float>{c}, doctest::Contains("out must be positive"), ConfigError);
  }
  {
    auto c = transformer_fdm_config<float>(s, 8);
    c.layers = 0;
    CHECK_THROWS_WITH_AS(TransformerFdm<float>{c}, doctest::Contains("TransformerFdm: layers must be at least 1"), ConfigError);
    c.layers = 2;
    c.dim = 30;
    CHECK_THROWS_WITH_AS(TransformerFdm<float>{c}, doctest::Contains("TransformerFdm: dim (30) must be a multiple of heads (4)"), ConfigError);
    c.dim = 32;
    c.ff_dim = 0;
    CHECK_THROWS_WITH_AS(TransformerFdm<float>{c}, doctest::Contains("ff_dim"), ConfigError);
    c.ff_dim = 64;
    c.latent_dim = 0;
    CHECK_THROWS_WITH_AS(TransformerFdm<float>{c}, doctest::Contains("latent_dim"), ConfigError);
  }
  {
    s.encoder_layers = 0;
    CHECK_THROWS_WITH_AS(TransformerLatentActionModel<float>(transformer_clam_config<float>(s)), doctest::Contains("layers"), ConfigError);
    s.encoder_layers = 2;
  }
  // Wrong input rows: a ShapeError at forward time naming the expected layout ...
  TransformerIdm<float> idm(transformer_idm_config<float>(s, 8));
  TransformerFdm<float> fdm(transformer_fdm_config<float>(s, 8));
  Mat<float> x(3 * 8 + 1, 2), y;
  x.setZero();
  typename TransformerIdm<float>::Cache ic;
  typename TransformerFdm<float>::Cache fc;
  CHECK_THROWS_WITH_AS(idm.forward(x, y, ic, Context::eval()), doctest::Contains("expected (context + 2) * obs_dim = 24"), ShapeError);
  CHECK_THROWS_WITH_AS(fdm.forward(x, y, fc, Context::eval()), doctest::Contains("expected (context + 1) * obs_dim + latent_dim = 24"),
                       ShapeError);
  // ... and a LAM whose parts disagree with its window is a ConfigError.
  auto cfg = transformer_clam_config<float>(s);
  cfg.idm.obs_dim = 7;
  CHECK_THROWS_WITH_AS(TransformerLatentActionModel<float>(cfg, 0), doctest::Contains("IDM takes"), ConfigError);
  cfg = transformer_clam_config<float>(s);
  cfg.fdm.latent_dim = 9;
  CHECK_THROWS_WITH_AS(TransformerLatentActionModel<float>(cfg, 0), doctest::Contains("FDM takes"), ConfigError);
}
