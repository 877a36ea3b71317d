#pragma once
// Crafting hostile checkpoints for tests: an independent reader / writer of the checkpoint byte
// layout (include/clam/io/checkpoint.hpp) that keeps every field as stored, so a test can change
// metadata, shapes, byte counts or tensor data and recompute the checksum, as anyone writing such
// a file by hand could. It does not use clam's own serializer, so a bug there cannot hide here.
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <iterator>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

namespace clam_test {

using Bytes = std::vector<unsigned char>;

inline std::uint64_t fnv1a(const unsigned char* p, std::size_t n) {
  std::uint64_t h = 1469598103934665603ull;
  for (std::size_t i = 0; i < n; ++i) {
    h ^= p[i];
    h *= 1099511628211ull;
  }
  return h;
}

struct CraftedTensor {
  std::string name;
  std::uint8_t dtype = 1;  // DType codes: 1 f32, 2 f64, 3 i64, 4 u8, 5 u64
  std::vector<std::uint64_t> shape;
  std::uint64_t nbytes = 0;  // as stored (a crafted file may disagree with the shape)
  Bytes data;
};

struct CraftedCheckpoint {
  std::uint32_t version = 1;
  std::vector<std::pair<std::string, std::string>> meta;
  std::vector<CraftedTensor> tensors;

  // Parses a well-formed file (the starting point for crafting); throws std::runtime_error otherwise.
  static CraftedCheckpoint parse(const Bytes& b) {
    std::size_t pos = 8;
    auto need = [&](std::size_t n) {
      if (b.size() < 8 || pos + n > b.size() - 8) throw std::runtime_error("CraftedCheckpoint: truncated");
    };
    auto u32 = [&] {
      need(4);
      std::uint32_t v;
      std::memcpy(&v, b.data() + pos, 4);
      pos += 4;
      return v;
    };
    auto u64 = [&] {
      need(8);
      std::uint64_t v;
      std::memcpy(&v, b.data() + pos, 8);
      pos += 8;
      return v;
    };
    auto str = [&] {
      const std::uint32_t n = u32();
      need(n);
      std::string s(reinterpret_cast<const char*>(b.data() + pos), n);
      pos += n;
      return s;
    };
    CraftedCheckpoint c;
    c.version = u32();
    for (std::uint32_t i = 0, n = u32(); i < n; ++i) {
      std::string k = str();
      c.meta.emplace_back(std::move(k), str());
    }
    for (std::uint32_t i = 0, n = u32(); i < n; ++i) {
      CraftedTensor t;
      t.name = str();
      need(2);
      t.dtype = b[pos++];
      const std::uint8_t rank = b[pos++];
      for (int d = 0; d < rank; ++d) t.shape.push_back(u64());
      t.nbytes = u64();
      need(t.nbytes);
      t.data.assign(b.begin() + static_cast<std::ptrdiff_t>(pos), b.begin() + static_cast<std::ptrdiff_t>(pos + t.nbytes));
      pos += t.nbytes;
      c.tensors.push_back(std::move(t));
    }
    return c;
  }
  static CraftedCheckpoint read(const std::string& path) {
    std::ifstream f(path, std::ios::binary);
    return parse(Bytes((std::istreambuf_iterator<char>(f)), std::istreambuf_iterator<char>()));
  }

  // The file's bytes, checksum recomputed.
  Bytes bytes() const {
    Bytes b{'C', 'L', 'A', 'M', 'C', 'K', 'P', 'T'};
    auto raw = [&](const void* p, std::size_t n) {
      const auto* c = static_cast<const unsigned char*>(p);
      b.insert(b.end(), c, c + n);
    };
    auto u32 = [&](std::uint32_t v) { raw(&v, 4); };
    auto u64 = [&](std::uint64_t v) { raw(&v, 8); };
    auto str = [&](const std::string& s) {
      u32(static_cast<std::uint32_t>(s.size()));
      raw(s.data(), s.size());
    };
    u32(version);
    u32(static_cast<std::uint32_t>(meta.size()));
    for (const auto& [k, v] : meta) {
      str(k);
      str(v);
    }
    u32(static_cast<std::uint32_t>(tensors.size()));
    for (const auto& t : tensors) {
      str(t.name);
      b.push_back(t.dtype);
      b.push_back(static_cast<unsigned char>(t.shape.size()));
      for (auto d : t.shape) u64(d);
      u64(t.nbytes);
      raw(t.data.data(), t.data.size());
    }
    u64(fnv1a(b.data(), b.size()));
    return b;
  }
  // Unlinks first: truncating an existing file makes ext4 flush it on close (auto_da_alloc).
  void write(const std::string& path) const {
    const Bytes b = bytes();
    std::remove(path.c_str());
    std::ofstream f(path, std::ios::binary | std::ios::trunc);
    f.write(reinterpret_cast<const char*>(b.data()), static_cast<std::streamsize>(b.size()));
  }

  bool has_meta(const std::string& key) const {
    for (const auto& kv : meta)
      if (kv.first == key) return true;
    return false;
  }
  // Replaces (or adds) one metadata value.
  void set_meta(const std::string& key, const std::string& value) {
    for (auto& kv : meta)
      if (kv.first == key) {
        kv.second = value;
        return;
      }
    meta.emplace_back(key, value);
  }
  CraftedTensor& tensor(const std::string& name) {
    for (auto& t : tensors)
      if (t.name == name) return t;
    throw std::runtime_error("CraftedCheckpoint: no tensor '" + name + "'");
  }
  // Overwrites element i of a float32 tensor.
  void set_f32(const std::string& name, std::size_t i, float v) {
    auto& t = tensor(name);
    if (t.dtype != 1 || (i + 1) * 4 > t.data.size()) throw std::runtime_error("CraftedCheckpoint::set_f32: '" + name + "'");
    std::memcpy(t.data.data() + 4 * i, &v, 4);
  }
};

}  // namespace clam_test
