#pragma once
// The supervised baselines: policies fitted to actions, without a latent action model.
//   bc          BC on D_labeled only (BC-AL)
//   bc-expert   privileged BC on D_expert WITH its true actions (a reference, not a competitor);
//               the same trainer, chosen by MethodProperties::needs_expert_actions
//   vpt         a supervised IDM on D_labeled labels D_expert with actions; BC on them
// Observations are z-scored with statistics of the data each method trains on, actions with
// those of its labelled data unless bounded (tanh) actions.
#include "common.hpp"

namespace clam {

inline TrainedPolicy train_bc(const MethodInfo& info, const MethodConfig& cfg, const MethodData& data) {
  using namespace detail;
  const auto& src = info.props.needs_expert_actions ? *data.expert : *data.labeled;
  const auto on = fit_obs(src);
  const auto an = fit_actions(src, cfg.sizes.tanh_actions);
  const auto d = normalized(src, on, &an);
  Mat<F> w, o, a;
  transitions(d, 0, w, &o, &a);
  return bc_policy(cfg, o, a, on, an, info.name, {});
}

inline TrainedPolicy train_vpt(const MethodInfo& info, const MethodConfig& cfg, const MethodData& data) {
  using namespace detail;
  const MlpSizes& s = cfg.sizes;
  // Statistics of the data the IDM is trained on (D_labeled); the expert set is normalised with them.
  const auto on = fit_obs(*data.labeled);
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
  return bc_policy(cfg, eo, pseudo, on, an, info.name, report);
}

}  // namespace clam
