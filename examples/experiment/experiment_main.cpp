// clam-experiment: the paper's comparison (Table 1) and its ablations on the project's MuJoCo
// tasks. Generates (or reuses) the three data regimes per task, trains every method for every
// seed, evaluates each policy over many rollouts, and writes a table, results.csv and a chart.
//
// With --obs images the same on 64x64 camera frames: the data carries frames.npy, every method
// trains on frames with the ACT-style image policy, and the evaluation renders the task camera in
// the closed loop. Beside the scores, coverage.csv: how much of the expert's state space D_labeled
// covers (coverage.hpp).
//
//   clam-experiment [--out DIR] [--obs states|images] [--scale small|paper] [--tasks a,b]
//                   [--methods m,n] [--seeds 3] [--rollouts 50] [--data-root DIR] [--threads N]
//                   [--labeled-mix R,P,M[,E]] [--ablation | --sweep] [--quiet]
#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <map>
#include <mutex>
#include <optional>
#include <sstream>
#include <thread>

#include <sys/resource.h>

#include <clam/train/methods.hpp>

#include "bar_chart.hpp"
#include "coverage.hpp"
#include "sweep.hpp"
#include "common/episode_split.hpp"
#include "common/tool_main.hpp"
#include "clam_mujoco/datagen.hpp"
#include "clam_mujoco/evaluate.hpp"
#include "clam_mujoco/render.hpp"
#include "clam_mujoco/tasks.hpp"

namespace cm = clam::mujoco;
namespace fs = std::filesystem;
using clam::Index;

namespace {

// The methods of each observation kind, in table order: the paper's comparison on states, and
// its image counterparts (the ST-ViViT latent action models, the same baselines on frames).
const std::vector<std::string> kStateMethods = {"bc", "lapo", "lapa", "dynamo", "vpt", "clam-mlp", "bc-expert"};
const std::vector<std::string> kImageMethods = {"bc", "vpt", "lapo-vivit", "lapa-vivit", "dynamo", "clam-vivit", "bc-expert"};
constexpr cm::FrameSize kImageFrames{64, 64};
// The image run's tasks: arm tasks, as the paper's image experiments are its MetaWorld
// manipulation tasks; place-in-bin joins them at the paper scale (hopper, halfcheetah with --tasks).
const std::vector<std::string> kImageSmallTasks = {"reach-block", "push-button", "close-microwave"};
const std::vector<std::string> kImagePaperTasks = {"reach-block", "push-button", "close-microwave", "place-in-bin"};
// Labelled trajectories of the image run: the paper's image figure gives every method 100.
constexpr int kImageLabeledEpisodes = 100;
// What the small image scale gives up against the paper to fit 60 minutes on 2 cores
// (docs/experiments.md, "Image experiment", has the measured job times behind it).
const char* kImageBudgetCut =
    "  - three arm tasks: place-in-bin, which no method solves on states at the state budget, and\n"
    "    its 150-step episodes left out (--tasks adds it);\n"
    "  - 800 stage-1 and 500 policy / IDM updates at batch 32 (the paper: 500k);\n"
    "  - ST-ViViT 64 wide with 2 + 2 blocks, an ACT policy 64 wide with one layer\n"
    "    (StVivitSizes::small, ActPolicySizes::small).\n";

// The labelled regimes of the expertise ablation (the paper's "data compositions of varying
// expertise levels"): one behaviour each, and the default mix with a quarter expert episodes.
struct ExpertiseRegime {
  const char* name;
  cm::BehaviourMix mix;
};
const std::vector<ExpertiseRegime> kExpertiseRegimes = {
    {"random", {1, 0, 0, 0}}, {"play", {0, 1, 0, 0}}, {"medium", {0, 0, 1, 0}}, {"with expert", {0.225, 0.3, 0.225, 0.25}}};
// Share of D_labeled's episodes held out (a seeded draw) to choose the sweep's point on.
constexpr double kSweepHoldout = 0.2;

std::string join(const std::vector<std::string>& v) {
  std::string out;
  for (const auto& x : v) out += (out.empty() ? "" : ",") + x;
  return out;
}

std::string description() {
  return R"(Runs the paper's comparison on the MuJoCo tasks: data generation (cached), training of every
method for every seed, evaluation, and a Table-1-shaped summary.
Outputs in --out: results.csv (method,task,seed,metric,score), decoding.csv, table.md, chart.png,
coverage.csv (ablation: ablation.csv, ablation_table.md, ablation_*.png, coverage.csv; sweep: sweep.csv,
sweep_table.md, sweep_choice.csv, sweep_*.png, coverage.csv).

--ablation (states, the arm tasks unless --tasks): quantisation x joint training, latent size,
labelled-set size (MLP-CLAM and VPT), labelled-data expertise (MLP-CLAM, VPT and BC-AL with
D_labeled of random, play or medium episodes only, or the default mix with a quarter expert
episodes; each its own cached data set, its coverage in coverage.csv) and the number of annotated
expert trajectories (MLP-CLAM and VPT with 25, 50 and 100 % of D_expert).

--sweep (states): the same grid for every method of --methods (default clam-mlp,vpt): learning
rates x1/3, x1, x3 (all of the method's) x hidden width 128, 256. 20 % of D_labeled's episodes are
held out (a draw by seed); per method and task the point with the lowest mean held-out action
MSE over seeds is chosen (decoded actions of a LAM, the IDM's for VPT): evaluation returns never
enter the choice. sweep_table.md has every point's scores and the chosen ones.

--obs images: every method on 64x64 RGB frames of the task camera (data with frames.npy under
runs/data/<scale>-frames64), the ACT-style image policy for all, the closed-loop evaluation
rendering the camera every step. Methods: )" +
         join(kImageMethods) + ".\nThe small image scale fits 60 minutes from a clean clone on 2 cores; the budget cut:\n" + kImageBudgetCut +
         R"(--scale paper keeps the paper's sizes (ST-ViViT 256 wide, 3 + 3 blocks; ACT 512 wide, 3 layers).

Coverage (coverage.csv, table.md): per task, the fraction of expert observations whose nearest
D_labeled (and, for reference, D_unlabeled) observation lies within --coverage-radius, and the
median nearest-neighbour distance; distances are the RMS over state features of the difference
z-scored with D_unlabeled's statistics (states even in the image run).)";
}

std::string display(const std::string& m) {
  static const std::map<std::string, std::string> names = {
      {"bc", "BC-AL"},          {"lapo", "LAPO"},           {"lapa", "LAPA"},
      {"dynamo", "DynaMo"},     {"vpt", "VPT"},             {"clam-mlp", "MLP-CLAM"},
      {"clam-transformer", "Transformer-CLAM"},             {"bc-expert", "BC-Expert"},
      {"clam-mlp-nojt", "Cont/noJT"},                       {"vq-jt", "Disc/JT"},
      {"clam-vivit", "ST-ViViT-CLAM"},                      {"lapo-vivit", "LAPO (ST-ViViT)"},
      {"lapa-vivit", "LAPA (ST-ViViT)"}};
  auto it = names.find(m);
  return it == names.end() ? m : it->second;
}

std::vector<std::string> split(const std::string& s) {
  std::vector<std::string> out;
  std::stringstream ss(s);
  std::string item;
  while (std::getline(ss, item, ','))
    if (!item.empty()) out.push_back(item);
  return out;
}

// "-labeled-R-P-M" (and "-E" when the mix has expert episodes): the data cache of a labelled mix.
std::string mix_suffix(const cm::BehaviourMix& m) {
  char buf[128];
  std::snprintf(buf, sizeof buf, "-labeled-%g-%g-%g", m.random, m.play, m.medium);
  std::string s = buf;
  if (m.expert > 0) {
    std::snprintf(buf, sizeof buf, "-%g", m.expert);
    s += buf;
  }
  return s;
}

// --labeled-mix R,P,M[,E]: fractions of random, play, medium (and expert) episodes in D_labeled.
cm::BehaviourMix parse_labeled_mix(const std::string& text) {
  const auto f = split(text);
  if (f.size() != 3 && f.size() != 4)
    throw clam::tools::UsageError("--labeled-mix: expected three or four fractions R,P,M[,E], got '" + text + "'");
  double v[4] = {0, 0, 0, 0};
  for (std::size_t k = 0; k < f.size(); ++k) {
    std::size_t used = 0;
    try {
      v[k] = std::stod(f[k], &used);
    } catch (const std::exception&) {
      used = 0;
    }
    if (used != f[k].size() || !(v[k] >= 0.0 && v[k] <= 1.0))
      throw clam::tools::UsageError("--labeled-mix: '" + f[k] + "' is not a fraction in [0, 1]");
  }
  if (v[0] + v[1] + v[2] + v[3] <= 0.0) throw clam::tools::UsageError("--labeled-mix: the fractions sum to 0");
  return {v[0], v[1], v[2], v[3]};
}

struct Scale {
  cm::DataConfig data;
  clam::MethodConfig method;
};

// The image scales: the same data sizes with 64x64 frames; the ST-ViViT latent action models and
// the ACT-style image policy of every method. Small: StVivitSizes::small / ActPolicySizes::small
// and the step budget of kImageBudgetCut; paper: the paper's sizes and steps.
Scale make_image_scale(const std::string& name) {
  Scale s;
  auto& m = s.method;
  m.policy = clam::PolicyKind::act;
  m.beta = clam::kImageDecoderLossWeight;
  const clam::FrameShape f{kImageFrames.height, kImageFrames.width, 3};
  if (name == "small") {
    s.data = cm::DataConfig::defaults();
    const auto v = clam::StVivitSizes::small(f, 0);
    m.vivit = v;
    m.sizes = v.shared;
    m.sizes.obs_dim = m.sizes.act_dim = 0;  // from the data
    m.sizes.idm_hidden = m.sizes.fdm_hidden = {128, 128};
    m.sizes.context = 1;
    m.act_policy = clam::ActPolicySizes::small();
    m.lam_steps = 800;
    m.idm_steps = m.policy_steps = 500;
    m.batch_size = 32;
  } else if (name == "paper") {
    s.data = cm::DataConfig::paper();
    m.vivit = clam::StVivitSizes::paper(f, 0);  // 256 wide, 4 heads, feed-forward 2048, 3 + 3 blocks, patch 16
    m.vivit.shared = {};
    m.act_policy = {};                          // ACT: 512 wide, 8 heads, 3 layers, chunk 5
    m.lam_steps = 50000;
    m.idm_steps = m.policy_steps = 20000;
    m.warmup_steps = 2500;
  } else {
    throw clam::tools::UsageError("--scale must be small or paper (got '" + name + "')");
  }
  s.data.frames = kImageFrames;
  s.data.labeled_episodes = kImageLabeledEpisodes;
  return s;
}

Scale make_scale(const std::string& name) {
  Scale s;
  if (name == "small") {
    s.data = cm::DataConfig::defaults();
    auto& m = s.method;
    m.sizes.idm_hidden = m.sizes.fdm_hidden = {256, 256};
    m.sizes.decoder_embedding = m.sizes.policy_embedding = 128;
    m.sizes.decoder_hidden = {256, 256};
    m.sizes.policy_hidden = {256, 256};
    m.sizes.latent_dim = 16;
    m.sizes.context = 1;
    // clam-transformer at this scale: 2 + 2 layers of width 64 (the paper's 256 / 2048 / 3 + 3
    // is the paper scale).
    m.transformer.dim = 64;
    m.transformer.heads = 4;
    m.transformer.ff_dim = 256;
    m.transformer.encoder_layers = m.transformer.decoder_layers = 2;
    m.lam_steps = 3000;
    m.idm_steps = m.policy_steps = 2000;
    m.batch_size = 128;
  } else if (name == "paper") {
    s.data = cm::DataConfig::paper();
    auto& m = s.method;  // the MLP-CLAM defaults: [1024, 1024], decoder 512 + [1024 x 3], latent 16
    m.lam_steps = 50000;
    m.idm_steps = m.policy_steps = 20000;
    m.warmup_steps = 2500;
  } else {
    throw clam::tools::UsageError("--scale must be small or paper (got '" + name + "')");
  }
  return s;
}

// What a job trains on besides the run's data: a labelled regime of the expertise ablation, a
// seeded draw of D_labeled or D_expert, a held-out share of D_labeled (the sweep).
struct JobData {
  std::string regime;  // empty: the run's D_labeled; else a kExpertiseRegimes name
  double labeled_fraction = 1.0, expert_fraction = 1.0, holdout_fraction = 0.0;
  int sweep_point = -1;  // index into sweep_grid()
};

struct Job {
  std::string task, group, variant;  // variant: method name or ablation / sweep label
  clam::MethodConfig cfg;            // cfg.method: the registry's name
  JobData data;
  int seed = 0;
  // results
  double score = NAN, mean_return = NAN, success = NAN, seconds = 0, train_cpu = 0, eval_cpu = 0;
  std::optional<clam::RegressionScore> holdout, expert;
};

// cm::Policy view of a trained run-time policy (one per evaluation thread).
class PolicyAdapter final : public cm::Policy {
 public:
  explicit PolicyAdapter(clam::ActionPolicy<float>& p) : p_(p) {}
  void reset(std::uint64_t) override { p_.reset(); }
  void act(std::span<const float> obs, std::span<float> action) override { p_.act(obs, action); }

 private:
  clam::ActionPolicy<float>& p_;
};

// cm::ImagePolicy view of a trained image policy: it reads the rendered frame only.
class ImagePolicyAdapter final : public cm::ImagePolicy {
 public:
  explicit ImagePolicyAdapter(clam::ActionPolicy<float>& p) : p_(p) {}
  void reset(std::uint64_t) override { p_.reset(); }
  void act(std::span<const float>, std::span<const std::uint8_t> frame, std::span<float> action) override { p_.act(frame, action); }

 private:
  clam::ActionPolicy<float>& p_;
};

struct RegimeCoverage {
  std::string regime;
  clam::experiment::Coverage coverage;
};

struct TaskSets {
  cm::TaskData meta;
  std::unique_ptr<cm::Task> task;
  clam::TrajectoryDataset<float> unlabeled, labeled, expert;  // states, or frames with --obs images
  std::map<std::string, clam::TrajectoryDataset<float>> labeled_regimes;  // the expertise ablation's D_labeled
  std::vector<RegimeCoverage> coverage;                       // of the expert's states, per regime
};

// CPU seconds of the calling thread (training and rendering run in the job's thread).
double thread_cpu_seconds() {
  rusage u{};
  getrusage(RUSAGE_THREAD, &u);
  return double(u.ru_utime.tv_sec + u.ru_stime.tv_sec) + 1e-6 * double(u.ru_utime.tv_usec + u.ru_stime.tv_usec);
}

double mean(const std::vector<double>& v) {
  double s = 0;
  for (double x : v) s += x;
  return v.empty() ? NAN : s / double(v.size());
}
double stderr_of(const std::vector<double>& v) {
  if (v.size() < 2) return 0;
  const double m = mean(v);
  double s = 0;
  for (double x : v) s += (x - m) * (x - m);
  return std::sqrt(s / double(v.size() - 1)) / std::sqrt(double(v.size()));
}

// The sweep's outcome: per method and task the point chosen on held-out labelled data
// (select_by_holdout) and its evaluation score, beside the default point's; also written to
// `csv` (method,task,point,lr_scale,width,holdout_mse,score, one row per method and task).
std::string sweep_choice_table(const std::vector<Job>& jobs, const std::vector<std::string>& tasks, const std::vector<std::string>& methods,
                               const std::vector<clam::experiment::SweepPoint>& grid, int seeds, const fs::path& csv_path) {
  std::vector<clam::experiment::SweepTrial> trials;
  for (const auto& j : jobs) trials.push_back({j.cfg.method, j.task, j.data.sweep_point, j.seed, j.holdout ? j.holdout->mse : NAN});
  const auto chosen = clam::experiment::select_by_holdout(trials);
  const int default_point = std::max(0, clam::experiment::default_point(grid));
  auto scores = [&](const std::string& m, const std::string& t, int p, double* holdout_mse) {
    std::vector<double> sc, ho;
    for (const auto& j : jobs)
      if (j.cfg.method == m && j.task == t && j.data.sweep_point == p) {
        sc.push_back(j.score);
        ho.push_back(j.holdout ? j.holdout->mse : NAN);
      }
    if (holdout_mse) *holdout_mse = mean(ho);
    return sc;
  };
  std::ofstream csv(csv_path);
  csv << "method,task,point,lr_scale,width,holdout_mse,score\n";
  std::ostringstream t;
  t << "\n### chosen on held-out labelled data (lowest mean held-out action MSE over seeds)\n\n| method |";
  for (const auto& task : tasks) t << ' ' << task << " |";
  t << " average |\n|---|";
  for (std::size_t k = 0; k <= tasks.size(); ++k) t << "---|";
  t << '\n';
  for (const auto& m : methods)
    for (const bool pick : {true, false}) {
      t << "| " << display(m) << (pick ? " (chosen)" : " (default: " + grid[std::size_t(default_point)].label() + ")") << " |";
      std::vector<double> per_seed_avg(static_cast<std::size_t>(seeds), 0.0);
      for (const auto& task : tasks) {
        const int p = pick ? chosen.at({m, task}) : default_point;
        double ho = NAN;
        const auto sc = scores(m, task, p, &ho);
        for (std::size_t s = 0; s < sc.size() && s < per_seed_avg.size(); ++s) per_seed_avg[s] += sc[s] / double(tasks.size());
        char cell[128];
        std::snprintf(cell, sizeof cell, " %.2f ± %.2f%s |", mean(sc), stderr_of(sc), pick ? (" (" + grid[std::size_t(p)].label() + ")").c_str() : "");
        t << cell;
        if (pick) csv << m << ',' << task << ',' << p << ',' << grid[std::size_t(p)].lr_scale << ',' << grid[std::size_t(p)].width << ',' << ho << ','
                      << mean(sc) << '\n';
      }
      char cell[64];
      std::snprintf(cell, sizeof cell, " **%.2f** ± %.2f |\n", mean(per_seed_avg), stderr_of(per_seed_avg));
      t << cell;
    }
  return t.str();
}

}  // namespace

int main(int argc, char** argv) {
  clam::tools::Tool tool("clam-experiment", description());
  CLI::App& app = tool.app();
  std::string scale_name = "small", obs_kind = "states", tasks_opt, methods_opt, labeled_mix;
  std::optional<std::string> out_opt, data_root_opt;
  int seeds = 3, rollouts = 50, threads = static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
  std::optional<std::int64_t> lam_steps, policy_steps, idm_steps;
  std::optional<Index> hidden, latent_dim, batch_size;
  std::optional<int> unlabeled_episodes, labeled_episodes, expert_episodes;
  double coverage_radius = 0.25;
  bool ablation = false, sweep = false, quiet = false, list = false;
  using clam::tools::in_range;
  app.add_option("--out", out_opt, "output directory (default runs/experiment, runs/ablation with --ablation, runs/sweep with --sweep)");
  app.add_option("--scale", scale_name, "small (minutes on 2 cores) or paper (the paper's data and network sizes)")
      ->check(CLI::IsMember({"small", "paper"}));
  app.add_option("--obs", obs_kind, "states, or images (64x64 camera frames, ACT image policies, rendered closed-loop evaluation)")
      ->check(CLI::IsMember({"states", "images"}));
  app.add_option("--tasks", tasks_opt, "comma-separated tasks (default: all; images: " + join(kImageSmallTasks) + ", at --scale paper also place-in-bin; see --list)");
  app.add_option("--methods", methods_opt,
                 "comma-separated methods (default: " + join(kStateMethods) + "; also clam-transformer, clam-mlp-nojt, vq-jt; images: " +
                     join(kImageMethods) + "; see --list)");
  app.add_option("--seeds", seeds, "training seeds per method and task")->check(in_range(1, 100));
  app.add_option("--rollouts", rollouts, "evaluation rollouts per seed")->check(in_range(1, 100000));
  app.add_option("--lam-steps", lam_steps, "override the scale's stage-1 updates")->check(in_range<std::int64_t>(0, 100000000));
  app.add_option("--policy-steps", policy_steps, "override the scale's policy updates")->check(in_range<std::int64_t>(0, 100000000));
  app.add_option("--idm-steps", idm_steps, "override the scale's VPT inverse-dynamics updates")->check(in_range<std::int64_t>(0, 100000000));
  app.add_option("--hidden", hidden, "override the scale's hidden width")->check(in_range<Index>(1, 65536));
  app.add_option("--latent-dim", latent_dim, "override the scale's latent size")->check(in_range<Index>(1, 4096));
  app.add_option("--batch-size", batch_size, "override the scale's batch size")->check(in_range<Index>(1, 65536));
  app.add_option("--unlabeled-episodes", unlabeled_episodes, "override the scale's D_unlabeled episodes")->check(in_range(1, 1000000));
  app.add_option("--labeled-episodes", labeled_episodes, "override the scale's D_labeled episodes")->check(in_range(1, 1000000));
  app.add_option("--expert-episodes", expert_episodes, "override the scale's expert episodes")->check(in_range(1, 1000000));
  app.add_option("--coverage-radius", coverage_radius, "coverage: the distance (RMS z-score over state features) counted as covered")
      ->check(in_range(0.0, 1000.0));
  app.add_option("--data-root", data_root_opt,
                 "data cache (default runs/data/<scale>, runs/data/<scale>-frames64 with --obs images, + -labeled-R-P-M with --labeled-mix)");
  app.add_option("--labeled-mix", labeled_mix,
                 "behaviour fractions R,P,M[,E] of D_labeled: random, play, medium and expert (default 0.3,0.4,0.3,0: the paper's "
                 "regime holds no expert), e.g. 0.5,0.5,0");
  app.add_option("--threads", threads, "parallel training jobs (default: all cores)")->check(in_range(1, 256));
  app.add_flag("--ablation", ablation,
               "run the ablations instead (quantisation x joint training, latent size, labelled-set size, labelled-data expertise, "
               "annotated expert trajectories) on the manipulation tasks unless --tasks is given");
  app.add_flag("--sweep", sweep,
               "run the hyperparameter sweep instead (learning rate x width for each of --methods, default clam-mlp,vpt; the point "
               "chosen on held-out labelled data)");
  app.add_flag("--list", list, "list tasks and methods");
  app.add_flag("--quiet", quiet, "fewer progress lines");
  return tool.run(argc, argv, [&]() -> int {
    if (list) {
      std::cout << "tasks:";
      for (const auto& t : cm::task_names()) std::cout << ' ' << t;
      std::cout << "\nmethods:\n";
      for (const auto& m : clam::method_list()) std::cout << "  " << m.name << " (" << display(m.name) << "): " << m.description << '\n';
      return 0;
    }
    const bool images = obs_kind == "images";
    if (images && ablation) throw clam::tools::UsageError("--ablation runs on states only (drop --obs images)");
    if (images && sweep) throw clam::tools::UsageError("--sweep runs on states only (drop --obs images)");
    if (ablation && sweep) throw clam::tools::UsageError("--ablation and --sweep are separate runs: give one");
    const bool grouped = ablation || sweep;  // outputs with a group column and one chart per group
    const std::string prefix = ablation ? "ablation" : sweep ? "sweep" : "results";
    Scale scale = images ? make_image_scale(scale_name) : make_scale(scale_name);
    scale.data.unlabeled_episodes = unlabeled_episodes.value_or(scale.data.unlabeled_episodes);
    scale.data.labeled_episodes = labeled_episodes.value_or(scale.data.labeled_episodes);
    scale.data.expert_episodes = expert_episodes.value_or(scale.data.expert_episodes);
    const fs::path out = out_opt.value_or(ablation ? "runs/ablation" : sweep ? "runs/sweep" : "runs/experiment");
    std::string data_suffix;
    if (!labeled_mix.empty()) {
      scale.data.labeled_mix = parse_labeled_mix(labeled_mix);
      data_suffix = mix_suffix(scale.data.labeled_mix);
    }
    // The expertise ablation's labelled regimes are cached beside the run's data: root + suffix.
    const std::string base_root = data_root_opt ? *data_root_opt : "runs/data/" + scale_name + (images ? "-frames64" : "");
    const fs::path data_root = data_root_opt.value_or(base_root + data_suffix);
    auto& mc = scale.method;
    mc.lam_steps = lam_steps.value_or(mc.lam_steps);
    mc.policy_steps = policy_steps.value_or(mc.policy_steps);
    mc.idm_steps = idm_steps.value_or(mc.idm_steps);
    mc.sizes.latent_dim = latent_dim.value_or(mc.sizes.latent_dim);
    mc.batch_size = batch_size.value_or(mc.batch_size);
    if (hidden) clam::experiment::with_width(mc, *hidden);
    mc.log.quiet = true;

    std::vector<std::string> tasks;
    if (!tasks_opt.empty()) {
      tasks = split(tasks_opt);
      for (const auto& t : tasks) cm::make_task(t);  // validates names
    } else if (images) {
      tasks = scale_name == "paper" ? kImagePaperTasks : kImageSmallTasks;
    } else {
      for (const auto& t : cm::task_names())
        if (!ablation || !cm::is_locomotion(t)) tasks.push_back(t);
    }
    const std::vector<std::string> methods = !methods_opt.empty() ? split(methods_opt)
                                             : images             ? kImageMethods
                                             : sweep              ? std::vector<std::string>{"clam-mlp", "vpt"}
                                                                  : kStateMethods;
    if (tasks.empty()) throw clam::tools::UsageError("--tasks: no task named in '" + tasks_opt + "'");
    if (methods.empty()) throw clam::tools::UsageError("--methods: no method named in '" + methods_opt + "'");
    for (const auto& m : methods) clam::method_info(m);
    fs::create_directories(out);

    std::string why;
    if (images && !cm::rendering_available(&why))
      throw std::runtime_error("--obs images renders the task camera, and rendering is unavailable here: " + why);

    // ---- data ----
    const std::string labeled_regime = labeled_mix.empty() ? "labeled" : data_suffix.substr(1);
    // The expertise ablation's labelled sets: generated (or reused) under their own cache
    // directories with the run's data settings but their own D_labeled mix.
    std::vector<std::pair<std::string, cm::DataConfig>> extra_regimes;
    if (ablation)
      for (const auto& r : kExpertiseRegimes) {
        auto dc = scale.data;
        dc.labeled_mix = r.mix;
        extra_regimes.emplace_back(r.name, dc);
      }
    std::map<std::string, TaskSets> sets;
    double coverage_seconds = 0;
    for (const auto& t : tasks) {
      TaskSets ts;
      ts.meta = cm::ensure_task_data(t, data_root, scale.data, quiet ? nullptr : &std::cerr);
      ts.task = cm::make_task(t, scale.data.task_options());
      auto load = [&](const char* regime, clam::ActionsOnLoad a, clam::ObservationSource src) {
        return clam::TrajectoryDataset<float>::load((ts.meta.dir / regime).string(), a, src);
      };
      using clam::ActionsOnLoad;
      const auto src = images ? clam::ObservationSource::frames : clam::ObservationSource::observations;
      ts.unlabeled = load("unlabeled", ActionsOnLoad::ignore, src);
      ts.labeled = load("labeled", ActionsOnLoad::required, src);
      ts.expert = load("expert", ActionsOnLoad::required, src);
      for (const auto& [name, dc] : extra_regimes) {
        const auto meta = cm::ensure_task_data(t, base_root + mix_suffix(dc.labeled_mix), dc, quiet ? nullptr : &std::cerr);
        ts.labeled_regimes.emplace(name, clam::TrajectoryDataset<float>::load((meta.dir / "labeled").string(), ActionsOnLoad::required, src));
      }
      if (images) {  // frames z-scored per channel with D_unlabeled's statistics, for every method alike
        std::vector<double> mean, sd;
        ts.unlabeled.frames().channel_statistics(mean, sd);
        for (auto* d : {&ts.unlabeled, &ts.labeled, &ts.expert}) d->frames().set_channel_normalization(mean, sd);
      }
      {  // coverage of the expert's states, z-scored with D_unlabeled's statistics
        const auto tc = std::chrono::steady_clock::now();
        const auto st_unl = images ? load("unlabeled", ActionsOnLoad::ignore, clam::ObservationSource::observations) : ts.unlabeled;
        const auto st_lab = images ? load("labeled", ActionsOnLoad::ignore, clam::ObservationSource::observations) : ts.labeled;
        const auto st_exp = images ? load("expert", ActionsOnLoad::ignore, clam::ObservationSource::observations) : ts.expert;
        clam::Normalizer<float> norm;
        norm.fit(st_unl.observations());
        std::vector<std::pair<std::string, const clam::TrajectoryDataset<float>*>> regimes = {{labeled_regime, &st_lab},
                                                                                              {"unlabeled", &st_unl}};
        for (const auto& [name, set] : ts.labeled_regimes) regimes.emplace_back("labeled " + name, &set);  // states only (ablation)
        for (const auto& [regime, set] : regimes)
          ts.coverage.push_back({regime, clam::experiment::nearest_neighbour_coverage(st_exp.observations(), set->observations(), norm,
                                                                                      coverage_radius)});
        coverage_seconds += std::chrono::duration<double>(std::chrono::steady_clock::now() - tc).count();
      }
      std::fprintf(stderr, "data %-16s unlabeled %5ld  labeled %5ld  expert %5ld transitions%s%s; expert states within %.2f of D_labeled: %.2f\n",
                   t.c_str(), (long)ts.unlabeled.num_transitions(), (long)ts.labeled.num_transitions(), (long)ts.expert.num_transitions(),
                   images ? ", 64x64 frames" : "", ts.meta.regenerated ? " (generated)" : " (cached)", coverage_radius,
                   ts.coverage[0].coverage.fraction_within);
      sets.emplace(t, std::move(ts));
    }
    if (!quiet) std::fprintf(stderr, "coverage measured in %.1f s\n", coverage_seconds);

    // ---- jobs ----
    std::vector<Job> jobs;
    auto add = [&](const std::string& group, const std::string& variant, const std::string& method, clam::MethodConfig cfg,
                   JobData data = {}) {
      cfg.method = method;
      for (const auto& t : tasks)
        for (int s = 0; s < seeds; ++s) {
          Job j;
          j.task = t;
          j.group = group;
          j.variant = variant;
          j.cfg = cfg;
          j.cfg.seed = static_cast<std::uint64_t>(s);
          j.data = data;
          j.seed = s;
          jobs.push_back(std::move(j));
        }
    };
    auto percent = [](double f) { return std::to_string(int(f * 100 + 0.5)) + "%"; };
    const auto grid = clam::experiment::sweep_grid();
    if (sweep) {
      for (const auto& m : methods)
        for (std::size_t p = 0; p < grid.size(); ++p) {
          JobData d;
          d.holdout_fraction = kSweepHoldout;
          d.sweep_point = int(p);
          add("sweep " + display(m), display(m) + " " + grid[p].label(), m, clam::experiment::at_point(mc, grid[p]), d);
        }
    } else if (!ablation) {
      for (const auto& m : methods) add("main", m, m, mc);
    } else {
      for (const auto& m : {"lapo", "vq-jt", "clam-mlp-nojt", "clam-mlp"}) add("quantisation x joint training", display(m), m, mc);
      for (Index z : {2, 4, 8, 16}) {
        auto c = mc;
        c.sizes.latent_dim = z;
        add("latent dimension", "z=" + std::to_string(z), "clam-mlp", c);
      }
      // VPT alongside: the paper's claim is that it "can only scale with the limited amount of
      // labeled data" while CLAM's IDM learns from the unlabelled corpus.
      for (const char* m : {"clam-mlp", "vpt"})
        for (double f : {0.1, 0.3, 1.0}) {
          JobData d;
          d.labeled_fraction = f;
          add("labelled set size", display(m) + " " + percent(f) + " labelled", m, mc, d);
        }
      // The paper compares CLAM with BC on the same labelled data of each expertise; VPT is the
      // method whose IDM sees only that data.
      for (const auto& r : kExpertiseRegimes)
        for (const char* m : {"clam-mlp", "vpt", "bc"}) {
          JobData d;
          d.regime = r.name;
          add("labelled-data expertise", display(m) + " " + r.name, m, mc, d);
        }
      for (const char* m : {"clam-mlp", "vpt"})
        for (double f : {0.25, 0.5, 1.0}) {
          const int n = std::max(1, int(f * scale.data.expert_episodes + 0.5));
          JobData d;
          d.expert_fraction = f;
          add("annotated expert trajectories", display(m) + " " + std::to_string(n) + " expert traj.", m, mc, d);
        }
    }

    std::fprintf(stderr, "running %zu jobs (%zu tasks x %d seeds) on %d threads, %d rollouts each\n", jobs.size(), tasks.size(), seeds, threads,
                 rollouts);
    std::atomic<std::size_t> next{0}, done{0};
    std::mutex io;
    const auto t0 = std::chrono::steady_clock::now();
    std::mutex failure_mu;
    std::exception_ptr failure;  // the first job that throws stops the run; its error is the run's
    auto run_job = [&](Job& j) {
      const TaskSets& ts = sets.at(j.task);
      const auto tj = std::chrono::steady_clock::now();
      const double cpu0 = thread_cpu_seconds();
      // Subsets are seeded draws of episodes, not the first ones recorded.
      auto draw = [&](const clam::TrajectoryDataset<float>& d, double fraction, const char* purpose) {
        return clam::tools::split_episodes(d, std::max<Index>(1, Index(fraction * double(d.num_episodes()) + 0.5)), j.cfg.seed, purpose);
      };
      clam::TrajectoryDataset<float> lab_subset, holdout, exp_subset;
      const clam::TrajectoryDataset<float>* lab = j.data.regime.empty() ? &ts.labeled : &ts.labeled_regimes.at(j.data.regime);
      const clam::TrajectoryDataset<float>* exp = &ts.expert;
      if (j.data.labeled_fraction < 1.0) {
        lab_subset = draw(*lab, j.data.labeled_fraction, "clam-experiment labelled subset").drawn;
        lab = &lab_subset;
      }
      if (j.data.holdout_fraction > 0.0) {
        if (lab->num_episodes() < 2)
          throw std::runtime_error("a labelled hold-out needs at least 2 labelled episodes (D_labeled of " + j.task + " has " +
                                   std::to_string(lab->num_episodes()) + ")");
        auto split = draw(*lab, j.data.holdout_fraction, "clam-experiment labelled hold-out");
        lab_subset = std::move(split.kept);
        holdout = std::move(split.drawn);
        lab = &lab_subset;
      }
      if (j.data.expert_fraction < 1.0) {
        exp_subset = draw(ts.expert, j.data.expert_fraction, "clam-experiment expert subset").drawn;
        exp = &exp_subset;
      }
      auto trained = clam::train_method(j.cfg, {&ts.unlabeled, lab, exp, holdout.num_episodes() > 0 ? &holdout : nullptr});
      if (holdout.num_episodes() > 0 && !trained.report.holdout_actions)  // the first job of each variant runs first: stops early
        throw std::runtime_error("the sweep chooses on held-out action predictions, and " + j.cfg.method +
                                 " makes none (an IDM + decoder or a supervised IDM does: e.g. clam-mlp, lapo, vpt)");
      const double cpu1 = thread_cpu_seconds();
      const std::uint64_t eval_seed = 1000003ull * (j.seed + 1);
      cm::EvalResult ev;
      if (images) {  // the env renders the task camera every step; the policy reads the frame
        const auto make_policy = [&]() -> std::unique_ptr<cm::ImagePolicy> { return std::make_unique<ImagePolicyAdapter>(*trained.policy); };
        ev = cm::evaluate(ts.task->env_factory(), cm::ImagePolicyFactory(make_policy), *scale.data.frames, rollouts, eval_seed, 1);
      } else {
        const auto make_policy = [&]() -> std::unique_ptr<cm::Policy> { return std::make_unique<PolicyAdapter>(*trained.policy); };
        ev = cm::evaluate(ts.task->env_factory(), cm::PolicyFactory(make_policy), rollouts, eval_seed, 1);
      }
      j.train_cpu = cpu1 - cpu0;
      j.eval_cpu = thread_cpu_seconds() - cpu1;
      j.score = ts.meta.reference.score(ev);
      j.mean_return = ev.mean_return();
      j.success = ev.success_rate();
      j.holdout = trained.report.holdout_actions;
      j.expert = trained.report.expert_actions;
      j.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - tj).count();
    };
    // Run order: the first job of every variant, then the rest, so that a method that refuses the
    // data (e.g. a state-only trainer given frames) stops the run within minutes; the outputs keep
    // the order of `jobs`.
    std::vector<std::size_t> order;
    for (std::size_t i = 0; i < jobs.size(); ++i)
      if (i == 0 || jobs[i].variant != jobs[i - 1].variant) order.push_back(i);
    for (std::size_t i = 0; i < jobs.size(); ++i)
      if (!(i == 0 || jobs[i].variant != jobs[i - 1].variant)) order.push_back(i);
    auto worker = [&] {
      for (std::size_t n; (n = next.fetch_add(1)) < jobs.size();) {
        Job& j = jobs[order[n]];
        try {
          run_job(j);
        } catch (const std::exception& e) {  // named: which job, then the trainer's own message
          std::lock_guard<std::mutex> lock(failure_mu);
          if (!failure)
            failure = std::make_exception_ptr(std::runtime_error(j.variant + " on " + j.task + " (seed " + std::to_string(j.seed) + "): " + e.what()));
          next = jobs.size();  // no new jobs; the running ones finish
          return;
        }
        const std::size_t k = ++done;
        const double el = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
        std::lock_guard<std::mutex> lock(io);
        std::fprintf(stderr, "[%3zu/%zu] %-16s %-26s seed %d  score %6.3f  return %9.2f  success %.2f  (%.0f s; CPU train %.0f s, eval %.0f s)  ETA %s\n",
                     k, jobs.size(), j.task.c_str(), j.variant.c_str(), j.seed, j.score, j.mean_return, j.success, j.seconds, j.train_cpu,
                     j.eval_cpu, clam::ProgressLog::format_duration(el / double(k) * double(jobs.size() - k)).c_str());
      }
    };
    std::vector<std::thread> pool;
    for (int k = 0; k < threads; ++k) pool.emplace_back(worker);
    for (auto& th : pool) th.join();
    if (failure) std::rethrow_exception(failure);

    // ---- outputs ----
    const std::string metric_of_task = "score";
    auto metric = [&](const std::string& t) { return cm::is_locomotion(t) ? "normalized_return" : "success_rate"; };
    std::vector<std::string> variants;
    std::vector<std::string> groups;
    for (const auto& j : jobs) {
      if (std::find(variants.begin(), variants.end(), j.variant) == variants.end()) variants.push_back(j.variant);
      if (std::find(groups.begin(), groups.end(), j.group) == groups.end()) groups.push_back(j.group);
    }
    {
      std::ofstream csv(out / (prefix + ".csv"));
      csv << (grouped ? "group," : "") << "method,task,seed,metric,score\n";
      for (const auto& j : jobs)
        csv << (grouped ? "\"" + j.group + "\"," : "") << j.variant << ',' << j.task << ',' << j.seed << ',' << metric(j.task) << ','
            << j.score << '\n';
      std::ofstream dec(out / "decoding.csv");
      dec << "method,task,seed,expert_r2,expert_r2_weighted,expert_mse,holdout_r2,holdout_mse,mean_return,success_rate,train_eval_seconds\n";
      for (const auto& j : jobs)
        dec << j.variant << ',' << j.task << ',' << j.seed << ',' << (j.expert ? j.expert->r2 : NAN) << ','
            << (j.expert ? j.expert->r2_weighted : NAN) << ',' << (j.expert ? j.expert->mse : NAN) << ','
            << (j.holdout ? j.holdout->r2 : NAN) << ',' << (j.holdout ? j.holdout->mse : NAN)
            << ',' << j.mean_return << ',' << j.success << ',' << j.seconds << '\n';
    }
    std::ostringstream table;
    for (const auto& g : groups) {
      std::vector<std::string> gv;
      for (const auto& v : variants)
        for (const auto& j : jobs)
          if (j.group == g && j.variant == v) {
            gv.push_back(v);
            break;
          }
      if (grouped) table << "\n### " << g << "\n\n";
      table << "| method |";
      for (const auto& t : tasks) table << ' ' << t << " |";
      table << " average |\n|---|";
      for (std::size_t k = 0; k <= tasks.size(); ++k) table << "---|";
      table << '\n';
      std::vector<clam::experiment::BarSeries> series;
      for (const auto& v : gv) {
        clam::experiment::BarSeries bs;
        bs.name = grouped ? v : display(v);
        table << "| " << bs.name << " |";
        std::vector<double> per_seed_avg(static_cast<std::size_t>(seeds), 0.0);
        for (const auto& t : tasks) {
          std::vector<double> sc;
          for (const auto& j : jobs)
            if (j.group == g && j.variant == v && j.task == t) {
              sc.push_back(j.score);
              per_seed_avg[static_cast<std::size_t>(j.seed)] += j.score / double(tasks.size());
            }
          char cell[64];
          std::snprintf(cell, sizeof cell, " %.2f ± %.2f |", mean(sc), stderr_of(sc));
          table << cell;
          bs.values.push_back(mean(sc));
          bs.errors.push_back(stderr_of(sc));
        }
        char cell[64];
        std::snprintf(cell, sizeof cell, " **%.2f** ± %.2f |\n", mean(per_seed_avg), stderr_of(per_seed_avg));
        table << cell;
        bs.values.push_back(mean(per_seed_avg));
        bs.errors.push_back(stderr_of(per_seed_avg));
        series.push_back(std::move(bs));
      }
      std::vector<std::string> labels = tasks;
      labels.push_back("average");
      std::string file = grouped ? prefix + "_" + std::to_string(&g - &groups[0]) + ".png" : "chart.png";
      clam::experiment::grouped_bar_chart((out / file).string(), grouped ? g : "normalised return / success rate", "score", labels, series);
    }
    // Coverage of the expert's states per task and regime.
    std::ostringstream cov_table;
    {
      std::ofstream cov(out / "coverage.csv");
      cov << "task,regime,fraction_within,radius,median_nn\n";
      cov_table << "\nCoverage of the expert's states (fraction of expert observations whose nearest observation of the set lies within "
                << coverage_radius << ", RMS over state features of the difference z-scored with D_unlabeled's statistics; median "
                << "nearest-neighbour distance in brackets)\n\n| regime |";
      for (const auto& t : tasks) cov_table << ' ' << t << " |";
      cov_table << "\n|---|";
      for (std::size_t k = 0; k < tasks.size(); ++k) cov_table << "---|";
      cov_table << '\n';
      for (const auto& t : tasks)
        for (const auto& rc : sets.at(t).coverage)
          cov << t << ',' << rc.regime << ',' << rc.coverage.fraction_within << ',' << rc.coverage.radius << ',' << rc.coverage.median_nn << '\n';
      for (std::size_t r = 0; r < sets.at(tasks[0]).coverage.size(); ++r) {
        cov_table << "| " << sets.at(tasks[0]).coverage[r].regime << " |";
        for (const auto& t : tasks) {
          char cell[64];
          std::snprintf(cell, sizeof cell, " %.2f (%.2f) |", sets.at(t).coverage[r].coverage.fraction_within, sets.at(t).coverage[r].coverage.median_nn);
          cov_table << cell;
        }
        cov_table << '\n';
      }
    }
    if (sweep) table << sweep_choice_table(jobs, tasks, methods, grid, seeds, out / "sweep_choice.csv");
    const std::string header = std::string(ablation ? "Ablations" : sweep ? "Hyperparameter sweep" : "Results") + " (" + scale_name + " scale, " +
                               (images ? "64x64 camera frames, " : "") + std::to_string(seeds) +
                               " seeds x " + std::to_string(rollouts) +
                               " rollouts; mean ± standard error over seeds; locomotion: normalised return, manipulation: success rate)\n\n";
    const std::string table_file = grouped ? prefix + "_table.md" : "table.md";
    std::ofstream(out / table_file) << header << table.str() << cov_table.str();
    std::cout << '\n' << header << table.str() << cov_table.str() << '\n';
    const double total = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    std::cout << "wrote " << (out / (prefix + ".csv")).string() << ", " << (out / "decoding.csv").string() << ", "
              << (out / table_file).string() << ", " << (out / "coverage.csv").string() << (sweep ? ", sweep_choice.csv" : "")
              << " and chart(s) in " << out.string() << " ("
              << clam::ProgressLog::format_duration(total) << " of training and evaluation)\n";
    return 0;
  });
}
