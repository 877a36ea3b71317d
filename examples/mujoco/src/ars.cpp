#include "clam_mujoco/ars.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <numeric>
#include <sstream>
#include <stdexcept>

#include <clam/core/rng.hpp>

#include "clam_mujoco/parallel.hpp"
#include "clam_mujoco/seeds.hpp"

namespace clam::mujoco {

ArsConfig ArsConfig::hopper() {
  ArsConfig c;
  c.directions = 8;
  c.top = 4;
  c.step_size = 0.01;
  c.noise = 0.025;
  c.reward_shift = 1.0;
  return c;
}

ArsConfig ArsConfig::halfcheetah() {
  ArsConfig c;
  c.directions = 32;
  c.top = 4;
  c.step_size = 0.02;
  c.noise = 0.03;
  c.reward_shift = 0.0;
  return c;
}

// "r2": random numbers from clam::Rng since data format 2 (other streams, so other runs).
std::string ArsConfig::key() const {
  char buf[256];
  std::snprintf(buf, sizeof buf, "ars-v2t r2 it=%d N=%d b=%d a=%a nu=%a H=%d shift=%a ev=%d er=%d seed=%llu",
                iterations, directions, top, step_size, noise, horizon, reward_shift, eval_every,
                eval_rollouts, static_cast<unsigned long long>(seed));
  return buf;
}

const ArsSnapshot& ArsResult::best() const {
  if (snapshots.empty()) throw std::logic_error("ArsResult: no snapshots");
  return *std::max_element(snapshots.begin(), snapshots.end(),
                           [](const auto& a, const auto& b) { return a.eval_return < b.eval_return; });
}

const ArsSnapshot& ArsResult::medium(double fraction) const {
  const ArsSnapshot& b = best();
  const double target = snapshots.front().eval_return +
                        fraction * (b.eval_return - snapshots.front().eval_return);
  const ArsSnapshot* pick = &snapshots.front();
  for (const auto& s : snapshots) {
    if (s.iteration >= b.iteration) break;
    if (std::abs(s.eval_return - target) < std::abs(pick->eval_return - target)) pick = &s;
  }
  return *pick;
}

namespace {

struct RolloutOut {
  double ret = 0.0;
  long steps = 0;
  std::vector<double> sum, sumsq;  // state statistics of this rollout (V2 normalisation)
};

// One rollout of the linear policy W (act x obs) with fixed normalisation.
RolloutOut rollout(Env& env, const std::vector<double>& W, const std::vector<double>& mean,
                   const std::vector<double>& inv_std, std::uint64_t seed, int horizon, double shift,
                   bool collect, std::vector<float>& obs, std::vector<float>& act) {
  const int n = env.obs_dim(), m = env.act_dim();
  RolloutOut out;
  if (collect) {
    out.sum.assign(n, 0.0);
    out.sumsq.assign(n, 0.0);
  }
  env.reset(seed);
  const auto lo = env.action_low(), hi = env.action_high();
  for (int t = 0; t < horizon; ++t) {
    env.observation(obs);
    if (collect)
      for (int i = 0; i < n; ++i) {
        out.sum[i] += obs[i];
        out.sumsq[i] += static_cast<double>(obs[i]) * obs[i];
      }
    for (int r = 0; r < m; ++r) {
      double a = 0.0;
      const double* w = W.data() + static_cast<std::size_t>(r) * n;
      for (int c = 0; c < n; ++c) a += w[c] * (obs[c] - mean[c]) * inv_std[c];
      act[r] = static_cast<float>(std::clamp(a, static_cast<double>(lo[r]), static_cast<double>(hi[r])));
    }
    const StepResult s = env.step(act);
    out.ret += s.reward - shift;
    ++out.steps;
    if (s.done()) break;
  }
  return out;
}

}  // namespace

ArsResult train_ars(const EnvFactory& make_env, const ArsConfig& cfg, const ArsProgress& progress) {
  if (cfg.directions < 1 || cfg.top < 1 || cfg.top > cfg.directions)
    throw std::invalid_argument("ArsConfig: need 1 <= top <= directions, got top=" +
                                std::to_string(cfg.top) + " directions=" + std::to_string(cfg.directions));
  if (cfg.iterations < 0 || cfg.horizon < 1 || cfg.eval_every < 1 || cfg.eval_rollouts < 1)
    throw std::invalid_argument("ArsConfig: iterations >= 0, horizon, eval_every, eval_rollouts >= 1");
  const auto t0 = std::chrono::steady_clock::now();
  const int workers = resolve_threads(cfg.threads, 2L * cfg.directions);
  std::vector<std::unique_ptr<Env>> envs;
  for (int w = 0; w < workers; ++w) envs.push_back(make_env());
  const int n = envs[0]->obs_dim(), m = envs[0]->act_dim();
  const std::size_t nw = static_cast<std::size_t>(n) * m;

  std::vector<double> W(nw, 0.0), mean(n, 0.0), stdv(n, 1.0), inv_std(n, 1.0);
  double st_count = 0.0;
  std::vector<double> st_sum(n, 0.0), st_sumsq(n, 0.0);
  long env_steps = 0;
  ArsResult result;

  auto evaluate_now = [&](int iteration) {
    std::vector<double> rets(cfg.eval_rollouts);
    parallel_jobs(cfg.eval_rollouts, workers, [&](int w) {
      return [&, w, obs = std::vector<float>(n), act = std::vector<float>(m)](long j) mutable {
        rets[j] = rollout(*envs[w], W, mean, inv_std, mix_seed(cfg.seed, 0xE7A1000000ull + j),
                          cfg.horizon, 0.0, false, obs, act)
                      .ret;
      };
    });
    ArsSnapshot s;
    s.iteration = iteration;
    s.env_steps = env_steps;
    s.eval_return = std::accumulate(rets.begin(), rets.end(), 0.0) / rets.size();
    s.params = {n, m, W, mean, stdv};
    result.snapshots.push_back(std::move(s));
    if (progress)
      progress(result.snapshots.back(),
               std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
  };

  evaluate_now(0);
  const int N = cfg.directions;
  std::vector<std::vector<double>> delta(N, std::vector<double>(nw));
  std::vector<RolloutOut> outs(2 * N);
  for (int it = 1; it <= cfg.iterations; ++it) {
    for (int k = 0; k < N; ++k) {
      Rng rng(mix_seed(cfg.seed, (static_cast<std::uint64_t>(it) << 20) + k));
      for (auto& d : delta[k]) d = rng.normal();
    }
    parallel_jobs(2L * N, workers, [&](int w) {
      return [&, w, Wp = std::vector<double>(nw), obs = std::vector<float>(n),
              act = std::vector<float>(m)](long job) mutable {
        const int k = static_cast<int>(job / 2);
        const double sign = (job % 2 == 0) ? 1.0 : -1.0;
        for (std::size_t i = 0; i < nw; ++i) Wp[i] = W[i] + sign * cfg.noise * delta[k][i];
        // Antithetic pair shares the env seed (common random numbers).
        const std::uint64_t seed = mix_seed(cfg.seed, (static_cast<std::uint64_t>(it) << 20) + 0x80000 + k);
        outs[job] = rollout(*envs[w], Wp, mean, inv_std, seed, cfg.horizon, cfg.reward_shift, true, obs, act);
      };
    });
    // Rank directions by max(r+, r-), keep the top b.
    std::vector<int> order(N);
    std::iota(order.begin(), order.end(), 0);
    std::stable_sort(order.begin(), order.end(), [&](int a, int b) {
      return std::max(outs[2 * a].ret, outs[2 * a + 1].ret) > std::max(outs[2 * b].ret, outs[2 * b + 1].ret);
    });
    std::vector<double> used;
    for (int i = 0; i < cfg.top; ++i) {
      used.push_back(outs[2 * order[i]].ret);
      used.push_back(outs[2 * order[i] + 1].ret);
    }
    const double mu = std::accumulate(used.begin(), used.end(), 0.0) / used.size();
    double var = 0.0;
    for (double r : used) var += (r - mu) * (r - mu);
    double sigma = std::sqrt(var / used.size());
    if (!(sigma > 1e-8)) sigma = 1.0;
    const double scale = cfg.step_size / (cfg.top * sigma);
    for (int i = 0; i < cfg.top; ++i) {
      const int k = order[i];
      const double diff = outs[2 * k].ret - outs[2 * k + 1].ret;
      for (std::size_t j = 0; j < nw; ++j) W[j] += scale * diff * delta[k][j];
    }
    // V2: update the state statistics with every state seen this iteration, in job order.
    for (const auto& o : outs) {
      env_steps += o.steps;
      st_count += static_cast<double>(o.steps);
      for (int i = 0; i < n; ++i) {
        st_sum[i] += o.sum[i];
        st_sumsq[i] += o.sumsq[i];
      }
    }
    for (int i = 0; i < n; ++i) {
      mean[i] = st_sum[i] / st_count;
      const double v = std::max(st_sumsq[i] / st_count - mean[i] * mean[i], 0.0);
      stdv[i] = std::sqrt(v);
      inv_std[i] = stdv[i] > 1e-8 ? 1.0 / stdv[i] : 1.0;
    }
    if (it % cfg.eval_every == 0 || it == cfg.iterations) evaluate_now(it);
  }
  result.env_steps = env_steps;
  result.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return result;
}

namespace {

void put_vec(std::ostream& os, const char* tag, const std::vector<double>& v) {
  os << tag << ' ' << v.size();
  char b[40];
  for (double x : v) {
    std::snprintf(b, sizeof b, " %a", x);  // hex float: exact round trip
    os << b;
  }
  os << '\n';
}

[[noreturn]] void bad(const std::filesystem::path& f, const std::string& what) {
  throw std::runtime_error("clam::mujoco: ARS cache '" + f.string() + "' is damaged: " + what +
                           " (delete it to retrain)");
}

double read_double(std::istream& is, const std::filesystem::path& f, const char* field) {
  std::string tok;
  if (!(is >> tok)) bad(f, std::string("missing ") + field);
  char* end = nullptr;
  const double v = std::strtod(tok.c_str(), &end);
  if (end == tok.c_str() || *end != '\0') bad(f, std::string("bad number '") + tok + "' in " + field);
  return v;
}

std::vector<double> get_vec(std::istream& is, const std::filesystem::path& f, const char* tag) {
  std::string t;
  std::size_t k = 0;
  if (!(is >> t >> k) || t != tag) bad(f, std::string("expected '") + tag + "'");
  if (k > 1000000) bad(f, std::string("implausible length in ") + tag);
  std::vector<double> v(k);
  for (auto& x : v) x = read_double(is, f, tag);
  return v;
}

}  // namespace

void save_ars(const std::filesystem::path& file, const ArsResult& r, const std::string& key) {
  std::filesystem::create_directories(file.parent_path());
  const auto tmp = file.string() + ".tmp";
  {
    std::ofstream os(tmp, std::ios::trunc);
    if (!os) throw std::runtime_error("clam::mujoco: cannot write ARS cache '" + tmp + "'");
    os << "clam-mujoco-ars 1\n";
    os << "key " << key << '\n';
    char b[64];
    std::snprintf(b, sizeof b, "%a", r.seconds);
    os << "seconds " << b << "\nenv_steps " << r.env_steps << "\nsnapshots " << r.snapshots.size() << '\n';
    for (const auto& s : r.snapshots) {
      std::snprintf(b, sizeof b, "%a", s.eval_return);
      os << "snapshot " << s.iteration << ' ' << s.env_steps << ' ' << b << ' ' << s.params.obs_dim
         << ' ' << s.params.act_dim << '\n';
      put_vec(os, "mean", s.params.mean);
      put_vec(os, "std", s.params.std);
      put_vec(os, "weights", s.params.weights);
    }
    os << "end\n";
    if (!os) throw std::runtime_error("clam::mujoco: writing ARS cache '" + tmp + "' failed");
  }
  std::filesystem::rename(tmp, file);  // atomic: a crash never leaves a half-written cache
}

std::optional<ArsResult> load_ars(const std::filesystem::path& file, const std::string& key) {
  std::ifstream is(file);
  if (!is) return std::nullopt;
  std::string line;
  if (!std::getline(is, line) || line != "clam-mujoco-ars 1") bad(file, "bad header '" + line + "'");
  if (!std::getline(is, line) || line.rfind("key ", 0) != 0) bad(file, "missing key");
  if (line.substr(4) != key) return std::nullopt;  // made with other settings: stale
  ArsResult r;
  std::string tag;
  std::size_t count = 0;
  if (!(is >> tag) || tag != "seconds") bad(file, "missing seconds");
  r.seconds = read_double(is, file, "seconds");
  if (!(is >> tag >> r.env_steps) || tag != "env_steps") bad(file, "missing env_steps");
  if (!(is >> tag >> count) || tag != "snapshots" || count == 0 || count > 100000)
    bad(file, "bad snapshot count");
  for (std::size_t i = 0; i < count; ++i) {
    ArsSnapshot s;
    if (!(is >> tag >> s.iteration >> s.env_steps) || tag != "snapshot") bad(file, "bad snapshot line");
    s.eval_return = read_double(is, file, "eval_return");
    if (!(is >> s.params.obs_dim >> s.params.act_dim)) bad(file, "bad dims");
    s.params.mean = get_vec(is, file, "mean");
    s.params.std = get_vec(is, file, "std");
    s.params.weights = get_vec(is, file, "weights");
    const auto n = static_cast<std::size_t>(s.params.obs_dim);
    if (s.params.mean.size() != n || s.params.std.size() != n ||
        s.params.weights.size() != n * static_cast<std::size_t>(s.params.act_dim))
      bad(file, "shape mismatch in snapshot " + std::to_string(i));
    r.snapshots.push_back(std::move(s));
  }
  if (!(is >> tag) || tag != "end") bad(file, "truncated (no 'end')");
  return r;
}

}  // namespace clam::mujoco
