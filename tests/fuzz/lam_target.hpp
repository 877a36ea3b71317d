#pragma once
// The latent action model loader (clam-annotate's lam.ckpt) as a fuzz target. Separate from
// targets.hpp because train/methods.hpp is a heavy include.
#include <clam/train/methods.hpp>

#include "fuzz/targets.hpp"

namespace clam_fuzz {

// Any bytes as lam.ckpt (written to `path`): loads (and then annotates a small data set of its
// observation size) or raises CheckpointError.
inline bool lam_checkpoint_target(const Bytes& bytes, const std::string& path) {
  write_file(path, bytes);
  std::unique_ptr<clam::LatentAnnotator> a;
  try {
    a = clam::load_latent_annotator(path);
  } catch (const clam::CheckpointError&) {
    return false;
  }
  if (a->obs_dim() <= 4096) {
    clam::TrajectoryDataset<float> d({a->obs_dim()}, 0);
    clam::Mat<float> o = clam::Mat<float>::Constant(a->obs_dim(), 4, 0.25f);
    d.add_episode(o);
    d.add_episode(o);
    clam::Mat<float> z, act;
    a->annotate(d, z, act);
    if (z.rows() != a->latent_dim() || act.rows() != a->act_dim() || z.cols() != act.cols())
      throw UnexpectedOutcome("annotate gave inconsistent shapes");
  }
  return true;
}

}  // namespace clam_fuzz
