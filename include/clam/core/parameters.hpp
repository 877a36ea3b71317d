#pragma once
// One contiguous buffer of parameters per network, a parallel buffer of gradients, and a named
// view (Param) per tensor. Optimizers, clipping and checkpoints work on the flat buffers; layers
// work on their views.
#include <algorithm>
#include <cstddef>
#include <cstdint>
#include <new>
#include <string>
#include <string_view>
#include <vector>

#include "checked_size.hpp"
#include "parallel.hpp"
#include "error.hpp"
#include "tensor.hpp"

namespace clam {

// A parameter tensor owned by a layer; its storage lives in a ParameterSet.
template <class T>
class Param {
 public:
  Param() = default;
  Param(Index rows, Index cols) : rows_(rows), cols_(cols) {}
  // A Param is a view: copying or assigning one copies the shape and the pointers (Network then
  // rebinds copies to their own buffer). The implicit versions would use Eigen::Map's assignment,
  // which copies the *elements* into the old storage and keeps the old pointers.
  Param(const Param& o) : rows_(o.rows_), cols_(o.cols_) { bind_like(o); }
  Param& operator=(const Param& o) {
    rows_ = o.rows_;
    cols_ = o.cols_;
    bind_like(o);
    return *this;
  }
  Index rows() const { return rows_; }
  Index cols() const { return cols_; }
  Index size() const { return rows_ * cols_; }
  MatMap<T>& value() { return value_; }
  const MatMap<T>& value() const { return value_; }
  MatMap<T>& grad() { return grad_; }
  const MatMap<T>& grad() const { return grad_; }
  bool bound() const { return value_.data() != nullptr; }

  // Called by ParameterSet only: point the views at the buffers.
  void bind(T* value, T* grad) {
    new (&value_) MatMap<T>(value, rows_, cols_);
    new (&grad_) MatMap<T>(grad, rows_, cols_);
  }

 private:
  void bind_like(const Param& o) {
    if (o.bound()) {
      bind(const_cast<T*>(o.value_.data()), const_cast<T*>(o.grad_.data()));
    } else {  // unbound, as a freshly constructed Param
      new (&value_) MatMap<T>(nullptr, 0, 0);
      new (&grad_) MatMap<T>(nullptr, 0, 0);
    }
  }
  Index rows_ = 0, cols_ = 0;
  MatMap<T> value_{nullptr, 0, 0};
  MatMap<T> grad_{nullptr, 0, 0};
};

// Joins a scope and a local name the way PyTorch's state_dict does ("encoder.0.weight").
inline std::string join_name(std::string_view scope, std::string_view name) {
  if (scope.empty()) return std::string(name);
  std::string s(scope);
  s += '.';
  s += name;
  return s;
}

// Visits the parameters of `layer` with names prefixed by `scope`.
template <class Layer, class V>
void visit_scoped(Layer& layer, std::string_view scope, V&& v) {
  layer.visit_params([&](std::string_view name, auto& p) { v(join_name(scope, name), p); });
}

namespace detail {
// 64-byte (cache-line) aligned storage for the parameter buffers. Eigen::aligned_allocator only
// guarantees EIGEN_MAX_ALIGN_BYTES, which is 16 on x86-64 without AVX.
template <class T>
struct CacheLineAllocator {
  using value_type = T;
  static constexpr std::align_val_t alignment{64};
  CacheLineAllocator() = default;
  template <class U>
  CacheLineAllocator(const CacheLineAllocator<U>&) noexcept {}
  T* allocate(std::size_t n) { return static_cast<T*>(::operator new(n * sizeof(T), alignment)); }
  void deallocate(T* p, std::size_t) noexcept { ::operator delete(p, alignment); }
  template <class U>
  bool operator==(const CacheLineAllocator<U>&) const noexcept { return true; }
};
}  // namespace detail

template <class T>
class ParameterSet {
 public:
  struct Entry {
    std::string name;
    Index rows, cols;
    std::size_t offset;  // into values() / grads()
    Index size() const { return rows * cols; }
  };

  ParameterSet() = default;
  // Copying a set alone would leave the layers pointing at the old buffer: Network handles copies.
  ParameterSet(const ParameterSet&) = delete;
  ParameterSet& operator=(const ParameterSet&) = delete;
  ParameterSet(ParameterSet&&) noexcept = default;  // std::vector keeps its heap block: views stay valid
  ParameterSet& operator=(ParameterSet&&) noexcept = default;

  // Lays out every parameter of `net` in one buffer (each tensor 64-byte aligned) and binds views.
  template <class Net>
  void bind(Net& net) {
    bind_visited([&](auto&& v) { net.visit_params(v); });
  }
  // The same for the tensors `visit(v)` reports: v(name, Param<T>&) for each (Network binds a
  // module's buffers this way, from visit_buffers).
  template <class Visit>
  void bind_visited(Visit&& visit) {
    std::size_t total = 0;
    entries_ = plan(visit, total);
    values_.assign(total, T(0));
    grads_.assign(total, T(0));
    std::size_t i = 0;
    visit([&](std::string_view, Param<T>& p) {
      p.bind(values_.data() + entries_[i].offset, grads_.data() + entries_[i].offset);
      ++i;
    });
  }
  // The entries bind() would make for `net`, computed without allocating the buffers: a loader
  // compares them with a file before it builds a network sized by that file.
  template <class Net>
  static std::vector<Entry> layout(Net& net) {
    return layout_visited([&](auto&& v) { net.visit_params(v); });
  }
  // The same for the tensors `visit(v)` reports (a module's buffers).
  template <class Visit>
  static std::vector<Entry> layout_visited(Visit&& visit) {
    std::size_t total = 0;
    return plan(visit, total);
  }

  const std::vector<Entry>& entries() const { return entries_; }
  const Entry* find(std::string_view name) const {
    for (const auto& e : entries_)
      if (e.name == name) return &e;
    return nullptr;
  }
  // Number of scalar parameters (padding excluded).
  Index count() const {
    Index n = 0;
    for (const auto& e : entries_) n += e.size();
    return n;
  }
  // Flat buffers, padding included (padding is always zero in values and grads).
  T* values() { return values_.data(); }
  const T* values() const { return values_.data(); }
  T* grads() { return grads_.data(); }
  const T* grads() const { return grads_.data(); }
  std::size_t buffer_size() const { return values_.size(); }
  VecMap<T> value_vector() { return VecMap<T>(values_.data(), static_cast<Index>(values_.size())); }
  VecMap<T> grad_vector() { return VecMap<T>(grads_.data(), static_cast<Index>(grads_.size())); }

  void zero_grad() {
    T* g = grads_.data();
    parallel::for_chunks(grads_.size(), std::size_t(1) << 15, [&](std::size_t b, std::size_t e) { std::fill(g + b, g + e, T(0)); });
  }
  // grads += o's grads (the same layout): a gradient replica's contribution (Network::share_values_of).
  void add_grads_from(const ParameterSet& o) {
    if (o.grads_.size() != grads_.size()) throw ShapeError("ParameterSet::add_grads_from: layouts differ");
    T* g = grads_.data();
    const T* h = o.grads_.data();
    parallel::for_chunks(grads_.size(), std::size_t(1) << 15, [&](std::size_t b, std::size_t e) {
      for (std::size_t i = b; i < e; ++i) g[i] += h[i];
    });
  }
  // The same, and o's grads zeroed in that sweep: a replica left ready for its next step without
  // a second pass over its buffer.
  void move_grads_from(ParameterSet& o) {
    if (o.grads_.size() != grads_.size()) throw ShapeError("ParameterSet::move_grads_from: layouts differ");
    T* g = grads_.data();
    T* h = o.grads_.data();
    parallel::for_chunks(grads_.size(), std::size_t(1) << 15, [&](std::size_t b, std::size_t e) {
      for (std::size_t i = b; i < e; ++i) {
        g[i] += h[i];
        h[i] = T(0);
      }
    });
  }
  void copy_values_from(const ParameterSet& o) {
    if (o.values_.size() != values_.size()) throw ShapeError("ParameterSet::copy_values_from: layouts differ");
    std::copy(o.values_.begin(), o.values_.end(), values_.begin());  // in place: the views stay valid
  }

 private:
  // Names, shapes and offsets; `total` receives the buffer length. Every size is checked: a
  // negative shape or a buffer that would overflow is a ShapeError naming the parameter.
  template <class Visit>
  static std::vector<Entry> plan(Visit&& visit, std::size_t& total) {
    std::vector<Entry> entries;
    std::size_t offset = 0;
    constexpr std::size_t align = 64 / sizeof(T) > 0 ? 64 / sizeof(T) : 1;
    constexpr std::size_t max_elements = static_cast<std::size_t>(PTRDIFF_MAX) / sizeof(T);
    visit([&](std::string_view name, Param<T>& p) {
      for (const auto& e : entries)
        if (e.name == name) throw ConfigError("duplicate parameter name '" + std::string(name) + "'");
      std::size_t n = 0, padded = 0, end = 0;
      const bool fits = p.rows() >= 0 && p.cols() >= 0 &&
                        checked_mul(static_cast<std::size_t>(p.rows()), static_cast<std::size_t>(p.cols()), n) &&
                        checked_add(n, align - 1, padded) && checked_add(offset, padded / align * align, end) && end <= max_elements;
      if (!fits) {
        std::string msg = "parameter '";
        msg += name;
        msg += "' of shape (" + std::to_string(p.rows());
        msg += ", " + std::to_string(p.cols());
        msg += ") does not fit in a parameter buffer";
        throw ShapeError(msg);
      }
      entries.push_back(Entry{std::string(name), p.rows(), p.cols(), offset});
      offset = end;
    });
    total = offset;
    return entries;
  }

  std::vector<Entry> entries_;
  std::vector<T, detail::CacheLineAllocator<T>> values_, grads_;
};

}  // namespace clam
