#pragma once
// A set of trajectories: observations (state vectors or image frames flattened HWC), optional
// actions, and episode boundaries. In memory, observations are (obs_dim, N) column-major, i.e.
// the same bytes as the (N, obs_dim) .npy file. On-disk layout: docs/data-format.md.
#include <cmath>
#include <filesystem>
#include <string>
#include <vector>

#include "../core/checked_size.hpp"
#include "../core/error.hpp"
#include "../core/tensor.hpp"
#include "npy.hpp"

namespace clam {

enum class ActionsOnLoad { required, optional, ignore };

template <class T = float>
class TrajectoryDataset {
 public:
  TrajectoryDataset() = default;
  // obs_shape: {obs_dim} for state vectors, {H, W, C} for images (stored flattened HWC in [0, 1]).
  TrajectoryDataset(std::vector<Index> obs_shape, Index act_dim) : obs_shape_(std::move(obs_shape)), act_dim_(act_dim) {
    obs_dim_ = 1;
    for (auto d : obs_shape_) obs_dim_ *= d;
    require(obs_dim_ > 0, "TrajectoryDataset: observation size must be positive");
    require(act_dim >= 0, "TrajectoryDataset: action size must be >= 0");
  }

  Index obs_dim() const { return obs_dim_; }
  const std::vector<Index>& obs_shape() const { return obs_shape_; }
  bool is_image() const { return obs_shape_.size() == 3; }
  Index act_dim() const { return act_dim_; }
  bool has_actions() const { return act_dim_ > 0; }
  Index size() const { return obs_.cols(); }
  Index num_episodes() const { return static_cast<Index>(lengths_.size()); }
  Index episode_start(Index e) const { return starts_[static_cast<std::size_t>(e)]; }
  Index episode_length(Index e) const { return lengths_[static_cast<std::size_t>(e)]; }
  const Mat<T>& observations() const { return obs_; }
  Mat<T>& observations() { return obs_; }
  const Mat<T>& actions() const { return act_; }
  Mat<T>& actions() { return act_; }
  // Transitions (o_t, a_t, o_{t+1}) available for training.
  Index num_transitions() const {
    Index n = 0;
    for (auto l : lengths_) n += l - 1;
    return n;
  }

  // Appends an episode: obs (obs_dim, T), actions (act_dim, T) or nullptr for an unlabelled set.
  void add_episode(const Mat<T>& obs, const Mat<T>* actions = nullptr) {
    if (obs.rows() != obs_dim_)
      throw ShapeError("TrajectoryDataset::add_episode: observations have " + std::to_string(obs.rows()) + " rows, expected " +
                       std::to_string(obs_dim_));
    if (obs.cols() < 1) throw ShapeError("TrajectoryDataset::add_episode: empty episode");
    if (has_actions()) {
      if (!actions) throw ShapeError("TrajectoryDataset::add_episode: this data set is labelled, actions are required");
      if (actions->rows() != act_dim_ || actions->cols() != obs.cols())
        throw ShapeError("TrajectoryDataset::add_episode: actions are " + detail::shape_str(actions->rows(), actions->cols()) +
                         ", expected " + detail::shape_str(act_dim_, obs.cols()));
    }
    const Index n0 = obs_.cols(), t = obs.cols();
    obs_.conservativeResize(obs_dim_, n0 + t);
    obs_.middleCols(n0, t) = obs;
    if (has_actions()) {
      act_.conservativeResize(act_dim_, n0 + t);
      act_.middleCols(n0, t) = *actions;
    }
    starts_.push_back(n0);
    lengths_.push_back(t);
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
    for (Index e : which) {
      if (e < 0 || e >= num_episodes())
        throw ShapeError("TrajectoryDataset::select: episode " + std::to_string(e) + " outside " + std::to_string(num_episodes()) + " episodes");
      const Mat<T> o = obs_.middleCols(episode_start(e), episode_length(e));
      if (has_actions()) {
        const Mat<T> a = act_.middleCols(episode_start(e), episode_length(e));
        d.add_episode(o, &a);
      } else {
        d.add_episode(o);
      }
    }
    return d;
  }

  // ---- files (docs/data-format.md) ----
  static TrajectoryDataset load(const std::string& dir, ActionsOnLoad actions = ActionsOnLoad::optional) {
    namespace fs = std::filesystem;
    if (!fs::is_directory(dir)) throw DataError(dir + ": data set directory not found");
    const std::string obs_path = dir + "/observations.npy", len_path = dir + "/episode_lengths.npy",
                      act_path = dir + "/actions.npy";
    if (!fs::exists(obs_path)) throw DataError(obs_path + ": missing (every data set needs observations.npy)");
    if (!fs::exists(len_path)) throw DataError(len_path + ": missing (every data set needs episode_lengths.npy)");
    NpyHeader oh, lh, ah;
    std::vector<T> obs = read_npy_float<T>(obs_path, oh);  // its size is bounded by the file's (npy.hpp)
    if (oh.shape.size() != 2 && oh.shape.size() != 4)
      throw DataError(obs_path + ": shape " + npy_shape_str(oh.shape) + " has rank " + std::to_string(oh.shape.size()) +
                      "; expected (N, obs_dim) or (N, H, W, C)");
    if (oh.shape[0] == 0) throw DataError(obs_path + ": empty data set (0 observations)");
    for (std::size_t i = 1; i < oh.shape.size(); ++i)
      if (oh.shape[i] == 0) throw DataError(obs_path + ": shape " + npy_shape_str(oh.shape) + " has a zero-width observation");
    // Every dimension is now >= 1 and the product is the file's element count: all fit in Index.
    const auto N = static_cast<Index>(oh.shape[0]);
    std::vector<Index> shape;
    for (std::size_t i = 1; i < oh.shape.size(); ++i) shape.push_back(static_cast<Index>(oh.shape[i]));
    if (oh.shape.size() == 4 && oh.descr == "|u1")
      for (auto& v : obs) v /= T(255);
    check_finite(obs, obs_path);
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

  void save(const std::string& dir) const {
    std::filesystem::create_directories(dir);
    std::vector<std::size_t> oshape{static_cast<std::size_t>(size())};
    for (auto d : obs_shape_) oshape.push_back(static_cast<std::size_t>(d));
    const Mat<float> obs = obs_.template cast<float>();
    write_npy(dir + "/observations.npy", obs.data(), oshape);
    std::vector<std::int64_t> lengths(lengths_.begin(), lengths_.end());
    write_npy(dir + "/episode_lengths.npy", lengths.data(), {lengths.size()});
    if (has_actions()) {
      const Mat<float> act = act_.template cast<float>();
      write_npy(dir + "/actions.npy", act.data(), {static_cast<std::size_t>(size()), static_cast<std::size_t>(act_dim_)});
    }
  }

 private:
  static void check_finite(const std::vector<T>& v, const std::string& path) {
    for (std::size_t i = 0; i < v.size(); ++i)
      if (!std::isfinite(v[i])) throw DataError(path + ": non-finite value (NaN or Inf) at flat index " + std::to_string(i));
  }

  std::vector<Index> obs_shape_;
  Index obs_dim_ = 0, act_dim_ = 0;
  Mat<T> obs_, act_;
  std::vector<Index> starts_, lengths_;
};

}  // namespace clam
