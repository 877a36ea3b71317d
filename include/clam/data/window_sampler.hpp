#pragma once
// Windows o_{t-H} .. o_t, o_{t+1} (context H) inside one episode, for every transition t of a
// data set. Frames before the episode start repeat o_0, so episodes shorter than the window still
// give every transition they have; a window never reads another episode's frames.
// Batches are stacked along features, oldest frame first: rows [f * obs_dim, (f + 1) * obs_dim)
// hold frame t - H + f, so the FDM context is the top (H + 1) * obs_dim rows and the target
// o_{t+1} the bottom obs_dim rows.
// State vectors and image frames are gathered alike: frames are converted from the data set's
// uint8 store into the batch (FrameStore::convert), so a window of H*W*C-pixel frames is a
// column of (H + 2) * H*W*C floats, which is also the (H*W*C, (H + 2) * n) matrix of its frames.
// next_batch can apply random-shift augmentation to image windows (random_shift.hpp): one shift
// per window, the same for all its frames; gather() never augments.
#include <algorithm>
#include <cstdint>
#include <numeric>
#include <span>
#include <string>
#include <vector>

#include "../core/error.hpp"
#include "../core/rng.hpp"
#include "random_shift.hpp"
#include "trajectory_dataset.hpp"

namespace clam {

struct WindowRef {
  Index episode;
  Index t;  // index of o_t within the episode (0 <= t <= length - 2)
};

template <class T = float>
class WindowSampler {
 public:
  WindowSampler(const TrajectoryDataset<T>& data, Index context, std::uint64_t seed = 0, RandomShift shift = {})
      : data_(&data), context_(context), seed_(seed), shift_(shift) {
    require(context >= 0, "WindowSampler: context must be >= 0 (got " + std::to_string(context) + ")");
    if (shift.enabled()) {
      require(data.is_image(), "WindowSampler: random-shift augmentation needs image frames (the data set holds " +
                                   data.describe_observations() + ")");
      shift.validate(data.frame_shape());
    }
    for (Index e = 0; e < data.num_episodes(); ++e)
      for (Index t = 0; t + 1 < data.episode_length(e); ++t) windows_.push_back({e, t});
    if (windows_.empty())
      throw DataError("WindowSampler: the data set has no transitions (every episode has a single observation)");
    order_.resize(windows_.size());
    reshuffle();
  }

  Index context() const { return context_; }
  Index frames() const { return context_ + 2; }
  Index window_rows() const { return frames() * data_->obs_dim(); }
  Index size() const { return static_cast<Index>(windows_.size()); }
  const std::vector<WindowRef>& windows() const { return windows_; }
  const TrajectoryDataset<T>& data() const { return *data_; }
  const RandomShift& shift() const { return shift_; }

  // Global data-set column of frame t + offset of window w (offset in [-H, 1]), clamped at the
  // episode start.
  Index frame_column(const WindowRef& w, Index offset) const {
    const Index t = std::max<Index>(0, w.t + offset);
    return data_->episode_start(w.episode) + t;
  }

  // Fills windows (window_rows, n) and, if given, actions a_t (act_dim, n) for the listed windows.
  void gather(std::span<const Index> ids, Mat<T>& windows, Mat<T>* actions = nullptr) const {
    gather_shifted(ids, windows, actions, nullptr);
  }
  // The same with window j's frames shifted by shifts[j] (one per id), for a trainer that draws
  // its own batches (WindowBatches, train/policy_batches.hpp).
  void gather(std::span<const Index> ids, Mat<T>& windows, Mat<T>* actions, std::span<const FrameShift> shifts) const {
    if (shifts.size() != ids.size())
      throw ShapeError("WindowSampler::gather: " + std::to_string(shifts.size()) + " shifts for " + std::to_string(ids.size()) + " windows");
    if (!data_->is_image())
      throw ConfigError("WindowSampler::gather: shifted windows need image frames (the data set holds " + data_->describe_observations() + ")");
    gather_shifted(ids, windows, actions, shifts.data());
  }

  // The next `n` windows of a seeded shuffled pass; a new permutation starts each epoch.
  void next_batch(Index n, Mat<T>& windows, Mat<T>* actions = nullptr) {
    batch_ids_.resize(static_cast<std::size_t>(n));
    if (shift_.enabled()) batch_shifts_.resize(static_cast<std::size_t>(n));
    for (Index j = 0; j < n; ++j) {
      if (pos_ == order_.size()) {
        ++epoch_;
        reshuffle();
      }
      if (shift_.enabled()) batch_shifts_[static_cast<std::size_t>(j)] = shift_.draw(seed_, epoch_, static_cast<std::int64_t>(pos_));
      batch_ids_[static_cast<std::size_t>(j)] = order_[pos_++];
    }
    gather_shifted(batch_ids_, windows, actions, shift_.enabled() ? batch_shifts_.data() : nullptr);
  }

  // Sampling position, for exact resume from a checkpoint.
  std::int64_t epoch() const { return epoch_; }
  std::int64_t position() const { return static_cast<std::int64_t>(pos_); }
  void seek(std::int64_t epoch, std::int64_t position) {
    if (position < 0 || position > static_cast<std::int64_t>(order_.size()))
      throw ConfigError("WindowSampler::seek: position " + std::to_string(position) + " outside [0, " +
                        std::to_string(order_.size()) + "]");
    epoch_ = epoch;
    reshuffle();
    pos_ = static_cast<std::size_t>(position);
  }

 private:
  // gather(), with window j's frames shifted by shifts[j] when shifts is given.
  void gather_shifted(std::span<const Index> ids, Mat<T>& windows, Mat<T>* actions, const FrameShift* shifts) const {
    const Index D = data_->obs_dim(), n = static_cast<Index>(ids.size());
    ensure_shape(windows, window_rows(), n);
    if (actions) {
      if (!data_->has_actions()) throw DataError("WindowSampler::gather: actions requested from an unlabelled data set");
      ensure_shape(*actions, data_->act_dim(), n);
    }
    const FrameStore* images = data_->is_image() ? &data_->frames() : nullptr;
    const Mat<T>* states = images ? nullptr : &data_->observations();
    for (Index j = 0; j < n; ++j) {
      const WindowRef& w = windows_[static_cast<std::size_t>(ids[static_cast<std::size_t>(j)])];
      for (Index f = 0; f < frames(); ++f) {
        if (images)
          images->convert(frame_column(w, f - context_), windows.col(j).data() + f * D, shifts ? shifts[j] : FrameShift{});
        else
          windows.col(j).segment(f * D, D) = states->col(frame_column(w, f - context_));
      }
      if (actions) actions->col(j) = data_->actions().col(frame_column(w, 0));
    }
  }
  void reshuffle() {
    std::iota(order_.begin(), order_.end(), Index(0));
    Rng rng(seed_ * 0x9E3779B97F4A7C15ull + static_cast<std::uint64_t>(epoch_));
    for (std::size_t i = order_.size(); i > 1; --i) std::swap(order_[i - 1], order_[rng.below(i)]);
    pos_ = 0;
  }

  const TrajectoryDataset<T>* data_;
  Index context_;
  std::uint64_t seed_;
  RandomShift shift_;
  std::vector<WindowRef> windows_;
  std::vector<Index> order_, batch_ids_;
  std::vector<FrameShift> batch_shifts_;
  std::size_t pos_ = 0;
  std::int64_t epoch_ = 0;
};

}  // namespace clam
