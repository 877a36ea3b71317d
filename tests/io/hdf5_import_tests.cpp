// The HDF5 importers (examples/import: D4RL and robomimic / LIBERO layouts) on small files this
// test writes with the HDF5 C API: episodes end at terminals and timeouts, keys concatenate in
// the order given, frames stay uint8, the result loads as a TrajectoryDataset; and every bad file
// (missing dataset, mismatched lengths, wrong dtype or rank, NaN, bad flags, memory limit, not
// HDF5) is a DataError naming the file and the dataset.
#include <clam/data/trajectory_dataset.hpp>
#include <clam_import/d4rl.hpp>
#include <clam_import/robomimic.hpp>
#include <doctest/doctest.h>

#include <cmath>
#include <fstream>
#include <limits>
#include <string>
#include <vector>

#include "support/temp_dir.hpp"

using namespace clam;
using namespace clam::import;

namespace {

// Writes datasets (creating parent groups) into a new HDF5 file.
class Writer {
 public:
  explicit Writer(const std::string& path) : file_(H5Fcreate(path.c_str(), H5F_ACC_TRUNC, H5P_DEFAULT, H5P_DEFAULT), H5Fclose) {
    REQUIRE(file_.valid());
  }
  template <class T>
  void put(const std::string& name, std::vector<hsize_t> dims, const std::vector<T>& v, hid_t type) {
    groups(name);
    const H5Handle space(H5Screate_simple(static_cast<int>(dims.size()), dims.data(), nullptr), H5Sclose);
    const H5Handle d(H5Dcreate2(file_.get(), name.c_str(), type, space.get(), H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT), H5Dclose);
    REQUIRE(d.valid());
    if (!v.empty()) REQUIRE(H5Dwrite(d.get(), type, H5S_ALL, H5S_ALL, H5P_DEFAULT, v.data()) >= 0);
  }
  void floats(const std::string& name, std::vector<hsize_t> dims, const std::vector<float>& v) { put(name, dims, v, H5T_NATIVE_FLOAT); }
  void doubles(const std::string& name, std::vector<hsize_t> dims, const std::vector<double>& v) { put(name, dims, v, H5T_NATIVE_DOUBLE); }
  void bytes(const std::string& name, std::vector<hsize_t> dims, const std::vector<std::uint8_t>& v) { put(name, dims, v, H5T_NATIVE_UINT8); }
  void ints(const std::string& name, std::vector<hsize_t> dims, const std::vector<std::int32_t>& v) { put(name, dims, v, H5T_NATIVE_INT32); }
  // numpy bool as h5py stores it: an int8 enum {FALSE = 0, TRUE = 1}.
  void bools(const std::string& name, const std::vector<std::int8_t>& v) {
    const H5Handle t(H5Tenum_create(H5T_NATIVE_INT8), H5Tclose);
    const std::int8_t no = 0, yes = 1;
    H5Tenum_insert(t.get(), "FALSE", &no);
    H5Tenum_insert(t.get(), "TRUE", &yes);
    put(name, {v.size()}, v, t.get());
  }
  // A chunked dataset whose chunks are never written: a huge shape in a tiny file.
  void unallocated(const std::string& name, std::vector<hsize_t> dims) {
    groups(name);
    const H5Handle space(H5Screate_simple(static_cast<int>(dims.size()), dims.data(), nullptr), H5Sclose);
    const H5Handle plist(H5Pcreate(H5P_DATASET_CREATE), H5Pclose);
    std::vector<hsize_t> chunk;
    for (auto d : dims) chunk.push_back(std::min<hsize_t>(d, 1024));
    REQUIRE(H5Pset_chunk(plist.get(), static_cast<int>(chunk.size()), chunk.data()) >= 0);
    const H5Handle d(H5Dcreate2(file_.get(), name.c_str(), H5T_NATIVE_FLOAT, space.get(), H5P_DEFAULT, plist.get(), H5P_DEFAULT), H5Dclose);
    REQUIRE(d.valid());
  }
  void strings(const std::string& name, std::size_t n) {
    const H5Handle t(H5Tcopy(H5T_C_S1), H5Tclose);
    H5Tset_size(t.get(), 4);
    put(name, {n}, std::vector<char>(4 * n, 'x'), t.get());
  }

 private:
  void groups(const std::string& name) {
    for (auto slash = name.find('/'); slash != std::string::npos; slash = name.find('/', slash + 1)) {
      const std::string g = name.substr(0, slash);
      if (H5Lexists(file_.get(), g.c_str(), H5P_DEFAULT) <= 0) H5Handle(H5Gcreate2(file_.get(), g.c_str(), H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT), H5Gclose);
    }
  }
  H5Handle file_;
};

std::vector<float> iota(std::size_t n, float scale = 1) {
  std::vector<float> v(n);
  for (std::size_t i = 0; i < n; ++i) v[i] = scale * static_cast<float>(i);
  return v;
}

// A D4RL file of N = 10 steps, obs 3, act 2: a terminal at step 2, a timeout at step 6, and
// three trailing steps without a flag (episodes of 3, 4, 3).
void d4rl_file(const std::string& path, bool with_rewards = true) {
  Writer w(path);
  w.floats("observations", {10, 3}, iota(30));
  w.doubles("actions", {10, 2}, std::vector<double>(20, 0.5));
  if (with_rewards) w.floats("rewards", {10}, iota(10, 0.1f));
  w.bools("terminals", {0, 0, 1, 0, 0, 0, 0, 0, 0, 0});
  w.floats("timeouts", {10}, {0, 0, 0, 0, 0, 0, 1, 0, 0, 0});
}

void expect_error(const std::function<void()>& f, const std::string& what) {
  INFO("expected: " << what);
  try {
    f();
    FAIL("accepted");
  } catch (const DataError& e) {
    const std::string m = e.what();
    INFO("message: " << m);
    CHECK(m.find(what) != std::string::npos);
  }
}

}  // namespace

TEST_CASE("clam-import d4rl: episodes end at terminals and timeouts; the result loads as a data set") {
  test::TempDir dir("clam_hdf5");
  d4rl_file(dir.file("d.hdf5"));
  const ImportedData d = import_d4rl(dir.file("d.hdf5"));
  CHECK(d.episode_lengths == std::vector<std::int64_t>{3, 4, 3});
  CHECK(d.obs_shape == std::vector<std::size_t>{3});
  CHECK(d.observations == iota(30));
  CHECK(d.act_dim == 2);
  CHECK(d.rewards.size() == 10);
  d.write(dir.file("out"));
  const auto ds = TrajectoryDataset<float>::load(dir.file("out"), ActionsOnLoad::required);
  CHECK(ds.num_episodes() == 3);
  CHECK(ds.episode_length(1) == 4);
  CHECK(ds.obs_dim() == 3);
  CHECK(ds.observations()(2, 4) == 14.0f);  // step 4, feature 2
  CHECK(ds.actions()(1, 9) == 0.5f);

  ImportOptions first2;
  first2.max_episodes = 2;
  const ImportedData two = import_d4rl(dir.file("d.hdf5"), first2);
  CHECK(two.episode_lengths == std::vector<std::int64_t>{3, 4});
  CHECK(two.observations.size() == 21);
  CHECK(two.rewards.size() == 7);

  // Without rewards the file still imports, and a stale rewards.npy is removed.
  d4rl_file(dir.file("nr.hdf5"), false);
  import_d4rl(dir.file("nr.hdf5")).write(dir.file("out"));
  CHECK(!std::filesystem::exists(dir.file("out/rewards.npy")));
}

TEST_CASE("clam-import d4rl: bad files are named errors") {
  test::TempDir dir("clam_hdf5_bad");
  const std::string p = dir.file("bad.hdf5");
  auto import = [&] { (void)import_d4rl(p); };
  SUBCASE("not HDF5 / missing") {
    std::ofstream(p) << "not hdf5";
    expect_error(import, "bad.hdf5: not an HDF5 file");
    expect_error([&] { (void)import_d4rl(dir.file("none.hdf5")); }, "none.hdf5: file not found");
  }
  SUBCASE("missing datasets") {
    { Writer w(p); w.floats("actions", {2, 1}, {0, 0}); }
    expect_error(import, "bad.hdf5: missing dataset 'observations'");
    { Writer w(p); w.floats("observations", {2, 1}, {0, 0}); w.floats("terminals", {2}, {0, 1}); }
    expect_error(import, "missing dataset 'actions'");
    { Writer w(p); w.floats("observations", {2, 1}, {0, 0}); w.floats("actions", {2, 1}, {0, 0}); }
    expect_error(import, "missing datasets 'terminals' and 'timeouts'");
  }
  SUBCASE("mismatched lengths") {
    { Writer w(p); w.floats("observations", {3, 1}, {0, 0, 0}); w.floats("actions", {2, 1}, {0, 0}); w.floats("terminals", {3}, {0, 0, 1}); }
    expect_error(import, "dataset 'actions': 2 steps, but 'observations' has 3");
    { Writer w(p); w.floats("observations", {3, 1}, {0, 0, 0}); w.floats("actions", {3, 1}, {0, 0, 0}); w.floats("terminals", {4}, {0, 0, 0, 1}); }
    expect_error(import, "dataset 'terminals': 4 steps, but 'observations' has 3");
    { Writer w(p); w.floats("observations", {3, 1}, {0, 0, 0}); w.floats("actions", {3, 1}, {0, 0, 0}); w.floats("terminals", {3}, {0, 0, 1}); w.floats("rewards", {2}, {0, 0}); }
    expect_error(import, "dataset 'rewards': 2 steps");
  }
  SUBCASE("wrong dtypes and ranks") {
    { Writer w(p); w.ints("observations", {2, 1}, {1, 2}); w.floats("actions", {2, 1}, {0, 0}); w.floats("terminals", {2}, {0, 1}); }
    expect_error(import, "dataset 'observations': has dtype int32, expected floating point");
    { Writer w(p); w.floats("observations", {2, 1}, {0, 0}); w.floats("actions", {2, 1}, {0, 0}); w.strings("terminals", 2); }
    expect_error(import, "dataset 'terminals': has dtype a non-numeric type");
    { Writer w(p); w.floats("observations", {2, 1, 1}, {0, 0}); w.floats("actions", {2, 1}, {0, 0}); w.floats("terminals", {2}, {0, 1}); }
    expect_error(import, "dataset 'observations': shape (2, 1, 1), expected (N, obs_dim)");
    { Writer w(p); w.floats("observations", {2, 1}, {0, 0}); w.floats("actions", {2, 1}, {0, 0}); w.floats("terminals", {2}, {0, 2}); }
    expect_error(import, "dataset 'terminals': value 2.000000 at row 1 (flags must be 0 or 1)");
  }
  SUBCASE("NaN and Inf") {
    const float nan = std::numeric_limits<float>::quiet_NaN(), inf = std::numeric_limits<float>::infinity();
    { Writer w(p); w.floats("observations", {2, 2}, {0, 0, 0, nan}); w.floats("actions", {2, 1}, {0, 0}); w.floats("terminals", {2}, {0, 1}); }
    expect_error(import, "dataset 'observations': non-finite value (NaN or Inf) at row 1, column 1");
    { Writer w(p); w.floats("observations", {2, 2}, {0, 0, 0, 0}); w.floats("actions", {2, 1}, {inf, 0}); w.floats("terminals", {2}, {0, 1}); }
    expect_error(import, "dataset 'actions': non-finite value (NaN or Inf) at row 0");
  }
  SUBCASE("a huge shape in a tiny file stops at the memory limit, before allocating") {
    const hsize_t huge = hsize_t(1) << 32;
    { Writer w(p); w.unallocated("observations", {huge, 64}); w.unallocated("actions", {huge, 1}); w.unallocated("terminals", {huge}); }
    CHECK(std::filesystem::file_size(p) < 100000);
    expect_error(import, "bad.hdf5: 4294967296 steps of 64 observation and 1 action values needs 1138688 MiB, beyond the import's memory limit (8192 MiB");
    ImportOptions small;
    small.max_bytes = 1 << 20;
    { Writer w(p); w.unallocated("observations", {1 << 16, 64}); w.unallocated("actions", {1 << 16, 1}); w.floats("terminals", {1 << 16}, std::vector<float>(1 << 16, 0)); }
    expect_error([&] { (void)import_d4rl(p, small); }, "beyond the import's memory limit");
  }
}

TEST_CASE("clam-import robomimic: demos in numeric order, keys concatenated in the given order, frames as uint8") {
  test::TempDir dir("clam_hdf5_robo");
  const std::string p = dir.file("r.hdf5");
  {
    Writer w(p);
    const std::vector<std::pair<int, hsize_t>> demos{{0, 3}, {10, 2}, {2, 4}};
    float base = 0;
    for (const auto& [i, T] : demos) {
      const std::string g = "data/demo_" + std::to_string(i);
      std::vector<float> a(T * 2), b(T);
      for (hsize_t t = 0; t < T; ++t) {
        a[2 * t] = base + 10 * float(t);
        a[2 * t + 1] = base + 10 * float(t) + 1;
        b[t] = -(base + float(t));
      }
      w.floats(g + "/obs/pos", {T, 2}, a);
      w.floats(g + "/obs/grip", {T}, b);
      w.bytes(g + "/obs/image", {T, 2, 2, 3}, std::vector<std::uint8_t>(T * 12, static_cast<std::uint8_t>(i)));
      w.floats(g + "/actions", {T, 7}, std::vector<float>(T * 7, float(i)));
      w.floats(g + "/rewards", {T}, std::vector<float>(T, 1));
      base += 100;
    }
    w.floats("mask/train", {1}, {0});  // other top-level groups are ignored
  }
  const ImportedData d = import_robomimic(p, {"pos", "grip"});
  CHECK(d.episode_lengths == std::vector<std::int64_t>{3, 4, 2});  // demo_0, demo_2, demo_10
  CHECK(d.obs_shape == std::vector<std::size_t>{3});
  // demo_0 step 1: pos (10, 11), grip -1; demo_2 (written second, base 200) step 0: (200, 201), -200.
  CHECK(std::vector<float>(d.observations.begin() + 3, d.observations.begin() + 6) == std::vector<float>{10, 11, -1});
  CHECK(std::vector<float>(d.observations.begin() + 9, d.observations.begin() + 12) == std::vector<float>{200, 201, -200});
  CHECK(d.actions[3 * 7] == 2.0f);  // the first step of demo_2
  CHECK(d.rewards.size() == 9);
  const ImportedData swapped = import_robomimic(p, {"grip", "pos"});
  CHECK(std::vector<float>(swapped.observations.begin() + 3, swapped.observations.begin() + 6) == std::vector<float>{-1, 10, 11});

  const ImportedData img = import_robomimic(p, {"image"});
  CHECK(img.is_image());
  CHECK(img.obs_shape == std::vector<std::size_t>{2, 2, 3});
  CHECK(img.frames.size() == 9 * 12);
  CHECK(img.frames[3 * 12] == 2);
  img.write(dir.file("frames"));
  const auto ds = TrajectoryDataset<float>::load(dir.file("frames"), ActionsOnLoad::required);
  CHECK(ds.is_image());
  CHECK(ds.frames().bytes()[3 * 12] == 2);  // kept as uint8 (frame 3, demo_2's first); floats u / 255 when gathered
  Mat<float> frame3;
  ds.frames().gather_frames(std::vector<Index>{3}, frame3);
  CHECK(frame3(0, 0) == doctest::Approx(2.0 / 255));

  ImportOptions first;
  first.max_episodes = 1;
  CHECK(import_robomimic(p, {"pos"}, first).episode_lengths == std::vector<std::int64_t>{3});
}

TEST_CASE("clam-import robomimic: bad files are named errors") {
  test::TempDir dir("clam_hdf5_robo_bad");
  const std::string p = dir.file("bad.hdf5");
  auto import = [&](std::vector<std::string> keys) { return [&, keys] { (void)import_robomimic(p, keys); }; };
  auto demo = [](Writer& w, int i, hsize_t T, hsize_t width = 2) {
    const std::string g = "data/demo_" + std::to_string(i);
    w.floats(g + "/obs/pos", {T, width}, std::vector<float>(T * width, 0));
    w.floats(g + "/actions", {T, 3}, std::vector<float>(T * 3, 0));
  };
  { Writer w(p); w.floats("observations", {1, 1}, {0}); }
  expect_error(import({"pos"}), "bad.hdf5: missing group 'data'");
  { Writer w(p); w.floats("data/other", {1}, {0}); }
  expect_error(import({"pos"}), "group 'data' holds no demo_<i> groups");
  { Writer w(p); demo(w, 0, 3); }
  expect_error(import({"pos", "vel"}), "missing dataset 'data/demo_0/obs/vel'");
  expect_error(import({}), "no observation keys given");
  expect_error(import({"pos", "pos"}), "observation key 'pos' given twice");
  { Writer w(p); demo(w, 0, 3); demo(w, 1, 2, 5); }
  expect_error(import({"pos"}), "dataset 'data/demo_1/obs/pos': shape (T, 5) differs from the first demonstration's (T, 2)");
  { Writer w(p); demo(w, 0, 3); w.floats("data/demo_0/obs/vel", {4, 1}, {0, 0, 0, 0}); }
  expect_error(import({"pos", "vel"}), "dataset 'data/demo_0/obs/vel': 4 steps, but 'data/demo_0/actions' has 3");
  { Writer w(p); w.floats("data/demo_0/obs/pos", {3, 2}, std::vector<float>(6, 0)); }
  expect_error(import({"pos"}), "missing dataset 'data/demo_0/actions'");
  { Writer w(p); demo(w, 0, 2); w.bytes("data/demo_0/obs/image", {2, 2, 2, 3}, std::vector<std::uint8_t>(24, 0)); }
  expect_error(import({"pos", "image"}), "an image key cannot be concatenated with other keys");
  { Writer w(p); demo(w, 0, 2); w.floats("data/demo_0/obs/image", {2, 2, 2, 3}, std::vector<float>(24, 0)); }
  expect_error(import({"image"}), "dataset 'data/demo_0/obs/image': image key with dtype float32, expected uint8");
  { Writer w(p); demo(w, 0, 2); w.ints("data/demo_0/obs/count", {2}, {1, 2}); }
  expect_error(import({"count"}), "has dtype int32, expected floating point for a state key");
  { Writer w(p); demo(w, 0, 2); w.floats("data/demo_0/obs/m", {2, 2, 2}, std::vector<float>(8, 0)); }
  expect_error(import({"m"}), "shape (2, 2, 2), expected (T,) or (T, d) state or (T, H, W, C) uint8 frames");
  {
    Writer w(p);
    demo(w, 0, 2);
    w.floats("data/demo_1/obs/pos", {2, 2}, {0, 0, 0, std::numeric_limits<float>::quiet_NaN()});
    w.floats("data/demo_1/actions", {2, 3}, std::vector<float>(6, 0));
  }
  expect_error(import({"pos"}), "dataset 'data/demo_1/obs/pos': non-finite value (NaN or Inf) at row 1, column 1");
}
