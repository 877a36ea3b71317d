#pragma once
// A set of trajectories: observations (state vectors or image frames), optional actions, and
// episode boundaries. On-disk layout: docs/data-format.md.
//   state vectors  (obs_dim, N) floats, column-major: the bytes of the (N, obs_dim) .npy file
//                  (observations()).
//   image frames   uint8 (N, H, W, C) kept as bytes (frames(), a FrameStore; obs_dim = H*W*C):
//                  they become floats in [0, 1] (optionally normalised per channel) only when a
//                  batch is gathered (WindowSampler, FrameStore::gather_frames).
// Which one a data set holds is fixed by its shape: {obs_dim} or {H, W, C} (is_image()).
#include <cmath>
#include <filesystem>
#include <string>
#include <vector>

#include "../core/checked_size.hpp"
#include "../core/error.hpp"
#include "../core/tensor.hpp"
#include "frame_store.hpp"
#include "npy.hpp"

namespace clam {

enum class ActionsOnLoad { required, optional, ignore };
// Which file of a data set directory holds the observations: observations.npy (state vectors,
// or uint8 frames), or the camera frames.npy the MuJoCo generator writes beside the states.
enum class ObservationSource { observations, frames };

inline const char* observation_file(ObservationSource s) { return s == ObservationSource::frames ? "frames.npy" : "observations.npy"; }

template <class T = float>
class TrajectoryDataset {
 public:
  TrajectoryDataset() = default;
  // obs_shape: {obs_dim} for state vectors, {H, W, C} for image frames (kept as uint8).
  TrajectoryDataset(std::vector<Index> obs_shape, Index act_dim) : obs_shape_(std::move(obs_shape)), act_dim_(act_dim) {
    require(obs_shape_.size() == 1 || obs_shape_.size() == 3,
            "TrajectoryDataset: observation shape must be {obs_dim} or {H, W, C} (got " + std::to_string(obs_shape_.size()) + " sizes)");
    obs_dim_ = 1;
    for (auto d : obs_shape_) {
      require(d > 0, "TrajectoryDataset: observation size must be positive");
      obs_dim_ *= d;
    }
    require(act_dim >= 0, "TrajectoryDataset: action size must be >= 0");
    if (is_image()) frames_ = FrameStore(frame_shape());
  }

  Index obs_dim() const { return obs_dim_; }
  const std::vector<Index>& obs_shape() const { return obs_shape_; }
  bool is_image() const { return obs_shape_.size() == 3; }
  // {H, W, C} of an image data set ({0, 0, 0} for state vectors).
  FrameShape frame_shape() const { return is_image() ? FrameShape{obs_shape_[0], obs_shape_[1], obs_shape_[2]} : FrameShape{}; }
  // "17 state features" or "64x64x3 uint8 frames", for messages.
  std::string describe_observations() const {
    return is_image() ? frame_shape().str() + " uint8 frames" : std::to_string(obs_dim_) + " state features";
  }
  Index act_dim() const { return act_dim_; }
  bool has_actions() const { return act_dim_ > 0; }
  Index size() const { return is_image() ? frames_.size() : obs_.cols(); }
  Index num_episodes() const { return static_cast<Index>(lengths_.size()); }
  Index episode_start(Index e) const { return starts_[static_cast<std::size_t>(e)]; }
  Index episode_length(Index e) const { return lengths_[static_cast<std::size_t>(e)]; }
  // State vectors (obs_dim, N). An image data set has none: it keeps uint8 frames (frames()).
  const Mat<T>& observations() const {
    require_states("observations");
    return obs_;
  }
  Mat<T>& observations() {
    require_states("observations");
    return obs_;
  }
  // The uint8 frames of an image data set.
  const FrameStore& frames() const {
    require_images("frames");
    return frames_;
  }
  FrameStore& frames() {
    require_images("frames");
    return frames_;
  }
  // Observation `i` as obs_dim floats at `out` (frames converted as FrameStore::convert does).
  void observation(Index i, T* out, FrameShift shift = {}) const {
    if (is_image())
      frames_.convert(i, out, shift);
    else
      Eigen::Map<Vec<T>>(out, obs_dim_) = obs_.col(i);
  }
  const Mat<T>& actions() const { return act_; }
  Mat<T>& actions() { return act_; }
  // Transitions (o_t, a_t, o_{t+1}) available for training.
  Index num_transitions() const {
    Index n = 0;
    for (auto l : lengths_) n += l - 1;
    return n;
  }

  // Appends an episode of state vectors: obs (obs_dim, T), actions (act_dim, T) or nullptr for an
  // unlabelled set.
  void add_episode(const Mat<T>& obs, const Mat<T>* actions = nullptr) {
    if (is_image())
      throw ShapeError("TrajectoryDataset::add_episode: this data set holds " + describe_observations() +
                       "; add its frames with add_episode_frames (uint8, one frame per column)");
    check_episode(obs.rows(), obs.cols(), actions);
    const Index n0 = size(), t = obs.cols();
    obs_.conservativeResize(obs_dim_, n0 + t);
    obs_.middleCols(n0, t) = obs;
    append_actions(n0, t, actions);
  }
  // Appends an episode of image frames: frames (H*W*C, T) uint8, pixels in (row, column, channel)
  // order (FrameStore).
  void add_episode_frames(const FrameMat& frames, const Mat<T>* actions = nullptr) {
    require_images("add_episode_frames");
    check_episode(frames.rows(), frames.cols(), actions);
    const Index n0 = size(), t = frames.cols();
    frames_.append(frames.data(), t);
    append_actions(n0, t, actions);
  }

  // Drops the actions (the unlabelled view of a labelled set).
  TrajectoryDataset without_actions() const {
    TrajectoryDataset d = *this;
    d.act_dim_ = 0;
    d.act_.resize(0, 0);
    return d;
  }
  // Episodes [first, first + count) as a new data set (for held-out splits).
  TrajectoryDataset episodes(Index first, Index count) const {
    if (first < 0 || count < 0 || first + count > num_episodes())
      throw ShapeError("TrajectoryDataset::episodes: range [" + std::to_string(first) + ", " + std::to_string(first + count) +
                       ") outside " + std::to_string(num_episodes()) + " episodes");
    std::vector<Index> which(static_cast<std::size_t>(count));
    for (Index k = 0; k < count; ++k) which[static_cast<std::size_t>(k)] = first + k;
    return select(which);
  }
  // The given episodes, in the given order, as a new data set (for seeded splits).
  TrajectoryDataset select(const std::vector<Index>& which) const {
    TrajectoryDataset d(obs_shape_, act_dim_);
    if (is_image()) d.frames_ = frames_without_bytes();  // keeps the channel normalisation
    for (Index e : which) {
      if (e < 0 || e >= num_episodes())
        throw ShapeError("TrajectoryDataset::select: episode " + std::to_string(e) + " outside " + std::to_string(num_episodes()) + " episodes");
      const Index s = episode_start(e), t = episode_length(e);
      const Mat<T> a = has_actions() ? Mat<T>(act_.middleCols(s, t)) : Mat<T>();
      const Mat<T>* ap = has_actions() ? &a : nullptr;
      if (is_image())
        d.add_episode_frames(frames_.frames(s, t), ap);
      else
        d.add_episode(Mat<T>(obs_.middleCols(s, t)), ap);
    }
    return d;
  }

  // ---- files (docs/data-format.md) ----
  // Observations from `source`: observations.npy holds state vectors (N, obs_dim) as float32 /
  // float64, or image frames (N, H, W, C) as uint8; frames.npy must hold uint8 frames.
  static TrajectoryDataset load(const std::string& dir, ActionsOnLoad actions = ActionsOnLoad::optional,
                                ObservationSource source = ObservationSource::observations) {
    namespace fs = std::filesystem;
    if (!fs::is_directory(dir)) throw DataError(dir + ": data set directory not found");
    const std::string obs_path = dir + "/" + observation_file(source), len_path = dir + "/episode_lengths.npy",
                      act_path = dir + "/actions.npy";
    if (!fs::exists(obs_path))
      throw DataError(obs_path + (source == ObservationSource::frames
                                      ? ": missing (ObservationSource::frames reads the camera frames; this data set has none)"
                                      : ": missing (every data set needs observations.npy)"));
    if (!fs::exists(len_path)) throw DataError(len_path + ": missing (every data set needs episode_lengths.npy)");
    NpyHeader oh, lh, ah;
    const NpyHeader peek = read_npy_header(obs_path);  // every size checked against the file (npy.hpp)
    const bool bytes = peek.descr == "|u1" || peek.descr == "<u1";
    check_observation_header(peek, obs_path, bytes, source);
    const auto N = static_cast<Index>(peek.shape[0]);
    std::vector<Index> shape;
    for (std::size_t i = 1; i < peek.shape.size(); ++i) shape.push_back(static_cast<Index>(peek.shape[i]));
    std::vector<T> obs;
    std::vector<std::uint8_t> frame_bytes;
    if (bytes) {
      frame_bytes = read_npy_u8(obs_path, oh);  // its size is bounded by the file's (npy.hpp)
    } else {
      obs = read_npy_float<T>(obs_path, oh);
      check_finite(obs, obs_path);
    }
    if (oh.shape != peek.shape) throw DataError(obs_path + ": changed while it was read");
    const auto lengths = read_npy_int(len_path, lh);
    if (lh.shape.size() != 1) throw DataError(len_path + ": shape " + npy_shape_str(lh.shape) + " should be (num_episodes,)");
    if (lengths.empty()) throw DataError(len_path + ": no episodes");
    std::int64_t total = 0;
    for (std::size_t i = 0; i < lengths.size(); ++i) {
      if (lengths[i] < 1)
        throw DataError(len_path + ": episode " + std::to_string(i) + " has length " + std::to_string(lengths[i]) + " (must be >= 1)");
      if (!checked_add<std::int64_t>(total, lengths[i], total))
        throw DataError(len_path + ": episode lengths overflow a 64-bit sum at episode " + std::to_string(i) + " (" + obs_path +
                        " holds " + std::to_string(N) + " observations)");
    }
    if (total != N)
      throw DataError(len_path + ": episode lengths sum to " + std::to_string(total) + " but " + obs_path + " holds " +
                      std::to_string(N) + " observations");
    Index act_dim = 0;
    std::vector<T> act;
    const bool have_act_file = fs::exists(act_path);
    if (actions == ActionsOnLoad::required && !have_act_file)
      throw DataError(act_path + ": missing (this data set must be labelled with actions)");
    if (actions != ActionsOnLoad::ignore && have_act_file) {
      act = read_npy_float<T>(act_path, ah);
      if (ah.shape.size() != 2) throw DataError(act_path + ": shape " + npy_shape_str(ah.shape) + " should be (N, act_dim)");
      if (static_cast<Index>(ah.shape[0]) != N)
        throw DataError(act_path + ": " + std::to_string(ah.shape[0]) + " actions but " + std::to_string(N) +
                        " observations in " + obs_path);
      act_dim = static_cast<Index>(ah.shape[1]);
      if (act_dim == 0) throw DataError(act_path + ": zero-width actions");
      check_finite(act, act_path);
    }
    TrajectoryDataset d(shape, act_dim);
    if (bytes)
      d.frames_ = FrameStore(d.frame_shape(), std::move(frame_bytes));
    else
      d.obs_ = Eigen::Map<Mat<T>>(obs.data(), d.obs_dim_, N);
    if (act_dim) d.act_ = Eigen::Map<Mat<T>>(act.data(), act_dim, N);
    Index s = 0;
    for (auto l : lengths) {
      d.starts_.push_back(s);
      d.lengths_.push_back(static_cast<Index>(l));
      s += static_cast<Index>(l);
    }
    return d;
  }

  // observations.npy as float32 (N, obs_dim), or uint8 (N, H, W, C) for frames (the channel
  // normalisation is a property of the loaded store, not of the file, and is not saved).
  void save(const std::string& dir) const {
    std::filesystem::create_directories(dir);
    std::vector<std::size_t> oshape{static_cast<std::size_t>(size())};
    for (auto d : obs_shape_) oshape.push_back(static_cast<std::size_t>(d));
    if (is_image()) {
      write_npy(dir + "/observations.npy", frames_.bytes().data(), oshape);
    } else {
      const Mat<float> obs = obs_.template cast<float>();
      write_npy(dir + "/observations.npy", obs.data(), oshape);
    }
    std::vector<std::int64_t> lengths(lengths_.begin(), lengths_.end());
    write_npy(dir + "/episode_lengths.npy", lengths.data(), {lengths.size()});
    if (has_actions()) {
      const Mat<float> act = act_.template cast<float>();
      write_npy(dir + "/actions.npy", act.data(), {static_cast<std::size_t>(size()), static_cast<std::size_t>(act_dim_)});
    }
  }

 private:
  void require_states(const char* what) const {
    if (is_image())
      throw DataError(std::string("TrajectoryDataset::") + what + "(): this data set holds " + describe_observations() +
                      ", not state vectors; read them with frames(), observation() or a WindowSampler");
  }
  void require_images(const char* what) const {
    if (!is_image())
      throw DataError(std::string("TrajectoryDataset::") + what + "(): this data set holds " + describe_observations() +
                      ", not image frames");
  }
  void check_episode(Index rows, Index t, const Mat<T>* actions) const {
    if (rows != obs_dim_)
      throw ShapeError("TrajectoryDataset::add_episode: observations have " + std::to_string(rows) + " rows, expected " +
                       std::to_string(obs_dim_));
    if (t < 1) throw ShapeError("TrajectoryDataset::add_episode: empty episode");
    if (has_actions()) {
      if (!actions) throw ShapeError("TrajectoryDataset::add_episode: this data set is labelled, actions are required");
      if (actions->rows() != act_dim_ || actions->cols() != t)
        throw ShapeError("TrajectoryDataset::add_episode: actions are " + detail::shape_str(actions->rows(), actions->cols()) +
                         ", expected " + detail::shape_str(act_dim_, t));
    }
  }
  void append_actions(Index n0, Index t, const Mat<T>* actions) {
    if (has_actions()) {
      act_.conservativeResize(act_dim_, n0 + t);
      act_.middleCols(n0, t) = *actions;
    }
    starts_.push_back(n0);
    lengths_.push_back(t);
  }
  // An empty store with this one's shape and conversion.
  FrameStore frames_without_bytes() const {
    FrameStore f(frames_.shape());
    if (frames_.channel_normalized()) f.set_channel_normalization(frames_.channel_mean(), frames_.channel_stddev());
    return f;
  }
  // dtype, rank and sizes of an observation file, before anything is read from it.
  static void check_observation_header(const NpyHeader& h, const std::string& path, bool bytes, ObservationSource source) {
    const std::string shape = npy_shape_str(h.shape);
    if (bytes && h.shape.size() != 4)
      throw DataError(path + ": uint8 array of shape " + shape + " has rank " + std::to_string(h.shape.size()) +
                      "; uint8 observations are image frames (N, H, W, C)");
    if (!bytes && source == ObservationSource::frames)
      throw DataError(path + ": dtype '" + h.descr + "' is not uint8; frames are uint8 (N, H, W, C)");
    if (!bytes && h.shape.size() == 4)
      throw DataError(path + ": dtype '" + h.descr + "' with shape " + shape + ": image frames (N, H, W, C) must be uint8");
    if (!bytes && h.shape.size() != 2)
      throw DataError(path + ": shape " + shape + " has rank " + std::to_string(h.shape.size()) + "; expected (N, obs_dim) or (N, H, W, C)");
    if (!bytes && h.descr != "<f4" && h.descr != "<f8")
      throw DataError(path + ": dtype '" + h.descr + "' is not float32, float64 or uint8");
    if (h.shape[0] == 0) throw DataError(path + ": empty data set (0 observations)");
    for (std::size_t i = 1; i < h.shape.size(); ++i)
      if (h.shape[i] == 0) throw DataError(path + ": shape " + shape + " has a zero-width observation");
    // Every dimension is now >= 1 and the product is the file's element count: all fit in Index.
    if (bytes && h.shape[3] > static_cast<std::size_t>(FrameStore::kMaxChannels))
      throw DataError(path + ": shape " + shape + " has " + std::to_string(h.shape[3]) + " channels (at most " +
                      std::to_string(FrameStore::kMaxChannels) + ")");
  }
  static void check_finite(const std::vector<T>& v, const std::string& path) {
    for (std::size_t i = 0; i < v.size(); ++i)
      if (!std::isfinite(v[i])) throw DataError(path + ": non-finite value (NaN or Inf) at flat index " + std::to_string(i));
  }

  std::vector<Index> obs_shape_;
  Index obs_dim_ = 0, act_dim_ = 0;
  Mat<T> obs_, act_;
  FrameStore frames_;
  std::vector<Index> starts_, lengths_;
};

// Throws DataError unless `a` and `b` hold the same kind and size of observations (state vectors
// of one width, or frames of one H x W x C), naming both: the three sets of a run must agree.
template <class T>
void require_same_observations(const TrajectoryDataset<T>& a, const std::string& a_name, const TrajectoryDataset<T>& b,
                               const std::string& b_name) {
  if (a.is_image() != b.is_image() || a.obs_shape() != b.obs_shape())
    throw DataError(a_name + " holds " + a.describe_observations() + " but " + b_name + " holds " + b.describe_observations());
}

}  // namespace clam
