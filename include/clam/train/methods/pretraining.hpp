#pragma once
// The pretraining baselines: representation or policy pretraining on action-free data, then a
// supervised fit to D_labeled's actions (no expert labelling).
//   dynamo   an encoder pretrained on D_unlabeled by next-embedding prediction (Cui et al. 2024);
//            a BC head on frozen embeddings of D_labeled
//   lapa     VQ LAM pretraining; a policy pretrained on its latents of all action-free data gets
//            a fresh action head and is fine-tuned on D_labeled (Ye et al. 2024; the paper: BC
//            with a better initialisation)
#include <algorithm>
#include <string>

#include "../dynamo.hpp"
#include "../lam_variants.hpp"
#include "../../nn/sequential.hpp"
#include "common.hpp"
#include "latent.hpp"

namespace clam {

namespace detail {
// Copies the values of every tensor of `src` into the tensor of `dst` named `prefix + name`
// (same shapes), skipping those whose name starts with `skip` (when not empty).
template <class T>
void copy_params_into(ParameterSet<T>& dst, const std::string& prefix, const ParameterSet<T>& src, const std::string& skip = "") {
  for (const auto& ent : src.entries()) {
    if (!skip.empty() && ent.name.rfind(skip, 0) == 0) continue;
    const auto* de = dst.find(prefix + ent.name);
    std::copy(src.values() + ent.offset, src.values() + ent.offset + ent.size(), dst.values() + de->offset);
  }
}
}  // namespace detail

inline TrainedPolicy train_dynamo(const MethodInfo& info, const MethodConfig& cfg, const MethodData& data) {
  using namespace detail;
  const MlpSizes& s = cfg.sizes;
  const auto on = fit_obs(*data.unlabeled);
  const auto an = fit_actions(*data.labeled, s.tanh_actions);
  const auto unl = normalized(*data.unlabeled, on, nullptr);
  const auto lab = normalized(*data.labeled, on, &an);
  const Index E = cfg.dynamo_embedding, L = s.latent_dim;
  Network<Net> enc(mlp_config<F>(s.obs_dim, s.idm_hidden, E, s.negative_slope), derive_seed(cfg.seed, Stream::dynamo_encoder));
  Network<Net> idm(mlp_config<F>(2 * E, s.idm_hidden, L, s.negative_slope), derive_seed(cfg.seed, Stream::dynamo_idm));
  Network<Net> fdm(mlp_config<F>(E + L, s.fdm_hidden, E, s.negative_slope), derive_seed(cfg.seed, Stream::dynamo_fdm));
  typename DynamoPretrainer<Net, Net, Net>::Config dc;
  dc.steps = cfg.lam_steps;
  dc.batch_size = cfg.batch_size;
  dc.cov_weight = cfg.dynamo_cov_weight;
  dc.optim = adamw(cfg.lam_lr, cfg.lam_weight_decay);
  dc.seed = cfg.seed;
  dc.log = cfg.log;
  DynamoPretrainer<Net, Net, Net>(enc, idm, fdm, unl, dc).run();
  // BC head on frozen embeddings of the labelled set.
  Mat<F> w, o, a;
  transitions(lab, 0, w, &o, &a);
  const Mat<F> e = predict(enc, o);
  Network<Net> head(mlp_config<F>(E, s.policy_hidden, s.act_dim, s.negative_slope,
                                  s.tanh_actions ? OutputActivation::tanh : OutputActivation::none),
                    derive_seed(cfg.seed, Stream::dynamo_head));
  SupervisedTrainer<Net>(head, supervised_cfg(cfg, cfg.policy_steps, info.name + "/bc-head", Stream::dynamo_head)).fit(e, a);
  // The run-time policy is encoder then head: "0.*" and "1.*" of one Sequential.
  using Seq = Sequential<Net, Net>;
  Network<Seq> full(typename Seq::Config(enc.net().config(), head.net().config()));
  copy_params_into(full.params(), "0.", enc.params());
  copy_params_into(full.params(), "1.", head.params());
  return wrap(std::make_unique<RuntimePolicy<Seq>>(direct_spec<RuntimePolicy<Seq>>(s), on, an, std::move(full)), {});
}

namespace detail {
template <class Variant, template <class> class Q>
TrainedPolicy train_lapa_as(const MethodInfo& info, const MethodConfig& cfg, const MethodData& data) {
  using Lam = typename Variant::template Lam<Q>;
  const MlpSizes& s = cfg.sizes;
  const LatentData d = latent_data(data, s.tanh_actions);
  const auto lam_ptr = train_stage1<Lam>(info, cfg, Variant::template lam_config<Q>(Variant::sizes(cfg), method_quantizer_config<Q>(cfg)),
                                         d, false);
  const Lam& lam = *lam_ptr;
  // Latent pretraining of a policy o_t -> z_t on the LAM's latents of all action-free data, then
  // its last layer is replaced by an action head and the whole policy is fine-tuned on D_labeled.
  // It never labels the expert set with actions.
  MlpSizes s1 = s;
  s1.chunk = 1;
  const auto au = annotate(lam, d.unl), ae = annotate(lam, d.exp);
  Mat<F> obs(s.obs_dim, au.observations.cols() + ae.observations.cols());
  Mat<F> lat(lam.latent_dim(), obs.cols());
  obs << au.observations, ae.observations;
  lat << au.latents, ae.latents;
  Network<Net> latent_pol(mlp_policy_config<F>(s1, lam.latent_dim()), derive_seed(cfg.seed, Stream::lapa_latent_policy));
  SupervisedTrainer<Net>(latent_pol, supervised_cfg(cfg, cfg.policy_steps, info.name + "/latent-pretrain", Stream::lapa_latent_policy))
      .fit(obs, lat);
  Network<Net> pol(mlp_policy_config<F>(s1, s.act_dim), derive_seed(cfg.seed, Stream::lapa_policy));
  const std::string head = std::to_string(2 * (latent_pol.net().depth() - 1)) + ".";  // the new action head keeps its fresh initialisation
  copy_params_into(pol.params(), "", latent_pol.params(), head);
  Mat<F> w, o, a;
  transitions(d.lab, 0, w, &o, &a);
  SupervisedTrainer<Net>(pol, supervised_cfg(cfg, cfg.policy_steps, info.name + "/finetune", Stream::lapa_policy)).fit(o, a);
  return wrap(std::make_unique<RuntimePolicy<Net>>(direct_spec<RuntimePolicy<Net>>(s), d.on, d.an, std::move(pol)), {});
}
}  // namespace detail

inline TrainedPolicy train_lapa(const MethodInfo& info, const MethodConfig& cfg, const MethodData& data) {
  return visit_lam(info.props, [&]<class Variant, template <class> class Q>() { return detail::train_lapa_as<Variant, Q>(info, cfg, data); });
}

}  // namespace clam
