#pragma once
// The tiny synthetic image data and method configuration that the image methods' tests share
// (tests/train/vivit_methods.cpp, image_baselines.cpp): 16x16x3 frames of a moving square
// (support/moving_square_video.hpp), the smallest ST-ViViT and ACT image policy sizes, a few
// steps of each phase.
#include <clam/train/method_config.hpp>

#include <string>

#include "support/moving_square_video.hpp"

namespace clam::test {

struct TinyVideo {
  MovingSquareVideo v{.size = 16, .square = 5, .speed = 2, .distractor = 0, .length = 12};
  Rng rng{5};
  TrajectoryDataset<float> unl = v.make(12, rng).without_actions(), lab = v.make(6, rng), held = v.make(3, rng), expert = v.make(4, rng);
  MethodData view() const { return {&unl, &lab, &expert, &held}; }
};

inline MethodConfig tiny_image_method(const std::string& m) {
  MethodConfig c;
  c.method = m;
  c.sizes.latent_dim = 4;
  c.sizes.decoder_embedding = c.sizes.policy_embedding = 16;
  c.sizes.decoder_hidden = {16};
  c.sizes.policy_hidden = {16};
  c.vivit.patch = 8;
  c.vivit.dim = 16;
  c.vivit.heads = 2;
  c.vivit.ff_dim = 32;
  c.vivit.encoder_layers = c.vivit.decoder_layers = 1;
  c.vivit.dropout = 0.0;
  c.beta = kImageDecoderLossWeight;
  c.policy = PolicyKind::act;  // the policy family on frames (an MLP policy on frames is refused)
  c.act_policy = ActPolicySizes::small();
  c.act_policy.dim = 16;
  c.act_policy.heads = 2;
  c.act_policy.ff_dim = 32;
  c.act_policy.layers = 1;
  c.act_policy.encoder_channels = {4, 8};
  c.lam_steps = 6;
  c.idm_steps = c.policy_steps = 4;
  c.batch_size = 8;
  c.dynamo_embedding = 16;
  c.log.quiet = true;
  return c;
}

}  // namespace clam::test
