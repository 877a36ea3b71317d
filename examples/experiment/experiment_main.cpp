// clam-experiment: the paper's comparison (Table 1) and its ablations on the project's MuJoCo
// tasks. Generates (or reuses) the three data regimes per task, trains every method for every
// seed, evaluates each policy over many rollouts, and writes a table, results.csv and a chart.
//
//   clam-experiment [--out DIR] [--scale small|paper] [--tasks a,b] [--methods m,n] [--seeds 3]
//                   [--rollouts 50] [--data-root DIR] [--threads N] [--ablation] [--quiet]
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

#include <clam/train/methods.hpp>

#include "bar_chart.hpp"
#include "common/episode_split.hpp"
#include "common/tool_main.hpp"
#include "clam_mujoco/datagen.hpp"
#include "clam_mujoco/evaluate.hpp"
#include "clam_mujoco/tasks.hpp"

namespace cm = clam::mujoco;
namespace fs = std::filesystem;
using clam::Index;

namespace {

const char* kDescription = R"(Runs the paper's comparison on the MuJoCo tasks: data generation (cached), training of every
method for every seed, evaluation, and a Table-1-shaped summary.
Outputs in --out: results.csv (method,task,seed,metric,score), decoding.csv, table.md, chart.png
(ablation: ablation.csv, ablation_table.md, ablation_*.png).)";

std::string display(const std::string& m) {
  static const std::map<std::string, std::string> names = {
      {"bc", "BC-AL"},          {"lapo", "LAPO"},           {"lapa", "LAPA"},
      {"dynamo", "DynaMo"},     {"vpt", "VPT"},             {"clam-mlp", "MLP-CLAM"},
      {"clam-transformer", "Transformer-CLAM"},             {"bc-expert", "BC-Expert"},
      {"clam-mlp-nojt", "Cont/noJT"},                       {"vq-jt", "Disc/JT"}};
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

struct Scale {
  cm::DataConfig data;
  clam::MethodConfig method;
};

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

struct Job {
  std::string task, group, variant;  // variant: method name or ablation label
  clam::MethodConfig cfg;
  double labeled_fraction = 1.0;
  int seed = 0;
  // results
  double score = NAN, mean_return = NAN, success = NAN, seconds = 0;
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

struct TaskSets {
  cm::TaskData meta;
  std::unique_ptr<cm::Task> task;
  clam::TrajectoryDataset<float> unlabeled, labeled, expert;
};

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

}  // namespace

int main(int argc, char** argv) {
  clam::tools::Tool tool("clam-experiment", kDescription);
  CLI::App& app = tool.app();
  std::string scale_name = "small", tasks_opt, methods_opt, labeled_mix;
  std::optional<std::string> out_opt, data_root_opt;
  int seeds = 3, rollouts = 50, threads = static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
  std::optional<std::int64_t> lam_steps, policy_steps, idm_steps;
  std::optional<Index> hidden, latent_dim;
  bool ablation = false, quiet = false, list = false;
  using clam::tools::in_range;
  app.add_option("--out", out_opt, "output directory (default runs/experiment, or runs/ablation with --ablation)");
  app.add_option("--scale", scale_name, "small (minutes on 2 cores) or paper (the paper's data and network sizes)")
      ->check(CLI::IsMember({"small", "paper"}));
  app.add_option("--tasks", tasks_opt, "comma-separated tasks (default: all; see --list)");
  app.add_option("--methods", methods_opt,
                 "comma-separated methods (default: bc,lapo,lapa,dynamo,vpt,clam-mlp,bc-expert; also clam-transformer, clam-mlp-nojt, "
                 "vq-jt; see --list)");
  app.add_option("--seeds", seeds, "training seeds per method and task")->check(in_range(1, 100));
  app.add_option("--rollouts", rollouts, "evaluation rollouts per seed")->check(in_range(1, 100000));
  app.add_option("--lam-steps", lam_steps, "override the scale's stage-1 updates")->check(in_range<std::int64_t>(0, 100000000));
  app.add_option("--policy-steps", policy_steps, "override the scale's policy updates")->check(in_range<std::int64_t>(0, 100000000));
  app.add_option("--idm-steps", idm_steps, "override the scale's VPT inverse-dynamics updates")->check(in_range<std::int64_t>(0, 100000000));
  app.add_option("--hidden", hidden, "override the scale's hidden width")->check(in_range<Index>(1, 65536));
  app.add_option("--latent-dim", latent_dim, "override the scale's latent size")->check(in_range<Index>(1, 4096));
  app.add_option("--data-root", data_root_opt, "data cache (default runs/data/<scale>, or runs/data/<scale>-labeled-R-P-M with --labeled-mix)");
  app.add_option("--labeled-mix", labeled_mix,
                 "behaviour fractions R,P,M of D_labeled: random, play, medium (default 0.3,0.4,0.3; never expert), e.g. 0.5,0.5,0");
  app.add_option("--threads", threads, "parallel training jobs (default: all cores)")->check(in_range(1, 256));
  app.add_flag("--ablation", ablation,
               "run the ablations instead (quantisation x joint training, latent size, labelled-set size) on the manipulation tasks "
               "unless --tasks is given");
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
    Scale scale = make_scale(scale_name);
    const fs::path out = out_opt.value_or(ablation ? "runs/ablation" : "runs/experiment");
    std::string data_suffix;
    if (!labeled_mix.empty()) {
      const auto f = split(labeled_mix);
      if (f.size() != 3) throw clam::tools::UsageError("--labeled-mix: expected three fractions R,P,M, got '" + labeled_mix + "'");
      double v[3];
      for (int k = 0; k < 3; ++k) {
        std::size_t used = 0;
        try {
          v[k] = std::stod(f[static_cast<std::size_t>(k)], &used);
        } catch (const std::exception&) {
          used = 0;
        }
        if (used != f[static_cast<std::size_t>(k)].size() || !(v[k] >= 0.0 && v[k] <= 1.0))
          throw clam::tools::UsageError("--labeled-mix: '" + f[static_cast<std::size_t>(k)] + "' is not a fraction in [0, 1]");
      }
      if (v[0] + v[1] + v[2] <= 0.0) throw clam::tools::UsageError("--labeled-mix: the fractions sum to 0");
      scale.data.labeled_mix = {v[0], v[1], v[2], 0.0};
      data_suffix = "-labeled-" + f[0] + "-" + f[1] + "-" + f[2];
    }
    const fs::path data_root = data_root_opt.value_or("runs/data/" + scale_name + data_suffix);
    auto& mc = scale.method;
    mc.lam_steps = lam_steps.value_or(mc.lam_steps);
    mc.policy_steps = policy_steps.value_or(mc.policy_steps);
    mc.idm_steps = idm_steps.value_or(mc.idm_steps);
    mc.sizes.latent_dim = latent_dim.value_or(mc.sizes.latent_dim);
    if (hidden) {
      const Index h = *hidden;
      mc.sizes.idm_hidden = mc.sizes.fdm_hidden = mc.sizes.policy_hidden = {h, h};
      mc.sizes.decoder_hidden = {h, h};
      mc.sizes.decoder_embedding = mc.sizes.policy_embedding = std::max<Index>(1, h / 2);
    }
    mc.log.quiet = true;

    std::vector<std::string> tasks;
    if (!tasks_opt.empty()) {
      tasks = split(tasks_opt);
      for (const auto& t : tasks) cm::make_task(t);  // validates names
    } else {
      for (const auto& t : cm::task_names())
        if (!ablation || !cm::is_locomotion(t)) tasks.push_back(t);
    }
    const std::vector<std::string> methods =
        !methods_opt.empty() ? split(methods_opt) : std::vector<std::string>{"bc", "lapo", "lapa", "dynamo", "vpt", "clam-mlp", "bc-expert"};
    for (const auto& m : methods) clam::method_info(m);
    fs::create_directories(out);

    // ---- data ----
    std::map<std::string, TaskSets> sets;
    for (const auto& t : tasks) {
      TaskSets ts;
      ts.meta = cm::ensure_task_data(t, data_root, scale.data, quiet ? nullptr : &std::cerr);
      ts.task = cm::make_task(t, scale.data.task_options());
      ts.unlabeled = clam::TrajectoryDataset<float>::load((ts.meta.dir / "unlabeled").string(), clam::ActionsOnLoad::ignore);
      ts.labeled = clam::TrajectoryDataset<float>::load((ts.meta.dir / "labeled").string(), clam::ActionsOnLoad::required);
      ts.expert = clam::TrajectoryDataset<float>::load((ts.meta.dir / "expert").string(), clam::ActionsOnLoad::required);
      std::fprintf(stderr, "data %-16s unlabeled %5ld  labeled %5ld  expert %5ld transitions%s\n", t.c_str(),
                   (long)ts.unlabeled.num_transitions(), (long)ts.labeled.num_transitions(), (long)ts.expert.num_transitions(),
                   ts.meta.regenerated ? " (generated)" : " (cached)");
      sets.emplace(t, std::move(ts));
    }

    // ---- jobs ----
    std::vector<Job> jobs;
    auto add = [&](const std::string& group, const std::string& variant, clam::MethodConfig cfg, double frac) {
      for (const auto& t : tasks)
        for (int s = 0; s < seeds; ++s) {
          Job j;
          j.task = t;
          j.group = group;
          j.variant = variant;
          j.cfg = cfg;
          j.cfg.seed = static_cast<std::uint64_t>(s);
          j.labeled_fraction = frac;
          j.seed = s;
          jobs.push_back(std::move(j));
        }
    };
    if (!ablation) {
      for (const auto& m : methods) {
        auto c = mc;
        c.method = m;
        add("main", m, c, 1.0);
      }
    } else {
      for (const auto& m : {"lapo", "vq-jt", "clam-mlp-nojt", "clam-mlp"}) {
        auto c = mc;
        c.method = m;
        add("quantisation x joint training", display(m), c, 1.0);
      }
      for (Index z : {2, 4, 8, 16}) {
        auto c = mc;
        c.method = "clam-mlp";
        c.sizes.latent_dim = z;
        add("latent dimension", "z=" + std::to_string(z), c, 1.0);
      }
      // VPT alongside: the paper's claim is that it "can only scale with the limited amount of
      // labeled data" while CLAM's IDM learns from the unlabelled corpus.
      for (const char* m : {"clam-mlp", "vpt"})
        for (double f : {0.1, 0.3, 1.0}) {
          auto c = mc;
          c.method = m;
          add("labelled set size", display(m) + " " + std::to_string(int(f * 100 + 0.5)) + "% labelled", c, f);
        }
    }

    std::fprintf(stderr, "running %zu jobs (%zu tasks x %d seeds) on %d threads, %d rollouts each\n", jobs.size(), tasks.size(), seeds, threads,
                 rollouts);
    std::atomic<std::size_t> next{0}, done{0};
    std::mutex io;
    const auto t0 = std::chrono::steady_clock::now();
    auto worker = [&] {
      for (std::size_t i; (i = next.fetch_add(1)) < jobs.size();) {
        Job& j = jobs[i];
        const TaskSets& ts = sets.at(j.task);
        const auto tj = std::chrono::steady_clock::now();
        clam::TrajectoryDataset<float> lab = ts.labeled;
        if (j.labeled_fraction < 1.0)  // a seeded draw of episodes, not the first ones recorded
          lab = clam::tools::split_episodes(ts.labeled, std::max<Index>(1, Index(j.labeled_fraction * double(ts.labeled.num_episodes()) + 0.5)),
                                            j.cfg.seed, "clam-experiment labelled subset")
                    .drawn;
        auto trained = clam::train_method(j.cfg, {&ts.unlabeled, &lab, &ts.expert, nullptr});
        const auto make_policy = [&]() -> std::unique_ptr<cm::Policy> { return std::make_unique<PolicyAdapter>(*trained.policy); };
        const auto ev = cm::evaluate(ts.task->env_factory(), cm::PolicyFactory(make_policy), rollouts, 1000003ull * (j.seed + 1), 1);
        j.score = ts.meta.reference.score(ev);
        j.mean_return = ev.mean_return();
        j.success = ev.success_rate();
        j.holdout = trained.report.holdout_actions;
        j.expert = trained.report.expert_actions;
        j.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - tj).count();
        const std::size_t k = ++done;
        const double el = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
        std::lock_guard<std::mutex> lock(io);
        std::fprintf(stderr, "[%3zu/%zu] %-16s %-26s seed %d  score %6.3f  return %9.2f  success %.2f  (%.0f s)  ETA %s\n", k, jobs.size(),
                     j.task.c_str(), j.variant.c_str(), j.seed, j.score, j.mean_return, j.success, j.seconds,
                     clam::ProgressLog::format_duration(el / double(k) * double(jobs.size() - k)).c_str());
      }
    };
    std::vector<std::thread> pool;
    for (int k = 0; k < threads; ++k) pool.emplace_back(worker);
    for (auto& th : pool) th.join();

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
      std::ofstream csv(out / (ablation ? "ablation.csv" : "results.csv"));
      csv << (ablation ? "group," : "") << "method,task,seed,metric,score\n";
      for (const auto& j : jobs)
        csv << (ablation ? "\"" + j.group + "\"," : "") << j.variant << ',' << j.task << ',' << j.seed << ',' << metric(j.task) << ','
            << j.score << '\n';
      std::ofstream dec(out / "decoding.csv");
      dec << "method,task,seed,expert_r2,expert_r2_weighted,expert_mse,mean_return,success_rate,train_eval_seconds\n";
      for (const auto& j : jobs)
        dec << j.variant << ',' << j.task << ',' << j.seed << ',' << (j.expert ? j.expert->r2 : NAN) << ','
            << (j.expert ? j.expert->r2_weighted : NAN) << ',' << (j.expert ? j.expert->mse : NAN)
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
      if (ablation) table << "\n### " << g << "\n\n";
      table << "| method |";
      for (const auto& t : tasks) table << ' ' << t << " |";
      table << " average |\n|---|";
      for (std::size_t k = 0; k <= tasks.size(); ++k) table << "---|";
      table << '\n';
      std::vector<clam::experiment::BarSeries> series;
      for (const auto& v : gv) {
        clam::experiment::BarSeries bs;
        bs.name = ablation ? v : display(v);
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
      std::string file = ablation ? "ablation_" + std::to_string(&g - &groups[0]) + ".png" : "chart.png";
      clam::experiment::grouped_bar_chart((out / file).string(), ablation ? g : "normalised return / success rate", "score", labels, series);
    }
    const std::string header = std::string(ablation ? "Ablations" : "Results") + " (" + scale_name + " scale, " + std::to_string(seeds) +
                               " seeds x " + std::to_string(rollouts) +
                               " rollouts; mean ± standard error over seeds; locomotion: normalised return, manipulation: success rate)\n\n";
    std::ofstream(out / (ablation ? "ablation_table.md" : "table.md")) << header << table.str();
    std::cout << '\n' << header << table.str() << '\n';
    const double total = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    std::cout << "wrote " << (out / (ablation ? "ablation.csv" : "results.csv")).string() << ", " << (out / "decoding.csv").string() << ", "
              << (out / (ablation ? "ablation_table.md" : "table.md")).string() << " and chart(s) in " << out.string() << " ("
              << clam::ProgressLog::format_duration(total) << " of training and evaluation)\n";
    return 0;
  });
}
