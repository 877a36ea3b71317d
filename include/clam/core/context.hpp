#pragma once
// Per-call information that is not part of a layer's structure: train/eval mode, the random
// generator for dropout, and the sequence layout of the columns (see tensor.hpp).
#include "rng.hpp"
#include "tensor.hpp"

namespace clam {

// key_padding(k, b) != 0 marks key k of sequence b as padding: it is excluded from attention.
using PaddingMask = Eigen::Matrix<std::uint8_t, Eigen::Dynamic, Eigen::Dynamic>;

struct Context {
  bool training = false;
  Rng* rng = nullptr;                          // required when training with dropout
  Index seq_len = 1;                           // columns per sequence of the main input
  Index memory_seq_len = 1;                    // columns per sequence of the cross-attention memory
  const PaddingMask* key_padding = nullptr;    // (seq_len, batch) for self-attention, optional
  const PaddingMask* memory_padding = nullptr; // (memory_seq_len, batch) for cross-attention, optional

  // The same mode and dropout generator with another token layout and no padding masks: what the
  // inner layers of a composite see when it regroups its tokens (space-time attention, ACT head).
  Context with_layout(Index seq, Index memory_seq = 1) const {
    Context c;
    c.training = training;
    c.rng = rng;
    c.seq_len = seq;
    c.memory_seq_len = memory_seq;
    return c;
  }
  static Context eval(Index seq_len = 1) {
    Context c;
    c.seq_len = seq_len;
    return c;
  }
  static Context train(Rng& rng, Index seq_len = 1) {
    Context c;
    c.training = true;
    c.rng = &rng;
    c.seq_len = seq_len;
    return c;
  }
};

}  // namespace clam
