#include "clam_mujoco/evaluate.hpp"

#include <algorithm>
#include <cmath>
#include <numeric>
#include <stdexcept>

#include "clam_mujoco/parallel.hpp"
#include "clam_mujoco/seeds.hpp"

namespace clam::mujoco {

double EvalResult::mean_return() const {
  return returns.empty() ? 0.0 : std::accumulate(returns.begin(), returns.end(), 0.0) / returns.size();
}
double EvalResult::std_return() const {
  if (returns.size() < 2) return 0.0;
  const double m = mean_return();
  double s = 0;
  for (double r : returns) s += (r - m) * (r - m);
  return std::sqrt(s / (returns.size() - 1));
}
double EvalResult::success_rate() const {
  if (successes.empty()) return 0.0;
  double s = 0;
  for (auto v : successes) s += v;
  return s / successes.size();
}
double EvalResult::mean_length() const {
  if (lengths.empty()) return 0.0;
  return std::accumulate(lengths.begin(), lengths.end(), 0.0) / lengths.size();
}

double ReferenceScores::normalize(double ret) const {
  const double span = expert_return - random_return;
  if (!(std::abs(span) > 1e-9))
    throw std::runtime_error("ReferenceScores: expert return " + std::to_string(expert_return) +
                             " equals random return " + std::to_string(random_return));
  return (ret - random_return) / span;
}

double ReferenceScores::score(const EvalResult& r) const {
  return scoring == Scoring::success_rate ? r.success_rate() : normalize(r.mean_return());
}

EpisodeStats run_episode(Env& env, Policy& policy, std::uint64_t env_seed, std::uint64_t policy_seed,
                         std::vector<float>* observations, std::vector<float>* actions,
                         std::vector<float>* rewards) {
  env.reset(env_seed);
  policy.reset(policy_seed);
  std::vector<float> obs(env.obs_dim()), act(env.act_dim());
  EpisodeStats st;
  for (;;) {
    env.observation(obs);
    policy.act(obs, act);
    // Store the action the env actually applies (clipped, finite): that is the label.
    for (int i = 0; i < env.act_dim(); ++i) {
      float a = std::isfinite(act[i]) ? act[i] : 0.0f;
      a = std::min(std::max(a, env.action_low()[i]), env.action_high()[i]);
      act[i] = a;
    }
    if (observations) observations->insert(observations->end(), obs.begin(), obs.end());
    if (actions) actions->insert(actions->end(), act.begin(), act.end());
    const StepResult r = env.step(act);
    if (rewards) rewards->push_back(static_cast<float>(r.reward));
    st.ret += r.reward;
    st.success = st.success || r.success;
    ++st.length;
    if (r.done()) break;
  }
  return st;
}

EvalResult evaluate(const EnvFactory& make_env, const PolicyFactory& make_policy, int n_rollouts,
                    std::uint64_t seed, int threads) {
  if (n_rollouts < 1) throw std::invalid_argument("evaluate: n_rollouts must be >= 1");
  EvalResult res;
  res.returns.resize(n_rollouts);
  res.successes.resize(n_rollouts);
  res.lengths.resize(n_rollouts);
  parallel_jobs(n_rollouts, threads, [&](int) {
    auto env = make_env();
    auto policy = make_policy();
    if (!env || !policy) throw std::runtime_error("evaluate: factory returned null");
    return [&, env = std::shared_ptr<Env>(std::move(env)),
            policy = std::shared_ptr<Policy>(std::move(policy))](long i) {
      const EpisodeStats st = run_episode(*env, *policy, mix_seed(seed, 2 * static_cast<std::uint64_t>(i)),
                                          mix_seed(seed, 2 * static_cast<std::uint64_t>(i) + 1));
      res.returns[i] = st.ret;
      res.successes[i] = st.success ? 1 : 0;
      res.lengths[i] = st.length;
    };
  });
  return res;
}

namespace {
class CallbackPolicy final : public Policy {
 public:
  explicit CallbackPolicy(const PolicyFn& fn) : fn_(fn) {}
  void reset(std::uint64_t) override {}
  void act(std::span<const float> obs, std::span<float> action) override { fn_(obs, action); }

 private:
  const PolicyFn& fn_;
};
}  // namespace

EvalResult evaluate(const EnvFactory& make_env, const PolicyFn& policy, int n_rollouts,
                    std::uint64_t seed, int threads) {
  if (!policy) throw std::invalid_argument("evaluate: empty policy callback");
  return evaluate(make_env, PolicyFactory([&] { return std::make_unique<CallbackPolicy>(policy); }),
                  n_rollouts, seed, threads);
}

}  // namespace clam::mujoco
