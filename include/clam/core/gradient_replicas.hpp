#pragma once
// The gradient replicas of a data-parallel step (Stage1Trainer, SupervisedTrainer): one copy of
// the model per extra thread, bound to the model's parameter values (share_values_of) and keeping
// its own gradients, caches and dropout stream. The trainer sums a replica's gradients into the
// model's with ParameterSet::move_grads_from, which zeroes the replica's in the same sweep, so
// the next step can skip zeroing them; this class tracks whether that holds.
#include <cstddef>
#include <vector>

namespace clam {

template <class Model>
class GradientReplicas {
 public:
  // Replicas for threads 1 .. workers - 1, (re)bound to master's values (bound again every step:
  // an assignment or a checkpoint load replaces master's buffers). Returns whether all their
  // gradients are zero: not when a replica is new (a copy of master's gradients) or when the last
  // step did not reach summed() (a pass threw), so then the caller zeroes them.
  bool prepare(Model& master, std::size_t workers) {
    const std::size_t had = replicas_.size();
    while (replicas_.size() + 1 < workers) replicas_.push_back(master);
    const bool zero = zero_ && replicas_.size() == had;
    zero_ = false;
    for (std::size_t w = 1; w < workers; ++w) replicas_[w - 1].share_values_of(master);
    return zero;
  }
  // Thread w's replica (1 <= w < workers).
  Model& operator[](std::size_t w) { return replicas_[w - 1]; }
  // Every replica's gradients were moved into the model's (and so are zero).
  void summed() { zero_ = true; }

 private:
  std::vector<Model> replicas_;
  bool zero_ = false;
};

}  // namespace clam
