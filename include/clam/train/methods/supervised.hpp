#pragma once
// The supervised baselines: policies fitted to actions, without a latent action model.
//   bc          BC on D_labeled only (BC-AL)
//   bc-expert   privileged BC on D_expert WITH its true actions (a reference, not a competitor);
//               the same trainer, chosen by MethodProperties::needs_expert_actions
//   vpt         a supervised IDM on D_labeled labels D_expert with actions; BC on them. The IDM
//               is the MLP variant's over state windows and, on image frames, the ST-ViViT IDM
//               that clam-vivit trains (MethodConfig::vivit sizes, out = act_dim)
// Observations are z-scored with D_unlabeled's statistics like every method's
// (detail::observation_stats; the set it trains on when the run has no D_unlabeled), actions with
// those of the set whose actions it fits unless bounded (tanh) actions.
// The policy is an MLP o_t -> a_t or, with MethodConfig::policy = act, an ACT-style policy on
// action chunks (act_policies.hpp).
#include "../../models/st_vivit_idm.hpp"
#include "../../nn/activations.hpp"
#include "../../nn/sequential.hpp"
#include "../lam_variants.hpp"
#include "act_policies.hpp"
#include "common.hpp"

namespace clam {

inline TrainedPolicy train_bc(const MethodInfo& info, const MethodConfig& cfg, const MethodData& data) {
  using namespace detail;
  const auto& src = info.props.needs_expert_actions ? *data.expert : *data.labeled;
  const auto on = observation_stats(data, src);
  const auto an = fit_actions(src, cfg.sizes.tanh_actions);
  const auto d = normalized(src, on, &an);
  if (cfg.policy == PolicyKind::act) {
    const auto windows = all_windows(d);
    return act_bc_policy(cfg, {{&d, windows, window_actions(d, windows)}}, on, an, info.name, {});
  }
  Mat<F> w, o, a;
  transitions(d, 0, w, &o, &a);
  return bc_policy(cfg, o, a, on, an, info.name, {});
}

namespace detail {
// f(Network<Idm>) with VPT's inverse dynamics model o_{t-H} .. o_{t+1} -> a_t for d's observations:
// the MLP over state windows (MethodConfig::sizes.idm_hidden), the ST-ViViT IDM of clam-vivit
// over image windows (MethodConfig::vivit, its CLS token of o_{t+1} read out to act_dim values);
// a tanh output for bounded actions (on images a Tanh after the ST-ViViT IDM).
template <class Fn>
TrainedPolicy visit_vpt_idm(const MethodConfig& cfg, const TrajectoryDataset<F>& d, Fn&& f) {
  const MlpSizes& s = cfg.sizes;
  const std::uint64_t seed = derive_seed(cfg.seed, Stream::vpt_idm);
  if (!d.is_image())
    return f(Network<Net>(mlp_config<F>(s.idm_inputs(), s.idm_hidden, s.act_dim, s.negative_slope,
                                        s.tanh_actions ? OutputActivation::tanh : OutputActivation::none),
                          seed));
  const auto vc = st_vivit_idm_config<F>(LamVariant<Backbone::st_vivit>::sizes(cfg), s.act_dim);
  if (!s.tanh_actions) return f(Network<StVivitIdm<F>>(vc, seed));
  using Bounded = Sequential<StVivitIdm<F>, Tanh<F>>;
  return f(Network<Bounded>(typename Bounded::Config(vc, typename Tanh<F>::Config{}), seed));
}
}  // namespace detail

// VPT: the IDM is fitted to D_labeled's windows (gathered per batch: image frames are converted
// from uint8 batch by batch), labels every window of D_expert with a_t (batch by batch), and the
// policy is fitted to those labels.
inline TrainedPolicy train_vpt(const MethodInfo& info, const MethodConfig& cfg, const MethodData& data) {
  using namespace detail;
  const MlpSizes& s = cfg.sizes;
  const auto on = observation_stats(data, *data.labeled);
  const auto an = fit_actions(*data.labeled, s.tanh_actions);
  const auto lab = normalized(*data.labeled, on, &an);
  const auto exp = normalized(data.expert->without_actions(), on, nullptr);
  return visit_vpt_idm(cfg, lab, [&]<class Idm>(Network<Idm> idm) {
    SupervisedTrainer<Idm>(idm, supervised_cfg<Idm>(cfg, cfg.idm_steps, info.name + "/idm", Stream::vpt_idm))
        .fit(WindowBatches<F>(lab, s.context));
    auto idm_predict = [&](const Mat<F>& win) { return predict(idm, win); };
    MethodReport report;
    report.holdout_actions = score_actions(data.labeled_holdout, on, an, s.context, idm_predict);
    report.expert_actions = score_actions(data.expert, on, an, s.context, idm_predict);
    const Mat<F> pseudo = predict_windows(exp, s.context, idm_predict);  // a_t of every expert window, in WindowSampler order
    if (cfg.policy == PolicyKind::act) return act_bc_policy(cfg, {{&exp, all_windows(exp), pseudo}}, on, an, info.name, report);
    Mat<F> w, eo;
    transitions(exp, 0, w, &eo, nullptr);
    return bc_policy(cfg, eo, pseudo, on, an, info.name, report);
  });
}

}  // namespace clam
