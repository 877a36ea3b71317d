#pragma once
// Where SupervisedTrainer::fit draws its minibatches from (the BatchSource concept):
//   MatrixBatches  inputs and targets already in memory as matrices (state policies, IDMs);
//   ChunkBatches   observations o_t gathered from their data sets at batch time (state vectors
//                  copied, uint8 frames converted by FrameStore: the corpus never exists as
//                  floats) with chunk targets y_t .. y_{t+k-1} and a mask of the steps that
//                  exist, for ACT-style policies (models/act_policy.hpp); optionally with
//                  random-shift augmentation of the frames (set_random_shift);
//   WindowBatches  windows o_{t-H} .. o_{t+1} of one data set gathered per batch (WindowSampler:
//                  frames converted from uint8, optionally random-shifted) with their actions
//                  a_t, for inverse dynamics models on images (VPT's supervised IDM).
// Chunks at the end of an episode (chunk_targets_masked): a step past the episode's last
// transition repeats the last target (so an open-loop chunk ends by holding it) and is masked
// out of the loss, as ACT's is_pad does; the mask has one entry per step, repeated over the
// step's d rows when gathered.
#include <concepts>
#include <cstdint>
#include <span>
#include <string>
#include <vector>

#include "../core/error.hpp"
#include "../core/tensor.hpp"
#include "../data/random_shift.hpp"
#include "../data/trajectory_dataset.hpp"
#include "../data/window_sampler.hpp"

namespace clam {

// gather(ids, x, y, mask) fills (input_rows(), b) inputs and (target_rows(), b) targets of the
// samples `ids` (each in [0, size())), and the (target_rows(), b) 0/1 loss mask when masked().
template <class S, class T>
concept BatchSource = requires(const S& s, std::span<const Index> ids, Mat<T>& x, Mat<T>& y, Mat<T>* mask) {
  { s.size() } -> std::convertible_to<Index>;
  { s.input_rows() } -> std::convertible_to<Index>;
  { s.target_rows() } -> std::convertible_to<Index>;
  { s.masked() } -> std::convertible_to<bool>;
  s.gather(ids, x, y, mask);
};

template <class T>
class MatrixBatches {
 public:
  MatrixBatches(const Mat<T>& x, const Mat<T>& y) : x_(&x), y_(&y) {}
  Index size() const { return x_->cols(); }
  Index input_rows() const { return x_->rows(); }
  Index target_rows() const { return y_->rows(); }
  Index targets() const { return y_->cols(); }
  bool masked() const { return false; }
  void gather(std::span<const Index> ids, Mat<T>& x, Mat<T>& y, Mat<T>*) const {
    const auto b = static_cast<Index>(ids.size());
    ensure_shape(x, x_->rows(), b);
    ensure_shape(y, y_->rows(), b);
    for (Index j = 0; j < b; ++j) {
      const Index k = ids[static_cast<std::size_t>(j)];
      x.col(j) = x_->col(k);
      y.col(j) = y_->col(k);
    }
  }

 private:
  const Mat<T>* x_;
  const Mat<T>* y_;
};

// Chunk targets of `chunk` steps for the windows of one data set: column j holds the per-step
// targets of windows j, j + 1, ... of its episode (windows are listed episode by episode in time
// order), the last one repeated past the episode's end; mask(i, j) = 1 where step i exists.
template <class T>
void chunk_targets_masked(const Mat<T>& per_step, const std::vector<WindowRef>& windows, Index chunk, Mat<T>& targets, Mat<T>& mask) {
  require(chunk >= 1, "chunk_targets_masked: chunk must be >= 1");
  if (static_cast<Index>(windows.size()) != per_step.cols()) throw ShapeError("chunk_targets_masked: one target per window expected");
  const Index d = per_step.rows(), n = per_step.cols();
  targets.resize(d * chunk, n);
  mask.setZero(chunk, n);
  for (Index j = 0; j < n; ++j) {
    Index last = j;
    for (Index i = 0; i < chunk; ++i) {
      const Index idx = j + i;
      const bool exists = idx < n && windows[static_cast<std::size_t>(idx)].episode == windows[static_cast<std::size_t>(j)].episode;
      if (exists) {
        last = idx;
        mask(i, j) = T(1);
      }
      targets.block(i * d, j, d, 1) = per_step.col(last);
    }
  }
}

template <class T>
class ChunkBatches {
 public:
  explicit ChunkBatches(Index step_dim, Index chunk) : d_(step_dim), k_(chunk) {
    require(step_dim > 0 && chunk > 0, "ChunkBatches: step size and chunk must be positive");
  }
  // Adds the windows of `data` (which must outlive this object) with their per-step targets
  // (step_dim, windows.size()); o_t of each window is its input.
  void add(const TrajectoryDataset<T>& data, const std::vector<WindowRef>& windows, const Mat<T>& per_step) {
    if (!sets_.empty() && (data.obs_dim() != sets_[0]->obs_dim() || data.is_image() != sets_[0]->is_image()))
      throw DataError("ChunkBatches: data sets of different observations (" + data.describe_observations() + " and " +
                      sets_[0]->describe_observations() + ")");
    if (shift_.enabled()) require_frames_for_shift(data, shift_);
    if (per_step.rows() != d_) throw ShapeError("ChunkBatches: per-step targets have " + std::to_string(per_step.rows()) + " rows, expected " + std::to_string(d_));
    Mat<T> t, m;
    chunk_targets_masked(per_step, windows, k_, t, m);
    const Index n0 = size(), n = t.cols();
    targets_.conservativeResize(d_ * k_, n0 + n);
    mask_.conservativeResize(k_, n0 + n);
    targets_.middleCols(n0, n) = t;
    mask_.middleCols(n0, n) = m;
    const auto set = static_cast<std::uint32_t>(sets_.size());
    sets_.push_back(&data);
    for (const WindowRef& w : windows) refs_.push_back({set, data.episode_start(w.episode) + w.t});
  }

  // DrQ random shift of every gathered frame (data/random_shift.hpp, the augmentation
  // Stage1Trainer applies to its windows): sample j of the n-th gather() since this call moves by
  // shift.draw(seed, n, j), so the same seed and the same sequence of gathers give the same
  // batches. Image data only (a ConfigError naming the data otherwise); pad 0 turns it off.
  void set_random_shift(RandomShift shift, std::uint64_t seed) {
    if (shift.enabled())
      for (const auto* s : sets_) require_frames_for_shift(*s, shift);
    shift_ = shift;
    shift_seed_ = seed;
    gathers_ = 0;
  }
  const RandomShift& random_shift() const { return shift_; }

  Index size() const { return static_cast<Index>(refs_.size()); }
  Index input_rows() const { return sets_.empty() ? 0 : sets_[0]->obs_dim(); }
  Index target_rows() const { return d_ * k_; }
  bool masked() const { return true; }
  const Mat<T>& targets() const { return targets_; }
  const Mat<T>& step_mask() const { return mask_; }

  void gather(std::span<const Index> ids, Mat<T>& x, Mat<T>& y, Mat<T>* mask) const {
    const auto b = static_cast<Index>(ids.size());
    ensure_shape(x, input_rows(), b);
    ensure_shape(y, target_rows(), b);
    if (mask) ensure_shape(*mask, target_rows(), b);
    for (Index j = 0; j < b; ++j) {
      const Index s = ids[static_cast<std::size_t>(j)];
      const Ref& r = refs_[static_cast<std::size_t>(s)];
      const FrameShift shift = shift_.enabled() ? shift_.draw(shift_seed_, gathers_, j) : FrameShift{};
      sets_[r.set]->observation(r.column, x.col(j).data(), shift);
      y.col(j) = targets_.col(s);
      if (mask)
        for (Index i = 0; i < k_; ++i) mask->block(i * d_, j, d_, 1).setConstant(mask_(i, s));
    }
    if (shift_.enabled()) ++gathers_;
  }

 private:
  struct Ref {
    std::uint32_t set;
    Index column;  // o_t's column in its data set
  };
  static void require_frames_for_shift(const TrajectoryDataset<T>& data, const RandomShift& shift) {
    if (!data.is_image())
      throw ConfigError("ChunkBatches: random shift (pad " + std::to_string(shift.pad) + ") augments image frames; the data holds " +
                        data.describe_observations());
    shift.validate(data.frame_shape());
  }

  Index d_, k_;
  RandomShift shift_{};
  std::uint64_t shift_seed_ = 0;
  mutable std::int64_t gathers_ = 0;  // gathers since set_random_shift: the draw's "epoch"
  std::vector<const TrajectoryDataset<T>*> sets_;
  std::vector<Ref> refs_;
  Mat<T> targets_, mask_;
};

// The windows of every transition of `data` (which must outlive this object) as inputs and their
// actions a_t as targets, gathered when a batch is drawn. With random shift (image data) window j
// of the k-th gather() is shifted by shift.draw(seed, k, j), all its frames alike: the shifts
// follow the sequence of batches a trainer draws, so a run is repeated exactly by the same
// trainer and seed. gather() is const for SupervisedTrainer; the batch count is the one mutable.
template <class T>
class WindowBatches {
 public:
  WindowBatches(const TrajectoryDataset<T>& data, Index context, RandomShift shift = {}, std::uint64_t seed = 0)
      : sampler_(data, context, seed, shift), seed_(seed) {
    if (!data.has_actions()) throw DataError("WindowBatches: the data set has no actions to fit (" + data.describe_observations() + ")");
  }
  Index size() const { return sampler_.size(); }
  Index input_rows() const { return sampler_.window_rows(); }
  Index target_rows() const { return sampler_.data().act_dim(); }
  bool masked() const { return false; }
  const WindowSampler<T>& sampler() const { return sampler_; }

  void gather(std::span<const Index> ids, Mat<T>& x, Mat<T>& y, Mat<T>*) const {
    const RandomShift& shift = sampler_.shift();
    if (!shift.enabled()) {
      sampler_.gather(ids, x, &y);
      return;
    }
    shifts_.resize(ids.size());
    for (std::size_t j = 0; j < ids.size(); ++j) shifts_[j] = shift.draw(seed_, batches_, static_cast<std::int64_t>(j));
    ++batches_;
    sampler_.gather(ids, x, &y, shifts_);
  }

 private:
  WindowSampler<T> sampler_;  // holds the shift
  std::uint64_t seed_;
  mutable std::int64_t batches_ = 0;
  mutable std::vector<FrameShift> shifts_;
};

}  // namespace clam
