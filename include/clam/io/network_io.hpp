#pragma once
// A Network's state in a checkpoint: its parameters and its buffers (non-trainable state such as
// a VQ codebook updated by EMA), both as "<prefix><name>", so a module that moves a tensor between
// the two keeps its checkpoint names.
#include <cstdint>
#include <string>

#include "../core/network.hpp"
#include "checkpoint.hpp"

namespace clam {

template <class Net>
void save_network(Checkpoint& ck, const std::string& prefix, const Network<Net>& net) {
  save_parameters(ck, prefix, net.params());
  save_parameters(ck, prefix, net.buffers());
}

// Validates every tensor of both sets before `net` changes: a mismatched checkpoint leaves it as
// it was.
template <class Net>
void load_network(const Checkpoint& ck, const std::string& prefix, Network<Net>& net) {
  Network<Net> loaded = net;
  load_parameters(ck, prefix, loaded.params());
  load_parameters(ck, prefix, loaded.buffers());
  net = std::move(loaded);
}

// Scalars a module built from `cfg` keeps in its parameters and buffers, counted on the bare
// module (its Params are views without storage): a configuration read from a file can be checked
// against the tensors the file holds before a Network of that size is allocated.
template <class Net>
std::uint64_t stored_scalars(const typename Net::Config& cfg) {
  Net net(cfg);
  std::uint64_t n = 0;
  auto count = [&](auto&&, auto& p) { n += static_cast<std::uint64_t>(p.size()); };
  net.visit_params(count);
  if constexpr (HasBuffers<Net>) net.visit_buffers(count);
  return n;
}

// Scalars in the checkpoint's tensors whose names start with `prefix`.
inline std::uint64_t checkpoint_scalars(const Checkpoint& ck, const std::string& prefix) {
  std::uint64_t n = 0;
  for (const auto& [name, rec] : ck.tensors())
    if (name.compare(0, prefix.size(), prefix) == 0) n += rec.numel();
  return n;
}

}  // namespace clam
