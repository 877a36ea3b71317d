// A custom CLAM variant built in your own project: your own encoder layer (GatedLinear) in the
// IDM, your own quantizer (BoundedLatent: z = scale * tanh(z_e)), the library's FDM, decoder,
// trainers and run-time policy. Trains on a generated data set and runs act() like a controller.
#include <clam/clam.hpp>
#include <clam/control/runtime_policy.hpp>
#include <clam/data/linear_system.hpp>
#include <clam/models/latent_action_model.hpp>
#include <clam/models/mlp_variant.hpp>
#include <clam/nn/gradient_check.hpp>
#include <clam/train/metrics.hpp>
#include <clam/train/stage1_trainer.hpp>
#include <clam/train/stage2.hpp>
#include <clam/train/supervised.hpp>

#include <cstdio>

// ---- your own layer: y = (W x + b) * sigmoid(V x + c) ----
template <class T = float>
class GatedLinear {
 public:
  using Scalar = T;
  struct Config {
    clam::Index in = 0, out = 0;
  };
  struct Cache {
    clam::Mat<T> h, g;  // linear part, gate
  };
  explicit GatedLinear(const Config& c) : cfg_(c), w_(c.out, c.in), b_(c.out, 1), v_(c.out, c.in), c_(c.out, 1) {}
  clam::Index in_features() const { return cfg_.in; }
  clam::Index out_features() const { return cfg_.out; }
  template <class V>
  void visit_params(V&& v) {
    v("weight", w_);
    v("bias", b_);
    v("gate_weight", v_);
    v("gate_bias", c_);
  }
  void init(clam::Rng& rng) {
    const double k = 1.0 / std::sqrt(double(cfg_.in));
    for (auto* p : {&w_, &b_, &v_, &c_}) clam::fill_uniform(p->value(), rng, -k, k);
  }
  void forward(const clam::Mat<T>& x, clam::Mat<T>& y, Cache& c, const clam::Context&) const {
    c.h.noalias() = w_.value() * x;
    c.h.colwise() += b_.value().col(0);
    c.g.noalias() = v_.value() * x;
    c.g.colwise() += c_.value().col(0);
    c.g.array() = T(1) / (T(1) + (-c.g.array()).exp());
    y = c.h.cwiseProduct(c.g);
  }
  void backward(const clam::Mat<T>& x, const clam::Mat<T>&, const clam::Mat<T>& dy, clam::Mat<T>* dx, Cache& c,
                const clam::Context&) {
    const clam::Mat<T> dh = dy.cwiseProduct(c.g);
    const clam::Mat<T> dg = (dy.array() * c.h.array() * c.g.array() * (T(1) - c.g.array())).matrix();
    w_.grad().noalias() += dh * x.transpose();
    b_.grad().col(0) += dh.rowwise().sum();
    v_.grad().noalias() += dg * x.transpose();
    c_.grad().col(0) += dg.rowwise().sum();
    if (dx) *dx = w_.value().transpose() * dh + v_.value().transpose() * dg;
  }

 private:
  Config cfg_;
  clam::Param<T> w_, b_, v_, c_;
};
static_assert(clam::Layer<GatedLinear<float>>);

// ---- your own quantizer: a bounded continuous latent ----
template <class T = float>
class BoundedLatent : public clam::NoParameters {
 public:
  using Scalar = T;
  static constexpr bool is_discrete = false;
  struct Config {
    clam::Index latent_dim = 8;
    double scale = 3.0;
  };
  struct Cache {};
  explicit BoundedLatent(const Config& c) : cfg_(c) {}
  clam::Index in_features() const { return cfg_.latent_dim; }
  clam::Index out_features() const { return cfg_.latent_dim; }
  void forward(const clam::Mat<T>& ze, clam::Mat<T>& z, Cache&, const clam::Context&) const {
    z = (ze.array().tanh() * T(cfg_.scale)).matrix();
  }
  void backward(const clam::Mat<T>&, const clam::Mat<T>& z, const clam::Mat<T>& dz, clam::Mat<T>* dze, Cache&, const clam::Context&) {
    if (dze) *dze = (dz.array() * (T(cfg_.scale) - z.array().square() / T(cfg_.scale))).matrix();
  }
  T aux_loss(const Cache&) const { return T(0); }
  void update(const clam::Mat<T>&, Cache&) {}

 private:
  Config cfg_;
};
static_assert(clam::QuantizerType<BoundedLatent<float>>);

int main() {
  using namespace clam;
  // 1. Check the new layer's gradients like the library checks its own.
  Network<GatedLinear<double>> g({.in = 5, .out = 4}, 1);
  Mat<double> x(5, 3);
  Rng r(2);
  fill_uniform(x, r, -1, 1);
  const auto gc = check_layer(g, x);
  std::printf("GatedLinear gradient check: input %.2e, params %.2e\n", gc.input_error, gc.param_error);
  if (gc.max() > 1e-6) return 1;

  // 2. The variant: IDM = GatedLinear -> LeakyReLU -> Linear, the custom quantizer, library FDM/decoder.
  using Idm = Sequential<GatedLinear<float>, LeakyRelu<float>, Linear<float>>;
  using Lam = LatentActionModel<Idm, MlpNet<float>, BoundedLatent<float>, MlpNet<float>>;
  const Index D = 8, A = 3, Z = 8;
  Lam::Config cfg{.obs_dim = D, .act_dim = A, .context = 1};
  cfg.idm = Idm::Config({.in = cfg.idm_inputs(), .out = 64}, {.negative_slope = 0.2}, {.in = 64, .out = Z});  // window -> z
  cfg.fdm = mlp_config<float>(cfg.fdm_inputs(Z), {64, 64}, D, 0.2);                                         // [context; z] -> o_{t+1}
  cfg.quant = {.latent_dim = Z, .scale = 3.0};
  cfg.decoder = mlp_config<float>(Z, {64, 64}, A, 0.2);
  Lam lam(cfg, 0);

  // 3. Data: a controlled linear system (unlabelled, small labelled set, expert demonstrations).
  LinearSystem sys(7);
  const auto unl = sys.episodes(60, 40, 1, false), lab = sys.episodes(15, 40, 2, true), expert = sys.episodes(10, 40, 3, true, true);

  // 4. Stage 1 (joint training), stage 2 (latent policy on the annotated expert set).
  Stage1Trainer<Lam>::Config tc;
  tc.steps = 1500;
  tc.batch_size = tc.decoder_batch_size = 64;
  tc.lam_optim.lr = 1e-3;
  tc.log.every = 500;
  Stage1Trainer<Lam> trainer(lam, unl, lab, tc);
  trainer.run();
  const auto ann = annotate(lam, expert.without_actions());
  Network<MlpNet<float>> policy(mlp_config<float>(D, {64, 64}, Z, 0.2), 5);
  SupervisedTrainer<MlpNet<float>>::Config pc;
  pc.steps = 800;
  pc.batch_size = 64;
  pc.log.every = 400;
  SupervisedTrainer<MlpNet<float>>(policy, pc).fit(ann.observations, ann.latents);

  // 5. How well does the IDM + decoder recover the expert's true actions?
  typename Lam::Cache c;
  Mat<float> w, a_true, a_hat;
  WindowSampler<float> ws(expert, cfg.context);
  std::vector<Index> ids(static_cast<std::size_t>(ws.size()));
  for (Index i = 0; i < ws.size(); ++i) ids[static_cast<std::size_t>(i)] = i;
  ws.gather(ids, w, &a_true);
  lam.encode(w, c, Context::eval());
  lam.decode(c.z, a_hat, c, Context::eval());
  const auto score = regression_score(a_hat, a_true);
  std::printf("expert decoded-action R^2 %.3f\n", score.r2);

  // 6. The controller side: z = pi(o), a = p(z), allocation-free.
  Normalizer<float> identity_obs(D), identity_act(A);
  RuntimePolicy<MlpNet<float>, MlpNet<float>> runtime(
      {.obs_dim = D, .act_dim = A, .latent_dim = Z, .chunk = 1, .open_loop_chunk = false, .normalize_actions = false}, identity_obs,
      identity_act, std::move(policy), Network<MlpNet<float>>(lam.decoder()));
  std::vector<float> obs(expert.observations().col(0).data(), expert.observations().col(0).data() + D), act(A);
  runtime.act(obs, act);
  std::printf("act(o_0) = [%.3f, %.3f, %.3f]\n", act[0], act[1], act[2]);
  return score.r2 > 0.8 ? 0 : 1;
}
