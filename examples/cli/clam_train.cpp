// clam-train: train any method by name on your own data (three .npy data-set directories, see
// docs/data-format.md), write the run-time policy checkpoint (policy.ckpt), the latent action
// model (lam.ckpt, latent methods) and report.json with decoded-action R^2 / MSE.
//
//   clam-train --unlabeled DIR --labeled DIR --expert DIR --out DIR [--method clam-mlp] [--config FILE] ...
#include <clam/train/methods.hpp>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <tuple>

#include "options.hpp"
#include "run_output.hpp"

using namespace clam;

namespace {
const char* kUsage = R"(usage: clam-train --unlabeled DIR --labeled DIR --expert DIR --out DIR [options]

Trains a method on three data sets in the .npy layout of docs/data-format.md and writes
  OUT/policy.ckpt   the run-time policy (load with clam::RuntimePolicy<...>::load)
  OUT/lam.ckpt      the latent action model (latent methods; used by clam-annotate)
  OUT/report.json   decoded-action R^2 / MSE on held-out labelled data and on the expert set
  OUT/loss*.csv     loss curves

options (also as "key = value" lines in --config FILE):
  --method NAME          clam-mlp (default), clam-transformer, clam-mlp-nojt, vq-jt, lapo, lapa, vpt, dynamo, bc, bc-expert
  --lam-steps N          stage-1 updates N_C (default 5000)
  --policy-steps N       stage-2 / BC updates (default 3000)
  --idm-steps N          VPT IDM / LAPA fine-tuning updates (default 3000)
  --batch N              batch size (default 128)
  --latent-dim N         latent action size (default 16)
  --context N            context H: the IDM sees o_{t-H}..o_{t+1} (default 1)
  --decoder-every N      K: action-decoder update every K steps (default 2)
  --beta X               action-decoder loss weight (default 1)
  --hidden N             width of every hidden layer (default 1024; the decoder/policy embedding too)
  --depth N              hidden layers of IDM / FDM (default 2)
  --codebook N           VQ codebook size (default 128)
  --lr X                 LAM learning rate (default 3e-4)
  --warmup N             linear warm-up steps of the LAM learning rate (default 0)
  --holdout F            fraction of labelled episodes held out for the report (default 0.1)
  --seed N               seed (default 0)
  --tanh-actions         bounded actions in [-1, 1] (tanh decoder output, no action normalisation)
  --quiet                no progress lines
)";
}  // namespace

int main(int argc, char** argv) {
  cli::Options opt({"unlabeled", "labeled", "expert", "out", "method", "lam-steps", "policy-steps", "idm-steps", "batch", "latent-dim",
                    "context", "decoder-every", "beta", "hidden", "depth", "codebook", "lr", "warmup", "holdout", "seed"},
                   {"tanh-actions", "quiet", "help"});
  try {
    opt.parse(argc, argv);
    if (opt.has("help")) {
      std::cout << kUsage;
      return 0;
    }
    MethodConfig cfg;
    cfg.method = opt.str("method", "clam-mlp");
    method_info(cfg.method);  // validates the name
    cfg.lam_steps = opt.integer("lam-steps", 5000, 0, 100000000);
    cfg.policy_steps = opt.integer("policy-steps", 3000, 0, 100000000);
    cfg.idm_steps = opt.integer("idm-steps", 3000, 0, 100000000);
    cfg.batch_size = opt.integer("batch", 128, 1, 65536);
    cfg.decoder_every = opt.integer("decoder-every", 2, 1, 1000000);
    cfg.beta = opt.real("beta", 1.0, 0.0, 1e6);
    cfg.codebook_size = opt.integer("codebook", 128, 2, 65536);
    cfg.lam_lr = opt.real("lr", 3e-4, 1e-8, 1.0);
    cfg.warmup_steps = opt.integer("warmup", 0, 0, 100000000);
    cfg.seed = static_cast<std::uint64_t>(opt.integer("seed", 0, 0, (1ll << 62)));
    const Index hidden = opt.integer("hidden", 1024, 1, 65536), depth = opt.integer("depth", 2, 1, 64);
    cfg.sizes.latent_dim = opt.integer("latent-dim", 16, 1, 4096);
    cfg.sizes.context = opt.integer("context", 1, 0, 64);
    cfg.sizes.idm_hidden = cfg.sizes.fdm_hidden = std::vector<Index>(static_cast<std::size_t>(depth), hidden);
    cfg.sizes.decoder_hidden = std::vector<Index>(3, hidden);
    cfg.sizes.policy_hidden = std::vector<Index>(2, hidden);
    cfg.sizes.decoder_embedding = cfg.sizes.policy_embedding = std::min<Index>(hidden, 512);
    cfg.sizes.tanh_actions = opt.flag("tanh-actions");
    const double holdout = opt.real("holdout", 0.1, 0.0, 0.9);
    cfg.log.quiet = opt.flag("quiet");
    cli::RunOutput out(opt.required("out"), "clam-train", {"policy.ckpt", "lam.ckpt", "report.json", "loss*.csv"});

    // Every input is validated before anything is created under --out.
    const std::string unl_dir = opt.required("unlabeled"), lab_dir = opt.required("labeled"), exp_dir = opt.required("expert");
    const auto unl = TrajectoryDataset<float>::load(unl_dir, ActionsOnLoad::ignore);
    const auto lab_all = TrajectoryDataset<float>::load(lab_dir, ActionsOnLoad::required);
    const auto expert = TrajectoryDataset<float>::load(exp_dir, ActionsOnLoad::optional);
    if (unl.obs_dim() != lab_all.obs_dim() || expert.obs_dim() != lab_all.obs_dim())
      throw DataError("observation sizes differ: unlabeled " + std::to_string(unl.obs_dim()) + ", labeled " +
                      std::to_string(lab_all.obs_dim()) + ", expert " + std::to_string(expert.obs_dim()));
    if (expert.has_actions() && expert.act_dim() != lab_all.act_dim())
      throw DataError("expert actions have " + std::to_string(expert.act_dim()) + " dimensions, labelled " + std::to_string(lab_all.act_dim()));
    // Hold out the last episodes of the labelled set for the report (at least one remains for training).
    const Index E = lab_all.num_episodes();
    const Index n_hold = holdout > 0 && E >= 2 ? std::max<Index>(1, std::min<Index>(E - 1, Index(holdout * double(E) + 0.5))) : 0;
    const auto lab = lab_all.episodes(0, E - n_hold);
    const auto held = n_hold ? lab_all.episodes(E - n_hold, n_hold) : TrajectoryDataset<float>();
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

    std::ofstream r(out.file("report.json"));
    auto score = [&](const char* name, const std::optional<RegressionScore>& s) {
      r << "  \"" << name << "\": ";
      if (s)
        r << "{\"r2\": " << s->r2 << ", \"mse\": " << s->mse << ", \"transitions\": " << s->count << "}";
      else
        r << "null";
    };
    r << "{\n  \"method\": \"" << cfg.method << "\",\n";
    score("heldout_labeled", trained.report.holdout_actions);
    r << ",\n";
    score("expert", trained.report.expert_actions);
    r << ",\n  \"train_seconds\": " << trained.report.train_seconds << ",\n  \"lam_steps\": " << cfg.lam_steps
      << ",\n  \"policy_steps\": " << cfg.policy_steps << ",\n  \"latent_dim\": " << cfg.sizes.latent_dim << ",\n  \"context\": "
      << cfg.sizes.context << ",\n  \"seed\": " << cfg.seed << "\n}\n";
    r.close();
    if (!r) throw cli::OutputError("cannot write " + out.file("report.json"));
    out.commit();
    auto show = [](const char* name, const std::optional<RegressionScore>& s) {
      if (s) std::printf("%-24s R^2 %.4f  MSE %.5g  (%lld transitions)\n", name, s->r2, s->mse, (long long)s->count);
    };
    std::printf("method %s, trained in %.1f s\n", cfg.method.c_str(), trained.report.train_seconds);
    show("held-out labelled", trained.report.holdout_actions);
    show("expert (true actions)", trained.report.expert_actions);
    std::printf("wrote %s/policy.ckpt%s, report.json and loss*.csv\n", out.dir().c_str(), trained.save_model ? ", lam.ckpt" : "");
    return 0;
  } catch (const cli::UsageError& e) {
    std::fprintf(stderr, "clam-train: %s\n\n%s", e.what(), kUsage);
    return 2;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "clam-train: error: %s\n", e.what());
    return 1;
  }
}
