// clam-import: HDF5 data sets people already have, written as the project's .npy layout
// (docs/data-format.md) for clam-train:
//   clam-import d4rl FILE --out DIR                         D4RL: observations, actions, rewards,
//                                                           terminals / timeouts (episode ends)
//   clam-import robomimic FILE --obs-keys K1,K2 --out DIR   robomimic / LIBERO: data/demo_<i>/obs/<key>,
//                                                           data/demo_<i>/actions; keys concatenated
// Common options: --max-episodes N (the first N), --max-gib G (memory limit for the data, default 8).
#include <clam_import/d4rl.hpp>
#include <clam_import/robomimic.hpp>

#include <CLI/CLI.hpp>

#include <cstdio>
#include <string>
#include <vector>

using namespace clam::import;

int main(int argc, char** argv) {
  CLI::App app{"clam-import: D4RL and robomimic / LIBERO HDF5 data sets to clam's .npy layout (docs/data-format.md)"};
  app.require_subcommand(1);
  std::string file, out;
  std::vector<std::string> keys;
  std::int64_t max_episodes = 0;
  double max_gib = 8;
  auto common = [&](CLI::App* c) {
    c->add_option("FILE", file, "the HDF5 file")->required()->check(CLI::ExistingFile);
    c->add_option("--out", out, "data set directory to write (observations.npy, actions.npy, episode_lengths.npy, rewards.npy)")->required();
    c->add_option("--max-episodes", max_episodes, "keep the first N episodes (default: all)")->check(CLI::Range(std::int64_t(1), std::int64_t(1) << 40));
    c->add_option("--max-gib", max_gib, "memory the import may use for the data, in GiB (default 8)")->check(CLI::Range(0.001, 4096.0));
  };
  auto* d4rl = app.add_subcommand("d4rl", "D4RL layout: observations, actions, rewards, terminals, timeouts");
  common(d4rl);
  auto* robomimic = app.add_subcommand("robomimic", "robomimic / LIBERO layout: data/demo_<i>/obs/<key>, data/demo_<i>/actions");
  common(robomimic);
  robomimic->add_option("--obs-keys", keys, "observation keys, concatenated in this order (one image key alone becomes uint8 frames)")
      ->required()
      ->delimiter(',');
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e) == 0 ? 0 : 2;
  }
  try {
    ImportOptions opt;
    opt.max_bytes = static_cast<std::uint64_t>(max_gib * double(std::uint64_t(1) << 30));
    opt.max_episodes = max_episodes;
    const ImportedData data = *d4rl ? import_d4rl(file, opt) : import_robomimic(file, keys, opt);
    data.write(out);
    std::printf("clam-import: wrote %s: %s\n", out.c_str(), data.summary().c_str());
    return 0;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "clam-import: error: %s\n", e.what());
    return 1;
  }
}
