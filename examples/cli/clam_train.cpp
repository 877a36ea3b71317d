// clam-train: train any method by name on your own data (three .npy data-set directories, see
// docs/data-format.md), write the run-time policy checkpoint (policy.ckpt), the latent action
// model (lam.ckpt, latent methods), report.json (action accuracy, every size and step count
// used) and the loss curves (loss*.csv with a loss*.png chart beside each), as one unit
// (run_output.hpp).
//
//   clam-train --unlabeled DIR --labeled DIR --expert DIR --out DIR [--method clam-mlp] [--config FILE] ...
#include <clam/train/methods.hpp>

#include <nlohmann/json.hpp>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <optional>
#include <sstream>
#include <string>
#include <tuple>
#include <vector>

#include "common/episode_split.hpp"
#include "common/line_chart.hpp"
#include "common/tool_main.hpp"
#include "run_output.hpp"

using namespace clam;
using nlohmann::json;

namespace {

const char* kDescription = R"(Trains a method on three data sets in the .npy layout of docs/data-format.md and writes, as one unit,
  OUT/policy.ckpt           the run-time policy (load with clam::load_method_policy or RuntimePolicy<...>::load)
  OUT/lam.ckpt              the latent action model (latent MLP methods; used by clam-annotate)
  OUT/report.json           action accuracy (decoded actions and the policy's own actions, R^2 / MSE, on
                            held-out labelled episodes and on the expert set's true actions) and every
                            size and step count used
  OUT/loss*.csv, loss*.png  loss curves)";

json score_json(const std::optional<RegressionScore>& s) {
  if (!s) return nullptr;
  return {{"r2", s->r2}, {"r2_weighted", s->r2_weighted}, {"mse", s->mse}, {"transitions", s->count}};
}

// The trained policy's own actions against the true ones on every transition (o_t, a_t) of `d`,
// each episode from a reset (open-loop chunks run as they would on the robot).
std::optional<RegressionScore> policy_score(ActionPolicy<float>& policy, const TrajectoryDataset<float>& d) {
  if (!d.has_actions() || d.num_transitions() == 0) return std::nullopt;
  Mat<float> pred(d.act_dim(), d.num_transitions()), truth(d.act_dim(), d.num_transitions());
  Index k = 0;
  for (Index e = 0; e < d.num_episodes(); ++e) {
    policy.reset();
    for (Index t = 0; t + 1 < d.episode_length(e); ++t, ++k) {
      const Index i = d.episode_start(e) + t;
      const std::span<float> out(pred.col(k).data(), static_cast<std::size_t>(d.act_dim()));
      if (policy.takes_frames())  // an image policy reads the frame's bytes, as from a camera
        policy.act(std::span<const std::uint8_t>(d.frames().frame(i), static_cast<std::size_t>(d.obs_dim())), out);
      else
        policy.act(std::span<const float>(d.observations().col(i).data(), static_cast<std::size_t>(d.obs_dim())), out);
      truth.col(k) = d.actions().col(i);
    }
  }
  return regression_score(pred, truth);
}

// loss*.csv (header "step,name,...") -> a line chart beside it, loss*.png.
void chart_loss_csv(const std::filesystem::path& csv) {
  std::ifstream f(csv);
  std::string line;
  if (!std::getline(f, line)) return;
  std::vector<examples::LineSeries> series;
  {
    std::stringstream ss(line);
    std::string name;
    std::getline(ss, name, ',');  // step
    while (std::getline(ss, name, ',')) series.push_back({name, {}, {}});
  }
  while (std::getline(f, line)) {
    std::stringstream ss(line);
    std::string cell;
    std::getline(ss, cell, ',');
    const double step = std::strtod(cell.c_str(), nullptr);
    for (auto& s : series) {
      if (!std::getline(ss, cell, ',')) break;
      s.x.push_back(step);
      s.y.push_back(std::strtod(cell.c_str(), nullptr));
    }
  }
  std::filesystem::path png = csv;
  png.replace_extension(".png");
  examples::line_chart(png.string(), csv.stem().string(), "step", "loss", series);
}

}  // namespace

int main(int argc, char** argv) {
  tools::Tool tool("clam-train", kDescription);
  CLI::App& app = tool.app();
  MethodConfig cfg;
  std::string unl_dir, lab_dir, exp_dir, out_dir;
  Index hidden = 1024, depth = 2, embedding = 0;
  double holdout = 0.1;
  std::vector<std::string> methods;
  for (const auto& m : method_list()) methods.push_back(m.name);
  app.add_option("--unlabeled", unl_dir, "action-free data set (D_unlabeled)")->required();
  app.add_option("--labeled", lab_dir, "labelled data set (D_labeled, actions.npy required)")->required();
  app.add_option("--expert", exp_dir, "expert demonstrations (actions.npy optional: used for scoring and bc-expert)")->required();
  app.add_option("--out", out_dir, "output directory, replaced as one unit")->required();
  app.add_option("--method", cfg.method, "the method")->check(CLI::IsMember(methods));
  app.add_option("--lam-steps", cfg.lam_steps, "stage-1 updates N_C (also DynaMo's pretraining)")->check(tools::in_range<std::int64_t>(0, 100000000));
  app.add_option("--policy-steps", cfg.policy_steps, "stage-2 latent policy, BC policy and LAPA policy-phase updates")
      ->check(tools::in_range<std::int64_t>(0, 100000000));
  app.add_option("--idm-steps", cfg.idm_steps, "vpt only: updates of its supervised inverse dynamics model on D_labeled, which then labels the expert set")
      ->check(tools::in_range<std::int64_t>(0, 100000000));
  app.add_option("--batch", cfg.batch_size, "batch size")->check(tools::in_range<Index>(1, 65536));
  app.add_option("--latent-dim", cfg.sizes.latent_dim, "latent action size")->check(tools::in_range<Index>(1, 4096));
  app.add_option("--context", cfg.sizes.context, "context H: the IDM sees o_{t-H}..o_{t+1}")->check(tools::in_range<Index>(0, 64));
  app.add_option("--decoder-every", cfg.decoder_every, "K: an action-decoder update every K stage-1 steps")->check(tools::in_range<Index>(1, 1000000));
  app.add_option("--beta", cfg.beta, "action-decoder loss weight")->check(tools::in_range(0.0, 1e6));
  app.add_option("--hidden", hidden, "width of every hidden layer")->check(tools::in_range<Index>(1, 65536));
  app.add_option("--depth", depth, "hidden layers of the IDM and FDM")->check(tools::in_range<Index>(1, 64));
  app.add_option("--embedding", embedding, "width of the action decoder's and the latent policy's first layer (default: min(hidden, 512))")
      ->check(tools::in_range<Index>(1, 65536))
      ->default_str("min(hidden, 512)");
  app.add_option("--codebook", cfg.codebook_size, "VQ codebook size (lapo, lapa, vq-jt)")->check(tools::in_range<Index>(2, 65536));
  app.add_option("--commitment", cfg.commitment, "VQ commitment loss weight")->check(tools::in_range(0.0, 1e6));
  app.add_option("--dead-code-threshold", cfg.dead_code_threshold, "VQ: restart a code whose EMA usage per batch falls below this")
      ->check(tools::in_range(0.0, 1e6));
  app.add_option("--lr", cfg.lam_lr, "latent action model learning rate")->check(tools::in_range(1e-8, 1.0));
  app.add_option("--warmup", cfg.warmup_steps, "linear warm-up steps of the LAM learning rate")->check(tools::in_range<std::int64_t>(0, 100000000));
  app.add_option("--holdout", holdout, "fraction of labelled episodes held out for the report (a seeded draw)")->check(tools::in_range(0.0, 0.9));
  app.add_option("--seed", cfg.seed, "seed (training and the hold-out draw)")->check(tools::in_range<std::uint64_t>(0, std::uint64_t(1) << 62));
  std::string policy = "mlp";
  bool frames = false;
  app.add_option("--policy", policy, "policy family of the method: mlp, or act (ACT-style chunked policy; image data needs it)")
      ->check(CLI::IsMember({"mlp", "act"}));
  app.add_option("--chunk", cfg.act_policy.chunk, "act: steps k predicted per policy call")->check(tools::in_range<Index>(1, 256));
  app.add_option("--act-width", cfg.act_policy.dim, "act: width of the action queries and decoder layers")->check(tools::in_range<Index>(4, 8192));
  app.add_option("--act-heads", cfg.act_policy.heads, "act: attention heads")->check(tools::in_range<Index>(1, 64));
  app.add_option("--act-ff", cfg.act_policy.ff_dim, "act: feed-forward width")->check(tools::in_range<Index>(1, 65536));
  app.add_option("--act-layers", cfg.act_policy.layers, "act: decoder layers")->check(tools::in_range<Index>(1, 64));
  app.add_option("--act-dropout", cfg.act_policy.dropout, "act: dropout")->check(tools::in_range(0.0, 0.9));
  app.add_option("--random-shift", cfg.policy_shift.pad,
                 "act on image data: DrQ random shift of the ACT policy's training frames by up to PAD pixels, every method alike "
                 "(0: off; the latent action model's windows are not shifted)")
      ->check(tools::in_range<Index>(0, 1024));
  app.add_flag("--frames", frames, "read the camera frames (frames.npy) of each data set instead of observations.npy");
  app.add_flag("--tanh-actions", cfg.sizes.tanh_actions, "bounded actions in [-1, 1] (tanh decoder output, no action normalisation)");
  app.add_flag("--quiet", cfg.log.quiet, "no progress lines");

  return tool.run(argc, argv, [&] {
    cfg.policy = parse_policy_kind(policy);
    const ObservationSource source = frames ? ObservationSource::frames : ObservationSource::observations;
    cfg.sizes.idm_hidden = cfg.sizes.fdm_hidden = std::vector<Index>(static_cast<std::size_t>(depth), hidden);
    cfg.sizes.decoder_hidden = std::vector<Index>(3, hidden);
    cfg.sizes.policy_hidden = std::vector<Index>(2, hidden);
    cfg.sizes.decoder_embedding = cfg.sizes.policy_embedding = embedding ? embedding : std::min<Index>(hidden, 512);
    cli::RunOutput out(out_dir, "clam-train", {"policy.ckpt", "lam.ckpt", "report.json", "loss*.csv", "loss*.png"});

    // Every input is validated before anything is created under --out.
    const auto unl = TrajectoryDataset<float>::load(unl_dir, ActionsOnLoad::ignore, source);
    const auto lab_all = TrajectoryDataset<float>::load(lab_dir, ActionsOnLoad::required, source);
    const auto expert = TrajectoryDataset<float>::load(exp_dir, ActionsOnLoad::optional, source);
    if (unl.obs_dim() != lab_all.obs_dim() || expert.obs_dim() != lab_all.obs_dim())
      throw DataError("observation sizes differ: unlabeled " + std::to_string(unl.obs_dim()) + ", labeled " +
                      std::to_string(lab_all.obs_dim()) + ", expert " + std::to_string(expert.obs_dim()));
    require_same_observations(unl, unl_dir, lab_all, lab_dir);  // also the kind and the frame shape
    require_same_observations(expert, exp_dir, lab_all, lab_dir);
    if (expert.has_actions() && expert.act_dim() != lab_all.act_dim())
      throw DataError("expert actions have " + std::to_string(expert.act_dim()) + " dimensions, labelled " + std::to_string(lab_all.act_dim()));
    // Hold out a seeded draw of labelled episodes for the report (at least one stays for training).
    const Index E = lab_all.num_episodes();
    const Index n_hold = holdout > 0 && E >= 2 ? std::max<Index>(1, std::min<Index>(E - 1, Index(holdout * double(E) + 0.5))) : 0;
    const tools::EpisodeSplit split = tools::split_episodes(lab_all, n_hold, cfg.seed, "clam-train labelled hold-out");
    const auto& lab = split.kept;
    const auto& held = split.drawn;
    for (const auto& [set, dir, what] : {std::tuple{&unl, unl_dir, "unlabelled"}, {&lab, lab_dir, "labelled (training part)"},
                                         {&expert, exp_dir, "expert"}})
      if (set->num_transitions() == 0)
        throw DataError(dir + ": the " + what + " data set has no transitions (every episode has a single observation)");
    std::fprintf(stderr, "clam-train: %s on %lld unlabelled / %lld labelled (+%lld held out) / %lld expert transitions\n", cfg.method.c_str(),
                 (long long)unl.num_transitions(), (long long)lab.num_transitions(), (long long)held.num_transitions(),
                 (long long)expert.num_transitions());

    out.begin();
    cfg.log.csv = out.file("loss.csv");
    MethodData data{&unl, &lab, &expert, n_hold ? &held : nullptr};
    auto trained = train_method(cfg, data);
    trained.save(out.file("policy.ckpt"));
    if (trained.save_model) trained.save_model(out.file("lam.ckpt"));
    const auto policy_held = n_hold ? policy_score(*trained.policy, held) : std::nullopt;
    const auto policy_expert = policy_score(*trained.policy, expert);

    const MlpSizes& s = cfg.sizes;
    auto set_json = [](const std::string& dir, const TrajectoryDataset<float>& d) {
      return json{{"dir", dir}, {"episodes", d.num_episodes()}, {"transitions", d.num_transitions()}, {"has_actions", d.has_actions()}};
    };
    json report = {
        {"method", cfg.method},
        {"policy", policy_kind_name(cfg.policy)},
        {"observations", lab_all.describe_observations()},
        // Decoded actions (latent methods: decoder(IDM(window)); vpt: its IDM) against the true actions.
        {"heldout_labeled", score_json(trained.report.holdout_actions)},
        {"expert", score_json(trained.report.expert_actions)},
        // The trained run-time policy's own actions, what a robot would execute.
        {"policy_actions", {{"heldout_labeled", score_json(policy_held)}, {"expert", score_json(policy_expert)}}},
        {"train_seconds", trained.report.train_seconds},
        {"data",
         {{"unlabeled", set_json(unl_dir, unl)},
          {"labeled", set_json(lab_dir, lab)},
          {"heldout_labeled", {{"episodes_of_labeled", split.drawn_episodes}, {"transitions", held.num_transitions()}}},
          {"expert", set_json(exp_dir, expert)}}},
        {"sizes",
         {{"obs_dim", lab_all.obs_dim()},
          {"act_dim", lab_all.act_dim()},
          {"latent_dim", s.latent_dim},
          {"context", s.context},
          {"chunk", s.chunk},
          {"idm_hidden", s.idm_hidden},
          {"fdm_hidden", s.fdm_hidden},
          {"decoder_embedding", s.decoder_embedding},
          {"decoder_hidden", s.decoder_hidden},
          {"policy_embedding", s.policy_embedding},
          {"policy_hidden", s.policy_hidden},
          {"negative_slope", s.negative_slope},
          {"tanh_actions", s.tanh_actions},
          {"codebook_size", cfg.codebook_size},
          {"dynamo_embedding", cfg.dynamo_embedding}}},
        {"steps",
         {{"lam_steps", cfg.lam_steps},
          {"policy_steps", cfg.policy_steps},
          {"idm_steps", cfg.idm_steps},
          {"batch_size", cfg.batch_size},
          {"decoder_every", cfg.decoder_every},
          {"warmup_steps", cfg.warmup_steps}}},
        {"optimisation",
         {{"beta", cfg.beta},
          {"lam_lr", cfg.lam_lr},
          {"lam_weight_decay", cfg.lam_weight_decay},
          {"decoder_lr", cfg.decoder_lr},
          {"decoder_weight_decay", cfg.decoder_weight_decay},
          {"policy_lr", cfg.policy_lr},
          {"policy_weight_decay", cfg.policy_weight_decay},
          {"commitment", cfg.commitment},
          {"dead_code_threshold", cfg.dead_code_threshold},
          {"dynamo_cov_weight", cfg.dynamo_cov_weight}}},
        {"augmentation", {{"policy_random_shift_pad", cfg.policy_shift.pad}}},
        {"seed", cfg.seed},
        {"holdout_fraction", holdout},
    };
    if (cfg.policy == PolicyKind::act) {
      const ActPolicySizes& a = cfg.act_policy;
      report["sizes"]["act_policy"] = {{"chunk", a.chunk},     {"dim", a.dim},       {"heads", a.heads},
                                       {"ff_dim", a.ff_dim},   {"layers", a.layers}, {"dropout", a.dropout},
                                       {"encoder_channels", a.encoder_channels}, {"encoder_blocks", a.encoder_blocks},
                                       {"state_tokens", a.state_tokens}};
    }
    if (cfg.method == "clam-transformer") {
      const TransformerSizes& t = cfg.transformer;
      report["sizes"]["transformer"] = {{"dim", t.dim},
                                        {"heads", t.heads},
                                        {"ff_dim", t.ff_dim},
                                        {"encoder_layers", t.encoder_layers},
                                        {"decoder_layers", t.decoder_layers},
                                        {"dropout", t.dropout}};
    }
    {
      std::ofstream r(out.file("report.json"));
      r << report.dump(2) << '\n';
      r.close();
      if (!r) throw cli::OutputError("cannot write " + out.file("report.json"));
    }
    for (const auto& e : std::filesystem::directory_iterator(std::filesystem::path(out.file("report.json")).parent_path()))
      if (e.path().extension() == ".csv") chart_loss_csv(e.path());
    out.commit();

    auto show = [](const char* name, const std::optional<RegressionScore>& sc) {
      if (sc) std::printf("%-34s R^2 %.4f  MSE %.5g  (%lld transitions)\n", name, sc->r2, sc->mse, (long long)sc->count);
    };
    std::printf("method %s, trained in %.1f s\n", cfg.method.c_str(), trained.report.train_seconds);
    show("decoded actions, held-out labelled", trained.report.holdout_actions);
    show("decoded actions, expert", trained.report.expert_actions);
    show("policy actions, held-out labelled", policy_held);
    show("policy actions, expert", policy_expert);
    std::printf("wrote %s/policy.ckpt%s, report.json and loss*.csv / loss*.png\n", out.dir().c_str(), trained.save_model ? ", lam.ckpt" : "");
    return 0;
  });
}
