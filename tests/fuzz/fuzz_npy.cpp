// Fuzz the .npy reader and the data set loader: mutations of the valid files in
// tests/fixtures/fuzz/npy/ (raw bytes; the header's dictionary text edited, with its length field
// fixed up or not; data cut or extended) must read with values consistent with their header, or
// raise DataError; a data set directory with one mutated file loads or raises DataError.
#include <doctest/doctest.h>

#include "fuzz/targets.hpp"

using namespace clam_fuzz;

namespace {
void write_npy_corpus() {
  const std::string dir = corpus_dir("npy"), set = corpus_dir("dataset");
  const std::vector<float> f{0.5f, -1.f, 2.f, 3.5f, -4.f, 5.f, 6.25f, 7.f, -8.f, 9.f, 10.f, 11.f};
  const std::vector<double> d(f.begin(), f.end());
  const std::vector<std::uint8_t> px{0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 250, 251, 252, 253, 254, 255, 0, 128, 64, 32, 16, 8};
  const std::vector<std::int64_t> l64{2, 1, 3};
  const std::vector<std::int32_t> l32{4, 2};
  clam::write_npy(dir + "/floats_f4.npy", f.data(), {4, 3});
  clam::write_npy(dir + "/floats_f8.npy", d.data(), {6, 2});
  clam::write_npy(dir + "/frames_u1.npy", px.data(), {2, 2, 2, 3});
  clam::write_npy(dir + "/lengths_i8.npy", l64.data(), {3});
  clam::write_npy(dir + "/lengths_i4.npy", l32.data(), {2});
  clam::write_npy(dir + "/scalar_f4.npy", f.data(), {});
  {  // format 2.0 (4-byte header length), keys in another order
    const std::string dict = "{'shape': (3,), 'descr': '<f4', 'fortran_order': False}";
    const std::size_t len = (12 + dict.size() + 1 + 63) / 64 * 64 - 12;
    std::string h = dict + std::string(len - dict.size() - 1, ' ') + "\n";
    std::string out = std::string("\x93NUMPY\x02\x00", 8);
    for (int i = 0; i < 4; ++i) out += char((h.size() >> (8 * i)) & 0xFF);
    out += h;
    out.append(reinterpret_cast<const char*>(f.data()), 12);
    write_file(dir + "/version2_f4.npy", Bytes(out.begin(), out.end()));
  }
  clam::write_npy(set + "/observations.npy", f.data(), {6, 2});
  clam::write_npy(set + "/episode_lengths.npy", l64.data(), {3});
  clam::write_npy(set + "/actions.npy", f.data(), {6, 1});
}

// Splits a .npy file at the end of its header dictionary; returns false when it cannot be parsed.
bool split_header(const Bytes& b, std::size_t& prefix, std::string& dict, std::size_t& data_at) {
  if (b.size() < 10) return false;
  prefix = b[6] == 1 ? 10 : 12;
  if (b.size() < prefix) return false;
  std::size_t len = std::size_t(b[8]) | (std::size_t(b[9]) << 8);
  if (prefix == 12) len |= (std::size_t(b[10]) << 16) | (std::size_t(b[11]) << 24);
  if (prefix + len > b.size()) return false;
  dict.assign(b.begin() + static_cast<std::ptrdiff_t>(prefix), b.begin() + static_cast<std::ptrdiff_t>(prefix + len));
  data_at = prefix + len;
  return true;
}
Bytes join(const Bytes& b, std::size_t prefix, const std::string& dict, std::size_t data_at, bool fix_length) {
  Bytes out(b.begin(), b.begin() + static_cast<std::ptrdiff_t>(prefix));
  if (fix_length)
    for (std::size_t i = 8; i < prefix; ++i) out[i] = static_cast<unsigned char>(dict.size() >> (8 * (i - 8)));
  out.insert(out.end(), dict.begin(), dict.end());
  out.insert(out.end(), b.begin() + static_cast<std::ptrdiff_t>(data_at), b.end());
  return out;
}

Bytes mutate_npy(const Bytes& base, Mutator& m) {
  std::size_t prefix = 0, data_at = 0;
  std::string dict;
  switch (m.below(4)) {
    case 0: return m.mutate(base);
    case 1:  // data cut or extended
      if (m.coin(2)) return Bytes(base.begin(), base.begin() + static_cast<std::ptrdiff_t>(m.below(base.size() + 1)));
      else {
        Bytes b = base;
        b.insert(b.end(), 1 + m.below(64), static_cast<unsigned char>(m.below(256)));
        return b;
      }
    default:
      if (!split_header(base, prefix, dict, data_at)) return m.mutate(base);
      return join(base, prefix, m.mutate_text(dict), data_at, m.below(3) != 0);
  }
}
}  // namespace

TEST_CASE("fuzz corpus: the .npy files and the data set in tests/fixtures/fuzz load") {
  if (write_corpus_requested()) write_npy_corpus();
  ScratchDir tmp("npy_corpus");
  const auto files = corpus("npy", ".npy");
  CHECK(files.size() == 7);
  for (const auto& f : files) {
    INFO(f);
    CHECK(npy_target(read_file(f), tmp.file("x.npy")));
  }
  CHECK(dataset_target(corpus_dir("dataset")));
}

TEST_CASE("fuzz: mutated .npy files read consistently with their header, or raise DataError") {
  std::vector<Bytes> seeds;
  for (const auto& f : corpus("npy", ".npy")) seeds.push_back(read_file(f));
  REQUIRE(!seeds.empty());
  ScratchDir tmp("npy");
  const std::string path = tmp.file("x.npy");
  const std::uint64_t s = seed(20240619);
  Mutator m(s);
  long read = 0, rejected = 0;
  const long n = iterations(2000);
  for (long it = 0; it < n; ++it) {
    const Bytes b = mutate_npy(seeds[m.below(seeds.size())], m);
    try {
      (npy_target(b, path) ? read : rejected)++;
    } catch (const std::exception& e) {
      FAIL("seed " << s << " iteration " << it << ": " << std::string(e.what()));
    }
  }
  MESSAGE(".npy: " << n << " inputs, " << read << " read, " << rejected << " DataErrors");
  CHECK(rejected > 0);
  CHECK(read > 0);
}

TEST_CASE("fuzz: a data set with one mutated file loads with its invariants, or raises DataError") {
  const std::vector<std::string> names = {"observations.npy", "episode_lengths.npy", "actions.npy"};
  std::vector<Bytes> originals;
  for (const auto& f : names) originals.push_back(read_file(corpus_dir("dataset") + "/" + f));
  ScratchDir tmp("dataset");
  for (std::size_t i = 0; i < names.size(); ++i) write_file(tmp.file(names[i]), originals[i]);
  const std::uint64_t s = seed(20240620);
  Mutator m(s);
  long loaded = 0, rejected = 0;
  const long n = iterations(600);
  for (long it = 0; it < n; ++it) {
    const std::size_t which = m.below(names.size());
    write_file(tmp.file(names[which]), mutate_npy(originals[which], m));
    try {
      (dataset_target(tmp.path.string()) ? loaded : rejected)++;
    } catch (const std::exception& e) {
      FAIL("seed " << s << " iteration " << it << " (" << names[which] << "): " << std::string(e.what()));
    }
    write_file(tmp.file(names[which]), originals[which]);
  }
  MESSAGE("data sets: " << n << " inputs, " << loaded << " loaded, " << rejected << " DataErrors");
  CHECK(rejected > 0);
}
