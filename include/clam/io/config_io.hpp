#pragma once
// Network configurations stored as checkpoint metadata, so a saved model can be rebuilt without
// the caller knowing its sizes (the run-time policy, clam-train outputs). Specialise
// clam::ConfigIO<YourLayer> with save / load to make your own layer types storable.
// Loading is strict, since the values come from a file anyone can write: every size is an
// integer in [1, kMaxFileDim] (core/checked_size.hpp), every number finite, every flag 0 or 1;
// anything else is a CheckpointError naming the file, the key and the value.
#include <algorithm>
#include <charconv>
#include <cmath>
#include <optional>
#include <string>
#include <string_view>
#include <tuple>
#include <vector>

#include "../nn/activations.hpp"
#include "../nn/mlp.hpp"
#include "../nn/sequential.hpp"
#include "checkpoint.hpp"

namespace clam {

template <class Net>
struct ConfigIO;  // primary: not storable (a compile error names the type)

namespace detail {
// A stored network has at most this many hidden layers.
inline constexpr std::size_t kMaxFileLayers = 1024;

inline std::string join_ints(const std::vector<Index>& v) {
  std::string s;
  for (std::size_t i = 0; i < v.size(); ++i) {
    if (i) s += ',';
    s += std::to_string(v[i]);
  }
  return s;
}
// Shortest text that reads back as exactly `v` (std::to_string keeps only 6 decimals).
inline std::string format_double(double v) {
  char buf[32];
  const auto r = std::to_chars(buf, buf + sizeof buf, v);
  return std::string(buf, r.ptr);
}
// Strict parsing of metadata written by the savers: the whole text is one decimal integer in
// [lo, hi] (no sign, spaces or suffix), or one finite number.
inline std::optional<long long> parse_integer(std::string_view s, long long lo, long long hi) {
  long long v = 0;
  const auto r = std::from_chars(s.data(), s.data() + s.size(), v);
  if (s.empty() || r.ec != std::errc() || r.ptr != s.data() + s.size() || v < lo || v > hi) return std::nullopt;
  return v;
}
inline std::string range_text(long long lo, long long hi) { return "[" + std::to_string(lo) + ", " + std::to_string(hi) + "]"; }

// "64,64" -> {64, 64}; "" -> {} (no hidden layers). Each entry is a size in [1, kMaxFileDim].
inline std::vector<Index> split_ints(const std::string& s, const std::string& where) {
  std::vector<Index> out;
  if (s.empty()) return out;
  std::size_t p = 0;
  for (;;) {
    const std::size_t q = std::min(s.find(',', p), s.size());
    const std::string_view item(s.data() + p, q - p);
    const auto v = parse_integer(item, 1, kMaxFileDim);
    if (!v) throw CheckpointError(where + ": '" + std::string(item) + "' is not an integer in " + range_text(1, kMaxFileDim));
    if (out.size() == kMaxFileLayers) throw CheckpointError(where + ": more than " + std::to_string(kMaxFileLayers) + " entries");
    out.push_back(static_cast<Index>(*v));
    if (q == s.size()) break;
    p = q + 1;
  }
  return out;
}
// A size stored as metadata `key`: an integer in [lo, hi] (by default a positive size up to
// kMaxFileDim), else CheckpointError naming the file, the key and the value.
inline Index meta_size(const Checkpoint& ck, const std::string& key, Index lo = 1, Index hi = kMaxFileDim) {
  const std::string& text = ck.meta(key);
  const auto v = parse_integer(text, lo, hi);
  if (!v) throw CheckpointError(ck.source() + ": metadata '" + key + "' is '" + text + "', expected an integer in " + range_text(lo, hi));
  return static_cast<Index>(*v);
}
inline Index meta_index(const Checkpoint& ck, const std::string& key) { return meta_size(ck, key); }
inline double meta_double(const Checkpoint& ck, const std::string& key) {
  const std::string& text = ck.meta(key);
  double v = 0;
  const auto r = std::from_chars(text.data(), text.data() + text.size(), v);
  if (text.empty() || r.ec != std::errc() || r.ptr != text.data() + text.size() || !std::isfinite(v))
    throw CheckpointError(ck.source() + ": metadata '" + key + "' is '" + text + "', expected a finite number");
  return v;
}
inline bool meta_bool(const Checkpoint& ck, const std::string& key) {
  const std::string& text = ck.meta(key);
  if (text != "0" && text != "1") throw CheckpointError(ck.source() + ": metadata '" + key + "' is '" + text + "', expected 0 or 1");
  return text == "1";
}
template <class A>
struct ActivationName;
template <class T>
struct ActivationName<LeakyRelu<T>> {
  static constexpr const char* value = "leaky_relu";
};
template <class T>
struct ActivationName<Relu<T>> {
  static constexpr const char* value = "relu";
};
template <class T>
struct ActivationName<Gelu<T>> {
  static constexpr const char* value = "gelu";
};
template <class T>
struct ActivationName<Tanh<T>> {
  static constexpr const char* value = "tanh";
};
template <class T>
struct ActivationName<Silu<T>> {
  static constexpr const char* value = "silu";
};
}  // namespace detail

template <class T, template <class> class Act>
struct ConfigIO<Mlp<T, Act>> {
  using C = typename Mlp<T, Act>::Config;
  static void save(Checkpoint& ck, const std::string& p, const C& c) {
    ck.set_meta(p + "type", std::string("mlp/") + detail::ActivationName<Act<T>>::value);
    ck.set_meta(p + "in", std::to_string(c.in));
    ck.set_meta(p + "hidden", detail::join_ints(c.hidden));
    ck.set_meta(p + "out", std::to_string(c.out));
    ck.set_meta(p + "output", c.output == OutputActivation::tanh ? "tanh" : "none");
    if constexpr (std::is_same_v<Act<T>, LeakyRelu<T>>) ck.set_meta(p + "negative_slope", detail::format_double(c.activation.negative_slope));
  }
  static C load(const Checkpoint& ck, const std::string& p) {
    const std::string want = std::string("mlp/") + detail::ActivationName<Act<T>>::value;
    if (ck.meta(p + "type") != want)
      throw CheckpointError(ck.source() + ": network '" + p + "' is of type " + ck.meta(p + "type") + ", expected " + want);
    C c;
    c.in = detail::meta_index(ck, p + "in");
    c.hidden = detail::split_ints(ck.meta(p + "hidden"), ck.source() + ": metadata '" + p + "hidden'");
    c.out = detail::meta_index(ck, p + "out");
    const std::string out = ck.meta(p + "output");
    if (out != "tanh" && out != "none") throw CheckpointError(ck.source() + ": metadata '" + p + "output' is '" + out + "'");
    c.output = out == "tanh" ? OutputActivation::tanh : OutputActivation::none;
    if constexpr (std::is_same_v<Act<T>, LeakyRelu<T>>) c.activation.negative_slope = detail::meta_double(ck, p + "negative_slope");
    return c;
  }
};

// Sequential<Ls...>: each element under "<p><i>.".
template <class... Ls>
struct ConfigIO<Sequential<Ls...>> {
  using C = typename Sequential<Ls...>::Config;
  static void save(Checkpoint& ck, const std::string& p, const C& c) {
    ck.set_meta(p + "type", "sequential/" + std::to_string(sizeof...(Ls)));
    save_each(ck, p, c, std::index_sequence_for<Ls...>{});
  }
  static C load(const Checkpoint& ck, const std::string& p) {
    if (ck.meta(p + "type") != "sequential/" + std::to_string(sizeof...(Ls)))
      throw CheckpointError(ck.source() + ": network '" + p + "' is of type " + ck.meta(p + "type") + ", expected sequential/" +
                            std::to_string(sizeof...(Ls)));
    C c;
    load_each(ck, p, c, std::index_sequence_for<Ls...>{});
    return c;
  }

 private:
  template <std::size_t... I>
  static void save_each(Checkpoint& ck, const std::string& p, const C& c, std::index_sequence<I...>) {
    (ConfigIO<Ls>::save(ck, p + std::to_string(I) + ".", std::get<I>(c.layers)), ...);
  }
  template <std::size_t... I>
  static void load_each(const Checkpoint& ck, const std::string& p, C& c, std::index_sequence<I...>) {
    ((std::get<I>(c.layers) = ConfigIO<Ls>::load(ck, p + std::to_string(I) + ".")), ...);
  }
};

}  // namespace clam
