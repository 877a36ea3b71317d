#pragma once
// The ACT-style policy networks (Zhao et al. 2023; the paper's "Latent Policy Architecture"): an
// observation encoder that yields tokens, then ActPolicyHead (k learned action queries with fixed
// sinusoidal positions cross-attending to the tokens) giving a chunk of k outputs per call, step i
// in rows i*out .. i*out + out - 1 (the order RuntimePolicy reads them in). The outputs are k
// latent actions for the latent methods or k actions for the baselines; the same network serves
// both (only `out` differs), so every method of a comparison gets the same policy.
//   ImageActPolicy<T> = Sequential<ImpalaEncoder (tokens), ActPolicyHead>: a uint8 frame, scaled
//                       (and optionally normalised per channel) to floats, (H*W*C, B) in; the
//                       encoder's feature map (8x8 tokens of 32 channels at 64x64) is the memory,
//                       with 2-D sinusoidal positions.
//   StateActPolicy<T> = Sequential<StateTokens, ActPolicyHead>: a (normalised) state vector in,
//                       `state_tokens` learned views of it as the memory (no positions: the
//                       tokens' biases are per token).
// The output is linear: bounded (tanh) actions are clamped by the run-time policy's bounds.
// No pretrained image weights can be downloaded here, so the encoder trains from scratch (the
// paper uses an ImageNet ResNet18 stem with d_v = 512).
// Parameter names: 0.* (the encoder: stages.<i>.* or proj.*), 1.* (the head: memory_proj.*,
// queries, decoder.layers.<i>.*, head.*).
#include <string>

#include "../core/error.hpp"
#include "../data/frame_store.hpp"
#include "../nn/act_policy_head.hpp"
#include "../nn/impala_encoder.hpp"
#include "../nn/sequential.hpp"
#include "../nn/state_tokens.hpp"

namespace clam {

template <class T = float>
using ImageActPolicy = Sequential<ImpalaEncoder<T>, ActPolicyHead<T>>;
template <class T = float>
using StateActPolicy = Sequential<StateTokens<T>, ActPolicyHead<T>>;

// The sizes of an ACT-style policy, shared by the image and the state form. Defaults: the head's
// (chunk 5, width 512 as the paper's "k x 512" queries, 8 heads, feed-forward 2048, 3 layers,
// dropout 0.1) and IMPALA's channels.
struct ActPolicySizes {
  Index chunk = 5;  // k steps per call (the paper's: 1 s at 5 Hz)
  Index dim = 512, heads = 8, ff_dim = 2048, layers = 3;
  double dropout = 0.1;
  bool causal = true;  // step i of the chunk attends to steps <= i (the paper's causal decoder)
  // Images: the IMPALA encoder's stage channels and residual blocks per stage; token_dim > 0
  // projects every feature-map token to that width before the head (0: the raw channels).
  std::vector<Index> encoder_channels{16, 32, 32};
  Index encoder_blocks = 2, token_dim = 0;
  // States: the number of tokens a state vector becomes.
  Index state_tokens = 4;

  // Trains on 2 CPU cores: width 64, 4 heads, feed-forward 128, one layer, no dropout, IMPALA
  // channels 8, 16, 16 with one residual block each.
  static ActPolicySizes small() {
    ActPolicySizes s;
    s.dim = 64;
    s.heads = 4;
    s.ff_dim = 128;
    s.layers = 1;
    s.dropout = 0.0;
    s.encoder_channels = {8, 16, 16};
    s.encoder_blocks = 1;
    return s;
  }
};

namespace detail {
template <class T>
typename ActPolicyHead<T>::Config act_head_config(const ActPolicySizes& s, Index in_dim, Index memory_tokens, bool positions,
                                                  Index grid_width, Index out, Index chunk) {
  typename ActPolicyHead<T>::Config c;
  c.in_dim = in_dim;
  c.memory_tokens = memory_tokens;
  c.memory_positions = positions;
  c.grid_width = grid_width;
  c.chunk = chunk;
  c.out = out;
  c.dim = s.dim;
  c.heads = s.heads;
  c.ff_dim = s.ff_dim;
  c.layers = s.layers;
  c.dropout = s.dropout;
  c.causal = s.causal;
  return c;
}
}  // namespace detail

// An image policy for frames of `frame`: `chunk` predictions of width `out` per call.
template <class T = float>
typename ImageActPolicy<T>::Config image_act_policy_config(FrameShape frame, const ActPolicySizes& s, Index out, Index chunk) {
  typename ImpalaEncoder<T>::Config e;
  e.height = frame.height;
  e.width = frame.width;
  e.channels = frame.channels;
  e.stage_channels = s.encoder_channels;
  e.blocks = s.encoder_blocks;
  e.output = ImpalaEncoder<T>::Output::tokens;
  e.out = s.token_dim;
  const ImpalaEncoder<T> shape_only(e);  // parameters are views: nothing is allocated for them
  return typename ImageActPolicy<T>::Config(
      e, detail::act_head_config<T>(s, shape_only.out_features(), shape_only.tokens(), true, shape_only.map_width(), out, chunk));
}

// A state policy for `obs_dim` features: `chunk` predictions of width `out` per call.
template <class T = float>
typename StateActPolicy<T>::Config state_act_policy_config(Index obs_dim, const ActPolicySizes& s, Index out, Index chunk) {
  typename StateTokens<T>::Config st{.features = obs_dim, .tokens = s.state_tokens, .dim = s.dim};
  return typename StateActPolicy<T>::Config(st, detail::act_head_config<T>(s, s.dim, s.state_tokens, false, 0, out, chunk));
}

}  // namespace clam
