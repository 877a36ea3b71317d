#pragma once
// clam checkpoints and parameter sets as safetensors in PyTorch's layout, both ways
// (docs/weights.md). The rules:
//  - names: clam's parameter names already are PyTorch state_dict names (an Mlp's "0.weight",
//    "2.bias", ... are those of an nn.Sequential(Linear, LeakyReLU, Linear, ...)); a checkpoint's
//    tensors keep their full names ("policy.0.weight", "obs_norm.mean").
//  - matrices: clam keeps a (rows, cols) parameter column-major (Eigen), safetensors and PyTorch
//    keep C order: the elements are transposed and the shape kept, so a Linear weight is
//    (out, in) on both sides.
//  - column vectors: a clam (n, 1) parameter (a Linear bias, a LayerNorm weight) is PyTorch's
//    (n,). to_safetensors lists their names in the metadata key "clam.column_vectors" (a JSON
//    array) so that checkpoint_from_safetensors restores (n, 1) exactly; files from PyTorch lack
//    the list, and load_parameters takes (n,) for an (n, 1) parameter directly.
//  - dtypes: float32 / float64 / int64 / uint8 / uint64 are F32 / F64 / I64 / U8 / U64. Reading,
//    F16 and BF16 are widened to float (lossless); any other dtype is refused by name.
//  - other ranks are copied as they are. A clam Embedding table is (dim, num): PyTorch's
//    nn.Embedding weight is its transpose (num, dim).
#include <bit>
#include <cmath>
#include <optional>
#include <set>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "../core/parameters.hpp"
#include "checkpoint.hpp"
#include "safetensors.hpp"

namespace clam {

inline constexpr const char* kColumnVectorsKey = "clam.column_vectors";

inline const char* safetensors_dtype_of(DType d) {
  switch (d) {
    case DType::f32: return "F32";
    case DType::f64: return "F64";
    case DType::i64: return "I64";
    case DType::u8: return "U8";
    case DType::u64: return "U64";
  }
  return "";
}
inline std::optional<DType> clam_dtype_of(const std::string& safetensors_dtype) {
  for (DType d : {DType::f32, DType::f64, DType::i64, DType::u8, DType::u64})
    if (safetensors_dtype == safetensors_dtype_of(d)) return d;
  return std::nullopt;
}

namespace detail {
// Row-major (a, b) elements of `esize` bytes -> row-major (b, a). Column-major (r, c) is
// row-major (c, r), so this maps either layout onto the other.
inline std::vector<unsigned char> transpose_elements(const unsigned char* src, std::uint64_t a, std::uint64_t b, std::size_t esize) {
  std::vector<unsigned char> out(a * b * esize);
  for (std::uint64_t i = 0; i < a; ++i)
    for (std::uint64_t j = 0; j < b; ++j) std::memcpy(out.data() + (j * a + i) * esize, src + (i * b + j) * esize, esize);
  return out;
}

inline float half_to_float(std::uint16_t h) {
  const std::uint32_t sign = std::uint32_t(h >> 15) << 31, exp = (h >> 10) & 0x1F, mant = h & 0x3FF;
  if (exp == 0) {  // zero or subnormal: mant * 2^-24
    const float v = std::ldexp(static_cast<float>(mant), -24);
    return sign ? -v : v;
  }
  if (exp == 31) return std::bit_cast<float>(sign | 0x7F800000u | (mant << 13));  // inf / NaN
  return std::bit_cast<float>(sign | ((exp - 15 + 127) << 23) | (mant << 13));
}
inline float bfloat16_to_float(std::uint16_t h) { return std::bit_cast<float>(std::uint32_t(h) << 16); }

// The tensor's elements as T (C order), when its dtype converts to T without loss; else nullopt.
template <class T>
std::optional<std::vector<T>> float_values(const SafeTensor& t) {
  const std::size_t n = t.bytes.size() / std::max<std::size_t>(1, safetensors_dtype_size(t.dtype));
  std::vector<T> out(n);
  auto each = [&](auto decode, std::size_t esize) {
    for (std::size_t i = 0; i < n; ++i) out[i] = static_cast<T>(decode(t.bytes.data() + i * esize));
  };
  auto load = [](const unsigned char* p, auto v) {
    std::memcpy(&v, p, sizeof v);
    return v;
  };
  if (t.dtype == "F32" && sizeof(T) >= 4) each([&](const unsigned char* p) { return load(p, float{}); }, 4);
  else if (t.dtype == "F64" && sizeof(T) == 8) each([&](const unsigned char* p) { return load(p, double{}); }, 8);
  else if (t.dtype == "F16") each([&](const unsigned char* p) { return half_to_float(load(p, std::uint16_t{})); }, 2);
  else if (t.dtype == "BF16") each([&](const unsigned char* p) { return bfloat16_to_float(load(p, std::uint16_t{})); }, 2);
  else return std::nullopt;
  return out;
}

inline void put_bytes(Checkpoint& ck, const std::string& name, DType d, std::vector<std::uint64_t> shape, const std::vector<unsigned char>& b) {
  switch (d) {
    case DType::f32: ck.put<float>(name, reinterpret_cast<const float*>(b.data()), std::move(shape)); break;
    case DType::f64: ck.put<double>(name, reinterpret_cast<const double*>(b.data()), std::move(shape)); break;
    case DType::i64: ck.put<std::int64_t>(name, reinterpret_cast<const std::int64_t*>(b.data()), std::move(shape)); break;
    case DType::u8: ck.put<std::uint8_t>(name, b.data(), std::move(shape)); break;
    case DType::u64: ck.put<std::uint64_t>(name, reinterpret_cast<const std::uint64_t*>(b.data()), std::move(shape)); break;
  }
}

// The names listed under "clam.column_vectors"; each must be a rank-1 tensor of the file.
inline std::set<std::string> column_vectors(const SafeTensorsFile& st) {
  std::set<std::string> out;
  const auto it = st.metadata().find(kColumnVectorsKey);
  if (it == st.metadata().end()) return out;
  const std::string where = st.source() + ": metadata '" + kColumnVectorsKey + "'";
  nlohmann::json list;
  try {
    list = nlohmann::json::parse(it->second);
  } catch (const nlohmann::json::exception& e) {
    throw CheckpointError(where + " is not valid JSON (" + e.what() + ")");
  }
  if (!list.is_array()) throw CheckpointError(where + " is not a JSON array of tensor names");
  for (const auto& v : list) {
    if (!v.is_string()) throw CheckpointError(where + " holds " + v.dump() + ", not a tensor name");
    const std::string& name = v.get_ref<const std::string&>();
    if (!st.has(name)) throw CheckpointError(where + " names '" + name + "', which the file does not hold");
    if (st.tensor(name).shape.size() != 1)
      throw CheckpointError(where + " names '" + name + "', of shape " + SafeTensorsFile::shape_str(st.tensor(name).shape) +
                            " (a column vector is stored with rank 1)");
    out.insert(name);
  }
  return out;
}
}  // namespace detail

// Every tensor and metadata entry of `ck`, in PyTorch's layout (see the top of this header).
inline SafeTensorsFile to_safetensors(const Checkpoint& ck) {
  SafeTensorsFile st;
  nlohmann::json columns = nlohmann::json::array();
  for (const auto& [k, v] : ck.meta()) {
    if (k == kColumnVectorsKey) throw CheckpointError(ck.source() + ": metadata key '" + k + "' is reserved for the safetensors layout");
    st.set_metadata(k, v);
  }
  for (const auto& [name, r] : ck.tensors()) {
    SafeTensor t;
    t.dtype = safetensors_dtype_of(r.dtype);
    t.shape = r.shape;
    if (r.shape.size() == 2 && r.shape[1] == 1) {
      t.shape = {r.shape[0]};
      t.bytes = r.bytes;
      columns.push_back(name);
    } else if (r.shape.size() == 2) {
      t.bytes = detail::transpose_elements(r.bytes.data(), r.shape[1], r.shape[0], dtype_size(r.dtype));
    } else {
      t.bytes = r.bytes;
    }
    st.put(name, std::move(t));
  }
  if (!columns.empty()) st.set_metadata(kColumnVectorsKey, columns.dump());
  return st;
}

// The inverse of to_safetensors: a checkpoint whose bytes are those of the original.
inline Checkpoint checkpoint_from_safetensors(const SafeTensorsFile& st) {
  const auto columns = detail::column_vectors(st);
  Checkpoint ck;
  for (const auto& [k, v] : st.metadata())
    if (k != kColumnVectorsKey) ck.set_meta(k, v);
  for (const auto& [name, t] : st.tensors()) {
    const SafeTensor* src = &t;
    SafeTensor widened;
    if (t.dtype == "F16" || t.dtype == "BF16") {
      const auto v = *detail::float_values<float>(t);
      widened = SafeTensor{"F32", t.shape, std::vector<unsigned char>(v.size() * 4)};
      if (!v.empty()) std::memcpy(widened.bytes.data(), v.data(), widened.bytes.size());
      src = &widened;
    }
    const auto d = clam_dtype_of(src->dtype);
    if (!d)
      throw CheckpointError(st.source() + ": tensor '" + name + "' has dtype " + t.dtype +
                            ", which clam does not store (F32, F64, I64, U8, U64; F16 and BF16 are widened to F32)");
    if (columns.count(name)) {
      detail::put_bytes(ck, name, *d, {src->shape[0], 1}, src->bytes);
    } else if (src->shape.size() == 2) {
      detail::put_bytes(ck, name, *d, src->shape, detail::transpose_elements(src->bytes.data(), src->shape[0], src->shape[1], dtype_size(*d)));
    } else {
      detail::put_bytes(ck, name, *d, src->shape, src->bytes);
    }
  }
  return ck;
}

// Stores every parameter as "<prefix><name>" in PyTorch's layout: the state_dict of the
// equivalent torch module.
template <class T>
void save_parameters(SafeTensorsFile& st, const std::string& prefix, const ParameterSet<T>& params) {
  for (const auto& e : params.entries()) {
    const auto* p = reinterpret_cast<const unsigned char*>(params.values() + e.offset);
    const auto rows = static_cast<std::uint64_t>(e.rows), cols = static_cast<std::uint64_t>(e.cols);
    SafeTensor t;
    t.dtype = safetensors_dtype_of(dtype_of<T>());
    if (cols == 1) {
      t.shape = {rows};
      t.bytes.assign(p, p + rows * sizeof(T));
    } else {
      t.shape = {rows, cols};
      t.bytes = detail::transpose_elements(p, cols, rows, sizeof(T));
    }
    st.put(prefix + e.name, std::move(t));
  }
}

// Loads every parameter from "<prefix><name>" (a PyTorch state_dict saved as safetensors, or
// save_parameters' output): (rows, cols) C order, or (rows,) for a column; dtype T or one that
// widens to T without loss. Validates every tensor before copying any, so a mismatched file
// leaves the model untouched.
template <class T>
void load_parameters(const SafeTensorsFile& st, const std::string& prefix, ParameterSet<T>& params) {
  std::vector<std::vector<T>> values;
  for (const auto& e : params.entries()) {
    const std::string name = prefix + e.name;
    const SafeTensor& t = st.tensor(name);
    const std::vector<std::uint64_t> matrix{static_cast<std::uint64_t>(e.rows), static_cast<std::uint64_t>(e.cols)};
    const bool fits = t.shape == matrix || (e.cols == 1 && t.shape == std::vector<std::uint64_t>{matrix[0]});
    if (!fits)
      throw CheckpointError(st.source() + ": tensor '" + name + "' has shape " + SafeTensorsFile::shape_str(t.shape) +
                            ", model expects " + SafeTensorsFile::shape_str(matrix) + (e.cols == 1 ? " or (" + std::to_string(e.rows) + ",)" : ""));
    auto v = detail::float_values<T>(t);
    if (!v)
      throw CheckpointError(st.source() + ": tensor '" + name + "' has dtype " + t.dtype + ", model expects " +
                            safetensors_dtype_of(dtype_of<T>()) + " (or a dtype that widens to it)");
    values.push_back(std::move(*v));
  }
  for (std::size_t i = 0; i < values.size(); ++i) {
    const auto& e = params.entries()[i];
    // C-order (rows, cols) into the column-major view: the transpose of a (cols, rows) map.
    Eigen::Map<Mat<T>>(params.values() + e.offset, e.rows, e.cols) =
        Eigen::Map<const Mat<T>>(values[i].data(), e.cols, e.rows).transpose();
  }
}

}  // namespace clam
