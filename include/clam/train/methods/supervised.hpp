#pragma once
// The supervised baselines: policies fitted to actions, without a latent action model.
//   bc          BC on D_labeled only (BC-AL)
//   bc-expert   privileged BC on D_expert WITH its true actions (a reference, not a competitor);
//               the same trainer, chosen by MethodProperties::needs_expert_actions
//   vpt         a supervised IDM on D_labeled labels D_expert with actions; BC on them
// Observations are z-scored with D_unlabeled's statistics like every method's
// (detail::observation_stats; the set it trains on when the run has no D_unlabeled), actions with
// those of the set whose actions it fits unless bounded (tanh) actions.
// The policy is an MLP o_t -> a_t or, with MethodConfig::policy = act, an ACT-style policy on
// action chunks (act_policies.hpp).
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

inline TrainedPolicy train_vpt(const MethodInfo& info, const MethodConfig& cfg, const MethodData& data) {
  using namespace detail;
  const MlpSizes& s = cfg.sizes;
  if (data.labeled->is_image())
    throw ConfigError(info.name + ": image data needs an image IDM, which this trainer does not build yet (its IDM is an MLP over state windows)");
  const auto on = observation_stats(data, *data.labeled);
  const auto an = fit_actions(*data.labeled, s.tanh_actions);
  const auto lab = normalized(*data.labeled, on, &an);
  const auto exp = normalized(data.expert->without_actions(), on, nullptr);
  Mat<F> w, a;
  transitions(lab, s.context, w, nullptr, &a);
  Network<Net> idm(mlp_config<F>(s.idm_inputs(), s.idm_hidden, s.act_dim, s.negative_slope,
                                 s.tanh_actions ? OutputActivation::tanh : OutputActivation::none),
                   derive_seed(cfg.seed, Stream::vpt_idm));
  SupervisedTrainer<Net>(idm, supervised_cfg(cfg, cfg.idm_steps, info.name + "/idm", Stream::vpt_idm)).fit(w, a);
  auto idm_predict = [&](const Mat<F>& win) { return predict(idm, win); };
  MethodReport report;
  report.holdout_actions = score_actions(data.labeled_holdout, on, an, s.context, idm_predict);
  report.expert_actions = score_actions(data.expert, on, an, s.context, idm_predict);
  Mat<F> ew, eo;
  transitions(exp, s.context, ew, &eo, nullptr);
  const Mat<F> pseudo = predict(idm, ew);
  if (cfg.policy == PolicyKind::act)  // the expert windows, in the order transitions() lists them
    return act_bc_policy(cfg, {{&exp, all_windows(exp), pseudo}}, on, an, info.name, report);
  return bc_policy(cfg, eo, pseudo, on, an, info.name, report);
}

}  // namespace clam
