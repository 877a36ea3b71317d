#pragma once
// Validated .npy reading, and writing via xtensor (xt::dump_npy).
// Reading does not use xt::load_npy: xtensor 0.24 trusts the header (an absurd shape exhausts
// memory), sign-extends a header length whose low byte is >= 0x80 (it then reads the wrong bytes
// as header and data), and its header parser reads past the end of an empty header. read_npy_*
// parse the header strictly here (format versions 1.0 and 2.0, the three keys in any order, each
// once), overflow-check the shape's element and byte counts, require the file to hold exactly those
// bytes after the header, and only then allocate and read them, converting float64 -> float32
// (and int32 -> int64) where the caller asks for the other type. Errors are DataError naming the file.
#include <algorithm>
#include <charconv>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <string>
#include <string_view>
#include <type_traits>
#include <unistd.h>
#include <vector>

#include <xtensor/xadapt.hpp>
#include <xtensor/xnpy.hpp>

#include "../core/checked_size.hpp"
#include "../core/error.hpp"

namespace clam {

struct NpyHeader {
  std::string descr;  // e.g. "<f4"
  bool fortran_order = false;
  std::vector<std::size_t> shape;
  std::size_t word_size = 0;
  std::uint64_t data_offset = 0;  // where the data starts in the file
  // Element count (read_npy_header has checked that it and its byte count fit in 64 bits).
  std::size_t numel() const {
    std::size_t n = 1;
    for (auto d : shape) n *= d;
    return n;
  }
};

namespace detail {
// The header's Python dict literal, e.g. {'descr': '<f4', 'fortran_order': False, 'shape': (3, 2), }
// followed by spaces and a newline. Throws DataError(where + ...) for anything else.
class NpyDictParser {
 public:
  NpyDictParser(std::string_view text, const std::string& where) : s_(text), where_(where) {}

  void parse(NpyHeader& h) {
    bool seen_descr = false, seen_fortran = false, seen_shape = false;
    skip_space();
    expect('{');
    for (;;) {
      skip_space();
      if (peek() == '}') break;
      const std::string key = string_literal();
      skip_space();
      expect(':');
      skip_space();
      if (key == "descr") {
        once(seen_descr, key);
        h.descr = string_literal();
      } else if (key == "fortran_order") {
        once(seen_fortran, key);
        h.fortran_order = boolean();
      } else if (key == "shape") {
        once(seen_shape, key);
        h.shape = tuple();
      } else {
        fail("unexpected key '" + key + "'");
      }
      skip_space();
      if (peek() == ',') {
        ++pos_;
        continue;
      }
      if (peek() != '}') fail("expected ',' or '}'");
    }
    expect('}');
    skip_space();
    if (pos_ != s_.size()) fail("unexpected text after the dictionary");
    if (!seen_descr || !seen_fortran || !seen_shape) fail("the keys 'descr', 'fortran_order' and 'shape' are all required");
  }

 private:
  [[noreturn]] void fail(const std::string& what) const {
    throw DataError(where_ + ": malformed .npy header (" + what + " at byte " + std::to_string(pos_) + ")");
  }
  char peek() const { return pos_ < s_.size() ? s_[pos_] : '\0'; }
  void skip_space() {
    while (pos_ < s_.size() && (s_[pos_] == ' ' || s_[pos_] == '\n' || s_[pos_] == '\t' || s_[pos_] == '\r')) ++pos_;
  }
  void expect(char c) {
    if (peek() != c) fail(std::string("expected '") + c + "'");
    ++pos_;
  }
  void once(bool& seen, const std::string& key) {
    if (seen) fail("key '" + key + "' given twice");
    seen = true;
  }
  std::string string_literal() {
    const char q = peek();
    if (q != '\'' && q != '"') fail("expected a quoted string");
    const std::size_t end = s_.find(q, pos_ + 1);
    if (end == std::string_view::npos) fail("unterminated string");
    std::string out(s_.substr(pos_ + 1, end - pos_ - 1));
    pos_ = end + 1;
    return out;
  }
  bool boolean() {
    for (const auto& [word, value] : {std::pair<std::string_view, bool>{"True", true}, {"False", false}})
      if (s_.substr(pos_, word.size()) == word) {
        pos_ += word.size();
        return value;
      }
    fail("fortran_order must be True or False");
  }
  // (), (n,), (n, m), (n, m,) with decimal non-negative integers.
  std::vector<std::size_t> tuple() {
    std::vector<std::size_t> dims;
    expect('(');
    for (;;) {
      skip_space();
      if (peek() == ')') break;
      std::uint64_t v = 0;
      const auto r = std::from_chars(s_.data() + pos_, s_.data() + s_.size(), v);
      if (r.ec != std::errc() || r.ptr == s_.data() + pos_) fail("a dimension of 'shape' is not a non-negative 64-bit integer");
      pos_ = static_cast<std::size_t>(r.ptr - s_.data());
      if (dims.size() == 32) fail("'shape' has more than 32 dimensions");
      dims.push_back(static_cast<std::size_t>(v));
      skip_space();
      if (peek() == ',') {
        ++pos_;
        continue;
      }
      if (peek() != ')') fail("expected ',' or ')' in 'shape'");
    }
    expect(')');
    return dims;
  }

  std::string_view s_;
  const std::string& where_;
  std::size_t pos_ = 0;
};
}  // namespace detail

inline NpyHeader read_npy_header(const std::string& path) {
  std::ifstream f(path, std::ios::binary | std::ios::ate);
  if (!f) throw DataError(path + ": file not found or unreadable");
  const auto end = f.tellg();
  if (end < 0) throw DataError(path + ": file not found or unreadable");
  const auto file_size = static_cast<std::uint64_t>(end);
  f.seekg(0);
  unsigned char pre[12];
  if (file_size < 10 || !f.read(reinterpret_cast<char*>(pre), 10)) throw DataError(path + ": too short to be a .npy file");
  static const unsigned char magic[6] = {0x93, 'N', 'U', 'M', 'P', 'Y'};
  if (std::memcmp(pre, magic, 6) != 0) throw DataError(path + ": not a .npy file (bad magic)");
  if ((pre[6] != 1 && pre[6] != 2) || pre[7] != 0)
    throw DataError(path + ": unsupported .npy format version " + std::to_string(pre[6]) + "." + std::to_string(pre[7]) +
                    " (this reader knows 1.0 and 2.0)");
  std::uint64_t header_len = std::uint64_t(pre[8]) | (std::uint64_t(pre[9]) << 8), data_start = 10;
  if (pre[6] == 2) {
    if (!f.read(reinterpret_cast<char*>(pre + 10), 2)) throw DataError(path + ": truncated .npy header");
    header_len |= (std::uint64_t(pre[10]) << 16) | (std::uint64_t(pre[11]) << 24);
    data_start = 12;
  }
  data_start += header_len;
  if (data_start > file_size) throw DataError(path + ": truncated .npy header");
  std::string header(header_len, '\0');  // at most the file's size
  if (!f.read(header.data(), static_cast<std::streamsize>(header_len))) throw DataError(path + ": truncated .npy header");
  NpyHeader h;
  h.data_offset = data_start;
  if (header.empty() || header.back() != '\n') throw DataError(path + ": malformed .npy header (it must end with a newline)");
  detail::NpyDictParser(header, path).parse(h);
  // descr: byte order, kind, item size ("<f4", "|u1"); which kinds a reader accepts is its business.
  if (h.descr.size() < 3 || (h.descr[0] != '<' && h.descr[0] != '|'))
    throw DataError(path + ": unsupported dtype '" + h.descr + "' (need little-endian)");
  unsigned word = 0;
  const auto r = std::from_chars(h.descr.data() + 2, h.descr.data() + h.descr.size(), word);
  if (r.ec != std::errc() || r.ptr != h.descr.data() + h.descr.size() || word == 0 || word > 16)
    throw DataError(path + ": unsupported dtype '" + h.descr + "'");
  h.word_size = word;
  std::uint64_t numel = 1, need = 0;
  for (auto d : h.shape)
    if (!checked_mul<std::uint64_t>(numel, d, numel))
      throw DataError(path + ": shape's element count overflows 64 bits (corrupted header)");
  if (!checked_mul<std::uint64_t>(numel, h.word_size, need)) throw DataError(path + ": shape's byte count overflows 64 bits (corrupted header)");
  if (file_size - data_start != need)
    throw DataError(path + ": holds " + std::to_string(file_size - data_start) + " data bytes but shape and dtype '" + h.descr +
                    "' need " + std::to_string(need) + " (truncated or corrupted)");
  if (h.fortran_order && h.shape.size() > 1) throw DataError(path + ": Fortran-ordered arrays are not supported; save with C order");
  return h;
}

inline std::string npy_shape_str(const std::vector<std::size_t>& s) {
  std::string out = "(";
  for (std::size_t i = 0; i < s.size(); ++i) out += (i ? ", " : "") + std::to_string(s[i]);
  return out + (s.size() == 1 ? ",)" : ")");
}

namespace detail {
// Reads the data of `h` from `path` as Disk values converted to Out (the byte count was checked
// against the file's size by read_npy_header, so the allocation is bounded by the file).
template <class Disk, class Out>
void read_npy_data(const std::string& path, const NpyHeader& h, std::vector<Out>& out) {
  static_assert(std::is_trivially_copyable_v<Disk>);
  const std::size_t n = h.numel();
  out.resize(n);
  std::ifstream f(path, std::ios::binary);
  f.seekg(static_cast<std::streamoff>(h.data_offset));
  constexpr std::size_t kBlock = 1 << 16;
  std::vector<Disk> block(std::min(n, kBlock));
  for (std::size_t done = 0; done < n;) {
    const std::size_t k = std::min(kBlock, n - done);
    if (!f.read(reinterpret_cast<char*>(block.data()), static_cast<std::streamsize>(k * sizeof(Disk))))
      throw DataError(path + ": read failed (file changed while reading?)");
    for (std::size_t i = 0; i < k; ++i) out[done + i] = static_cast<Out>(block[i]);
    done += k;
  }
}
}  // namespace detail

// Reads a float array (float32, float64 or uint8 on disk) as T, in C order.
template <class T>
std::vector<T> read_npy_float(const std::string& path, NpyHeader& h) {
  h = read_npy_header(path);
  std::vector<T> out;
  if (h.descr == "<f4")
    detail::read_npy_data<float>(path, h, out);
  else if (h.descr == "<f8")
    detail::read_npy_data<double>(path, h, out);
  else if (h.descr == "|u1" || h.descr == "<u1")
    detail::read_npy_data<std::uint8_t>(path, h, out);
  else
    throw DataError(path + ": dtype '" + h.descr + "' is not float32, float64 or uint8");
  return out;
}

// Reads a uint8 array as bytes (image frames: kept as uint8 in memory, data/frame_store.hpp).
inline std::vector<std::uint8_t> read_npy_u8(const std::string& path, NpyHeader& h) {
  h = read_npy_header(path);
  if (h.descr != "|u1" && h.descr != "<u1") throw DataError(path + ": dtype '" + h.descr + "' is not uint8");
  std::vector<std::uint8_t> out;
  detail::read_npy_data<std::uint8_t>(path, h, out);
  return out;
}

// Reads an integer array (int64 or int32 on disk).
inline std::vector<std::int64_t> read_npy_int(const std::string& path, NpyHeader& h) {
  h = read_npy_header(path);
  std::vector<std::int64_t> out;
  if (h.descr == "<i8")
    detail::read_npy_data<std::int64_t>(path, h, out);
  else if (h.descr == "<i4")
    detail::read_npy_data<std::int32_t>(path, h, out);
  else
    throw DataError(path + ": dtype '" + h.descr + "' is not int64 or int32");
  return out;
}

// Writes `data` (C order) with the given shape via xtensor's .npy writer; atomic (temp file,
// checked write, rename), so a reader never sees a half-written file under `path`.
template <class T>
void write_npy(const std::string& path, const T* data, const std::vector<std::size_t>& shape) {
  std::size_t n = 1;
  for (auto d : shape)
    if (!checked_mul(n, d, n)) throw ShapeError(path + ": shape " + npy_shape_str(shape) + " overflows");
  const std::string tmp = path + ".tmp." + std::to_string(::getpid());
  try {
    std::ofstream f(tmp, std::ios::binary | std::ios::trunc);
    if (!f) throw DataError("cannot create " + tmp);
    xt::detail::dump_npy_stream(f, xt::adapt(data, n, xt::no_ownership(), shape));
    f.close();
    if (!f) throw DataError("write to " + tmp + " failed");
  } catch (const std::exception& e) {
    std::remove(tmp.c_str());
    throw DataError(path + ": cannot write (" + e.what() + ")");
  }
  if (std::rename(tmp.c_str(), path.c_str()) != 0) {
    std::remove(tmp.c_str());
    throw DataError(path + ": cannot rename " + tmp + " into place");
  }
}

}  // namespace clam
