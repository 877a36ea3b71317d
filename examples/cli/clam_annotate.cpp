// clam-annotate: label a data set with a trained latent action model's latent actions z_t (and
// the decoded actions) for every transition, written as .npy beside the inputs' layout (the
// directory is replaced as one unit, see run_output.hpp):
//   OUT/latents.npy (n, latent_dim), OUT/decoded_actions.npy (n, act_dim),
//   OUT/transition_index.npy (n, 2): (episode, t) of each row.
// An image model (clam-vivit, lapo-vivit) reads DIR/frames.npy when DIR has one (else uint8
// observations.npy); --frames asks for frames.npy whatever the model. Windows are gathered and
// their frames converted from uint8 per batch, with the model's own normalisation. Data of
// another kind or frame shape than the model reads is an error before anything is written.
#include <clam/data/npy.hpp>
#include <clam/train/latent_annotator.hpp>  // not methods.hpp: that would compile every trainer

#include <cstdio>
#include <filesystem>

#include "common/tool_main.hpp"
#include "run_output.hpp"

using namespace clam;

int main(int argc, char** argv) {
  tools::Tool tool("clam-annotate",
                   "Labels every transition of a data set with a latent action model's latents and decoded actions:\n"
                   "  OUT/latents.npy (n, latent_dim), OUT/decoded_actions.npy (n, act_dim), OUT/transition_index.npy (n, 2)");
  std::string model, data_dir, out_dir;
  tool.app().add_option("--model", model, "a latent action model (clam-train's OUT/lam.ckpt)")->required();
  tool.app().add_option("--data", data_dir, "the data set to annotate (docs/data-format.md; actions are ignored)")->required();
  tool.app().add_option("--out", out_dir, "output directory, replaced as one unit")->required();
  bool frames = false;
  tool.app().add_flag("--frames", frames, "read the camera frames (frames.npy) instead of observations.npy (an image model's default when DIR has one)");
  return tool.run(argc, argv, [&] {
    cli::RunOutput out(out_dir, "clam-annotate", {"latents.npy", "decoded_actions.npy", "transition_index.npy"});
    const auto annot = load_latent_annotator(model);
    const bool image_model = annot->frame_shape().size() > 0;
    const ObservationSource source = frames || (image_model && std::filesystem::exists(data_dir + "/frames.npy"))
                                         ? ObservationSource::frames
                                         : ObservationSource::observations;
    const auto data = TrajectoryDataset<float>::load(data_dir, ActionsOnLoad::ignore, source);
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
  });
}
