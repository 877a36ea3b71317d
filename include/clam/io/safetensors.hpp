#pragma once
// The safetensors weight format (PyTorch / Hugging Face): a u64 little-endian header length N,
// N bytes of JSON {"name": {"dtype", "shape", "data_offsets": [begin, end]}, ...,
// "__metadata__": {string: string}}, then the tensors' raw little-endian C-order bytes.
// This header reads and writes the format itself; clam's layouts (column-major matrices,
// PyTorch state_dict names) are mapped onto it in torch_layout.hpp.
//
// Reading is as strict as clam's own checkpoints: the header length is bounded (the format's
// 100 MB) and checked against the file before it is parsed; the JSON (nlohmann-json, so
// <clam/io/safetensors.hpp> needs the clam::safetensors CMake target) must be exactly the
// schema, without duplicate keys; every dtype, shape and offset is checked, sizes are
// overflow-checked, and the tensors must tile the data buffer exactly (no holes, no overlaps, no
// trailing bytes), all before a tensor's bytes are copied. Every failure is a CheckpointError
// naming the file and the field.
#include <algorithm>
#include <cstdint>
#include <cstring>
#include <fstream>
#include <iterator>
#include <map>
#include <set>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include <nlohmann/json.hpp>

#include "../core/error.hpp"
#include "atomic_file.hpp"

namespace clam {

// Element size of a safetensors dtype name, 0 for a name the format does not define.
inline std::size_t safetensors_dtype_size(std::string_view dtype) {
  struct Entry {
    std::string_view name;
    std::size_t size;
  };
  static constexpr Entry kTable[] = {{"BOOL", 1}, {"U8", 1},  {"I8", 1},   {"F8_E5M2", 1}, {"F8_E4M3", 1},
                                     {"I16", 2},  {"U16", 2}, {"F16", 2},  {"BF16", 2},    {"I32", 4},
                                     {"U32", 4},  {"F32", 4}, {"I64", 8},  {"U64", 8},     {"F64", 8}};
  for (const auto& e : kTable)
    if (e.name == dtype) return e.size;
  return 0;
}

struct SafeTensor {
  std::string dtype;                 // "F32", "I64", ...
  std::vector<std::uint64_t> shape;  // C order; {} is a scalar
  std::vector<unsigned char> bytes;  // little endian, C order
};

class SafeTensorsFile {
 public:
  static constexpr std::uint64_t kMaxHeaderBytes = 100'000'000;  // the format's own limit
  static constexpr std::size_t kMaxRank = 8;                      // as clam's checkpoints
  static constexpr const char* kMetadataKey = "__metadata__";

  // ---- building ----
  void set_metadata(const std::string& key, const std::string& value) { meta_[key] = value; }
  void put(const std::string& name, SafeTensor t) {
    if (name.empty() || name == kMetadataKey) throw CheckpointError("SafeTensorsFile::put: invalid tensor name '" + name + "'");
    const std::size_t esize = safetensors_dtype_size(t.dtype);
    if (esize == 0) throw CheckpointError("SafeTensorsFile::put('" + name + "'): unknown dtype '" + t.dtype + "'");
    const std::uint64_t need = checked_nbytes(t.shape, esize, "SafeTensorsFile::put: tensor '" + name + "'");
    if (need != t.bytes.size())
      throw CheckpointError("SafeTensorsFile::put('" + name + "'): " + std::to_string(t.bytes.size()) + " bytes, shape " +
                            shape_str(t.shape) + " of " + t.dtype + " needs " + std::to_string(need));
    tensors_[name] = std::move(t);
  }

  // ---- reading ----
  const std::string& source() const { return source_; }
  const std::map<std::string, std::string>& metadata() const { return meta_; }
  bool has_metadata(const std::string& key) const { return meta_.count(key) != 0; }
  const std::map<std::string, SafeTensor>& tensors() const { return tensors_; }
  bool has(const std::string& name) const { return tensors_.count(name) != 0; }
  const SafeTensor& tensor(const std::string& name) const {
    const auto it = tensors_.find(name);
    if (it == tensors_.end()) throw CheckpointError(where() + ": missing tensor '" + name + "'");
    return it->second;
  }

  // ---- bytes and files ----
  // Tensors in name order; the header is padded with spaces so that the data starts 8-byte aligned.
  std::vector<unsigned char> serialize() const {
    using nlohmann::json;
    json h = json::object();
    if (!meta_.empty()) h[kMetadataKey] = meta_;
    std::uint64_t off = 0;
    for (const auto& [name, t] : tensors_) {
      h[name] = json{{"dtype", t.dtype}, {"shape", t.shape}, {"data_offsets", json::array({off, off + t.bytes.size()})}};
      off += t.bytes.size();
    }
    std::string text;
    try {
      text = h.dump();
    } catch (const json::exception& e) {  // e.g. a metadata value that is not UTF-8
      throw CheckpointError(where() + ": cannot encode the safetensors header (" + e.what() + ")");
    }
    text.append((8 - text.size() % 8) % 8, ' ');
    const std::uint64_t n = text.size();
    std::vector<unsigned char> b(8 + n + off);
    std::memcpy(b.data(), &n, 8);
    std::memcpy(b.data() + 8, text.data(), n);
    std::size_t at = 8 + n;
    for (const auto& [name, t] : tensors_) {
      if (!t.bytes.empty()) std::memcpy(b.data() + at, t.bytes.data(), t.bytes.size());
      at += t.bytes.size();
    }
    return b;
  }
  void write(const std::string& path) const { write_file_atomically<CheckpointError>(path, serialize()); }

  static SafeTensorsFile read(const std::string& path) {
    std::ifstream f(path, std::ios::binary);
    if (!f) throw CheckpointError(path + ": cannot open safetensors file");
    const std::vector<unsigned char> bytes((std::istreambuf_iterator<char>(f)), std::istreambuf_iterator<char>());
    return parse(bytes, path);
  }

  static SafeTensorsFile parse(std::span<const unsigned char> b, const std::string& source = "<memory>") {
    using nlohmann::json;
    auto fail = [&](const std::string& m) -> CheckpointError { return CheckpointError(source + ": " + m); };
    if (b.size() < 8) throw fail("too short to be a safetensors file (" + std::to_string(b.size()) + " bytes)");
    std::uint64_t n;
    std::memcpy(&n, b.data(), 8);
    if (n > kMaxHeaderBytes)
      throw fail("header length " + std::to_string(n) + " exceeds the format's limit of " + std::to_string(kMaxHeaderBytes) + " bytes");
    if (n > b.size() - 8)
      throw fail("header length " + std::to_string(n) + " runs past the end of the file (" + std::to_string(b.size()) + " bytes)");
    const char* text = reinterpret_cast<const char*>(b.data() + 8);
    if (n < 2 || text[0] != '{') throw fail("header is not a JSON object (it must start with '{')");
    // nlohmann-json stops at a NUL byte as if the input ended there; JSON text never holds one.
    if (std::memchr(text, 0, n) != nullptr) throw fail("header is not valid JSON (it holds a NUL byte; padding must be spaces)");
    const json header = parse_header(text, text + n, source);
    if (!header.is_object()) throw fail("header is not a JSON object");

    const std::uint64_t buffer = b.size() - 8 - n;
    SafeTensorsFile st;
    st.source_ = source;
    struct Extent {
      std::uint64_t begin, end;
      const std::string* name;
    };
    std::vector<Extent> extents;  // tensors get their bytes only after the tiling check below
    for (const auto& [name, v] : header.items()) {
      if (name == kMetadataKey) {
        if (!v.is_object()) throw fail("'__metadata__' is not an object of strings");
        for (const auto& [k, s] : v.items()) {
          if (!s.is_string()) throw fail("metadata '" + k + "' is not a string");
          st.meta_[k] = s.get<std::string>();
        }
        continue;
      }
      const std::string what = "tensor '" + name + "'";
      if (name.empty()) throw fail("a tensor has an empty name");
      if (!v.is_object()) throw fail(what + ": entry is not an object");
      for (const auto& [k, unused] : v.items())
        if (k != "dtype" && k != "shape" && k != "data_offsets") throw fail(what + ": unknown field '" + k + "'");
      if (!v.contains("dtype") || !v.contains("shape") || !v.contains("data_offsets"))
        throw fail(what + ": needs the fields dtype, shape and data_offsets");
      const json& dt = v["dtype"];
      if (!dt.is_string()) throw fail(what + ": dtype is not a string");
      SafeTensor t;
      t.dtype = dt.get<std::string>();
      const std::size_t esize = safetensors_dtype_size(t.dtype);
      if (esize == 0) throw fail(what + ": unknown dtype '" + t.dtype + "'");
      const json& shape = v["shape"];
      if (!shape.is_array()) throw fail(what + ": shape is not an array");
      if (shape.size() > kMaxRank) throw fail(what + ": rank " + std::to_string(shape.size()) + " (at most " + std::to_string(kMaxRank) + ")");
      for (const auto& d : shape) {
        if (!d.is_number_unsigned()) throw fail(what + ": shape entry " + d.dump() + " is not a non-negative integer");
        t.shape.push_back(d.get<std::uint64_t>());
      }
      const std::uint64_t nbytes = checked_nbytes(t.shape, esize, source + ": " + what);
      const json& off = v["data_offsets"];
      if (!off.is_array() || off.size() != 2 || !off[0].is_number_unsigned() || !off[1].is_number_unsigned())
        throw fail(what + ": data_offsets is not a pair of non-negative integers");
      const auto begin = off[0].get<std::uint64_t>(), end = off[1].get<std::uint64_t>();
      if (begin > end || end > buffer)
        throw fail(what + ": data_offsets [" + std::to_string(begin) + ", " + std::to_string(end) + "] lie outside the " +
                   std::to_string(buffer) + "-byte data buffer");
      if (end - begin != nbytes)
        throw fail(what + ": data_offsets span " + std::to_string(end - begin) + " bytes but shape " + shape_str(t.shape) + " of " +
                   t.dtype + " needs " + std::to_string(nbytes));
      const auto slot = st.tensors_.emplace(name, std::move(t)).first;
      extents.push_back({begin, end, &slot->first});
    }
    // The tensors must tile [0, buffer) exactly: sorted by offset, each starts where the last ended.
    std::sort(extents.begin(), extents.end(), [](const Extent& x, const Extent& y) {
      return x.begin != y.begin ? x.begin < y.begin : x.end < y.end;
    });
    std::uint64_t at = 0;
    for (const auto& e : extents) {
      if (e.begin != at)
        throw fail("tensor '" + *e.name + "' starts at byte " + std::to_string(e.begin) + " of the data buffer, expected " +
                   std::to_string(at) + (e.begin < at ? " (overlaps the previous tensor)" : " (a gap before it)"));
      at = e.end;
    }
    if (at != buffer) throw fail(std::to_string(buffer - at) + " data bytes after the last tensor");
    const unsigned char* data = b.data() + 8 + n;
    for (const auto& e : extents) st.tensors_[*e.name].bytes.assign(data + e.begin, data + e.end);
    return st;
  }

  static std::string shape_str(const std::vector<std::uint64_t>& s) {
    std::string out = "(";
    for (std::size_t i = 0; i < s.size(); ++i) out += (i ? ", " : "") + std::to_string(s[i]);
    return out + (s.size() == 1 ? ",)" : ")");
  }
  // Bytes of a tensor, refusing shapes whose element count or size does not fit in 2^62.
  static std::uint64_t checked_nbytes(const std::vector<std::uint64_t>& shape, std::size_t esize, const std::string& what) {
    constexpr std::uint64_t kLimit = std::uint64_t(1) << 62;
    std::uint64_t n = esize;
    for (auto d : shape) {
      if (d != 0 && n > kLimit / d) throw CheckpointError(what + ": shape " + shape_str(shape) + " overflows");
      n *= d;
    }
    return n;
  }

 private:
  // JSON with a depth bound (the schema nests 4 levels) and no duplicate keys at any level
  // (nlohmann keeps the last of duplicates silently; the format forbids them).
  static nlohmann::json parse_header(const char* first, const char* last, const std::string& source) {
    using nlohmann::json;
    std::vector<std::set<std::string>> keys;
    const json::parser_callback_t check = [&](int depth, json::parse_event_t ev, json& parsed) {
      if (depth > 3) throw CheckpointError(source + ": header nests deeper than the safetensors schema");
      if (ev == json::parse_event_t::object_start) {
        keys.emplace_back();
      } else if (ev == json::parse_event_t::object_end) {
        keys.pop_back();
      } else if (ev == json::parse_event_t::key) {
        const auto& k = parsed.get_ref<const std::string&>();
        if (!keys.back().insert(k).second) throw CheckpointError(source + ": duplicate key '" + k + "' in the header");
      }
      return true;
    };
    try {
      return json::parse(first, last, check, /*allow_exceptions=*/true, /*ignore_comments=*/false);
    } catch (const json::exception& e) {
      throw CheckpointError(source + ": header is not valid JSON (" + e.what() + ")");
    }
  }
  std::string where() const { return source_.empty() ? std::string("<safetensors>") : source_; }

  std::string source_;
  std::map<std::string, std::string> meta_;
  std::map<std::string, SafeTensor> tensors_;
};

}  // namespace clam
