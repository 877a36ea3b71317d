#include "clam_mujoco/datagen.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <mutex>
#include <numeric>
#include <ostream>
#include <sstream>
#include <stdexcept>

#include <xtensor/xadapt.hpp>
#include <xtensor/xnpy.hpp>

#include <clam/core/rng.hpp>

#include "clam_mujoco/frames.hpp"
#include "clam_mujoco/parallel.hpp"
#include "clam_mujoco/render.hpp"
#include "clam_mujoco/seeds.hpp"

namespace clam::mujoco {
namespace fs = std::filesystem;

namespace {
// Bump when env dynamics, policies or the writer change in a way that changes the data.
constexpr const char* kGeneratorRevision = "clam-mujoco-datagen r1";
constexpr const char* kNpyFiles[] = {"observations.npy", "episode_lengths.npy", "actions.npy",
                                     "rewards.npy"};
constexpr const char* kFramesFile = "frames.npy";

std::string hexf(double x) {
  char b[40];
  std::snprintf(b, sizeof b, "%a", x);
  return b;
}
std::string fmt(double x) {
  char b[40];
  std::snprintf(b, sizeof b, "%.17g", x);
  return b;
}
std::uint64_t regime_id(std::string_view r) { return fnv1a(r.data(), r.size()); }
}  // namespace

double BehaviourMix::of(Behaviour b) const {
  switch (b) {
    case Behaviour::random: return random;
    case Behaviour::play: return play;
    case Behaviour::medium: return medium;
    case Behaviour::expert: return expert;
  }
  return 0.0;
}

namespace {
// ARS's published Hopper setting subtracts the alive bonus (shift 1) during training. With the
// short default horizon that makes ARS learn to dive forward and fall (measured: no
// improvement over the zero policy in 400 iterations); keeping the bonus (shift 0) learns a
// forward hop (about 3 reward per step, close to D4RL expert's 3.2). Used at both scales.
void keep_alive_bonus(ArsConfig& hopper) { hopper.reward_shift = 0.0; }
}  // namespace

ArsConfig DataConfig::default_ars(std::string_view task) {
  if (task == "hopper") {
    ArsConfig c = ArsConfig::hopper();
    c.horizon = 250;
    c.iterations = 200;
    c.eval_every = 10;
    keep_alive_bonus(c);
    return c;
  }
  if (task == "halfcheetah") {
    ArsConfig c = ArsConfig::halfcheetah();
    c.horizon = 250;
    c.iterations = 100;
    c.eval_every = 5;
    return c;
  }
  throw std::invalid_argument("DataConfig::default_ars: '" + std::string(task) + "' is not a locomotion task");
}

DataConfig DataConfig::paper() {
  DataConfig c;
  c.unlabeled_episodes = 1000;
  c.labeled_episodes = 50;
  c.expert_episodes = 20;
  c.locomotion_steps = 1000;
  c.reference_rollouts = 100;
  c.hopper_ars.horizon = 1000;
  c.hopper_ars.iterations = 600;
  c.hopper_ars.eval_every = 20;
  keep_alive_bonus(c.hopper_ars);
  c.halfcheetah_ars.horizon = 1000;
  c.halfcheetah_ars.iterations = 300;
  c.halfcheetah_ars.eval_every = 10;
  return c;
}

TaskOptions DataConfig::task_options() const {
  TaskOptions o;
  o.locomotion_steps = locomotion_steps;
  o.manipulation_steps = manipulation_steps;
  return o;
}

const ArsConfig& DataConfig::ars_for(std::string_view task) const {
  return task == "hopper" ? hopper_ars : halfcheetah_ars;
}

void DataConfig::validate() const {
  auto need = [](bool ok, const char* field, double v) {
    if (!ok)
      throw std::invalid_argument(std::string("DataConfig: bad value ") + fmt(v) + " for field '" +
                                  field + "'");
  };
  need(unlabeled_episodes >= 1, "unlabeled_episodes", unlabeled_episodes);
  need(labeled_episodes >= 1, "labeled_episodes", labeled_episodes);
  need(expert_episodes >= 1, "expert_episodes", expert_episodes);
  need(locomotion_steps >= 2, "locomotion_steps", locomotion_steps);
  need(manipulation_steps == 0 || manipulation_steps >= 2, "manipulation_steps", manipulation_steps);
  need(reference_rollouts >= 1, "reference_rollouts", reference_rollouts);
  if (frames) {
    need(frames->width >= 8 && frames->width <= 1024, "frames.width", frames->width);
    need(frames->height >= 8 && frames->height <= 1024, "frames.height", frames->height);
  }
  for (const auto* m : {&unlabeled_mix, &labeled_mix}) {
    const char* f = m == &unlabeled_mix ? "unlabeled_mix" : "labeled_mix";
    double sum = 0;
    for (Behaviour b : kAllBehaviours) {
      need(m->of(b) >= 0, f, m->of(b));
      sum += m->of(b);
    }
    need(sum > 0, f, sum);
  }
}

std::string DataConfig::describe(std::string_view task) const {
  std::ostringstream os;
  os << kGeneratorRevision << "; format " << kDataFormatVersion << "; task " << task << "; episodes "
     << unlabeled_episodes << "/" << labeled_episodes << "/" << expert_episodes;
  for (const auto* m : {&unlabeled_mix, &labeled_mix})
    os << "; mix " << hexf(m->random) << "," << hexf(m->play) << "," << hexf(m->medium) << ","
       << hexf(m->expert);
  if (is_locomotion(task))
    os << "; steps " << locomotion_steps << "; " << ars_for(task).key();
  else
    os << "; steps " << manipulation_steps;
  os << "; refs " << reference_rollouts << "; seed " << seed;
  if (frames) os << "; frames " << frames->width << "x" << frames->height;
  return os.str();
}

std::string config_hash(const DataConfig& cfg, std::string_view task) {
  const std::string d = cfg.describe(task);
  char b[20];
  std::snprintf(b, sizeof b, "%016llx", static_cast<unsigned long long>(fnv1a(d.data(), d.size())));
  return b;
}

// ---------------------------------------------------------------- meta.txt

namespace {

using Meta = std::map<std::string, std::string>;

Meta read_meta_file(const fs::path& file) {
  std::ifstream is(file);
  if (!is) throw std::runtime_error("clam::mujoco: cannot open meta file '" + file.string() + "'");
  Meta m;
  std::string line;
  int no = 0;
  while (std::getline(is, line)) {
    ++no;
    if (line.empty() || line[0] == '#') continue;
    const auto eq = line.find(" = ");
    if (eq == std::string::npos)
      throw std::runtime_error("clam::mujoco: meta file '" + file.string() + "' line " +
                               std::to_string(no) + ": expected 'key = value', got '" + line + "'");
    m[line.substr(0, eq)] = line.substr(eq + 3);
  }
  return m;
}

const std::string& field(const Meta& m, const fs::path& f, const std::string& key) {
  auto it = m.find(key);
  if (it == m.end())
    throw std::runtime_error("clam::mujoco: meta file '" + f.string() + "': missing field '" + key + "'");
  return it->second;
}

double num(const Meta& m, const fs::path& f, const std::string& key) {
  const std::string& v = field(m, f, key);
  char* end = nullptr;
  const double x = std::strtod(v.c_str(), &end);
  if (end == v.c_str() || *end != '\0')
    throw std::runtime_error("clam::mujoco: meta file '" + f.string() + "': field '" + key +
                             "' has bad value '" + v + "'");
  return x;
}

std::string frames_text(const std::optional<FrameSize>& frames) {
  return frames ? std::to_string(frames->width) + "x" + std::to_string(frames->height) : "none";
}

std::optional<FrameSize> parse_frames(const Meta& m, const fs::path& f) {
  const std::string& v = field(m, f, "frames");
  if (v == "none") return std::nullopt;
  FrameSize size;
  char tail = 0;
  if (std::sscanf(v.c_str(), "%dx%d%c", &size.width, &size.height, &tail) != 2 || size.width < 1 ||
      size.height < 1 || size.width > 4096 || size.height > 4096)
    throw std::runtime_error("clam::mujoco: meta file '" + f.string() + "': field 'frames' has bad value '" +
                             v + "' (expected 'none' or WIDTHxHEIGHT)");
  return size;
}

TaskData parse_meta(const fs::path& dir) {
  const fs::path f = dir / "meta.txt";
  const Meta m = read_meta_file(f);
  if (field(m, f, "format") != "clam-mujoco-data")
    throw std::runtime_error("clam::mujoco: meta file '" + f.string() + "': field 'format' is '" +
                             field(m, f, "format") + "', expected 'clam-mujoco-data'");
  TaskData d;
  d.dir = dir;
  d.task = field(m, f, "task");
  d.config_hash = field(m, f, "config_hash");
  d.obs_dim = static_cast<int>(num(m, f, "obs_dim"));
  d.act_dim = static_cast<int>(num(m, f, "act_dim"));
  d.max_episode_steps = static_cast<int>(num(m, f, "max_episode_steps"));
  const std::string& sc = field(m, f, "scoring");
  if (sc != "normalized_return" && sc != "success_rate")
    throw std::runtime_error("clam::mujoco: meta file '" + f.string() + "': field 'scoring' has bad value '" + sc + "'");
  d.reference.scoring = sc == "success_rate" ? Scoring::success_rate : Scoring::normalized_return;
  for (Behaviour b : kAllBehaviours) {
    const std::string p = "reference." + std::string(to_string(b)) + ".";
    BehaviourStats s;
    s.episodes = static_cast<int>(num(m, f, p + "rollouts"));
    s.transitions = static_cast<long>(num(m, f, p + "transitions"));
    s.mean_return = num(m, f, p + "return");
    s.success_rate = num(m, f, p + "success");
    d.behaviours[std::string(to_string(b))] = s;
  }
  d.reference.random_return = d.behaviours["random"].mean_return;
  d.reference.expert_return = d.behaviours["expert"].mean_return;
  d.reference.random_success = d.behaviours["random"].success_rate;
  d.reference.expert_success = d.behaviours["expert"].success_rate;
  for (const char* r : kRegimes) {
    RegimeSummary rs;
    const std::string p = std::string(r) + ".";
    rs.episodes = static_cast<int>(num(m, f, p + "episodes"));
    rs.transitions = static_cast<long>(num(m, f, p + "transitions"));
    for (Behaviour b : kAllBehaviours) {
      const std::string q = p + std::string(to_string(b)) + ".";
      if (m.count(q + "episodes") == 0) continue;
      BehaviourStats s;
      s.episodes = static_cast<int>(num(m, f, q + "episodes"));
      s.transitions = static_cast<long>(num(m, f, q + "transitions"));
      s.mean_return = num(m, f, q + "return");
      s.success_rate = num(m, f, q + "success");
      rs.by_behaviour[std::string(to_string(b))] = s;
    }
    d.regimes[r] = rs;
  }
  d.expert_description = field(m, f, "expert_policy");
  d.frames = parse_frames(m, f);
  d.generation_seconds = num(m, f, "generation_seconds");
  return d;
}

void write_meta(const fs::path& dir, const TaskData& d, const std::string& describe, int version) {
  const fs::path tmp = dir / "meta.txt.tmp";
  {
    std::ofstream os(tmp, std::ios::trunc);
    if (!os) throw std::runtime_error("clam::mujoco: cannot write '" + tmp.string() + "'");
    os << "# clam MuJoCo experiment data set (layout: docs/data-format.md)\n"
       << "# written by clam-mujoco-data; regenerated automatically when the config changes\n"
       << "format = clam-mujoco-data\n"
       << "version = " << version << "\n"
       << "task = " << d.task << "\n"
       << "config = " << describe << "\n"
       << "config_hash = " << d.config_hash << "\n"
       << "obs_dim = " << d.obs_dim << "\n"
       << "act_dim = " << d.act_dim << "\n"
       << "max_episode_steps = " << d.max_episode_steps << "\n"
       << "scoring = " << (d.reference.scoring == Scoring::success_rate ? "success_rate" : "normalized_return")
       << "\n"
       << "expert_policy = " << d.expert_description << "\n"
       << "frames = " << frames_text(d.frames) << "\n";
    for (const auto& [b, s] : d.behaviours) {
      const std::string p = "reference." + b + ".";
      os << p << "rollouts = " << s.episodes << "\n"
         << p << "transitions = " << s.transitions << "\n"
         << p << "return = " << fmt(s.mean_return) << "\n"
         << p << "success = " << fmt(s.success_rate) << "\n";
    }
    for (const auto& [r, rs] : d.regimes) {
      os << r << ".episodes = " << rs.episodes << "\n" << r << ".transitions = " << rs.transitions << "\n";
      for (const auto& [b, s] : rs.by_behaviour) {
        const std::string q = r + "." + b + ".";
        os << q << "episodes = " << s.episodes << "\n"
           << q << "transitions = " << s.transitions << "\n"
           << q << "return = " << fmt(s.mean_return) << "\n"
           << q << "success = " << fmt(s.success_rate) << "\n";
      }
    }
    os << "generation_seconds = " << fmt(d.generation_seconds) << "\n";
    if (!os) throw std::runtime_error("clam::mujoco: writing '" + tmp.string() + "' failed");
  }
  fs::rename(tmp, dir / "meta.txt");
}

// ---------------------------------------------------------------- generation

struct Episode {
  std::vector<float> obs, act, rew;
  EpisodeStats stats;
  Behaviour behaviour = Behaviour::random;
  std::uint64_t env_seed = 0;
};

/// Largest-remainder split of `total` episodes over the mix, then a seeded shuffle.
std::vector<Behaviour> assign_behaviours(const BehaviourMix& mix, int total, std::uint64_t seed) {
  double sum = 0;
  for (Behaviour b : kAllBehaviours) sum += mix.of(b);
  std::vector<int> count;
  std::vector<std::pair<double, int>> rem;
  int used = 0;
  for (int i = 0; i < 4; ++i) {
    const double exact = total * mix.of(kAllBehaviours[i]) / sum;
    count.push_back(static_cast<int>(std::floor(exact)));
    used += count.back();
    rem.emplace_back(exact - count.back(), i);
  }
  std::stable_sort(rem.begin(), rem.end(), [](auto a, auto b) { return a.first > b.first; });
  for (int k = 0; used < total; ++k, ++used) ++count[rem[k % 4].second];
  std::vector<Behaviour> out;
  for (int i = 0; i < 4; ++i) out.insert(out.end(), count[i], kAllBehaviours[i]);
  Rng rng(seed);
  for (std::size_t i = out.size(); i > 1; --i) std::swap(out[i - 1], out[rng.below(i)]);
  return out;
}

class Progress {
 public:
  Progress(std::ostream* log, std::string label, long total)
      : log_(log), label_(std::move(label)), total_(total), t0_(clock::now()), last_(t0_) {}
  void tick(long transitions) {
    if (!log_) return;
    std::lock_guard<std::mutex> lock(mu_);
    ++done_;
    trans_ += transitions;
    const auto now = clock::now();
    if (done_ < total_ && std::chrono::duration<double>(now - last_).count() < 2.0) return;
    last_ = now;
    const double el = std::chrono::duration<double>(now - t0_).count();
    const double eta = done_ > 0 ? el * (total_ - done_) / done_ : 0.0;
    char b[200];
    std::snprintf(b, sizeof b, "%s: %ld/%ld episodes, %ld transitions, %.1f s, ETA %.1f s\n",
                  label_.c_str(), done_, total_, trans_, el, eta);
    *log_ << b << std::flush;
  }

 private:
  using clock = std::chrono::steady_clock;
  std::ostream* log_;
  std::string label_;
  long total_, done_ = 0, trans_ = 0;
  clock::time_point t0_, last_;
  std::mutex mu_;
};

template <class T>
void dump(const fs::path& file, const std::vector<T>& data, std::vector<std::size_t> shape) {
  auto view = xt::adapt(data, shape);
  xt::dump_npy(file.string(), view);
  if (!fs::exists(file)) throw std::runtime_error("clam::mujoco: failed to write '" + file.string() + "'");
}

RegimeSummary write_regime(const fs::path& dir, const std::vector<Episode>& eps, int obs_dim, int act_dim) {
  std::vector<float> obs, act, rew;
  std::vector<std::int64_t> lengths;
  RegimeSummary rs;
  std::map<std::string, std::pair<double, double>> sums;  // return, success
  for (const Episode& e : eps) {
    obs.insert(obs.end(), e.obs.begin(), e.obs.end());
    act.insert(act.end(), e.act.begin(), e.act.end());
    rew.insert(rew.end(), e.rew.begin(), e.rew.end());
    lengths.push_back(e.stats.length);
    ++rs.episodes;
    rs.transitions += e.stats.length;
    auto& bs = rs.by_behaviour[std::string(to_string(e.behaviour))];
    ++bs.episodes;
    bs.transitions += e.stats.length;
    bs.mean_return += e.stats.ret;
    bs.success_rate += e.stats.success ? 1.0 : 0.0;
  }
  for (auto& [b, s] : rs.by_behaviour) {
    s.mean_return /= s.episodes;
    s.success_rate /= s.episodes;
  }
  const auto n = static_cast<std::size_t>(rs.transitions);
  for (float v : obs)
    if (!std::isfinite(v))
      throw std::runtime_error("clam::mujoco: non-finite observation generated for '" + dir.string() + "'");
  fs::create_directories(dir);
  dump(dir / "observations.npy", obs, {n, static_cast<std::size_t>(obs_dim)});
  dump(dir / "episode_lengths.npy", lengths, {lengths.size()});
  dump(dir / "actions.npy", act, {n, static_cast<std::size_t>(act_dim)});
  dump(dir / "rewards.npy", rew, {n});
  return rs;
}

bool files_present(const fs::path& dir, bool frames) {
  std::error_code ec;
  if (!fs::is_regular_file(dir / "meta.txt", ec)) return false;
  for (const char* r : kRegimes) {
    for (const char* f : kNpyFiles)
      if (!fs::is_regular_file(dir / r / f, ec)) return false;
    if (frames && !fs::is_regular_file(dir / r / kFramesFile, ec)) return false;
  }
  return true;
}

}  // namespace

std::optional<TaskData> load_task_data(std::string_view task, const fs::path& root, const DataConfig& cfg) {
  const fs::path dir = root / std::string(task);
  if (!files_present(dir, cfg.frames.has_value())) return std::nullopt;
  const Meta m = read_meta_file(dir / "meta.txt");
  auto v = m.find("version");
  auto h = m.find("config_hash");
  if (v == m.end() || v->second != std::to_string(kDataFormatVersion) || h == m.end() ||
      h->second != config_hash(cfg, task))
    return std::nullopt;
  TaskData d = parse_meta(dir);
  if (d.task != task)
    throw std::runtime_error("clam::mujoco: meta file '" + (dir / "meta.txt").string() +
                             "': field 'task' is '" + d.task + "', expected '" + std::string(task) + "'");
  return d;
}

TaskData read_task_meta(const fs::path& task_dir) { return parse_meta(task_dir); }

TaskData ensure_task_data(std::string_view task_name, const fs::path& root, const DataConfig& cfg,
                          std::ostream* log) {
  cfg.validate();
  try {
    if (auto d = load_task_data(task_name, root, cfg)) {
      if (log) *log << "[" << task_name << "] data up to date in " << d->dir.string() << "\n";
      return *d;
    }
  } catch (const std::exception& e) {
    if (log) *log << "[" << task_name << "] " << e.what() << "; regenerating\n";
  }
  const auto t0 = std::chrono::steady_clock::now();
  const std::string name(task_name);
  auto task = make_task(name, cfg.task_options());  // unknown names fail before touching disk
  std::string why;
  if (cfg.frames && !rendering_available(&why))
    throw std::runtime_error("clam::mujoco: data for '" + name + "' with frames: headless rendering unavailable: " +
                             why + " (or generate states only)");
  const fs::path dir = root / name;
  fs::create_directories(dir);
  fs::remove(dir / "meta.txt");  // the data set is stale until meta.txt is rewritten
  if (log) *log << "[" << name << "] generating data in " << dir.string() << "\n" << std::flush;

  task->prepare(dir / "ars.txt", cfg.ars_for(name), log);
  const std::uint64_t base = mix_seed(cfg.seed, fnv1a(name.data(), name.size()));

  TaskData td;
  td.dir = dir;
  td.task = name;
  td.obs_dim = task->obs_dim();
  td.act_dim = task->act_dim();
  td.max_episode_steps = task->max_episode_steps();
  td.reference.scoring = task->scoring();
  td.expert_description = task->expert_description();
  td.config_hash = config_hash(cfg, name);
  td.frames = cfg.frames;

  // Reference scores of every behaviour on evaluation seeds disjoint from the data's.
  for (Behaviour b : kAllBehaviours) {
    const EvalResult r =
        evaluate(task->env_factory(), PolicyFactory([&, b] { return task->make_policy(b); }),
                 cfg.reference_rollouts, mix_seed(base, 0xEFA10000ull + static_cast<int>(b)), cfg.threads);
    BehaviourStats s;
    s.episodes = cfg.reference_rollouts;
    s.transitions = std::accumulate(r.lengths.begin(), r.lengths.end(), 0L);
    s.mean_return = r.mean_return();
    s.success_rate = r.success_rate();
    td.behaviours[std::string(to_string(b))] = s;
    if (log) {
      char buf[200];
      std::snprintf(buf, sizeof buf, "[%s] reference %-6s return %10.2f  success %.2f  length %.1f\n",
                    name.c_str(), std::string(to_string(b)).c_str(), s.mean_return, s.success_rate,
                    r.mean_length());
      *log << buf << std::flush;
    }
  }
  td.reference.random_return = td.behaviours["random"].mean_return;
  td.reference.expert_return = td.behaviours["expert"].mean_return;
  td.reference.random_success = td.behaviours["random"].success_rate;
  td.reference.expert_success = td.behaviours["expert"].success_rate;

  for (const char* regime : kRegimes) {
    const std::string rname = regime;
    const int total = rname == "unlabeled" ? cfg.unlabeled_episodes
                      : rname == "labeled" ? cfg.labeled_episodes
                                           : cfg.expert_episodes;
    const BehaviourMix mix = rname == "unlabeled" ? cfg.unlabeled_mix
                             : rname == "labeled" ? cfg.labeled_mix
                                                  : BehaviourMix{0, 0, 0, 1};
    const std::uint64_t rseed = mix_seed(base, regime_id(rname));
    const std::vector<Behaviour> who = assign_behaviours(mix, total, mix_seed(rseed, 0x5A5A));
    std::vector<Episode> eps(total);
    Progress progress(log, "[" + name + "] " + rname, total);
    parallel_jobs(total, cfg.threads, [&](int) {
      auto env = std::shared_ptr<Env>(task->env_factory()());
      return [&, env](long e) {
        Episode& ep = eps[e];
        ep.behaviour = who[e];
        ep.env_seed = mix_seed(rseed, 2 * static_cast<std::uint64_t>(e));
        auto policy = task->make_policy(ep.behaviour);
        ep.stats = run_episode(*env, *policy, ep.env_seed, mix_seed(rseed, 2 * static_cast<std::uint64_t>(e) + 1),
                               &ep.obs, &ep.act, &ep.rew);
        progress.tick(ep.stats.length);
      };
    });
    // Write next to the final place, then swap in: readers never see a half-written regime.
    const fs::path tmp = dir / ("." + rname + ".tmp");
    fs::remove_all(tmp);
    td.regimes[rname] = write_regime(tmp, eps, td.obs_dim, td.act_dim);
    if (cfg.frames) {
      std::vector<RecordedEpisode> recorded;
      for (const Episode& ep : eps) recorded.push_back({ep.env_seed, ep.obs, ep.act});
      Progress frames_progress(log, "[" + name + "] " + rname + " frames", total);
      write_frames_npy(tmp / kFramesFile, recorded, task->env_factory(), *cfg.frames, cfg.threads,
                       [&](long length) { frames_progress.tick(length); });
    }
    fs::remove_all(dir / rname);
    fs::rename(tmp, dir / rname);
  }
  td.generation_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  td.regenerated = true;
  write_meta(dir, td, cfg.describe(name), kDataFormatVersion);
  if (log) {
    char buf[160];
    std::snprintf(buf, sizeof buf, "[%s] done in %.1f s\n", name.c_str(), td.generation_seconds);
    *log << buf << std::flush;
  }
  return td;
}

}  // namespace clam::mujoco
