#pragma once
// LatentActionModel<Idm, Fdm, Quantizer, Decoder>: the paper's latent action model (section 4.1)
// as a compile-time composition. Each part is its own Network (one parameter buffer each), so
// the trainer can give the IDM + FDM and the action decoder separate optimizers.
//   IDM      f(z_e | o_{t-H..t}, o_{t+1})   input: the stacked window, (H + 2) * obs_dim rows
//   quantizer z = q(z_e)                     Continuous (CLAM), VectorQuantizer (LAPO), Fsq
//   FDM      g(o_{t+1} | o_{t-H..t}, z)      input: [context rows of the window; z]
//   decoder  p(a_t | z_t)                    not conditioned on observations
// The parts only need to satisfy clam::Layer (quantizer: clam::QuantizerType), so MLP,
// Transformer and ST-ViViT IDMs / FDMs plug in unchanged: each sees a (rows, batch) matrix.
#include <cstdint>
#include <string>
#include <vector>

#include "../core/error.hpp"
#include "../core/network.hpp"
#include "../core/phase_timer.hpp"
#include "../io/checkpoint.hpp"
#include "../loss/mse.hpp"
#include "../quant/quantizer.hpp"

namespace clam {

template <class Idm, class Fdm, class Quant, class Decoder>
class LatentActionModel {
  CLAM_REQUIRE_LAYER(Idm);
  CLAM_REQUIRE_LAYER(Fdm);
  CLAM_REQUIRE_LAYER(Decoder);
  CLAM_REQUIRE_QUANTIZER(Quant);

 public:
  using Scalar = typename Idm::Scalar;
  using T = Scalar;
  using IdmNet = Idm;
  using FdmNet = Fdm;
  using QuantNet = Quant;
  using DecoderNet = Decoder;

  struct Config {
    Index obs_dim = 0, act_dim = 0, context = 1;  // context = H: frames o_{t-H} .. o_t
    typename Idm::Config idm{};
    typename Fdm::Config fdm{};
    typename Quant::Config quant{};
    typename Decoder::Config decoder{};

    // Input widths of the IDM (the stacked window o_{t-H} .. o_{t+1}) and of the FDM (the context
    // frames o_{t-H} .. o_t and the latent): what the parts' Configs must take.
    Index idm_inputs() const { return (context + 2) * obs_dim; }
    Index fdm_inputs(Index latent) const { return (context + 1) * obs_dim + latent; }
  };
  struct Cache {
    typename Idm::Cache idm;
    typename Quant::Cache quant;
    typename Fdm::Cache fdm;
    typename Decoder::Cache decoder;
    Mat<T> z_e, z, fdm_in, o_hat, target, a_hat;
    Mat<T> g_o, g_fdm_in, g_z, g_ze, g_a;
  };

  explicit LatentActionModel(const Config& c, std::uint64_t seed = 0)
      : cfg_(c), idm_(c.idm, seed * 4 + 1), fdm_(c.fdm, seed * 4 + 2), quant_(c.quant, seed * 4 + 3), decoder_(c.decoder, seed * 4 + 4) {
    validate();
  }

  const Config& config() const { return cfg_; }
  Index obs_dim() const { return cfg_.obs_dim; }
  Index act_dim() const { return cfg_.act_dim; }
  Index context() const { return cfg_.context; }
  Index latent_dim() const { return quant_.net().out_features(); }
  Index window_rows() const { return cfg_.idm_inputs(); }

  Network<Idm>& idm() { return idm_; }
  Network<Fdm>& fdm() { return fdm_; }
  Network<Quant>& quantizer() { return quant_; }
  Network<Decoder>& decoder() { return decoder_; }
  const Network<Idm>& idm() const { return idm_; }
  const Network<Fdm>& fdm() const { return fdm_; }
  const Network<Quant>& quantizer() const { return quant_; }
  const Network<Decoder>& decoder() const { return decoder_; }

  // z for each window column (evaluation or training mode per ctx).
  void encode(const Mat<T>& window, Cache& c, const Context& ctx) const {
    check_window(window);
    idm_.forward(window, c.z_e, c.idm, ctx);
    quant_.forward(c.z_e, c.z, c.quant, ctx);
  }
  // o_hat_{t+1} from the context frames and c.z.
  void predict_next(const Mat<T>& window, Cache& c, const Context& ctx) const {
    CLAM_PHASE("copies");
    const Index ctx_rows = (cfg_.context + 1) * cfg_.obs_dim, L = c.z.rows();
    ensure_shape(c.fdm_in, ctx_rows + L, window.cols());
    c.fdm_in.topRows(ctx_rows) = window.topRows(ctx_rows);
    c.fdm_in.bottomRows(L) = c.z;
    fdm_.forward(c.fdm_in, c.o_hat, c.fdm, ctx);
  }
  void decode(const Mat<T>& z, Mat<T>& a, Cache& c, const Context& ctx) const { decoder_.forward(z, a, c.decoder, ctx); }

  // One reconstruction forward + backward (Algorithm 1, line "update f and g with L_recon"):
  // ADDS gradients into IDM, quantizer and FDM; returns L_recon (and the quantizer's aux loss in
  // `aux` if given). Leaves z_e / cache ready for the quantizer's update().
  template <class Loss = MseLoss>
  T reconstruction_pass(const Mat<T>& window, Cache& c, const Context& ctx, T weight = T(1), T* aux = nullptr) {
    encode(window, c, ctx);
    predict_next(window, c, ctx);
    {
      CLAM_PHASE("copies");
      ensure_shape(c.target, cfg_.obs_dim, window.cols());
      c.target = window.bottomRows(cfg_.obs_dim);
    }
    const T loss = Loss::template forward_backward<T>(c.o_hat, c.target, &c.g_o, weight);
    if (aux) *aux = quant_.net().aux_loss(c.quant);
    fdm_.backward(c.fdm_in, c.o_hat, c.g_o, &c.g_fdm_in, c.fdm, ctx);
    c.g_z = c.g_fdm_in.bottomRows(c.z.rows());
    quant_.backward(c.z_e, c.z, c.g_z, &c.g_ze, c.quant, ctx);
    idm_.backward(window, c.z_e, c.g_ze, nullptr, c.idm, ctx);
    return loss;
  }

  // One action-decoder forward + backward on labelled windows: beta * Loss(p(z), a). Gradients go
  // into the decoder, and into the quantizer and IDM too when `through_idm` (joint training).
  template <class Loss = MseLoss>
  T action_pass(const Mat<T>& window, const Mat<T>& actions, Cache& c, const Context& ctx, T beta, bool through_idm) {
    encode(window, c, ctx);
    decode(c.z, c.a_hat, c, ctx);
    const T loss = Loss::template forward_backward<T>(c.a_hat, actions, &c.g_a, beta);
    decoder_.backward(c.z, c.a_hat, c.g_a, through_idm ? &c.g_z : nullptr, c.decoder, ctx);
    if (through_idm) {
      // Only the action term flows here: the quantizer's own aux gradient belongs to the recon pass.
      quant_backward_without_aux(c, ctx);
      idm_.backward(window, c.z_e, c.g_ze, nullptr, c.idm, ctx);
    }
    return loss;
  }

  void zero_grad() {
    idm_.zero_grad();
    fdm_.zero_grad();
    quant_.zero_grad();
    decoder_.zero_grad();
  }
  // Makes this model (a copy of `master`) a gradient replica of it, part by part (Network::share_values_of).
  void share_values_of(LatentActionModel& master) {
    idm_.share_values_of(master.idm_);
    fdm_.share_values_of(master.fdm_);
    quant_.share_values_of(master.quant_);
    decoder_.share_values_of(master.decoder_);
  }

  void save(Checkpoint& ck, const std::string& prefix = "lam.") const {
    ck.set_meta(prefix + "obs_dim", std::to_string(cfg_.obs_dim));
    ck.set_meta(prefix + "act_dim", std::to_string(cfg_.act_dim));
    ck.set_meta(prefix + "context", std::to_string(cfg_.context));
    save_network(ck, prefix + "idm.", idm_);
    save_network(ck, prefix + "fdm.", fdm_);
    save_network(ck, prefix + "quantizer.", quant_);
    save_network(ck, prefix + "decoder.", decoder_);
  }
  // Validates every part before changing any, so a mismatched checkpoint leaves the model as it was.
  void load(const Checkpoint& ck, const std::string& prefix = "lam.") {
    for (const char* key : {"obs_dim", "act_dim", "context"}) {
      const Index want = key[0] == 'o' ? cfg_.obs_dim : key[0] == 'a' ? cfg_.act_dim : cfg_.context;
      if (ck.has_meta(prefix + key) && ck.meta(prefix + key) != std::to_string(want))
        throw CheckpointError(ck.source() + ": " + prefix + key + " is " + ck.meta(prefix + key) + ", model has " + std::to_string(want));
    }
    Network<Idm> idm = idm_;
    Network<Fdm> fdm = fdm_;
    Network<Quant> quant = quant_;
    Network<Decoder> dec = decoder_;
    load_network(ck, prefix + "idm.", idm);
    load_network(ck, prefix + "fdm.", fdm);
    load_network(ck, prefix + "quantizer.", quant);
    load_network(ck, prefix + "decoder.", dec);
    idm_ = std::move(idm);
    fdm_ = std::move(fdm);
    quant_ = std::move(quant);
    decoder_ = std::move(dec);
  }

 private:
  void quant_backward_without_aux(Cache& c, const Context& ctx) {
    // The quantizer's backward adds its aux-loss gradient (commitment, KL); the action term must
    // not, so take the difference against a zero upstream gradient, and restore the quantizer's
    // parameter gradients (a codebook gets no gradient from the action loss). A quantizer without
    // an auxiliary gradient (quant/quantizer.hpp, has_aux_gradient) needs one plain backward.
    if (!quantizer_has_aux_gradient(quant_.net())) {
      quant_.backward(c.z_e, c.z, c.g_z, &c.g_ze, c.quant, ctx);
      return;
    }
    auto& qp = quant_.params();
    const std::vector<T> saved(qp.grads(), qp.grads() + qp.buffer_size());
    Mat<T> zero = Mat<T>::Zero(c.g_z.rows(), c.g_z.cols()), base;
    quant_.backward(c.z_e, c.z, zero, &base, c.quant, ctx);
    quant_.backward(c.z_e, c.z, c.g_z, &c.g_ze, c.quant, ctx);
    c.g_ze -= base;
    std::copy(saved.begin(), saved.end(), qp.grads());
  }
  void check_window(const Mat<T>& w) const {
    if (w.rows() != window_rows())
      throw ShapeError("LatentActionModel: window has " + std::to_string(w.rows()) + " rows, expected (context + 2) * obs_dim = " +
                       std::to_string(window_rows()));
  }
  void validate() const {
    auto fail = [](const std::string& m) { throw ConfigError("LatentActionModel: " + m); };
    require(cfg_.obs_dim > 0 && cfg_.act_dim > 0, "LatentActionModel: obs_dim and act_dim must be positive");
    require(cfg_.context >= 0, "LatentActionModel: context must be >= 0");
    const Index L = quant_.net().out_features();
    if (idm_.in_features() != window_rows())
      fail("IDM takes " + std::to_string(idm_.in_features()) + " inputs, the window has " + std::to_string(window_rows()));
    if (idm_.out_features() != quant_.in_features())
      fail("IDM gives " + std::to_string(idm_.out_features()) + " outputs, the quantizer takes " + std::to_string(quant_.in_features()));
    if (fdm_.in_features() != cfg_.fdm_inputs(L))
      fail("FDM takes " + std::to_string(fdm_.in_features()) + " inputs, expected (context + 1) * obs_dim + latent = " +
           std::to_string(cfg_.fdm_inputs(L)));
    if (fdm_.out_features() != cfg_.obs_dim) fail("FDM gives " + std::to_string(fdm_.out_features()) + " outputs, expected obs_dim");
    if (decoder_.in_features() != L) fail("decoder takes " + std::to_string(decoder_.in_features()) + " inputs, latent is " + std::to_string(L));
    if (decoder_.out_features() != cfg_.act_dim)
      fail("decoder gives " + std::to_string(decoder_.out_features()) + " outputs, act_dim is " + std::to_string(cfg_.act_dim));
  }

  Config cfg_;
  Network<Idm> idm_;
  Network<Fdm> fdm_;
  Network<Quant> quant_;
  Network<Decoder> decoder_;
};

}  // namespace clam
