// clam-make-synthetic: writes the three data sets of a synthetic linear system
// o' = A o + B a + noise (docs/data-format.md layout) to try clam-train without a robot:
//   OUT/unlabeled (random actions, actions withheld), OUT/labeled (random actions, with actions),
//   OUT/expert (a feedback controller; its true actions are kept only for scoring and bc-expert).
#include <clam/data/linear_system.hpp>

#include <cstdio>

#include "common/tool_main.hpp"

using namespace clam;

int main(int argc, char** argv) {
  tools::Tool tool("clam-make-synthetic",
                   "Writes OUT/unlabeled, OUT/labeled and OUT/expert: data sets of a synthetic linear system o' = A o + B a + noise");
  CLI::App& app = tool.app();
  std::string out;
  std::uint64_t seed = 42;
  Index unlabeled = 200, labeled = 30, expert = 20, length = 50, obs_dim = 8, act_dim = 3;
  app.add_option("--out", out, "output directory")->required();
  app.add_option("--unlabeled-episodes", unlabeled, "episodes of the action-free set")->check(tools::in_range<Index>(1, 10000000));
  app.add_option("--labeled-episodes", labeled, "episodes of the labelled set")->check(tools::in_range<Index>(1, 10000000));
  app.add_option("--expert-episodes", expert, "episodes of the expert set")->check(tools::in_range<Index>(1, 10000000));
  app.add_option("--length", length, "steps per episode")->check(tools::in_range<Index>(2, 1000000));
  app.add_option("--obs-dim", obs_dim, "observation size")->check(tools::in_range<Index>(1, 4096));
  app.add_option("--act-dim", act_dim, "action size")->check(tools::in_range<Index>(1, 1024));
  app.add_option("--seed", seed, "seed")->check(tools::in_range<std::uint64_t>(0, std::uint64_t(1) << 62));
  return tool.run(argc, argv, [&] {
    LinearSystem sys(seed, obs_dim, act_dim);
    sys.episodes(unlabeled, length, seed + 1, false).save(out + "/unlabeled");
    sys.episodes(labeled, length, seed + 2, true).save(out + "/labeled");
    sys.episodes(expert, length, seed + 3, true, true).save(out + "/expert");
    std::printf("wrote %s/{unlabeled,labeled,expert}\n", out.c_str());
    return 0;
  });
}
