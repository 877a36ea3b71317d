// clam-annotate: label a data set with a trained latent action model's latent actions z_t (and
// the decoded actions) for every transition, written as .npy beside the inputs' layout (the
// directory is replaced as one unit, see run_output.hpp):
//   OUT/latents.npy (n, latent_dim), OUT/decoded_actions.npy (n, act_dim),
//   OUT/transition_index.npy (n, 2): (episode, t) of each row.
#include <clam/data/npy.hpp>
#include <clam/train/methods.hpp>

#include <cstdio>
#include <filesystem>
#include <iostream>

#include "options.hpp"
#include "run_output.hpp"

using namespace clam;

int main(int argc, char** argv) {
  const char* usage = "usage: clam-annotate --model OUT/lam.ckpt --data DIR --out DIR\n";
  cli::Options opt({"model", "data", "out"}, {"help"});
  try {
    opt.parse(argc, argv);
    if (opt.has("help")) {
      std::cout << usage;
      return 0;
    }
    cli::RunOutput out(opt.required("out"), "clam-annotate", {"latents.npy", "decoded_actions.npy", "transition_index.npy"});
    const auto annot = load_latent_annotator(opt.required("model"));
    const auto data = TrajectoryDataset<float>::load(opt.required("data"), ActionsOnLoad::ignore);
    Mat<float> z, a;
    annot->annotate(data, z, a);  // validates the data against the model before anything is written
    out.begin();
    write_npy(out.file("latents.npy"), z.data(), {static_cast<std::size_t>(z.cols()), static_cast<std::size_t>(z.rows())});
    write_npy(out.file("decoded_actions.npy"), a.data(), {static_cast<std::size_t>(a.cols()), static_cast<std::size_t>(a.rows())});
    std::vector<std::int64_t> idx;
    for (Index e = 0; e < data.num_episodes(); ++e)
      for (Index t = 0; t + 1 < data.episode_length(e); ++t) {
        idx.push_back(e);
        idx.push_back(t);
      }
    write_npy(out.file("transition_index.npy"), idx.data(), {idx.size() / 2, 2});
    out.commit();
    std::printf("annotated %lld transitions: %s/latents.npy (%lld x %lld), decoded_actions.npy, transition_index.npy\n",
                (long long)z.cols(), out.dir().c_str(), (long long)z.cols(), (long long)z.rows());
    return 0;
  } catch (const cli::UsageError& e) {
    std::fprintf(stderr, "clam-annotate: %s\n%s", e.what(), usage);
    return 2;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "clam-annotate: error: %s\n", e.what());
    return 1;
  }
}
