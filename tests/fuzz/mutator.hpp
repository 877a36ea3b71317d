#pragma once
// Seeded, bounded mutation of valid files for the fuzz harnesses (tests/fuzz/*.cpp), in the
// manner of tests/robot/test_decoder_fuzz.cpp. The short run in ctest uses fixed seeds and
// iteration counts; a long run on demand sets
//   CLAM_FUZZ_ITERATIONS=N   iterations per harness (default: each harness's short count)
//   CLAM_FUZZ_SEED=S         a different seed (default: each harness's fixed seed)
// (docs/architecture.md, "Where the tests are").
#include <algorithm>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <random>
#include <string>
#include <unistd.h>
#include <vector>
#include "support/test_data_dir.hpp"

namespace clam_fuzz {

using Bytes = std::vector<unsigned char>;

inline long iterations(long short_run) {
  const char* v = std::getenv("CLAM_FUZZ_ITERATIONS");
  return v && *v ? std::strtol(v, nullptr, 10) : short_run;
}
inline std::uint64_t seed(std::uint64_t fixed) {
  const char* v = std::getenv("CLAM_FUZZ_SEED");
  return v && *v ? std::strtoull(v, nullptr, 10) : fixed;
}

inline Bytes read_file(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  return Bytes((std::istreambuf_iterator<char>(f)), std::istreambuf_iterator<char>());
}
// Unlinks first: rewriting the same file thousands of times would otherwise make ext4 flush it on
// every close (auto_da_alloc).
inline void write_file(const std::string& path, const Bytes& b) {
  ::unlink(path.c_str());
  std::ofstream f(path, std::ios::binary | std::ios::trunc);
  f.write(reinterpret_cast<const char*>(b.data()), static_cast<std::streamsize>(b.size()));
}

// The corpus: every file of tests/fixtures/fuzz/<kind>/ with the given extension, sorted.
inline std::vector<std::string> corpus(const std::string& kind, const std::string& ext) {
  std::vector<std::string> out;
  const std::filesystem::path dir = std::filesystem::path(CLAM_TEST_DATA_DIR) / "fuzz" / kind;
  if (std::filesystem::is_directory(dir))
    for (const auto& e : std::filesystem::directory_iterator(dir))
      if (e.path().extension() == ext) out.push_back(e.path().string());
  std::sort(out.begin(), out.end());
  return out;
}
inline bool write_corpus_requested() {
  const char* v = std::getenv("CLAM_FUZZ_WRITE_CORPUS");
  return v && std::string(v) == "1";
}
inline std::string corpus_dir(const std::string& kind) {
  const auto dir = std::filesystem::path(CLAM_TEST_DATA_DIR) / "fuzz" / kind;
  std::filesystem::create_directories(dir);
  return dir.string();
}

// A scratch directory, removed at the end.
struct ScratchDir {
  std::filesystem::path path;
  explicit ScratchDir(const std::string& tag)
      : path(std::filesystem::temp_directory_path() / ("clam_fuzz_" + tag + "_" + std::to_string(::getpid()))) {
    std::filesystem::remove_all(path);
    std::filesystem::create_directories(path);
  }
  ~ScratchDir() {
    std::error_code ec;
    std::filesystem::remove_all(path, ec);
  }
  std::string file(const std::string& name) const { return (path / name).string(); }
};

class Mutator {
 public:
  explicit Mutator(std::uint64_t seed) : rng_(seed) {}
  std::size_t below(std::size_t n) { return n == 0 ? 0 : std::uniform_int_distribution<std::size_t>(0, n - 1)(rng_); }
  bool coin(int one_in) { return below(static_cast<std::size_t>(one_in)) == 0; }

  // Values that sit on the boundaries size checks care about.
  std::uint64_t interesting_u64() {
    static constexpr std::uint64_t v[] = {0, 1, 2, 7, 8, 255, 256, 65535, 65536, 0x7FFFFFFFull, 0x80000000ull, 0xFFFFFFFFull,
                                          0x100000000ull, 1ull << 24, (1ull << 24) + 1, 1ull << 31, 1ull << 32, 1ull << 60,
                                          1ull << 61, 1ull << 62, 0x7FFFFFFFFFFFFFFFull, 0x8000000000000000ull, ~0ull};
    return v[below(std::size(v))];
  }
  std::string interesting_text() {
    static const char* v[] = {"0", "1", "-1", "2", "16777216", "16777217", "2147483648", "4294967296", "4294967297",
                              "9223372036854775807", "9223372036854775808", "18446744073709551615", "18446744073709551616",
                              "nan", "inf", "-inf", "1e999", "-0", "+1", "", " ", "0x10", "1,", ",", "1,,1", "3.5", "1e3"};
    return v[below(std::size(v))];
  }

  // 1 to 4 byte-level edits of `b`.
  Bytes mutate(Bytes b) {
    const int edits = 1 + static_cast<int>(below(4));
    for (int k = 0; k < edits; ++k) {
      switch (below(b.empty() ? 2 : 8)) {
        case 0: b.insert(b.begin() + static_cast<std::ptrdiff_t>(below(b.size() + 1)), static_cast<unsigned char>(below(256))); break;
        case 1: {  // insert a run of one byte
          const std::size_t n = 1 + below(16);
          b.insert(b.begin() + static_cast<std::ptrdiff_t>(below(b.size() + 1)), n, static_cast<unsigned char>(below(256)));
          break;
        }
        case 2: b[below(b.size())] ^= static_cast<unsigned char>(1u << below(8)); break;
        case 3: b[below(b.size())] = static_cast<unsigned char>(below(256)); break;
        case 4: {  // little-endian interesting integer of 4 or 8 bytes
          const std::uint64_t v = interesting_u64();
          const std::size_t w = coin(2) ? 4 : 8;
          const std::size_t at = below(b.size());
          for (std::size_t i = 0; i < w && at + i < b.size(); ++i) b[at + i] = static_cast<unsigned char>(v >> (8 * i));
          break;
        }
        case 5: {  // erase a range
          const std::size_t at = below(b.size()), n = 1 + below(std::min<std::size_t>(32, b.size() - at));
          b.erase(b.begin() + static_cast<std::ptrdiff_t>(at), b.begin() + static_cast<std::ptrdiff_t>(at + n));
          break;
        }
        case 6: {  // duplicate a range
          const std::size_t at = below(b.size()), n = 1 + below(std::min<std::size_t>(64, b.size() - at));
          const Bytes piece(b.begin() + static_cast<std::ptrdiff_t>(at), b.begin() + static_cast<std::ptrdiff_t>(at + n));
          b.insert(b.begin() + static_cast<std::ptrdiff_t>(below(b.size() + 1)), piece.begin(), piece.end());
          break;
        }
        default: b.resize(below(b.size())); break;  // truncate
      }
    }
    return b;
  }

  // 1 to 3 edits of a text (metadata values, .npy header dictionaries).
  std::string mutate_text(std::string s) {
    static const char alphabet[] = "0123456789,()':{}- +.eE\n\"TrueFalsnaif<|>";
    const int edits = 1 + static_cast<int>(below(3));
    for (int k = 0; k < edits; ++k) {
      switch (below(s.empty() ? 2 : 6)) {
        case 0: s = interesting_text(); break;
        case 1: s.insert(below(s.size() + 1), 1, alphabet[below(sizeof alphabet - 1)]); break;
        case 2: s.erase(below(s.size()), 1); break;
        case 3: s[below(s.size())] = alphabet[below(sizeof alphabet - 1)]; break;
        case 4: {  // a run of digits replaced by an interesting number, or shifted by 2^k (products that wrap)
          std::size_t at = s.find_first_of("0123456789", below(s.size()));
          if (at == std::string::npos) at = s.find_first_of("0123456789");
          if (at == std::string::npos) break;
          const std::size_t end = std::min(s.find_first_not_of("0123456789", at), s.size());
          std::string with = interesting_text();
          if (coin(2) && end - at < 19) {
            static constexpr int shifts[] = {31, 32, 60, 61, 62, 63};
            with = std::to_string(std::stoull(s.substr(at, end - at)) + (1ull << shifts[below(std::size(shifts))]));
          }
          s.replace(at, end - at, with);
          break;
        }
        default: {  // duplicate a piece
          const std::size_t at = below(s.size()), n = 1 + below(std::min<std::size_t>(12, s.size() - at));
          s.insert(below(s.size() + 1), s.substr(at, n));
          break;
        }
      }
    }
    return s;
  }

 private:
  std::mt19937_64 rng_;
};

}  // namespace clam_fuzz
