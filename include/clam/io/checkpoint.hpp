#pragma once
// Versioned binary checkpoints: named tensors (dtype, shape, bytes) plus string metadata,
// protected by a checksum, written atomically (temp file, fsync, rename).
//
// Layout (little endian):
//   "CLAMCKPT" | u32 format_version | u32 n_meta | n_meta x (u32 len, key, u32 len, value)
//   | u32 n_tensors | n_tensors x (u32 len, name, u8 dtype, u8 rank, rank x u64 dim, u64 nbytes, bytes)
//   | u64 FNV-1a checksum of every byte before it
// Reading validates every count and size against the bytes left before it allocates, so a
// truncated or corrupted file always ends in CheckpointError, never in a crash.
#include <bit>
#include <cerrno>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <fcntl.h>
#include <fstream>
#include <map>
#include <span>
#include <string>
#include <type_traits>
#include <unistd.h>
#include <vector>

#include "../core/checked_size.hpp"
#include "atomic_file.hpp"
#include "../core/error.hpp"
#include "../core/network.hpp"
#include "../core/parameters.hpp"

namespace clam {

static_assert(std::endian::native == std::endian::little, "clam checkpoints assume a little-endian machine");

enum class DType : std::uint8_t { f32 = 1, f64 = 2, i64 = 3, u8 = 4, u64 = 5 };

template <class T>
constexpr DType dtype_of() {
  if constexpr (std::is_same_v<T, float>) return DType::f32;
  else if constexpr (std::is_same_v<T, double>) return DType::f64;
  else if constexpr (std::is_same_v<T, std::int64_t>) return DType::i64;
  else if constexpr (std::is_same_v<T, std::uint8_t>) return DType::u8;
  else if constexpr (std::is_same_v<T, std::uint64_t>) return DType::u64;
  else static_assert(sizeof(T) == 0, "unsupported checkpoint dtype");
}
inline std::size_t dtype_size(DType d) {
  switch (d) {
    case DType::f32: return 4;
    case DType::f64: return 8;
    case DType::i64: return 8;
    case DType::u8: return 1;
    case DType::u64: return 8;
  }
  return 0;
}
inline const char* dtype_name(DType d) {
  switch (d) {
    case DType::f32: return "float32";
    case DType::f64: return "float64";
    case DType::i64: return "int64";
    case DType::u8: return "uint8";
    case DType::u64: return "uint64";
  }
  return "unknown";
}

struct TensorRecord {
  DType dtype = DType::f32;
  std::vector<std::uint64_t> shape;
  std::vector<unsigned char> bytes;
  // Element count; a shape whose count overflows 64 bits is a ShapeError (parse() refuses such
  // files before a record exists, so this fires only for shapes built in code).
  std::uint64_t numel() const {
    std::uint64_t n = 1;
    for (auto d : shape)
      if (!checked_mul(n, d, n)) throw ShapeError("tensor shape " + shape_text() + " has more elements than 64 bits count");
    return n;
  }
  std::string shape_text() const {
    std::string out = "(";
    for (std::size_t i = 0; i < shape.size(); ++i) out += (i ? ", " : "") + std::to_string(shape[i]);
    return out + ")";
  }
};

class Checkpoint {
 public:
  static constexpr std::uint32_t kFormatVersion = 1;
  static constexpr char kMagic[8] = {'C', 'L', 'A', 'M', 'C', 'K', 'P', 'T'};

  // ---- building ----
  void set_meta(const std::string& key, const std::string& value) { meta_[key] = value; }
  template <class T>
  void put(const std::string& name, const T* data, std::vector<std::uint64_t> shape) {
    TensorRecord r;
    r.dtype = dtype_of<T>();
    r.shape = std::move(shape);
    std::uint64_t nbytes = 0;
    if (!checked_mul<std::uint64_t>(r.numel(), sizeof(T), nbytes))
      throw ShapeError("Checkpoint::put('" + name + "'): shape " + r.shape_text() + " overflows a byte count");
    r.bytes.resize(nbytes);
    if (!r.bytes.empty()) std::memcpy(r.bytes.data(), data, r.bytes.size());
    tensors_[name] = std::move(r);
  }
  template <class T>
  void put_scalar(const std::string& name, T v) {
    put(name, &v, {1});
  }

  // ---- reading ----
  const std::string& source() const { return source_; }
  bool has(const std::string& name) const { return tensors_.count(name) != 0; }
  const std::map<std::string, TensorRecord>& tensors() const { return tensors_; }
  const std::map<std::string, std::string>& meta() const { return meta_; }
  bool has_meta(const std::string& key) const { return meta_.count(key) != 0; }
  const std::string& meta(const std::string& key) const {
    auto it = meta_.find(key);
    if (it == meta_.end()) throw CheckpointError(where() + ": missing metadata '" + key + "'");
    return it->second;
  }
  const TensorRecord& record(const std::string& name) const {
    auto it = tensors_.find(name);
    if (it == tensors_.end()) throw CheckpointError(where() + ": missing tensor '" + name + "'");
    return it->second;
  }
  // The record `name` after checking its dtype and shape (CheckpointError naming both): check
  // before allocating a destination whose size came from elsewhere in the file.
  template <class T>
  const TensorRecord& expect(const std::string& name, const std::vector<std::uint64_t>& expect_shape) const {
    const auto& r = record(name);
    if (r.dtype != dtype_of<T>())
      throw CheckpointError(where() + ": tensor '" + name + "' has dtype " + dtype_name(r.dtype) + ", expected " +
                            dtype_name(dtype_of<T>()));
    if (r.shape != expect_shape)
      throw CheckpointError(where() + ": tensor '" + name + "' has shape " + shape_str(r.shape) + ", expected " +
                            shape_str(expect_shape));
    return r;
  }
  // Validated copy into `out` (exact dtype and element count).
  template <class T>
  void get(const std::string& name, std::span<T> out, const std::vector<std::uint64_t>& expect_shape) const {
    const auto& r = expect<T>(name, expect_shape);
    if (r.bytes.size() != out.size_bytes())  // the caller's buffer disagrees with the shape it asked for
      throw ShapeError("Checkpoint::get('" + name + "'): destination holds " + std::to_string(out.size()) + " elements, shape " +
                       shape_str(expect_shape) + " has " + std::to_string(r.bytes.size() / sizeof(T)));
    if (!r.bytes.empty()) std::memcpy(out.data(), r.bytes.data(), r.bytes.size());  // an empty span may hold nullptr
  }
  template <class T>
  T get_scalar(const std::string& name) const {
    T v{};
    get<T>(name, std::span<T>(&v, 1), {1});
    return v;
  }

  // ---- files ----
  std::vector<unsigned char> serialize() const {
    std::vector<unsigned char> b(std::begin(kMagic), std::end(kMagic));
    put_u32(b, kFormatVersion);
    put_u32(b, static_cast<std::uint32_t>(meta_.size()));
    for (const auto& [k, v] : meta_) {
      put_str(b, k);
      put_str(b, v);
    }
    put_u32(b, static_cast<std::uint32_t>(tensors_.size()));
    for (const auto& [name, r] : tensors_) {
      put_str(b, name);
      b.push_back(static_cast<unsigned char>(r.dtype));
      b.push_back(static_cast<unsigned char>(r.shape.size()));
      for (auto d : r.shape) put_u64(b, d);
      put_u64(b, r.bytes.size());
      b.insert(b.end(), r.bytes.begin(), r.bytes.end());
    }
    put_u64(b, fnv1a(b.data(), b.size()));
    return b;
  }

  // Atomic: a crash at any point leaves either the old file or the new one, never a mix.
  void write(const std::string& path) const { write_file_atomically<CheckpointError>(path, serialize()); }

  static Checkpoint read(const std::string& path) {
    std::ifstream f(path, std::ios::binary);
    if (!f) throw CheckpointError(path + ": cannot open checkpoint file");
    std::vector<unsigned char> bytes((std::istreambuf_iterator<char>(f)), std::istreambuf_iterator<char>());
    return parse(bytes, path);
  }

  static Checkpoint parse(std::span<const unsigned char> b, const std::string& source = "<memory>") {
    Checkpoint c;
    c.source_ = source;
    Reader r{b, 0, source};
    if (b.size() < 8 + 4 + 8) throw CheckpointError(source + ": file too short to be a checkpoint (" + std::to_string(b.size()) + " bytes)");
    if (std::memcmp(b.data(), kMagic, 8) != 0) throw CheckpointError(source + ": not a clam checkpoint (bad magic)");
    const std::uint64_t stored = read_u64_at(b, b.size() - 8);
    if (stored != fnv1a(b.data(), b.size() - 8)) throw CheckpointError(source + ": checksum mismatch (file corrupted or truncated)");
    r.end = b.size() - 8;
    r.pos = 8;
    const std::uint32_t version = r.u32("format version");
    if (version != kFormatVersion)
      throw CheckpointError(source + ": unsupported checkpoint format version " + std::to_string(version) + " (this build reads " +
                            std::to_string(kFormatVersion) + ")");
    const std::uint32_t n_meta = r.u32("metadata count");
    for (std::uint32_t i = 0; i < n_meta; ++i) {
      std::string k = r.str("metadata key");
      c.meta_[k] = r.str("metadata value of '" + k + "'");
    }
    const std::uint32_t n_t = r.u32("tensor count");
    for (std::uint32_t i = 0; i < n_t; ++i) {
      const std::string name = r.str("tensor name");
      TensorRecord t;
      const auto dt = r.u8("dtype of '" + name + "'");
      if (dt < 1 || dt > 5) throw CheckpointError(source + ": tensor '" + name + "' has unknown dtype code " + std::to_string(dt));
      t.dtype = static_cast<DType>(dt);
      const auto rank = r.u8("rank of '" + name + "'");
      if (rank > 8) throw CheckpointError(source + ": tensor '" + name + "' has rank " + std::to_string(rank) + " (at most 8)");
      std::uint64_t numel = 1;
      for (int d = 0; d < rank; ++d) {
        const std::uint64_t dim = r.u64("shape of '" + name + "'");
        // At most 2^60 elements, so numel * dtype_size (<= 8) below cannot wrap around.
        if (dim != 0 && numel > (std::uint64_t(1) << 60) / dim) throw CheckpointError(source + ": tensor '" + name + "' shape overflows");
        numel *= dim;
        t.shape.push_back(dim);
      }
      const std::uint64_t nbytes = r.u64("byte count of '" + name + "'");
      if (nbytes != numel * dtype_size(t.dtype))
        throw CheckpointError(source + ": tensor '" + name + "' holds " + std::to_string(nbytes) + " bytes but shape " +
                              shape_str(t.shape) + " needs " + std::to_string(numel * dtype_size(t.dtype)));
      r.need(nbytes, "data of '" + name + "'");
      t.bytes.assign(b.begin() + static_cast<std::ptrdiff_t>(r.pos), b.begin() + static_cast<std::ptrdiff_t>(r.pos + nbytes));
      r.pos += nbytes;
      if (c.tensors_.count(name)) throw CheckpointError(source + ": duplicate tensor '" + name + "'");
      c.tensors_[name] = std::move(t);
    }
    if (r.pos != r.end) throw CheckpointError(source + ": " + std::to_string(r.end - r.pos) + " trailing bytes after the last tensor");
    return c;
  }

  static std::string shape_str(const std::vector<std::uint64_t>& s) {
    std::string out = "(";
    for (std::size_t i = 0; i < s.size(); ++i) out += (i ? ", " : "") + std::to_string(s[i]);
    return out + ")";
  }

 private:
  struct Reader {
    std::span<const unsigned char> b;
    std::size_t pos;
    std::string source;
    std::size_t end = 0;
    void need(std::uint64_t n, const std::string& what) const {
      if (n > end - pos) throw CheckpointError(source + ": truncated while reading " + what);
    }
    std::uint8_t u8(const std::string& what) {
      need(1, what);
      return b[pos++];
    }
    std::uint32_t u32(const std::string& what) {
      need(4, what);
      std::uint32_t v;
      std::memcpy(&v, b.data() + pos, 4);
      pos += 4;
      return v;
    }
    std::uint64_t u64(const std::string& what) {
      need(8, what);
      std::uint64_t v;
      std::memcpy(&v, b.data() + pos, 8);
      pos += 8;
      return v;
    }
    std::string str(const std::string& what) {
      const std::uint32_t n = u32(what + " length");
      need(n, what);
      std::string s(reinterpret_cast<const char*>(b.data() + pos), n);
      pos += n;
      return s;
    }
  };
  std::string where() const { return source_.empty() ? std::string("<checkpoint>") : source_; }
  static void put_u32(std::vector<unsigned char>& b, std::uint32_t v) {
    unsigned char t[4];
    std::memcpy(t, &v, 4);
    b.insert(b.end(), t, t + 4);
  }
  static void put_u64(std::vector<unsigned char>& b, std::uint64_t v) {
    unsigned char t[8];
    std::memcpy(t, &v, 8);
    b.insert(b.end(), t, t + 8);
  }
  static void put_str(std::vector<unsigned char>& b, const std::string& s) {
    put_u32(b, static_cast<std::uint32_t>(s.size()));
    b.insert(b.end(), s.begin(), s.end());
  }
  static std::uint64_t read_u64_at(std::span<const unsigned char> b, std::size_t at) {
    std::uint64_t v;
    std::memcpy(&v, b.data() + at, 8);
    return v;
  }
  static std::uint64_t fnv1a(const unsigned char* p, std::size_t n) {
    std::uint64_t h = 1469598103934665603ull;
    for (std::size_t i = 0; i < n; ++i) {
      h ^= p[i];
      h *= 1099511628211ull;
    }
    return h;
  }

  std::string source_;
  std::map<std::string, std::string> meta_;
  std::map<std::string, TensorRecord> tensors_;
};

// Stores every parameter of `params` as "<prefix><name>" with shape (rows, cols).
template <class T>
void save_parameters(Checkpoint& ck, const std::string& prefix, const ParameterSet<T>& params) {
  for (const auto& e : params.entries())
    ck.put<T>(prefix + e.name, params.values() + e.offset, {static_cast<std::uint64_t>(e.rows), static_cast<std::uint64_t>(e.cols)});
}

// Index of the first NaN or Inf among a float tensor's values, or -1 (other dtypes: -1).
inline std::int64_t first_non_finite(const TensorRecord& r) {
  auto scan = [&](auto zero) -> std::int64_t {
    using V = decltype(zero);
    const std::size_t n = r.bytes.size() / sizeof(V);
    for (std::size_t i = 0; i < n; ++i) {
      V v;
      std::memcpy(&v, r.bytes.data() + i * sizeof(V), sizeof(V));
      if (!std::isfinite(v)) return static_cast<std::int64_t>(i);
    }
    return -1;
  };
  if (r.dtype == DType::f32) return scan(0.0f);
  if (r.dtype == DType::f64) return scan(0.0);
  return -1;
}
// Throws CheckpointError naming tensor `name` when it holds a NaN or Inf.
inline void require_finite(const Checkpoint& ck, const std::string& name) {
  const std::int64_t i = first_non_finite(ck.record(name));
  if (i >= 0)
    throw CheckpointError(ck.source() + ": tensor '" + name + "' holds a non-finite value (NaN or Inf) at flat index " + std::to_string(i));
}

// Checks that the checkpoint holds "<prefix><name>" for every entry, with the entry's dtype and
// shape and only finite values (CheckpointError naming the tensor otherwise).
template <class T>
void check_parameters(const Checkpoint& ck, const std::string& prefix, const std::vector<typename ParameterSet<T>::Entry>& entries) {
  for (const auto& e : entries) {
    const std::string name = prefix + e.name;
    const auto& r = ck.record(name);
    const std::vector<std::uint64_t> want{static_cast<std::uint64_t>(e.rows), static_cast<std::uint64_t>(e.cols)};
    if (r.dtype != dtype_of<T>())
      throw CheckpointError(ck.source() + ": tensor '" + name + "' has dtype " + dtype_name(r.dtype) + ", model expects " +
                            dtype_name(dtype_of<T>()));
    if (r.shape != want)
      throw CheckpointError(ck.source() + ": tensor '" + name + "' has shape " + Checkpoint::shape_str(r.shape) + ", model expects " +
                            Checkpoint::shape_str(want));
    require_finite(ck, name);
  }
}

// Loads every parameter; validates all names, dtypes, shapes and values before copying anything,
// so a mismatched checkpoint leaves the model untouched.
template <class T>
void load_parameters(const Checkpoint& ck, const std::string& prefix, ParameterSet<T>& params) {
  check_parameters<T>(ck, prefix, params.entries());
  for (const auto& e : params.entries()) {
    const auto& r = ck.record(prefix + e.name);
    std::memcpy(params.values() + e.offset, r.bytes.data(), r.bytes.size());
  }
}

// Checks the stored tensors "<prefix>*" against the layout a network of configuration `cfg`
// would have, without allocating its parameters: call it before building a network whose
// configuration came from the same file, so the file bounds what gets allocated. Errors are
// CheckpointError naming the file and the tensor (or `prefix` for a configuration its layers
// refuse).
template <class Net>
void check_network(const Checkpoint& ck, const std::string& prefix, const typename Net::Config& cfg) {
  try {
    using Set = ParameterSet<typename Net::Scalar>;
    Net layout_only(cfg);  // layers hold shapes only until a ParameterSet binds them
    check_parameters<typename Net::Scalar>(ck, prefix, Set::layout(layout_only));
    if constexpr (HasBuffers<Net>)  // buffers are stored under the same prefix (save_network)
      check_parameters<typename Net::Scalar>(ck, prefix, Set::layout_visited([&](auto&& v) { layout_only.visit_buffers(v); }));
  } catch (const CheckpointError&) {
    throw;
  } catch (const Error& e) {
    throw CheckpointError(ck.source() + ": network '" + prefix + "' cannot be built from its stored configuration (" + e.what() + ")");
  }
}

// A Network's state: its parameters and its buffers (non-trainable state such as a VQ codebook
// updated by EMA), both as "<prefix><name>", so a module that moves a tensor between the two keeps
// its checkpoint names.
template <class Net>
void save_network(Checkpoint& ck, const std::string& prefix, const Network<Net>& net) {
  save_parameters(ck, prefix, net.params());
  save_parameters(ck, prefix, net.buffers());
}
// Loads both into an existing network; every tensor of both sets is validated before `net`
// changes, so a mismatched checkpoint leaves it as it was.
template <class Net>
void load_network(const Checkpoint& ck, const std::string& prefix, Network<Net>& net) {
  check_parameters<typename Net::Scalar>(ck, prefix, net.params().entries());
  check_parameters<typename Net::Scalar>(ck, prefix, net.buffers().entries());
  load_parameters(ck, prefix, net.params());
  load_parameters(ck, prefix, net.buffers());
}

// A network of configuration `cfg` (read from `ck`) with its parameters "<prefix>*" loaded,
// checked by check_network first.
template <class Net>
Network<Net> load_network(const Checkpoint& ck, const std::string& prefix, const typename Net::Config& cfg) {
  check_network<Net>(ck, prefix, cfg);
  Network<Net> net(cfg);
  load_parameters(ck, prefix, net.params());
  load_parameters(ck, prefix, net.buffers());
  return net;
}

}  // namespace clam
