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
  // Eval with weights that stay fixed for as long as the caller keeps the cache it passes: a layer
  // may then keep tables derived from its weights in that cache and reuse them on every call
  // (ActPolicyHead folds its memory projection into the cross-attention weights). Set only by
  // an owner of both the weights and the cache (RuntimePolicy), never while training.
  bool fixed_weights = false;

  // The same mode, dropout generator and fixed_weights with another token layout and no padding masks: what the
  // inner layers of a composite see when it regroups its tokens (space-time attention, ACT head).
  Context with_layout(Index seq, Index memory_seq = 1) const {
    Context c;
    c.training = training;
    c.rng = rng;
    c.seq_len = seq;
    c.memory_seq_len = memory_seq;
    c.fixed_weights = fixed_weights;
    return c;
  }
  static Context eval(Index seq_len = 1) {
    Context c;
    c.seq_len = seq_len;
    return c;
  }
  // Eval with fixed weights (see fixed_weights): what a deployed policy's every call passes.
  static Context inference(Index seq_len = 1) {
    Context c = eval(seq_len);
    c.fixed_weights = true;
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
