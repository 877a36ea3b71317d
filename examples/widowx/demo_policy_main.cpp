// clam-widowx-demo-policy: makes a small CLAM policy for clam-widowx-controller, honestly trained
// with the library on data recorded from the MuJoCo arm through RobotInterface (the observation
// the real driver gives, the 7-D action it takes):
//   unlabeled/, labeled/   task-agnostic play (PlayController: random smooth end-effector targets)
//   expert/                a scripted reach to a fixed target (ReachExpert), actions kept only for
//                          the decoded-action score (training never sees them)
// then clam-mlp (train_method) with small networks, policy.ckpt, and an evaluation of the saved
// checkpoint on the MuJoCo arm: success = end effector within reach_radius of the target at the
// end of an episode.
#include <clam/control/runtime_policy.hpp>
#include <clam/data/trajectory_dataset.hpp>
#include <clam/train/methods.hpp>

#include "clam_widowx/demo_task.hpp"
#include "clam_widowx/mujoco_widowx.hpp"
#include <CLI/CLI.hpp>

#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <functional>
#include <iostream>
#include <random>

using namespace clam;
using clam::robot::Action;
using clam::robot::Joints6;
using clam::robot::Observation;
namespace demo = clam::widowx::demo;

namespace {

/// A bad command line: exit status 2.
struct UsageError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

using Net = MlpNet<float>;
using Policy = RuntimePolicy<Net, Net>;
constexpr double kRate = 5.0;  // data, training and deployment all at the BridgeData rate

Joints6 random_start(std::mt19937_64& rng, const widowx::MujocoWidowX& arm) {
  return demo::random_start(rng, arm.kinematics(), arm.limiter());
}

Eigen::VectorXf obs_vector(const Observation& o) { return o.to_vector().cast<float>(); }

// Decoded-action R^2 of every action dimension on the expert set (the report's figure is their
// mean over the dimensions that vary), from the saved latent action model.
std::vector<double> expert_r2_per_dim(const std::string& lam_path, const TrajectoryDataset<float>& expert, Index context) {
  const auto annotator = load_latent_annotator(lam_path);
  Mat<float> z, pred, windows, truth;
  annotator->annotate(expert.without_actions(), z, pred);
  WindowSampler<float> sampler(expert, context);
  std::vector<Index> ids(static_cast<std::size_t>(sampler.size()));
  for (std::size_t i = 0; i < ids.size(); ++i) ids[i] = static_cast<Index>(i);
  sampler.gather(ids, windows, &truth);
  std::vector<double> out;
  for (Index i = 0; i < truth.rows(); ++i) {
    const Eigen::ArrayXd t = truth.row(i).cast<double>().transpose().array(), p = pred.row(i).cast<double>().transpose().array();
    const double sst = (t - t.mean()).square().sum();
    out.push_back(sst > 1e-12 ? 1.0 - (p - t).square().sum() / sst : std::nan(""));
  }
  return out;
}

// One episode through RobotInterface: o_t = observe(), a_t = controller(o_t), apply_action(a_t).
// The stored action is the one the arm executed (after its limits; the controllers stay inside them).
struct LimitCounts {
  long long commands = 0, limited = 0;  // commands a safety limit acted on
};

void record_episode(widowx::MujocoWidowX& arm, const std::function<Action(const Observation&)>& controller, int steps, Mat<float>& obs,
                    Mat<float>& act, LimitCounts& limits) {
  obs.resize(Observation::vector_size(6), steps);
  act.resize(robot::wx250s_action_size, steps);
  for (int t = 0; t < steps; ++t) {
    const Observation o = arm.observe();
    const Action a = controller(o);
    arm.apply_action(a);
    const auto& c = arm.last_command();
    ++limits.commands;
    limits.limited += c.limits() != "none";
    obs.col(t) = obs_vector(o);
    act.col(t) << c.translation.cast<float>(), c.rotation.cast<float>(), static_cast<float>(c.gripper);
  }
}

struct Collected {
  TrajectoryDataset<float> unlabeled{{Observation::vector_size(6)}, 0};
  TrajectoryDataset<float> labeled{{Observation::vector_size(6)}, robot::wx250s_action_size};
  TrajectoryDataset<float> expert{{Observation::vector_size(6)}, robot::wx250s_action_size};
  int expert_successes = 0;
};

struct Eval {
  int successes = 0, episodes = 0;
  double mean_final = 0, mean_start = 0;
};

// Runs `controller` from `episodes` seeded start states; success = within reach_radius at the end.
Eval evaluate(widowx::MujocoWidowX& arm, const std::function<Action(const Observation&)>& controller, const std::function<void()>& reset,
              int episodes, int steps, std::uint64_t seed) {
  Eval e;
  std::mt19937_64 rng(seed);
  for (int ep = 0; ep < episodes; ++ep) {
    arm.teleport(random_start(rng, arm), 1.0);
    reset();
    e.mean_start += (arm.observe().ee_position - demo::reach_target()).norm();
    for (int t = 0; t < steps; ++t) arm.apply_action(controller(arm.observe()));
    const double d = (arm.observe().ee_position - demo::reach_target()).norm();
    e.mean_final += d;
    e.successes += d < demo::reach_radius;
    ++e.episodes;
  }
  e.mean_final /= std::max(1, e.episodes);
  e.mean_start /= std::max(1, e.episodes);
  return e;
}

int run(int argc, char** argv) {
  struct {
    std::string out;
    int unlabeled = 120, labeled = 60, expert = 60, play_steps = 60, expert_steps = 30, eval_episodes = 20, eval_steps = 40;
    long long lam_steps = 3000, policy_steps = 2000, batch = 128, hidden = 128, latent_dim = 8, seed = 0;
    bool quiet = false;
  } args;
  CLI::App app(
      "Collects data on the MuJoCo WidowX-like arm through RobotInterface (observation [q(6), qd(6), gripper, ee xyz, ee rpy], 7-D "
      "action), writes DIR/unlabeled, DIR/labeled and DIR/expert in the .npy layout of docs/data-format.md, trains clam-mlp on them, "
      "writes DIR/policy.ckpt and DIR/report.json, and evaluates the saved policy reaching the demo target (0.32, 0.12, 0.14) m on the "
      "MuJoCo arm. Run it with clam-widowx-controller --policy DIR/policy.ckpt.",
      "clam-widowx-demo-policy");
  app.add_option("--out", args.out, "output directory DIR")->required();
  app.add_option("--unlabeled-episodes", args.unlabeled, "play episodes without actions")->check(CLI::Range(1, 100000))->capture_default_str();
  app.add_option("--labeled-episodes", args.labeled, "play episodes with actions (10 % held out for the report)")->check(CLI::Range(2, 100000))->capture_default_str();
  app.add_option("--expert-episodes", args.expert, "scripted reach episodes")->check(CLI::Range(1, 100000))->capture_default_str();
  app.add_option("--play-steps", args.play_steps, "ticks per play episode")->check(CLI::Range(3, 100000))->capture_default_str();
  app.add_option("--expert-steps", args.expert_steps, "ticks per expert episode")->check(CLI::Range(3, 100000))->capture_default_str();
  app.add_option("--eval-episodes", args.eval_episodes, "evaluation episodes of the trained policy")->check(CLI::Range(0, 100000))->capture_default_str();
  app.add_option("--eval-steps", args.eval_steps, "ticks per evaluation episode (40: 8 s at 5 Hz)")->check(CLI::Range(1, 100000))->capture_default_str();
  app.add_option("--lam-steps", args.lam_steps, "stage-1 (latent action model) updates")->check(CLI::Range(1LL, 10'000'000LL))->capture_default_str();
  app.add_option("--policy-steps", args.policy_steps, "latent-policy updates")->check(CLI::Range(1LL, 10'000'000LL))->capture_default_str();
  app.add_option("--hidden", args.hidden, "hidden width of every network")->check(CLI::Range(8LL, 4096LL))->capture_default_str();
  app.add_option("--latent-dim", args.latent_dim, "latent action size")->check(CLI::Range(1LL, 1024LL))->capture_default_str();
  app.add_option("--batch", args.batch, "batch size")->check(CLI::Range(1LL, 65536LL))->capture_default_str();
  app.add_option("--seed", args.seed, "seed")->check(CLI::Range(0LL, 1LL << 40))->capture_default_str();
  app.add_flag("--quiet", args.quiet, "no training progress lines");
  try {
    app.parse(argc, argv);
  } catch (const CLI::CallForHelp&) {
    std::cout << app.help();
    return 0;
  } catch (const CLI::ParseError& e) {
    throw UsageError(e.what());
  }
  const std::string out = args.out;
  const int n_unl = args.unlabeled, n_lab = args.labeled, n_exp = args.expert, play_steps = args.play_steps, expert_steps = args.expert_steps;
  const int n_eval = args.eval_episodes, eval_steps = args.eval_steps;
  const auto seed = static_cast<std::uint64_t>(args.seed);
  const Index hidden = args.hidden;

  MethodConfig cfg;
  cfg.method = "clam-mlp";
  cfg.lam_steps = args.lam_steps;
  cfg.policy_steps = args.policy_steps;
  cfg.batch_size = args.batch;
  cfg.seed = seed;
  cfg.log.quiet = args.quiet;
  cfg.sizes.latent_dim = args.latent_dim;
  cfg.sizes.context = 1;
  cfg.sizes.idm_hidden = cfg.sizes.fdm_hidden = {hidden, hidden};
  cfg.sizes.decoder_embedding = cfg.sizes.policy_embedding = std::min<Index>(hidden, 64);
  cfg.sizes.decoder_hidden = cfg.sizes.policy_hidden = {hidden, hidden};

  std::filesystem::create_directories(out);
  widowx::MujocoWidowXConfig mc;
  mc.control_rate_hz = kRate;
  mc.home = demo::home_pose();
  mc.start = demo::home_pose();
  widowx::MujocoWidowX arm(mc);

  // 1. Data, all through RobotInterface on the MuJoCo arm.
  const auto t_collect = std::chrono::steady_clock::now();
  Collected data;
  std::mt19937_64 rng(seed * 7919 + 1);
  Mat<float> o, a;
  LimitCounts play_limits, expert_limits;
  for (int ep = 0; ep < n_unl + n_lab; ++ep) {
    arm.teleport(random_start(rng, arm), std::uniform_int_distribution<int>(0, 1)(rng));
    demo::PlayController play(seed * 1'000'003 + static_cast<std::uint64_t>(ep));
    record_episode(arm, [&](const Observation& x) { return play.act(x); }, play_steps, o, a, play_limits);
    if (ep < n_unl)
      data.unlabeled.add_episode(o);
    else
      data.labeled.add_episode(o, &a);
  }
  const demo::ReachExpert expert;
  for (int ep = 0; ep < n_exp; ++ep) {
    arm.teleport(random_start(rng, arm), 1.0);
    record_episode(arm, [&](const Observation& x) { return expert.act(x); }, expert_steps, o, a, expert_limits);
    data.expert.add_episode(o, &a);
    data.expert_successes += (arm.observe().ee_position - demo::reach_target()).norm() < demo::reach_radius;
  }
  const double collect_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t_collect).count();
  data.unlabeled.save(out + "/unlabeled");
  data.labeled.save(out + "/labeled");
  data.expert.save(out + "/expert");
  std::printf("data: %lld unlabelled, %lld labelled, %lld expert transitions in %.2f s (expert reached the target in %d/%d episodes)\n",
              static_cast<long long>(data.unlabeled.num_transitions()), static_cast<long long>(data.labeled.num_transitions()),
              static_cast<long long>(data.expert.num_transitions()), collect_s, data.expert_successes, n_exp);
  std::printf("driver limits acted on %.1f %% of the play and %.1f %% of the expert commands (executed actions are recorded)\n",
              100.0 * static_cast<double>(play_limits.limited) / static_cast<double>(std::max(1ll, play_limits.commands)),
              100.0 * static_cast<double>(expert_limits.limited) / static_cast<double>(std::max(1ll, expert_limits.commands)));

  // 2. Train clam-mlp: the last ~10 % of the labelled episodes are held out for the report.
  const Index E = data.labeled.num_episodes();
  const Index n_hold = std::max<Index>(1, E / 10);
  const auto lab = data.labeled.episodes(0, E - n_hold);
  const auto held = data.labeled.episodes(E - n_hold, n_hold);
  MethodData md{&data.unlabeled, &lab, &data.expert, &held};
  auto trained = train_method(cfg, md);
  auto* policy = dynamic_cast<Policy*>(trained.policy.get());
  if (!policy) throw std::logic_error("clam-mlp did not return a latent run-time policy");
  // Decoded actions never leave the driver's per-command limits (the driver clamps them anyway).
  Vec<float> lo(7), hi(7);
  lo << -0.05f, -0.05f, -0.05f, -0.3f, -0.3f, -0.3f, 0.0f;
  hi << 0.05f, 0.05f, 0.05f, 0.3f, 0.3f, 0.3f, 1.0f;
  policy->set_action_bounds(lo, hi);
  const std::string ckpt = out + "/policy.ckpt";
  trained.save(ckpt);
  trained.save_model(out + "/lam.ckpt");
  const std::vector<double> r2_dims = expert_r2_per_dim(out + "/lam.ckpt", data.expert, cfg.sizes.context);

  // 3. Evaluate the saved checkpoint (what the controller loads) on the MuJoCo arm.
  Policy loaded = Policy::load(ckpt);
  std::vector<float> ov(static_cast<std::size_t>(loaded.obs_dim())), av(static_cast<std::size_t>(loaded.act_dim()));
  auto run_policy = [&](const Observation& x) {
    const Eigen::VectorXf v = obs_vector(x);
    std::copy(v.data(), v.data() + v.size(), ov.begin());
    loaded.act(ov, av);
    Action act(robot::wx250s_action_size);
    for (int i = 0; i < 7; ++i) act[i] = av[static_cast<std::size_t>(i)];
    return act;
  };
  const std::uint64_t eval_seed = seed * 31 + 12345;  // start states unseen in training
  const auto t_eval = std::chrono::steady_clock::now();
  const Eval ev = evaluate(arm, run_policy, [&] { loaded.reset(); }, n_eval, eval_steps, eval_seed);
  const Eval ev_expert = evaluate(arm, [&](const Observation& x) { return expert.act(x); }, [] {}, n_eval, eval_steps, eval_seed);
  const double eval_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t_eval).count();

  const auto& rep = trained.report;
  auto r2 = [](const std::optional<RegressionScore>& s) { return s ? s->r2 : std::nan(""); };
  std::printf("clam-mlp trained in %.1f s (lam %lld + policy %lld steps, hidden %lld, latent %lld)\n", rep.train_seconds,
              static_cast<long long>(cfg.lam_steps), static_cast<long long>(cfg.policy_steps), static_cast<long long>(hidden),
              static_cast<long long>(cfg.sizes.latent_dim));
  std::printf("decoded-action R^2: expert set %.4f, held-out labelled %.4f\n", r2(rep.expert_actions), r2(rep.holdout_actions));
  std::printf("expert R^2 per action dimension [dx dy dz droll dpitch dyaw gripper]: %s (nan: constant in the expert data)\n",
              robot::format_values(Eigen::Map<const Eigen::VectorXd>(r2_dims.data(), 7), "%.3f").c_str());
  if (n_eval)
    std::printf("reach success on MuJoCo (%d ticks = %.0f s, radius %.3f m): policy %d/%d (mean final distance %.4f m, start %.4f m); "
                "scripted expert %d/%d (%.4f m)\n",
                eval_steps, eval_steps / kRate, demo::reach_radius, ev.successes, ev.episodes, ev.mean_final, ev.mean_start,
                ev_expert.successes, ev_expert.episodes, ev_expert.mean_final);
  std::ofstream r(out + "/report.json");
  r << "{\n  \"method\": \"clam-mlp\",\n  \"expert_r2\": " << r2(rep.expert_actions) << ",\n  \"heldout_labeled_r2\": " << r2(rep.holdout_actions)
    << ",\n  \"reach_success\": " << ev.successes << ",\n  \"reach_episodes\": " << ev.episodes << ",\n  \"mean_final_distance_m\": "
    << ev.mean_final << ",\n  \"expert_reach_success\": " << ev_expert.successes << ",\n  \"train_seconds\": " << rep.train_seconds
    << ",\n  \"collect_seconds\": " << collect_s << ",\n  \"eval_seconds\": " << eval_s << ",\n  \"lam_steps\": " << cfg.lam_steps
    << ",\n  \"policy_steps\": " << cfg.policy_steps << ",\n  \"hidden\": " << hidden << ",\n  \"latent_dim\": " << cfg.sizes.latent_dim
    << ",\n  \"seed\": " << seed << "\n}\n";
  if (!r) throw std::runtime_error(out + "/report.json: write failed");
  std::printf("wrote %s (run it: clam-widowx-controller --policy %s --backend mujoco --target 0.32,0.12,0.14)\n", ckpt.c_str(),
              ckpt.c_str());
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  try {
    return run(argc, argv);
  } catch (const UsageError& e) {
    std::fprintf(stderr, "clam-widowx-demo-policy: %s (see --help)\n", e.what());
    return 2;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "clam-widowx-demo-policy: error: %s\n", e.what());
    return 1;
  }
}
