#pragma once
// Which observations a model reads, checked against a data set before training on it, so that a
// state model given image frames (an MLP would silently train on 12,288 pixel features) or an
// image model given state vectors is an error naming both.
// A network over image frames says so with a member `FrameShape frame_shape() const` (the
// H x W x C it reads; StVivitIdm, StVivitFdm); any other network reads state vectors.
#include <concepts>
#include <string>

#include "../core/error.hpp"
#include "../data/trajectory_dataset.hpp"

namespace clam {

template <class Net>
concept TakesFrames = requires(const Net& n) {
  { n.frame_shape() } -> std::same_as<FrameShape>;
};

// Throws DataError unless `data` holds the observations `lam`'s IDM reads: frames of its
// H x W x C for an image model, state vectors of lam.obs_dim() features otherwise. `who` names
// the caller and the data set, e.g. "Stage1Trainer: the unlabelled set".
template <class Lam, class T>
void require_observations_fit(const Lam& lam, const TrajectoryDataset<T>& data, const std::string& who) {
  using Idm = typename Lam::IdmNet;
  if constexpr (TakesFrames<Idm>) {
    const FrameShape want = lam.idm().net().frame_shape();
    if (!data.is_image() || data.frame_shape() != want)
      throw DataError(who + " holds " + data.describe_observations() + ", but the model reads " + want.str() + " uint8 frames" +
                      (data.is_image() ? "" : " (an image model needs image data: frames.npy or uint8 observations)"));
  } else {
    if (data.is_image())
      throw DataError(who + " holds " + data.describe_observations() + ", but the model reads " + std::to_string(lam.obs_dim()) +
                      " state features: a state model does not train on pixels (use an image model such as ST-ViViT)");
    if (data.obs_dim() != lam.obs_dim())
      throw DataError(who + " holds " + data.describe_observations() + ", but the model reads " + std::to_string(lam.obs_dim()));
  }
}

}  // namespace clam
