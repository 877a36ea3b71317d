#pragma once
// The latent-action methods: stage 1 of Algorithm 1 trains a latent action model (LAM) on
// D_unlabeled with the action decoder on D_labeled, stage 2 labels D_expert with the IDM's
// latents and fits a latent policy on them; at run time a = decoder(policy(o)).
//   clam-mlp          continuous latent + joint decoder training (the paper's method)
//   clam-transformer  the same with Transformer IDM and FDM over the window's frames
//   clam-mlp-nojt     continuous latent, decoder trained afterwards on the frozen IDM (ablation)
//   vq-jt             vector-quantised latent + joint training (ablation)
//   lapo              vector-quantised latent, decoder trained afterwards (LAPO-style)
//   clam-vivit        clam-mlp's recipe with ST-ViViT IDM and FDM over image frames
//   lapo-vivit        lapo's recipe with ST-ViViT IDM and FDM over image frames
// One trainer serves them all: the latent (quantizer), joint training and the IDM / FDM family
// are MethodProperties (lam_variants.hpp turns them into types). Observations are z-scored with
// D_unlabeled statistics, actions with D_labeled statistics unless bounded (tanh) actions. The
// latent policy is an MLP or, with MethodConfig::policy = act, an ACT-style policy on latent
// chunks z_t .. z_{t+k-1} (act_policies.hpp).
#include <memory>

#include "../lam_variants.hpp"
#include "../latent_annotator.hpp"
#include "../stage1_trainer.hpp"
#include "../stage2.hpp"
#include "act_policies.hpp"
#include "common.hpp"

namespace clam {

namespace detail {
// The data of a LAM method, normalised: observation statistics from D_unlabeled, action
// statistics from D_labeled.
struct LatentData {
  Normalizer<F> on, an;
  TrajectoryDataset<F> unl, lab, exp;
};
inline LatentData latent_data(const MethodData& d, bool tanh_actions) {
  LatentData out;
  out.on = observation_stats(d, *d.unlabeled);
  out.an = fit_actions(*d.labeled, tanh_actions);
  out.unl = normalized(d.unlabeled->without_actions(), out.on, nullptr);
  out.lab = normalized(*d.labeled, out.on, &out.an);
  out.exp = normalized(d.expert->without_actions(), out.on, nullptr);
  return out;
}

// Stage 1 (Algorithm 1) for the method's joint setting; with `decoder_after` a decoder is fitted
// on the frozen IDM afterwards (the no-joint-training ablation).
template <class Lam>
std::shared_ptr<Lam> train_stage1(const MethodInfo& info, const MethodConfig& cfg, const typename Lam::Config& lam_cfg, const LatentData& d,
                                  bool decoder_after) {
  auto lam = std::make_shared<Lam>(lam_cfg, cfg.seed);
  typename Stage1Trainer<Lam>::Config c;
  c.steps = cfg.lam_steps;
  c.batch_size = c.decoder_batch_size = cfg.batch_size;
  c.decoder_every = cfg.decoder_every;
  c.beta = cfg.beta;
  c.joint = info.props.joint;
  c.lam_optim = adamw(cfg.lam_lr, cfg.lam_weight_decay);
  c.decoder_optim = adamw(cfg.decoder_lr, cfg.decoder_weight_decay);
  c.warmup_steps = cfg.warmup_steps;
  c.seed = cfg.seed;
  c.log = cfg.log;
  Stage1Trainer<Lam> tr(*lam, d.unl, d.lab, c);
  tr.run();
  if (decoder_after) tr.train_decoder_frozen();
  return lam;
}

// IDM + decoder actions (normalised) for every window column, in batches of 1024.
template <class Lam>
Mat<F> decode_windows(const Lam& lam, const Mat<F>& win) {
  typename Lam::Cache c;
  Mat<F> out(lam.act_dim(), win.cols()), a;
  for (Index st = 0; st < win.cols(); st += 1024) {
    const Index n = std::min<Index>(1024, win.cols() - st);
    const Mat<F> wb = win.middleCols(st, n);
    lam.encode(wb, c, Context::eval());
    lam.decode(c.z, a, c, Context::eval());
    out.middleCols(st, n) = a;
  }
  return out;
}

template <class Variant, template <class> class Q>
TrainedPolicy train_latent_as(const MethodInfo& info, const MethodConfig& cfg, const MethodData& data) {
  using Lam = typename Variant::template Lam<Q>;
  const MlpSizes& s = cfg.sizes;
  const LatentData d = latent_data(data, s.tanh_actions);
  const auto sizes = Variant::sizes(cfg);
  const auto qc = method_quantizer_config<Q>(cfg);
  const auto lam_ptr = train_stage1<Lam>(info, cfg, Variant::template lam_config<Q>(sizes, qc), d, !info.props.joint);
  const Lam& lam = *lam_ptr;
  auto decode = [&](const Mat<F>& win) { return decode_windows(lam, win); };
  MethodReport report;
  report.holdout_actions = score_actions(data.labeled_holdout, d.on, d.an, s.context, decode);
  report.expert_actions = score_actions(data.expert, d.on, d.an, s.context, decode);
  // Stage 2: annotate the expert set, train the latent policy.
  const bool act = cfg.policy == PolicyKind::act;
  const auto ann = annotate(lam, d.exp, 512, /*with_observations*/ !act);
  const std::string name = info.name + "/latent-policy";
  TrainedPolicy t;
  if (act) {  // chunks z_t .. z_{t+k-1}, frames gathered per batch
    ChunkBatches<F> src(lam.latent_dim(), cfg.act_policy.chunk);
    src.add(d.exp, ann.windows, ann.latents);
    t = visit_act_policy(d.exp, [&]<class P>() {
      Network<P> pol = fit_act_policy<P>(cfg, src, act_policy_config<P>(cfg, d.exp, lam.latent_dim()), cfg.policy_steps, name,
                                         Stream::latent_policy);
      using RP = RuntimePolicy<P, Net>;
      return wrap(std::make_unique<RP>(act_spec<RP>(cfg, d.exp, lam.latent_dim()), d.on, d.an, std::move(pol), Network<Net>(lam.decoder())),
                  report);
    });
  } else {
    Network<Net> pol(mlp_policy_config<F>(s, lam.latent_dim()), derive_seed(cfg.seed, Stream::latent_policy));
    SupervisedTrainer<Net>(pol, supervised_cfg(cfg, cfg.policy_steps, name, Stream::latent_policy))
        .fit(ann.observations, chunk_targets(ann.latents, ann.windows, s.chunk));
    const typename RuntimePolicy<Net, Net>::Spec spec{.obs_dim = s.obs_dim, .act_dim = s.act_dim, .latent_dim = lam.latent_dim(),
                                                     .chunk = s.chunk, .open_loop_chunk = false, .normalize_actions = !s.tanh_actions};
    t = wrap(std::make_unique<RuntimePolicy<Net, Net>>(spec, d.on, d.an, std::move(pol), Network<Net>(lam.decoder())), report);
  }
  auto annot = std::make_shared<LamAnnotator<Variant, Q>>(lam_ptr, sizes, d.on, d.an, !s.tanh_actions);
  t.save_model = [annot, name = info.name](const std::string& path) { annot->save(path, name); };
  return t;
}
}  // namespace detail

inline TrainedPolicy train_latent(const MethodInfo& info, const MethodConfig& cfg, const MethodData& data) {
  return visit_lam(info.props, [&]<class Variant, template <class> class Q>() { return detail::train_latent_as<Variant, Q>(info, cfg, data); });
}

}  // namespace clam
