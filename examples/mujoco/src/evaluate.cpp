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

namespace {

// The control loop shared by every kind of policy: `act(obs, action)` chooses the action.
template <class Act>
EpisodeStats rollout(Env& env, Act&& act, std::vector<float>* observations, std::vector<float>* actions,
                     std::vector<float>* rewards) {
  std::vector<float> obs(env.obs_dim()), a(env.act_dim());
  EpisodeStats st;
  for (;;) {
    env.observation(obs);
    act(std::span<const float>(obs), std::span<float>(a));
    // Store the action the env actually applies (clipped, finite): that is the label.
    for (int i = 0; i < env.act_dim(); ++i) {
      float v = std::isfinite(a[i]) ? a[i] : 0.0f;
      v = std::min(std::max(v, env.action_low()[i]), env.action_high()[i]);
      a[i] = v;
    }
    if (observations) observations->insert(observations->end(), obs.begin(), obs.end());
    if (actions) actions->insert(actions->end(), a.begin(), a.end());
    const StepResult r = env.step(a);
    if (rewards) rewards->push_back(static_cast<float>(r.reward));
    st.ret += r.reward;
    st.success = st.success || r.success;
    ++st.length;
    if (r.done()) break;
  }
  return st;
}

// n rollouts, one env and one policy (from `make_policy`) per worker; `run(env, policy, env_seed,
// policy_seed)` plays one episode.
template <class Factory, class Run>
EvalResult evaluate_rollouts(const EnvFactory& make_env, const Factory& make_policy, int n_rollouts,
                             std::uint64_t seed, int threads, Run run) {
  if (n_rollouts < 1) throw std::invalid_argument("evaluate: n_rollouts must be >= 1");
  EvalResult res;
  res.returns.resize(n_rollouts);
  res.successes.resize(n_rollouts);
  res.lengths.resize(n_rollouts);
  parallel_jobs(n_rollouts, threads, [&](int) {
    auto env = make_env();
    auto policy = make_policy();
    if (!env || !policy) throw std::runtime_error("evaluate: factory returned null");
    using P = typename decltype(policy)::element_type;
    return [&, env = std::shared_ptr<Env>(std::move(env)), policy = std::shared_ptr<P>(std::move(policy))](long i) {
      const EpisodeStats st = run(*env, *policy, mix_seed(seed, 2 * static_cast<std::uint64_t>(i)),
                                  mix_seed(seed, 2 * static_cast<std::uint64_t>(i) + 1));
      res.returns[i] = st.ret;
      res.successes[i] = st.success ? 1 : 0;
      res.lengths[i] = st.length;
    };
  });
  return res;
}

}  // namespace

EpisodeStats run_episode(Env& env, Policy& policy, std::uint64_t env_seed, std::uint64_t policy_seed,
                         std::vector<float>* observations, std::vector<float>* actions,
                         std::vector<float>* rewards) {
  env.reset(env_seed);
  policy.reset(policy_seed);
  return rollout(env, [&](std::span<const float> obs, std::span<float> a) { policy.act(obs, a); }, observations,
                 actions, rewards);
}

EpisodeStats run_episode(Env& env, ImagePolicy& policy, FrameSize frames, std::uint64_t env_seed,
                         std::uint64_t policy_seed) {
  std::vector<std::uint8_t> frame(frames.bytes());
  env.reset(env_seed);
  policy.reset(policy_seed);
  return rollout(
      env,
      [&](std::span<const float> obs, std::span<float> a) {
        env.render(frames.width, frames.height, frame);
        policy.act(obs, frame, a);
      },
      nullptr, nullptr, nullptr);
}

EvalResult evaluate(const EnvFactory& make_env, const PolicyFactory& make_policy, int n_rollouts,
                    std::uint64_t seed, int threads) {
  return evaluate_rollouts(make_env, make_policy, n_rollouts, seed, threads,
                           [](Env& env, Policy& p, std::uint64_t es, std::uint64_t ps) {
                             return run_episode(env, p, es, ps);
                           });
}

EvalResult evaluate(const EnvFactory& make_env, const ImagePolicyFactory& make_policy, FrameSize frames,
                    int n_rollouts, std::uint64_t seed, int threads) {
  if (frames.width < 1 || frames.height < 1)
    throw std::invalid_argument("evaluate: bad frame size " + std::to_string(frames.width) + "x" +
                                std::to_string(frames.height));
  return evaluate_rollouts(make_env, make_policy, n_rollouts, seed, threads,
                           [frames](Env& env, ImagePolicy& p, std::uint64_t es, std::uint64_t ps) {
                             return run_episode(env, p, frames, es, ps);
                           });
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
