#pragma once
// The configuration the Transformer encoder and decoder layers share: PyTorch's
// nn.TransformerEncoderLayer / nn.TransformerDecoderLayer arguments. CausalDefault is whether
// self-attention is causal unless set (the decoder layer's default, not the encoder's).
#include "../core/tensor.hpp"
#include "feed_forward.hpp"

namespace clam {

template <bool CausalDefault>
struct TransformerLayerConfig {
  Index dim = 0, heads = 1, ff_dim = 0;
  double dropout = 0.1;
  FfnActivation activation = FfnActivation::relu;
  bool norm_first = false;
  bool causal = CausalDefault;
  double norm_eps = 1e-5;
};

}  // namespace clam
