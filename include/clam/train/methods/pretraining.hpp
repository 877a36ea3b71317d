#pragma once
// The pretraining baselines: representation or policy pretraining on action-free data, then a
// supervised fit to D_labeled's actions (no expert labelling).
//   dynamo   an encoder pretrained on D_unlabeled by next-embedding prediction (Cui et al. 2024);
//            a BC head on frozen embeddings of D_labeled. The encoder is an MLP on state vectors
//            and the IMPALA CNN of the ACT image policy on frames; the head is an MLP or, with
//            policy = act, the ACT-style state policy (StateTokens + ActPolicyHead) reading the
//            embedding, so that DynaMo ends with the policy family of the other methods on top
//            of its own frozen representation
//   lapa     VQ LAM pretraining; a policy pretrained on its latents of all action-free data gets
//            a fresh action head and is fine-tuned on D_labeled (Ye et al. 2024; the paper: BC
//            with a better initialisation); with policy = act both phases train the ACT policy on
//            chunks, and the fresh head is the ACT head's output layer (1.head.*)
#include <algorithm>
#include <numeric>
#include <span>
#include <string>
#include <vector>

#include "../dynamo.hpp"
#include "../lam_variants.hpp"
#include "../../nn/impala_encoder.hpp"
#include "../../nn/sequential.hpp"
#include "act_policies.hpp"
#include "common.hpp"
#include "latent.hpp"

namespace clam {

namespace detail {
// f(Network<Enc>) with DynaMo's observation encoder o -> e (MethodConfig::dynamo_embedding values)
// for d's observations: the MLP over state vectors (sizes.idm_hidden); on frames the IMPALA CNN
// of the ACT image policy (act_policy.encoder_channels and encoder_blocks), its feature map
// flattened and projected to the embedding by a Linear (ImpalaEncoder::Output::flat).
template <class Fn>
TrainedPolicy visit_dynamo_encoder(const MethodConfig& cfg, const TrajectoryDataset<F>& d, Fn&& f) {
  const MlpSizes& s = cfg.sizes;
  const std::uint64_t seed = derive_seed(cfg.seed, Stream::dynamo_encoder);
  if (!d.is_image()) return f(Network<Net>(mlp_config<F>(s.obs_dim, s.idm_hidden, cfg.dynamo_embedding, s.negative_slope), seed));
  typename ImpalaEncoder<F>::Config e;
  e.height = d.frame_shape().height;
  e.width = d.frame_shape().width;
  e.channels = d.frame_shape().channels;
  e.stage_channels = cfg.act_policy.encoder_channels;
  e.blocks = cfg.act_policy.encoder_blocks;
  e.output = ImpalaEncoder<F>::Output::flat;
  e.out = cfg.dynamo_embedding;
  return f(Network<ImpalaEncoder<F>>(e, seed));
}

// e = E(o) for the observations `columns` of d, batch by batch (frames converted per batch).
template <class Enc>
Mat<F> embed(const Network<Enc>& enc, const TrajectoryDataset<F>& d, const std::vector<Index>& columns) {
  return predict_in_batches(
      static_cast<Index>(columns.size()), eval_batch(d),
      [&](std::span<const Index> ids, Mat<F>& x) {
        ensure_shape(x, d.obs_dim(), static_cast<Index>(ids.size()));
        for (std::size_t j = 0; j < ids.size(); ++j)
          d.observation(columns[static_cast<std::size_t>(ids[j])], x.col(static_cast<Index>(j)).data());
      },
      [&](const Mat<F>& x) { return predict(enc, x); });
}
inline std::vector<Index> window_columns(const TrajectoryDataset<F>& d, const std::vector<WindowRef>& windows) {
  std::vector<Index> c;
  c.reserve(windows.size());
  for (const WindowRef& w : windows) c.push_back(d.episode_start(w.episode) + w.t);
  return c;
}

// policy = act: the ACT-style state policy (StateTokens + ActPolicyHead, the policy family of
// the other methods) on the frozen embeddings, fitted to action chunks of D_labeled; at run time
// Sequential<Enc, StateActPolicy>: "0.*" the encoder, "1.*" the policy.
template <class Enc>
TrainedPolicy dynamo_act_policy(const MethodInfo& info, const MethodConfig& cfg, const Network<Enc>& enc, const TrajectoryDataset<F>& lab,
                                const Normalizer<F>& on, const Normalizer<F>& an) {
  const MlpSizes& s = cfg.sizes;
  const Index E = enc.out_features();
  // D_labeled with its observations replaced by their embeddings (the same episodes and actions),
  // so that ChunkBatches builds the chunks as for every other ACT policy.
  std::vector<Index> all(static_cast<std::size_t>(lab.size()));
  std::iota(all.begin(), all.end(), Index(0));
  const Mat<F> e = embed(enc, lab, all);
  TrajectoryDataset<F> emb({E}, s.act_dim);
  for (Index k = 0; k < lab.num_episodes(); ++k) {
    const Index first = lab.episode_start(k), len = lab.episode_length(k);
    const Mat<F> ek = e.middleCols(first, len), ak = lab.actions().middleCols(first, len);
    emb.add_episode(ek, &ak);
  }
  const auto windows = all_windows(emb);
  ChunkBatches<F> src(s.act_dim, cfg.act_policy.chunk);
  src.add(emb, windows, window_actions(emb, windows));
  using P = StateActPolicy<F>;
  MethodConfig on_embeddings = cfg;  // the policy reads embeddings computed once, not frames: nothing to shift
  on_embeddings.policy_shift = {};
  const Network<P> pol = fit_act_policy<P>(on_embeddings, src, act_policy_config<P>(cfg, emb, s.act_dim), cfg.policy_steps,
                                           info.name + "/bc-head", Stream::dynamo_head);
  using Full = Sequential<Enc, P>;
  Network<Full> full(typename Full::Config(enc.net().config(), pol.net().config()));
  copy_params_into(full.params(), "0.", enc.params());
  copy_params_into(full.params(), "1.", pol.params());
  using RP = RuntimePolicy<Full>;
  return wrap(std::make_unique<RP>(act_spec<RP>(cfg, lab, s.act_dim), on, an, std::move(full)), MethodReport{});
}
}  // namespace detail

// DynaMo: the encoder, a latent IDM and an FDM on embeddings pretrained on D_unlabeled
// (DynamoPretrainer, frames gathered per batch), then a policy head on the frozen embeddings of
// D_labeled: an MLP e -> a_t, or with policy = act the ACT-style state policy on e
// (dynamo_act_policy). The run-time policy is encoder then head, taking o (a state vector or a
// uint8 frame).
inline TrainedPolicy train_dynamo(const MethodInfo& info, const MethodConfig& cfg, const MethodData& data) {
  using namespace detail;
  const MlpSizes& s = cfg.sizes;
  const auto on = observation_stats(data, *data.unlabeled);
  const auto an = fit_actions(*data.labeled, s.tanh_actions);
  const auto unl = normalized(*data.unlabeled, on, nullptr);
  const auto lab = normalized(*data.labeled, on, &an);
  const Index E = cfg.dynamo_embedding, L = s.latent_dim;
  return visit_dynamo_encoder(cfg, unl, [&]<class Enc>(Network<Enc> enc) {
    Network<Net> idm(mlp_config<F>(2 * E, s.idm_hidden, L, s.negative_slope), derive_seed(cfg.seed, Stream::dynamo_idm));
    Network<Net> fdm(mlp_config<F>(E + L, s.fdm_hidden, E, s.negative_slope), derive_seed(cfg.seed, Stream::dynamo_fdm));
    typename DynamoPretrainer<Enc, Net, Net>::Config dc;
    dc.steps = cfg.lam_steps;
    dc.batch_size = cfg.batch_size;
    dc.cov_weight = cfg.dynamo_cov_weight;
    dc.optim = adamw(cfg.lam_lr, cfg.lam_weight_decay);
    dc.seed = cfg.seed;
    dc.log = cfg.log;
    DynamoPretrainer<Enc, Net, Net>(enc, idm, fdm, unl, dc).run();
    if (cfg.policy == PolicyKind::act) return dynamo_act_policy(info, cfg, enc, lab, on, an);
    // MLP head on frozen embeddings of the labelled set's transitions o_t.
    const auto windows = all_windows(lab);
    const Mat<F> e = embed(enc, lab, window_columns(lab, windows)), a = window_actions(lab, windows);
    Network<Net> head(mlp_config<F>(E, s.policy_hidden, s.act_dim, s.negative_slope,
                                    s.tanh_actions ? OutputActivation::tanh : OutputActivation::none),
                      derive_seed(cfg.seed, Stream::dynamo_head));
    SupervisedTrainer<Net>(head, supervised_cfg(cfg, cfg.policy_steps, info.name + "/bc-head", Stream::dynamo_head)).fit(e, a);
    // The run-time policy is encoder then head: "0.*" and "1.*" of one Sequential.
    using Seq = Sequential<Enc, Net>;
    Network<Seq> full(typename Seq::Config(enc.net().config(), head.net().config()));
    copy_params_into(full.params(), "0.", enc.params());
    copy_params_into(full.params(), "1.", head.params());
    using RP = RuntimePolicy<Seq>;
    auto spec = direct_spec<RP>(s);
    spec.frame = lab.frame_shape();  // {} for state vectors; frames: act() takes the uint8 frame
    return wrap(std::make_unique<RP>(spec, on, an, std::move(full)), MethodReport{});
  });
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
  if (cfg.policy == PolicyKind::act) {  // the same with ACT policies on chunks; the new head is the ACT head's output layer
    const auto au = annotate(lam, d.unl, 512, false), ae = annotate(lam, d.exp, 512, false);
    ChunkBatches<F> latents(lam.latent_dim(), cfg.act_policy.chunk);
    latents.add(d.unl, au.windows, au.latents);
    latents.add(d.exp, ae.windows, ae.latents);
    const auto lab_windows = all_windows(d.lab);
    ChunkBatches<F> actions(s.act_dim, cfg.act_policy.chunk);
    actions.add(d.lab, lab_windows, window_actions(d.lab, lab_windows));
    return visit_act_policy(d.lab, [&]<class P>() {
      const Network<P> latent_pol = fit_act_policy<P>(cfg, latents, act_policy_config<P>(cfg, d.lab, lam.latent_dim()), cfg.policy_steps,
                                                      info.name + "/latent-pretrain", Stream::lapa_latent_policy);
      Network<P> pol = fit_act_policy<P>(cfg, actions, act_policy_config<P>(cfg, d.lab, s.act_dim), cfg.policy_steps, info.name + "/finetune",
                                         Stream::lapa_policy, &latent_pol, "1.head.");
      using RP = RuntimePolicy<P>;
      return wrap(std::make_unique<RP>(act_spec<RP>(cfg, d.lab, s.act_dim), d.on, d.an, std::move(pol)), MethodReport{});
    });
  }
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
