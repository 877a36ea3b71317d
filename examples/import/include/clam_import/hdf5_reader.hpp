#pragma once
// Read-only access to an HDF5 file through the HDF5 C library, for the data set importers: RAII
// handles, existence checks per path component, group listings, and validated reads. Every
// dataset's rank, dtype and size is checked before a buffer is allocated, against a byte budget
// for the whole import (a compressed or unallocated dataset can claim far more memory than the
// file holds). Errors are clam::DataError naming the file and the dataset.
#include <hdf5.h>

#include <cmath>
#include <cstdint>
#include <cstring>
#include <filesystem>
#include <string>
#include <utility>
#include <vector>

#include <clam/core/error.hpp>

namespace clam::import {

// An HDF5 identifier, closed on destruction.
class H5Handle {
 public:
  H5Handle() = default;
  H5Handle(hid_t id, herr_t (*close)(hid_t)) : id_(id), close_(close) {}
  H5Handle(const H5Handle&) = delete;
  H5Handle& operator=(const H5Handle&) = delete;
  H5Handle(H5Handle&& o) noexcept : id_(std::exchange(o.id_, -1)), close_(o.close_) {}
  H5Handle& operator=(H5Handle&& o) noexcept {
    std::swap(id_, o.id_);
    std::swap(close_, o.close_);
    return *this;
  }
  ~H5Handle() {
    if (id_ >= 0 && close_) close_(id_);
  }
  hid_t get() const { return id_; }
  bool valid() const { return id_ >= 0; }

 private:
  hid_t id_ = -1;
  herr_t (*close_)(hid_t) = nullptr;
};

// Bytes the import may still allocate; every read takes its share before allocating.
struct ReadBudget {
  std::uint64_t left;
  void take(std::uint64_t bytes, const std::string& what) {
    if (bytes > left)
      throw DataError(what + " needs " + std::to_string(bytes >> 20) + " MiB, beyond the import's memory limit (" + std::to_string(left >> 20) +
                      " MiB left; raise it with --max-gib)");
    left -= bytes;
  }
};

enum class ElementKind { floating, integer, boolean_enum, other };

struct DatasetInfo {
  std::string path;
  std::vector<std::uint64_t> dims;
  ElementKind kind = ElementKind::other;
  std::size_t element_size = 0;
  bool is_signed = false;
  std::uint64_t count() const {
    std::uint64_t n = 1;
    for (auto d : dims) n *= d;
    return n;
  }
  std::string dtype() const {
    switch (kind) {
      case ElementKind::floating: return "float" + std::to_string(8 * element_size);
      case ElementKind::integer: return std::string(is_signed ? "int" : "uint") + std::to_string(8 * element_size);
      case ElementKind::boolean_enum: return "enum (bool)";
      case ElementKind::other: break;
    }
    return "a non-numeric type";
  }
  std::string shape() const {
    std::string s = "(";
    for (std::size_t i = 0; i < dims.size(); ++i) s += (i ? ", " : "") + std::to_string(dims[i]);
    return s + (dims.size() == 1 ? ",)" : ")");
  }
};

class Hdf5File {
 public:
  explicit Hdf5File(std::string path) : path_(std::move(path)) {
    H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);  // errors come back as messages, not as prints
    if (!std::filesystem::is_regular_file(path_)) throw DataError(path_ + ": file not found");
    if (H5Fis_hdf5(path_.c_str()) <= 0) throw DataError(path_ + ": not an HDF5 file");
    file_ = H5Handle(H5Fopen(path_.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT), H5Fclose);
    if (!file_.valid()) throw DataError(path_ + ": cannot open the HDF5 file (" + last_error() + ")");
  }
  const std::string& path() const { return path_; }

  // Whether every component of "a/b/c" exists (H5Lexists needs the parents to exist).
  bool exists(const std::string& object) const {
    std::string prefix;
    std::size_t start = 0;
    while (start <= object.size()) {
      const auto slash = object.find('/', start);
      prefix = object.substr(0, slash);
      if (H5Lexists(file_.get(), prefix.c_str(), H5P_DEFAULT) <= 0) return false;
      if (slash == std::string::npos) break;
      start = slash + 1;
    }
    return true;
  }
  H5I_type_t type_of(const std::string& object) const {
    if (!exists(object)) return H5I_BADID;
    const H5Handle o(H5Oopen(file_.get(), object.c_str(), H5P_DEFAULT), H5Oclose);
    return o.valid() ? H5Iget_type(o.get()) : H5I_BADID;
  }
  bool is_group(const std::string& object) const { return type_of(object) == H5I_GROUP; }
  bool is_dataset(const std::string& object) const { return type_of(object) == H5I_DATASET; }

  // The names of the links in a group, in HDF5's name order.
  std::vector<std::string> children(const std::string& group) const {
    if (!is_group(group)) throw DataError(path_ + ": missing group '" + group + "'");
    const H5Handle g(H5Gopen2(file_.get(), group.c_str(), H5P_DEFAULT), H5Gclose);
    H5G_info_t info;
    if (!g.valid() || H5Gget_info(g.get(), &info) < 0) throw DataError(path_ + ": cannot list group '" + group + "' (" + last_error() + ")");
    if (info.nlinks > kMaxChildren) throw DataError(path_ + ": group '" + group + "' has " + std::to_string(info.nlinks) + " members (at most " + std::to_string(kMaxChildren) + ")");
    std::vector<std::string> names;
    for (hsize_t i = 0; i < info.nlinks; ++i) {
      const ssize_t n = H5Lget_name_by_idx(g.get(), ".", H5_INDEX_NAME, H5_ITER_INC, i, nullptr, 0, H5P_DEFAULT);
      if (n < 0 || n > 4096) throw DataError(path_ + ": cannot read member " + std::to_string(i) + " of group '" + group + "'");
      std::string name(static_cast<std::size_t>(n) + 1, '\0');
      H5Lget_name_by_idx(g.get(), ".", H5_INDEX_NAME, H5_ITER_INC, i, name.data(), name.size(), H5P_DEFAULT);
      name.resize(static_cast<std::size_t>(n));
      names.push_back(std::move(name));
    }
    return names;
  }

  DatasetInfo info(const std::string& dataset) const {
    if (!is_dataset(dataset)) throw DataError(path_ + ": missing dataset '" + dataset + "'");
    const H5Handle d = open(dataset);
    const H5Handle space(H5Dget_space(d.get()), H5Sclose), type(H5Dget_type(d.get()), H5Tclose);
    if (!space.valid() || !type.valid()) throw DataError(where(dataset) + ": cannot read its dataspace or type (" + last_error() + ")");
    DatasetInfo info;
    info.path = dataset;
    const int rank = H5Sget_simple_extent_ndims(space.get());
    if (rank < 0 || rank > 8) throw DataError(where(dataset) + ": unsupported dataspace (rank " + std::to_string(rank) + ")");
    std::vector<hsize_t> dims(static_cast<std::size_t>(rank));
    if (rank > 0) H5Sget_simple_extent_dims(space.get(), dims.data(), nullptr);
    info.dims.assign(dims.begin(), dims.end());
    info.element_size = H5Tget_size(type.get());
    switch (H5Tget_class(type.get())) {
      case H5T_FLOAT: info.kind = ElementKind::floating; break;
      case H5T_INTEGER:
        info.kind = ElementKind::integer;
        info.is_signed = H5Tget_sign(type.get()) == H5T_SGN_2;
        break;
      case H5T_ENUM: {
        const H5Handle base(H5Tget_super(type.get()), H5Tclose);
        if (base.valid() && H5Tget_class(base.get()) == H5T_INTEGER && H5Tget_nmembers(type.get()) == 2) {
          info.kind = ElementKind::boolean_enum;  // h5py stores numpy bool as enum {FALSE = 0, TRUE = 1}
          info.is_signed = H5Tget_sign(base.get()) == H5T_SGN_2;
        }
        break;
      }
      default: break;
    }
    // At most 2^60 elements, so count * element size below cannot wrap around.
    std::uint64_t n = 1;
    for (auto v : info.dims) {
      if (v != 0 && n > (std::uint64_t(1) << 60) / v) throw DataError(where(dataset) + ": shape " + info.shape() + " overflows");
      n *= v;
    }
    return info;
  }

  // A floating-point dataset as float (HDF5 converts float64 / float16); every value finite.
  std::vector<float> read_floats(const DatasetInfo& info, ReadBudget& budget) const {
    if (info.kind != ElementKind::floating)
      throw DataError(where(info.path) + ": has dtype " + info.dtype() + ", expected floating point (float32 or float64)");
    budget.take(info.count() * sizeof(float), where(info.path));
    std::vector<float> out(info.count());
    read(info.path, H5T_NATIVE_FLOAT, out.data());
    const std::uint64_t row = info.dims.size() > 1 ? info.count() / std::max<std::uint64_t>(1, info.dims[0]) : 1;
    for (std::size_t i = 0; i < out.size(); ++i)
      if (!std::isfinite(out[i]))
        throw DataError(where(info.path) + ": non-finite value (NaN or Inf) at row " + std::to_string(i / row) + ", column " + std::to_string(i % row));
    return out;
  }
  // An unsigned 8-bit dataset (image frames), as it is.
  std::vector<std::uint8_t> read_uint8(const DatasetInfo& info, ReadBudget& budget) const {
    if (info.kind != ElementKind::integer || info.element_size != 1 || info.is_signed)
      throw DataError(where(info.path) + ": has dtype " + info.dtype() + ", expected uint8 (image frames)");
    budget.take(info.count(), where(info.path));
    std::vector<std::uint8_t> out(info.count());
    read(info.path, H5T_NATIVE_UINT8, out.data());
    return out;
  }
  // Bytes per element read_flags holds at most while it reads (raw, as double, and the result).
  static constexpr std::uint64_t kFlagBytes = 8 + sizeof(double) + 1;
  // Flags (terminals, timeouts): bool, integer or float values that must be 0 or 1.
  std::vector<std::uint8_t> read_flags(const DatasetInfo& info, ReadBudget& budget) const {
    budget.take(info.count() * kFlagBytes, where(info.path));
    std::vector<double> v;
    if (info.kind == ElementKind::boolean_enum) {
      // Enums do not convert to integers in HDF5: read the raw base integers.
      const std::size_t es = info.element_size;
      if (es != 1 && es != 2 && es != 4 && es != 8) throw DataError(where(info.path) + ": unsupported enum size " + std::to_string(es));
      std::vector<unsigned char> raw(info.count() * es);
      const H5Handle d = open(info.path);
      const H5Handle ftype(H5Dget_type(d.get()), H5Tclose), mtype(H5Tget_native_type(ftype.get(), H5T_DIR_ASCEND), H5Tclose);
      if (!mtype.valid() || H5Tget_size(mtype.get()) != es || H5Dread(d.get(), mtype.get(), H5S_ALL, H5S_ALL, H5P_DEFAULT, raw.data()) < 0)
        throw DataError(where(info.path) + ": read failed (" + last_error() + ")");
      v.resize(info.count());
      for (std::size_t i = 0; i < v.size(); ++i) v[i] = decode_integer(raw.data() + i * es, es, info.is_signed);
    } else if (info.kind == ElementKind::integer || info.kind == ElementKind::floating) {
      v.resize(info.count());
      read(info.path, H5T_NATIVE_DOUBLE, v.data());
    } else {
      throw DataError(where(info.path) + ": has dtype " + info.dtype() + ", expected bool, integer or float flags");
    }
    std::vector<std::uint8_t> out(v.size());
    for (std::size_t i = 0; i < v.size(); ++i) {
      if (v[i] != 0.0 && v[i] != 1.0)
        throw DataError(where(info.path) + ": value " + std::to_string(v[i]) + " at row " + std::to_string(i) + " (flags must be 0 or 1)");
      out[i] = v[i] != 0.0;
    }
    return out;
  }

  std::string where(const std::string& dataset) const { return path_ + ": dataset '" + dataset + "'"; }

 private:
  static constexpr hsize_t kMaxChildren = 10'000'000;

  H5Handle open(const std::string& dataset) const {
    H5Handle d(H5Dopen2(file_.get(), dataset.c_str(), H5P_DEFAULT), H5Dclose);
    if (!d.valid()) throw DataError(where(dataset) + ": cannot open (" + last_error() + ")");
    return d;
  }
  void read(const std::string& dataset, hid_t memtype, void* out) const {
    const H5Handle d = open(dataset);
    if (H5Dread(d.get(), memtype, H5S_ALL, H5S_ALL, H5P_DEFAULT, out) < 0)
      throw DataError(where(dataset) + ": read failed (" + last_error() + ")");
  }
  static double decode_integer(const unsigned char* p, std::size_t size, bool is_signed) {
    std::uint64_t u = 0;
    std::memcpy(&u, p, size);  // little-endian native integers
    if (is_signed && size < 8 && (u >> (8 * size - 1)) & 1) u |= ~std::uint64_t(0) << (8 * size);
    return is_signed ? static_cast<double>(static_cast<std::int64_t>(u)) : static_cast<double>(u);
  }
  // The innermost message on HDF5's error stack.
  static std::string last_error() {
    std::string msg;
    H5Ewalk2(
        H5E_DEFAULT, H5E_WALK_UPWARD,
        [](unsigned n, const H5E_error2_t* e, void* data) -> herr_t {
          if (n == 0 && e && e->desc) *static_cast<std::string*>(data) = e->desc;
          return 0;
        },
        &msg);
    return msg.empty() ? "HDF5 error" : msg;
  }

  std::string path_;
  H5Handle file_;
};

}  // namespace clam::import
