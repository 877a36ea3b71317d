#pragma once
// ConfigIO for the ACT-style policy networks (models/act_policy.hpp): ImpalaEncoder,
// StateTokens and ActPolicyHead configurations as checkpoint metadata, so that ImageActPolicy
// and StateActPolicy (Sequentials of them) are stored with a run-time policy and rebuilt from
// the file alone. Loading is as strict as model_config_io.hpp's, and it also bounds what a
// stored configuration would make a constructor or a first forward pass allocate outside the
// parameters (which check_network compares with the stored tensors): an image of at most
// kMaxFilePixels values, sinusoidal tables of at most kMaxFileTable values, at most kMaxFileLayers blocks or layers.
#include <string>
#include <type_traits>

#include "../models/act_policy.hpp"
#include "model_config_io.hpp"

namespace clam {

namespace detail {
// H*W*C of an image a stored encoder reads: 2^22 (a 1024 x 1024 x 4 frame). A first forward pass
// allocates a few times this (the first convolution's output, its padded input copy), whatever
// the parameters are.
inline constexpr Index kMaxFilePixels = Index(1) << 22;
// dim x tokens of a fixed (non-parameter) table a stored layer builds at construction.
inline constexpr Index kMaxFileTable = Index(1) << 24;

inline void require_product_at_most(const Checkpoint& ck, const std::string& what, std::initializer_list<Index> factors, Index cap) {
  Index p = 1;
  for (Index f : factors)
    if (!checked_mul(p, f, p) || p > cap)
      throw CheckpointError(ck.source() + ": " + what + " exceeds " + std::to_string(cap) + " values");
}
}  // namespace detail

template <class T>
struct ConfigIO<ImpalaEncoder<T>> : detail::FieldConfigIO<ConfigIO<ImpalaEncoder<T>>, typename ImpalaEncoder<T>::Config> {
  using Base = detail::FieldConfigIO<ConfigIO<ImpalaEncoder<T>>, typename ImpalaEncoder<T>::Config>;
  static constexpr const char* type = "impala_encoder";
  template <class IO, class C>
  static void fields(IO& io, C& c) {
    io("height", c.height);
    io("width", c.width);
    io("channels", c.channels);
    io("stage_channels", c.stage_channels);
    io("blocks", c.blocks);
    bool tokens = c.output == ImpalaEncoder<T>::Output::tokens;
    io("tokens", tokens);
    if constexpr (!std::is_const_v<C>) c.output = tokens ? ImpalaEncoder<T>::Output::tokens : ImpalaEncoder<T>::Output::flat;
    io("out", c.out);
  }
  static typename Base::C load(const Checkpoint& ck, const std::string& p) {
    auto c = Base::load(ck, p);
    detail::require_product_at_most(ck, "metadata '" + p + "height' x 'width' x 'channels'", {c.height, c.width, c.channels},
                                    detail::kMaxFilePixels);
    detail::require_product_at_most(ck, "metadata '" + p + "blocks'", {c.blocks}, Index(detail::kMaxFileLayers));
    return c;
  }
};

template <class T>
struct ConfigIO<StateTokens<T>> : detail::FieldConfigIO<ConfigIO<StateTokens<T>>, typename StateTokens<T>::Config> {
  static constexpr const char* type = "state_tokens";
  template <class IO, class C>
  static void fields(IO& io, C& c) {
    io("features", c.features);
    io("tokens", c.tokens);
    io("dim", c.dim);
  }
};

template <class T>
struct ConfigIO<ActPolicyHead<T>> : detail::FieldConfigIO<ConfigIO<ActPolicyHead<T>>, typename ActPolicyHead<T>::Config> {
  using Base = detail::FieldConfigIO<ConfigIO<ActPolicyHead<T>>, typename ActPolicyHead<T>::Config>;
  static constexpr const char* type = "act_policy_head";
  template <class IO, class C>
  static void fields(IO& io, C& c) {
    io("in_dim", c.in_dim);
    io("memory_tokens", c.memory_tokens);
    io("memory_positions", c.memory_positions);
    io("grid_width", c.grid_width);
    io("chunk", c.chunk);
    io("out", c.out);
    io("dim", c.dim);
    io("heads", c.heads);
    io("ff_dim", c.ff_dim);
    io("layers", c.layers);
    io("dropout", c.dropout);
    io("activation", c.activation);
    io("norm_first", c.norm_first);
    io("causal", c.causal);
    io("norm_eps", c.norm_eps);
    io("query_init_std", c.query_init_std);
  }
  static typename Base::C load(const Checkpoint& ck, const std::string& p) {
    auto c = Base::load(ck, p);
    detail::require_product_at_most(ck, "metadata '" + p + "dim' x 'memory_tokens'", {c.dim, c.memory_tokens}, detail::kMaxFileTable);
    detail::require_product_at_most(ck, "metadata '" + p + "dim' x 'chunk'", {c.dim, c.chunk}, detail::kMaxFileTable);
    detail::require_product_at_most(ck, "metadata '" + p + "layers'", {c.layers}, Index(detail::kMaxFileLayers));
    return c;
  }
};

}  // namespace clam
