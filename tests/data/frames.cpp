// Image data sets: uint8 frames kept as bytes, converted when a batch is gathered (bitwise the
// float reference), random-shift augmentation (deterministic, in bounds, one shift per window),
// every named loading error, and state / image mismatches between a model and its data.
#include <clam/data/frame_store.hpp>
#include <clam/data/npy.hpp>
#include <clam/data/random_shift.hpp>
#include <clam/data/trajectory_dataset.hpp>
#include <clam/data/window_sampler.hpp>
#include <clam/models/mlp_variant.hpp>
#include <clam/train/stage1_trainer.hpp>
#include <doctest/doctest.h>

#include <filesystem>
#include <set>

#include "support/temp_dir.hpp"

using namespace clam;
namespace fs = std::filesystem;

namespace {
constexpr Index H = 6, W = 5, C = 3, D = H * W * C;

// Pixel (y, x, c) of global frame n: distinct per frame, row, column and channel, all 256 values.
std::uint8_t pixel(Index n, Index y, Index x, Index c) { return static_cast<std::uint8_t>((n * 37 + y * 11 + x * 5 + c * 97) % 256); }

// An image data set (episodes of the given lengths) and the same frames as float state vectors
// u / 255: the reference a gathered image window must equal bitwise.
struct Pair {
  TrajectoryDataset<float> images{{H, W, C}, 2}, states{{D}, 2};
};
Pair make_pair(std::vector<Index> lengths) {
  Pair p;
  Index n = 0;
  for (Index len : lengths) {
    FrameMat f(D, len);
    Mat<float> s(D, len), a(2, len);
    for (Index t = 0; t < len; ++t, ++n) {
      for (Index y = 0; y < H; ++y)
        for (Index x = 0; x < W; ++x)
          for (Index c = 0; c < C; ++c) {
            f((y * W + x) * C + c, t) = pixel(n, y, x, c);
            s((y * W + x) * C + c, t) = float(pixel(n, y, x, c)) / 255.0f;
          }
      a(0, t) = float(n);
      a(1, t) = -float(t);
    }
    p.images.add_episode_frames(f, &a);
    p.states.add_episode(s, &a);
  }
  return p;
}
std::vector<Index> all_ids(const WindowSampler<float>& s) {
  std::vector<Index> ids(static_cast<std::size_t>(s.size()));
  for (Index i = 0; i < s.size(); ++i) ids[static_cast<std::size_t>(i)] = i;
  return ids;
}
}  // namespace

TEST_CASE("frames stay uint8; copies share them; gathered windows are bitwise the float reference") {
  const Pair p = make_pair({4, 1, 7});
  CHECK(p.images.is_image());
  CHECK(p.images.frame_shape() == FrameShape{H, W, C});
  CHECK(p.images.obs_dim() == D);
  CHECK(p.images.size() == 12);
  CHECK(p.images.frames().bytes().size() == std::size_t(12 * D));  // one byte per pixel, no float copy
  const auto copy = p.images.without_actions();
  CHECK(copy.frames().bytes().data() == p.images.frames().bytes().data());  // shared, not copied
  // A state accessor on frames (and the reverse) is a named error, not a silent empty matrix.
  CHECK_THROWS_WITH_AS(p.images.observations(), doctest::Contains("6x5x3 uint8 frames"), DataError);
  CHECK_THROWS_WITH_AS(p.states.frames(), doctest::Contains("90 state features"), DataError);
  CHECK_THROWS_AS(TrajectoryDataset<float>({H, W, C}, 0).add_episode(Mat<float>::Zero(D, 2)), ShapeError);

  for (Index context : {0, 1, 2}) {
    WindowSampler<float> si(p.images, context), ss(p.states, context);
    const auto ids = all_ids(si);
    Mat<float> wi, ws, ai, as;
    si.gather(ids, wi, &ai);
    ss.gather(ids, ws, &as);
    CHECK(wi.rows() == (context + 2) * D);
    CHECK(wi == ws);  // bitwise: T(u) / T(255), as loading used to store them
    CHECK(ai == as);
  }
  // Double precision converts in double.
  TrajectoryDataset<double> dd({H, W, C}, 0);
  dd.add_episode_frames(p.images.frames().frames(0, 4));
  Mat<double> f;
  dd.frames().gather_frames(std::vector<Index>{3, 0}, f);
  CHECK(f(7, 0) == double(pixel(3, 0, 2, 1)) / 255.0);
  CHECK(f(7, 1) == double(pixel(0, 0, 2, 1)) / 255.0);
  CHECK_THROWS_AS(dd.frames().gather_frames(std::vector<Index>{4}, f), ShapeError);

  // The held-out split of an image set holds the same frames.
  const auto part = p.images.episodes(2, 1);
  CHECK(part.size() == 7);
  CHECK(part.frames().frames(0, 7) == p.images.frames().frames(5, 7));
  CHECK(part.actions() == p.images.actions().middleCols(5, 7));
}

TEST_CASE("per-channel normalisation at gather time") {
  Pair p = make_pair({5, 3});
  std::vector<double> mean, sd;
  p.images.frames().channel_statistics(mean, sd);
  REQUIRE(mean.size() == 3);
  // Against a direct computation over the float reference.
  for (Index c = 0; c < C; ++c) {
    double s = 0, s2 = 0, n = 0;
    for (Index j = 0; j < p.states.size(); ++j)
      for (Index k = c; k < D; k += C) {
        const double x = p.states.observations()(k, j);
        s += x;
        s2 += x * x;
        ++n;
      }
    CHECK(mean[static_cast<std::size_t>(c)] == doctest::Approx(s / n).epsilon(1e-6));
    CHECK(sd[static_cast<std::size_t>(c)] == doctest::Approx(std::sqrt(s2 / n - (s / n) * (s / n))).epsilon(1e-6));
  }
  p.images.frames().set_channel_normalization(mean, sd);
  WindowSampler<float> si(p.images, 1);
  Mat<float> w;
  si.gather(all_ids(si), w);
  const auto& ref = p.states.observations();
  for (Index j = 0; j < w.cols(); ++j)
    for (Index k = 0; k < D; ++k) {
      const auto c = static_cast<std::size_t>(k % C);
      const Index col = si.frame_column(si.windows()[static_cast<std::size_t>(j)], 0);
      CHECK(w(D + k, j) == (ref(k, col) - float(mean[c])) / float(sd[c]));  // frame o_t, same float arithmetic
    }
  // A split keeps the normalisation; bad statistics are refused by name.
  CHECK(p.images.episodes(1, 1).frames().channel_normalized());
  CHECK_THROWS_WITH_AS(p.images.frames().set_channel_normalization({0, 0}, {1, 1}), doctest::Contains("needs 3"), ConfigError);
  CHECK_THROWS_WITH_AS(p.images.frames().set_channel_normalization({0, 0, 0}, {1, 0, 1}), doctest::Contains("channel 1"), ConfigError);
}

TEST_CASE("uint8 round trip: observations.npy or frames.npy, (N, H, W, C) uint8 on disk") {
  test::TempDir tmp("clam_frames");
  const Pair p = make_pair({3, 4});
  const std::string dir = tmp.file("set");
  p.images.save(dir);
  const NpyHeader h = read_npy_header(dir + "/observations.npy");
  CHECK(h.descr == "|u1");
  CHECK(h.shape == std::vector<std::size_t>{7, H, W, C});
  const auto r = TrajectoryDataset<float>::load(dir, ActionsOnLoad::required);
  CHECK(r.is_image());
  CHECK(r.frame_shape() == FrameShape{H, W, C});
  CHECK(std::equal(r.frames().bytes().begin(), r.frames().bytes().end(), p.images.frames().bytes().begin()));
  CHECK(r.actions() == p.images.actions());
  CHECK(r.num_episodes() == 2);
  // The MuJoCo generator's layout: states in observations.npy, camera frames in frames.npy.
  const std::string both = tmp.file("both");
  p.states.save(both);
  fs::copy_file(dir + "/observations.npy", both + "/frames.npy");
  const auto states = TrajectoryDataset<float>::load(both);
  CHECK_FALSE(states.is_image());
  CHECK(states.observations() == p.states.observations());
  const auto frames = TrajectoryDataset<float>::load(both, ActionsOnLoad::required, ObservationSource::frames);
  CHECK(frames.is_image());
  CHECK(std::equal(frames.frames().bytes().begin(), frames.frames().bytes().end(), p.images.frames().bytes().begin()));
}

TEST_CASE("image loading errors are DataErrors naming the file and the problem") {
  test::TempDir tmp("clam_frames_bad");
  const std::string dir = tmp.file("bad");
  const Pair p = make_pair({3, 4});
  auto fresh = [&] {
    fs::remove_all(dir);
    p.images.save(dir);
  };
  auto expect = [&](const std::string& fragment, ObservationSource src = ObservationSource::observations) {
    INFO(fragment);
    CHECK_THROWS_WITH_AS(TrajectoryDataset<float>::load(dir, ActionsOnLoad::optional, src), doctest::Contains(fragment.c_str()), DataError);
  };
  auto write_bytes = [&](const std::string& file, std::vector<std::size_t> shape) {
    std::size_t n = 1;
    for (auto d : shape) n *= d;
    std::vector<std::uint8_t> v(n, 7);
    write_npy(dir + "/" + file, v.data(), shape);
  };
  fresh();
  CHECK_NOTHROW(TrajectoryDataset<float>::load(dir));
  expect("frames.npy: missing (ObservationSource::frames", ObservationSource::frames);
  // frames.npy that is not uint8 (N, H, W, C).
  {
    std::vector<float> v(7 * D, 0.5f);
    write_npy(dir + "/frames.npy", v.data(), {7, H, W, C});
  }
  expect("frames.npy: dtype '<f4' is not uint8", ObservationSource::frames);
  write_bytes("frames.npy", {7, D});
  expect("frames.npy: uint8 array of shape (7, 90) has rank 2", ObservationSource::frames);
  // observations.npy: float images, uint8 states, zero sizes, too many channels.
  fresh();
  {
    std::vector<float> v(7 * D, 0.5f);
    write_npy(dir + "/observations.npy", v.data(), {7, H, W, C});
  }
  expect("observations.npy: dtype '<f4' with shape (7, 6, 5, 3): image frames (N, H, W, C) must be uint8");
  write_bytes("observations.npy", {7, D});
  expect("observations.npy: uint8 array of shape (7, 90) has rank 2");
  write_bytes("observations.npy", {7, H, 0, C});
  expect("has a zero-width observation");
  write_bytes("observations.npy", {0, H, W, C});
  expect("empty data set");
  write_bytes("observations.npy", {7, 1, 1, 65});
  expect("65 channels (at most 64)");
  // Frame count against the episode lengths, truncation, a wrapping shape.
  write_bytes("observations.npy", {8, H, W, C});
  expect("episode lengths sum to 7 but");
  fresh();
  fs::resize_file(dir + "/observations.npy", fs::file_size(dir + "/observations.npy") - 5);
  expect("truncated or corrupted");
  // H, W, C must match across the three sets of a run.
  const Pair q = make_pair({2});
  TrajectoryDataset<float> other({W, H, C}, 2);
  other.add_episode_frames(q.images.frames().frames(0, 2), &q.images.actions());
  CHECK_NOTHROW(require_same_observations(p.images, "unlabelled", q.images, "labelled"));
  CHECK_THROWS_WITH_AS(require_same_observations(p.images, "unlabelled", other, "labelled"),
                       doctest::Contains("unlabelled holds 6x5x3 uint8 frames but labelled holds 5x6x3 uint8 frames"), DataError);
  CHECK_THROWS_WITH_AS(require_same_observations(p.images, "unlabelled", p.states, "expert"),
                       doctest::Contains("expert holds 90 state features"), DataError);
}

TEST_CASE("random shift: replicated border, deterministic per (seed, epoch, position), one shift per window, in bounds") {
  const Pair p = make_pair({9, 6});
  const RandomShift shift{2};
  // Against a direct reference: pad by replication, crop at the offset.
  WindowSampler<float> sampler(p.images, 1, 3, shift), same(p.images, 1, 3, shift), other(p.images, 1, 4, shift);
  std::set<std::pair<Index, Index>> seen;
  Mat<float> w, w2, w3;
  for (int b = 0; b < 6; ++b) {
    const std::int64_t epoch = sampler.epoch(), pos0 = sampler.position();
    sampler.next_batch(5, w);
    same.next_batch(5, w2);
    other.next_batch(5, w3);
    CHECK(w == w2);
    for (Index j = 0; j < w.cols(); ++j) {
      // Recompute the sample's shift and window id, then every pixel of every frame.
      std::int64_t e = epoch, pos = pos0 + j;
      if (pos >= sampler.size()) {
        ++e;
        pos -= sampler.size();
      }
      const FrameShift s = shift.draw(3, e, pos);
      CHECK(std::abs(s.dy) <= 2);
      CHECK(std::abs(s.dx) <= 2);
      seen.insert({s.dy, s.dx});
      CHECK(w.col(j).minCoeff() >= 0.0f);
      CHECK(w.col(j).maxCoeff() <= 1.0f);
    }
  }
  CHECK(w != w3);            // another seed, other shifts (and another order)
  CHECK(seen.size() >= 15);  // most of the 25 offsets drawn in 30 samples
  // Pixel-exact check on a batch whose ids we know: gather order 0..n via a fresh epoch.
  WindowSampler<float> plain(p.images, 1, 3), shifted(p.images, 1, 3, shift);
  Mat<float> a, b;
  plain.next_batch(plain.size(), a);
  shifted.next_batch(shifted.size(), b);
  // Same seed: same order; window j was drawn at (epoch 0, position j).
  for (Index j = 0; j < a.cols(); ++j) {
    const FrameShift s = shift.draw(3, 0, j);
    for (Index f = 0; f < 3; ++f)  // every frame of the window moves by the same (dy, dx)
      for (Index y = 0; y < H; ++y)
        for (Index x = 0; x < W; ++x)
          for (Index c = 0; c < C; ++c) {
            const Index sy = std::clamp<Index>(y + s.dy, 0, H - 1), sx = std::clamp<Index>(x + s.dx, 0, W - 1);
            CHECK(b(f * D + (y * W + x) * C + c, j) == a(f * D + (sy * W + sx) * C + c, j));
          }
  }
  // Resume: seek reproduces the shifts too.
  WindowSampler<float> resumed(p.images, 1, 3, shift);
  resumed.seek(sampler.epoch(), sampler.position());
  sampler.next_batch(4, w);
  resumed.next_batch(4, w2);
  CHECK(w == w2);
  // gather() never augments; state data and oversized pads are refused.
  Mat<float> g1, g2;
  shifted.gather(all_ids(shifted), g1);
  plain.gather(all_ids(plain), g2);
  CHECK(g1 == g2);
  CHECK_THROWS_WITH_AS(WindowSampler<float>(p.states, 1, 0, shift), doctest::Contains("needs image frames"), ConfigError);
  CHECK_THROWS_WITH_AS(WindowSampler<float>(p.images, 1, 0, RandomShift{5}), doctest::Contains("smaller than the frame"), ConfigError);
}

TEST_CASE("a state model given frames, or given the wrong width, is a named error") {
  const Pair p = make_pair({5, 5});
  MlpSizes s;
  s.obs_dim = D;
  s.act_dim = 2;
  s.latent_dim = 2;
  s.idm_hidden = s.fdm_hidden = {8};
  s.decoder_embedding = 8;
  s.decoder_hidden = {8};
  MlpLatentActionModel<float> lam(mlp_clam_config<float>(s), 1);
  using Trainer = Stage1Trainer<MlpLatentActionModel<float>>;
  CHECK_THROWS_WITH_AS(Trainer(lam, p.images, p.states, {}),
                       doctest::Contains("the unlabelled set holds 6x5x3 uint8 frames, but the model reads 90 state features"), DataError);
  CHECK_THROWS_WITH_AS(Trainer(lam, p.states, p.images, {}), doctest::Contains("the labelled set holds 6x5x3 uint8 frames"), DataError);
  CHECK_NOTHROW(Trainer(lam, p.states, p.states, {}));
}
