#pragma once
// DynaMo-style self-supervised encoder pretraining (Cui et al. 2024), as the paper's baseline:
// an encoder e = E(o), a latent IDM z = I(e_t, e_{t+1}) and an FDM e_hat_{t+1} = F(e_t, z)
// trained on D_unlabeled to predict the NEXT EMBEDDING: L = 1 - cos(e_hat_{t+1}, sg(e_{t+1}))
// + cov_weight * sum of squared off-diagonal entries of the embedding covariance over FEATURES
// (the reference release took it over samples, a known defect) / dim. A BC head is then trained
// on frozen embeddings of D_labeled (train/methods/pretraining.hpp).
// The data are state vectors or uint8 image frames: each step gathers its o_t, o_{t+1} pairs from
// the data set (WindowSampler, frames converted batch by batch), so any encoder whose input is
// one observation (an MLP, an IMPALA CNN over H*W*C pixels) trains here.
#include <cstdint>
#include <string>

#include "../core/error.hpp"

#include "../core/network.hpp"
#include "../data/window_sampler.hpp"
#include "../core/layer.hpp"
#include "../loss/cosine.hpp"
#include "../loss/loss.hpp"
#include "../optim/adam.hpp"
#include "../optim/clip.hpp"
#include "../optim/optimizer.hpp"
#include "progress.hpp"

namespace clam {

template <class Enc, class IdmNet, class FdmNet, class Loss = CosineLoss, template <class> class Optim = AdamW>
class DynamoPretrainer {
 public:
  using T = typename Enc::Scalar;
  using Optimizer = Optim<T>;
  CLAM_REQUIRE_LAYER(Enc);
  CLAM_REQUIRE_LAYER(IdmNet);
  CLAM_REQUIRE_LAYER(FdmNet);
  CLAM_REQUIRE_LOSS(Loss, T);
  CLAM_REQUIRE_OPTIMIZER(Optim<T>, T);

  struct Config {
    std::int64_t steps = 10000;
    Index batch_size = 128;
    double cov_weight = 0.04;
    typename Optimizer::Config optim = detail::optim_defaults<typename Optimizer::Config>(3e-4, 1e-3);
    double clip = 1.0;
    std::uint64_t seed = 0;
    LogOptions log{};
  };

  DynamoPretrainer(Network<Enc>& enc, Network<IdmNet>& idm, Network<FdmNet>& fdm, const TrajectoryDataset<T>& unlabeled, Config cfg)
      : enc_(&enc), idm_(&idm), fdm_(&fdm), cfg_(std::move(cfg)), sampler_(unlabeled, 0, cfg_.seed + 11),
        oe_(cfg_.optim), oi_(cfg_.optim), of_(cfg_.optim), rng_(cfg_.seed + 12) {
    const Index E = enc.out_features();
    if (enc.in_features() != unlabeled.obs_dim())
      throw DataError("DynamoPretrainer: the encoder reads " + std::to_string(enc.in_features()) + " inputs, the unlabelled set holds " +
                      unlabeled.describe_observations() + " (" + std::to_string(unlabeled.obs_dim()) + " values each)");
    if (idm.in_features() != 2 * E) throw ConfigError("DynamoPretrainer: IDM input must be 2 x embedding");
    if (fdm.in_features() != E + idm.out_features() || fdm.out_features() != E)
      throw ConfigError("DynamoPretrainer: FDM must map [embedding, latent] -> embedding");
  }

  double run() {
    ProgressLog log("dynamo", cfg_.steps, {"cosine", "cov"}, cfg_.log.every, cfg_.log.csv, cfg_.log.quiet ? nullptr : stderr);
    const Index D = sampler_.data().obs_dim(), E = enc_->out_features(), L = idm_->out_features(), B = cfg_.batch_size;
    Mat<T> w, obs(D, 2 * B), emb, idm_in(2 * E, B), z, fdm_in(E + L, B), pred, target, g_pred, g_fdm_in, g_z, g_idm_in, g_emb;
    typename Enc::Cache ce;
    typename IdmNet::Cache ci;
    typename FdmNet::Cache cf;
    double avg = 0;
    for (std::int64_t s = 0; s < cfg_.steps; ++s) {
      const Context ctx = Context::train(rng_);
      sampler_.next_batch(B, w);  // rows: [o_t; o_{t+1}] (context 0)
      obs.leftCols(B) = w.topRows(D);
      obs.rightCols(B) = w.bottomRows(D);
      enc_->zero_grad();
      idm_->zero_grad();
      fdm_->zero_grad();
      enc_->forward(obs, emb, ce, ctx);  // (E, 2B): e_t then e_{t+1}
      idm_in.topRows(E) = emb.leftCols(B);
      idm_in.bottomRows(E) = emb.rightCols(B);
      idm_->forward(idm_in, z, ci, ctx);
      fdm_in.topRows(E) = emb.leftCols(B);
      fdm_in.bottomRows(L) = z;
      fdm_->forward(fdm_in, pred, cf, ctx);
      target = emb.rightCols(B);  // stop-gradient target
      const T cos_loss = Loss::template forward_backward<T>(pred, target, &g_pred, T(1));
      fdm_->backward(fdm_in, pred, g_pred, &g_fdm_in, cf, ctx);
      g_z = g_fdm_in.bottomRows(L);
      idm_->backward(idm_in, z, g_z, &g_idm_in, ci, ctx);
      g_emb.resize(E, 2 * B);
      g_emb.leftCols(B) = g_idm_in.topRows(E) + g_fdm_in.topRows(E);
      g_emb.rightCols(B) = g_idm_in.bottomRows(E);
      const T cov = covariance_penalty(emb, g_emb, T(cfg_.cov_weight));
      enc_->backward(obs, emb, g_emb, nullptr, ce, ctx);
      if (cfg_.clip > 0) clip_grad_norm(T(cfg_.clip), enc_->params(), idm_->params(), fdm_->params());
      oe_.step(enc_->params(), 1.0);
      oi_.step(idm_->params(), 1.0);
      of_.step(fdm_->params(), 1.0);
      avg = s == 0 ? cos_loss : 0.98 * avg + 0.02 * cos_loss;
      log.log(s + 1, {double(cos_loss), double(cov)});
    }
    return avg;
  }

  // weight * sum_{i != j} C_ij^2 / d over the feature covariance C of the columns of e; ADDS
  // its gradient into g. Public for the gradient-check test.
  static T covariance_penalty(const Mat<T>& e, Mat<T>& g, T weight) {
    const Index d = e.rows(), n = e.cols();
    if (n < 2) return T(0);
    const Mat<T> xc = e.colwise() - e.rowwise().mean();
    Mat<T> C = (xc * xc.transpose()) / T(n - 1);
    C.diagonal().setZero();
    const T pen = weight * C.squaredNorm() / T(d);
    g.noalias() += (T(4) * weight / (T(d) * T(n - 1))) * (C * xc);
    return pen;
  }

 private:
  Network<Enc>* enc_;
  Network<IdmNet>* idm_;
  Network<FdmNet>* fdm_;
  Config cfg_;
  WindowSampler<T> sampler_;
  Optimizer oe_, oi_, of_;
  Rng rng_;
};

}  // namespace clam
