// Data sets on disk and in memory, windows, normalisation: the window sampler never crosses an
// episode, short episodes still give their transitions, and bad files raise errors naming them.
#include <clam/data/linear_system.hpp>
#include <clam/data/normalizer.hpp>
#include <clam/data/npy.hpp>
#include <clam/data/trajectory_dataset.hpp>
#include <clam/data/window_sampler.hpp>
#include <doctest/doctest.h>

#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>

using namespace clam;
namespace fs = std::filesystem;

namespace {
// Observation value = 1000 * episode + t, so every frame says where it came from.
TrajectoryDataset<float> tagged(std::vector<Index> lengths, bool labeled = true) {
  TrajectoryDataset<float> d({2}, labeled ? 1 : 0);
  for (std::size_t e = 0; e < lengths.size(); ++e) {
    Mat<float> o(2, lengths[e]), a(1, lengths[e]);
    for (Index t = 0; t < lengths[e]; ++t) {
      o(0, t) = float(1000 * e + t);
      o(1, t) = float(e);
      a(0, t) = float(t);
    }
    labeled ? d.add_episode(o, &a) : d.add_episode(o);
  }
  return d;
}
struct TempDir {
  fs::path path;
  TempDir() : path(fs::temp_directory_path() / ("clam_data_test_" + std::to_string(::getpid()))) { fs::create_directories(path); }
  ~TempDir() { fs::remove_all(path); }
};
}  // namespace

TEST_CASE("windows never cross an episode and short episodes are handled") {
  const auto d = tagged({1, 2, 5, 3});
  WindowSampler<float> s(d, 2);  // frames o_{t-2}, o_{t-1}, o_t, o_{t+1}
  CHECK(s.size() == 0 + 1 + 4 + 2);
  std::vector<Index> ids(static_cast<std::size_t>(s.size()));
  for (Index i = 0; i < s.size(); ++i) ids[static_cast<std::size_t>(i)] = i;
  Mat<float> w, a;
  s.gather(ids, w, &a);
  REQUIRE(w.rows() == 8);
  for (Index j = 0; j < w.cols(); ++j) {
    const auto& ref = s.windows()[static_cast<std::size_t>(j)];
    for (Index f = 0; f < 4; ++f) {
      CHECK(w(2 * f + 1, j) == float(ref.episode));  // every frame from the window's own episode
      const Index t = std::max<Index>(0, ref.t + f - 2);
      CHECK(w(2 * f, j) == float(1000 * ref.episode + t));
    }
    CHECK(a(0, j) == float(ref.t));  // a_t, not a_{t+1}
  }
  // A data set of single-frame episodes has no transitions.
  CHECK_THROWS_AS(WindowSampler<float>(tagged({1, 1}), 1), DataError);
}

TEST_CASE("seeded shuffling: deterministic, a permutation per epoch, exact seek") {
  const auto d = tagged({10, 7, 12});
  WindowSampler<float> a(d, 1, 5), b(d, 1, 5), c(d, 1, 6);
  Mat<float> wa, wb, wc;
  std::vector<float> seen;
  for (int i = 0; i < 6; ++i) {
    a.next_batch(8, wa);
    b.next_batch(8, wb);
    c.next_batch(8, wc);
    CHECK(wa == wb);
  }
  CHECK(wa != wc);
  // One epoch visits every window exactly once.
  WindowSampler<float> e(d, 0, 1);
  Mat<float> w;
  e.next_batch(e.size(), w);
  std::vector<float> tags;
  for (Index j = 0; j < w.cols(); ++j) tags.push_back(w(0, j));
  std::sort(tags.begin(), tags.end());
  CHECK(std::adjacent_find(tags.begin(), tags.end()) == tags.end());
  // Seek reproduces the stream from any position.
  WindowSampler<float> f(d, 1, 5);
  f.seek(a.epoch(), a.position());
  a.next_batch(5, wa);
  f.next_batch(5, wb);
  CHECK(wa == wb);
}

TEST_CASE("save / load round trip in the documented layout") {
  TempDir tmp;
  const auto d = LinearSystem(3).episodes(4, 9, 1, true);
  d.save((tmp.path / "set").string());
  const auto r = TrajectoryDataset<float>::load((tmp.path / "set").string(), ActionsOnLoad::required);
  CHECK(r.num_episodes() == 4);
  CHECK(r.observations() == d.observations());
  CHECK(r.actions() == d.actions());
  const auto u = TrajectoryDataset<float>::load((tmp.path / "set").string(), ActionsOnLoad::ignore);
  CHECK_FALSE(u.has_actions());
  NpyHeader h = read_npy_header((tmp.path / "set" / "observations.npy").string());
  CHECK(h.descr == "<f4");
  CHECK(h.shape == std::vector<std::size_t>{36, 8});
}

TEST_CASE("bad data files raise DataError naming the file and the problem") {
  TempDir tmp;
  const std::string dir = (tmp.path / "bad").string();
  auto fresh = [&] {
    fs::remove_all(dir);
    tagged({3, 4}).save(dir);
  };
  auto expect = [&](const std::string& fragment, ActionsOnLoad mode = ActionsOnLoad::required) {
    INFO(fragment);
    CHECK_THROWS_WITH_AS(TrajectoryDataset<float>::load(dir, mode), doctest::Contains(fragment.c_str()), DataError);
  };
  fresh();
  CHECK_NOTHROW(TrajectoryDataset<float>::load(dir));
  CHECK_THROWS_WITH_AS(TrajectoryDataset<float>::load(dir + "/nowhere"), doctest::Contains("not found"), DataError);
  fs::remove(dir + "/observations.npy");
  expect("observations.npy: missing");
  fresh();
  fs::remove(dir + "/actions.npy");
  expect("actions.npy: missing");
  CHECK_NOTHROW(TrajectoryDataset<float>::load(dir, ActionsOnLoad::optional));
  // Wrong rank.
  fresh();
  {
    std::vector<float> v(7, 1.f);
    write_npy(dir + "/observations.npy", v.data(), {7});
  }
  expect("has rank 1");
  // Length mismatch between observations and actions.
  fresh();
  {
    std::vector<float> v(6, 0.f);
    write_npy(dir + "/actions.npy", v.data(), {6, 1});
  }
  expect("6 actions but 7 observations");
  // Episode lengths that do not add up.
  fresh();
  {
    std::vector<std::int64_t> l{3, 5};
    write_npy(dir + "/episode_lengths.npy", l.data(), {2});
  }
  expect("sum to 8");
  // NaN / Inf.
  fresh();
  {
    std::vector<float> v(14, 0.f);
    v[5] = std::numeric_limits<float>::quiet_NaN();
    write_npy(dir + "/observations.npy", v.data(), {7, 2});
  }
  expect("non-finite");
  // Empty set.
  fresh();
  {
    std::vector<float> v;
    write_npy(dir + "/observations.npy", v.data(), {0, 2});
  }
  expect("empty data set");
  // Truncated file and garbage.
  fresh();
  fs::resize_file(dir + "/observations.npy", fs::file_size(dir + "/observations.npy") - 3);
  expect("truncated or corrupted");
  fresh();
  {
    std::ofstream f(dir + "/observations.npy", std::ios::binary | std::ios::trunc);
    f << "this is not numpy";
  }
  expect("bad magic");
  // Wrong dtype.
  fresh();
  {
    std::vector<std::int64_t> v(14, 1);
    write_npy(dir + "/observations.npy", v.data(), {7, 2});
  }
  expect("is not float32");
}

TEST_CASE("normaliser: z-scores frames of a window, survives a checkpoint, rejects invalid statistics") {
  Mat<float> x(2, 4);
  x << 1, 2, 3, 4, 5, 5, 5, 5;  // second feature constant: std becomes 1
  Normalizer<float> n;
  n.fit(x);
  CHECK(n.mean()(0) == doctest::Approx(2.5));
  CHECK(n.stddev()(1) == 1.0f);
  Mat<float> w(4, 1);
  w << 2.5, 5, 4, 6;  // two stacked frames
  n.normalize(w);
  CHECK(w(0, 0) == doctest::Approx(0));
  CHECK(w(2, 0) == doctest::Approx(1.5 / std::sqrt(1.25)));
  CHECK(w(3, 0) == doctest::Approx(1));
  n.denormalize(w);
  CHECK(w(3, 0) == doctest::Approx(6));
  Checkpoint ck;
  n.save(ck, "n.");
  Normalizer<float> m;
  m.load(Checkpoint::parse(ck.serialize()), "n.", 2);
  CHECK(m.mean() == n.mean());
  float bad[2] = {1, 0};
  ck.put<float>("n.std", bad, {2});
  CHECK_THROWS_AS(m.load(Checkpoint::parse(ck.serialize()), "n.", 2), CheckpointError);
  CHECK_THROWS_AS(m.load(Checkpoint::parse(ck.serialize()), "n.", 3), CheckpointError);
}

// ---------------------------------------------------------------- hostile .npy files

namespace {
// A .npy file written byte by byte: `dict` is the header's Python literal, padded with spaces to
// `header_len` bytes (0: the smallest 16-aligned length) and ended by a newline.
void write_raw_npy(const std::string& path, const std::string& dict, const std::vector<unsigned char>& data, int major = 1,
                   std::size_t header_len = 0) {
  const std::size_t prefix = major == 1 ? 10 : 12;
  if (header_len == 0) header_len = (prefix + dict.size() + 1 + 15) / 16 * 16 - prefix;
  std::string h = dict;
  if (h.size() + 1 <= header_len) h += std::string(header_len - h.size() - 1, ' ') + '\n';
  std::string out = "\x93NUMPY";
  out += char(major);
  out += char(0);
  for (std::size_t i = 0; i < (major == 1 ? 2u : 4u); ++i) out += char((h.size() >> (8 * i)) & 0xFF);
  out += h;
  out.append(reinterpret_cast<const char*>(data.data()), data.size());
  std::ofstream f(path, std::ios::binary | std::ios::trunc);
  f << out;
}
std::vector<unsigned char> float_bytes(const std::vector<float>& v) {
  std::vector<unsigned char> b(v.size() * 4);
  std::memcpy(b.data(), v.data(), b.size());
  return b;
}
std::string dict_of(const std::string& descr, const std::string& shape) {
  return "{'descr': '" + descr + "', 'fortran_order': False, 'shape': " + shape + ", }";
}
}  // namespace

TEST_CASE("hostile .npy headers: shapes whose product wraps, negative or absurd dimensions, broken headers raise DataError") {
  TempDir tmp;
  const std::string path = (tmp.path / "x.npy").string();
  NpyHeader h;
  auto refused = [&](const std::string& dict, const std::vector<unsigned char>& data, const std::string& fragment, int major = 1) {
    write_raw_npy(path, dict, data, major);
    INFO(dict);
    CHECK_THROWS_WITH_AS(read_npy_float<float>(path, h), doctest::Contains(fragment.c_str()), DataError);
  };
  refused(dict_of("<f4", "(4294967296, 4294967296)"), {}, "x.npy");               // 2^64 elements wrap to 0 bytes
  refused(dict_of("<f4", "(4611686018427387905,)"), float_bytes({1.f}), "x.npy");  // (2^62 + 1) * 4 bytes wrap to 4
  refused(dict_of("<f8", "(2305843009213693952, 8)"), {}, "x.npy");
  refused(dict_of("<f4", "(-1, 2)"), {}, "x.npy");
  refused(dict_of("<f4", "(18446744073709551617,)"), {}, "x.npy");
  refused(dict_of("<f4", "(2, x)"), {}, "x.npy");
  refused(dict_of("<f4", "(2,,)"), {}, "x.npy");
  refused(dict_of("<f4", "2, 2"), {}, "x.npy");
  refused(dict_of("<f99999999999999999999", "(1,)"), {}, "x.npy");
  refused(dict_of("<f0", "(1,)"), {}, "x.npy");
  refused("{'descr': '<f4', 'shape': (1,), }", float_bytes({1.f}), "x.npy");  // no fortran_order
  refused("{'descr': '<f4', 'fortran_order': Maybe, 'shape': (1,), }", float_bytes({1.f}), "x.npy");
  refused("{'descr': '<f4', 'descr': '<f4', 'fortran_order': False, 'shape': (1,), }", float_bytes({1.f}), "x.npy");
  refused("", {}, "x.npy");
  refused("{", {}, "x.npy");
  refused(dict_of("<f4", "(1,)") + "}", float_bytes({1.f}), "x.npy");
  // Version 3 and non-zero minor versions are not what this reader understands.
  {
    write_raw_npy(path, dict_of("<f4", "(1,)"), float_bytes({1.f}), 3);
    CHECK_THROWS_AS(read_npy_float<float>(path, h), DataError);
  }
}

TEST_CASE(".npy headers of any valid length, either version, keys in any order, read the right values") {
  TempDir tmp;
  const std::string path = (tmp.path / "ok.npy").string();
  const std::vector<float> v{1.5f, -2.f, 3.25f, 4.f, 5.f, 6.f};
  NpyHeader h;
  // 134 = 0x86 bytes: a length whose low byte has its top bit set (xtensor 0.24's reader
  // sign-extends it and reads the wrong header).
  for (std::size_t len : {std::size_t(0), std::size_t(134), std::size_t(246), std::size_t(4086)}) {
    write_raw_npy(path, dict_of("<f4", "(3, 2)"), float_bytes(v), 1, len);
    INFO("header length " << len);
    CHECK(read_npy_float<float>(path, h) == v);
    CHECK(h.shape == std::vector<std::size_t>{3, 2});
  }
  write_raw_npy(path, dict_of("<f4", "(3, 2)"), float_bytes(v), 2);
  CHECK(read_npy_float<float>(path, h) == v);
  write_raw_npy(path, "{\"shape\": (6,), \"fortran_order\": False, \"descr\": \"<f4\"}", float_bytes(v));
  CHECK(read_npy_float<float>(path, h) == v);
  CHECK(h.shape == std::vector<std::size_t>{6});
  write_raw_npy(path, dict_of("<f4", "(2, 0, 5)"), {});
  CHECK(read_npy_float<float>(path, h).empty());
  write_raw_npy(path, dict_of("<f4", "()"), float_bytes({7.f}));  // a 0-d array holds one value
  CHECK(read_npy_float<float>(path, h) == std::vector<float>{7.f});
}

TEST_CASE("episode lengths that overflow an int64 sum, or exceed the observations, raise DataError before anything grows") {
  TempDir tmp;
  const std::string dir = (tmp.path / "lengths").string();
  tagged({3, 4}).save(dir);
  auto expect = [&](std::vector<std::int64_t> l, const std::string& fragment) {
    write_npy(dir + "/episode_lengths.npy", l.data(), {l.size()});
    INFO(fragment);
    CHECK_THROWS_WITH_AS(TrajectoryDataset<float>::load(dir), doctest::Contains(fragment.c_str()), DataError);
  };
  const std::int64_t q = std::int64_t(1) << 62;  // four of them wrap an int64 sum to 0
  expect({q, q, q, q + 7}, "episode_lengths.npy");
  expect({std::numeric_limits<std::int64_t>::max(), 8}, "episode_lengths.npy");
  expect({8}, "episode_lengths.npy");
  // Zero-width observations are a DataError naming the file (not a ConfigError from the constructor).
  std::vector<float> none;
  write_npy(dir + "/observations.npy", none.data(), {7, 0});
  std::vector<std::int64_t> ok{3, 4};
  write_npy(dir + "/episode_lengths.npy", ok.data(), {2});
  CHECK_THROWS_WITH_AS(TrajectoryDataset<float>::load(dir), doctest::Contains("observations.npy"), DataError);
}

TEST_CASE("select: chosen episodes in the given order, whole, with their actions; out of range is a ShapeError") {
  const auto d = tagged({3, 4, 2, 5});
  const auto s = d.select({3, 0});
  REQUIRE(s.num_episodes() == 2);
  CHECK(s.episode_length(0) == 5);
  CHECK(s.episode_length(1) == 3);
  CHECK(s.observations()(0, 0) == 3000.f);  // episode 3, t = 0
  CHECK(s.observations()(0, 5) == 0.f);     // episode 0, t = 0
  CHECK(s.actions()(0, 4) == 4.f);
  CHECK(d.select({}).num_episodes() == 0);
  CHECK_THROWS_AS(d.select({4}), ShapeError);
  CHECK_THROWS_AS(d.select({-1}), ShapeError);
  CHECK(d.episodes(1, 2).observations() == d.select({1, 2}).observations());
}
