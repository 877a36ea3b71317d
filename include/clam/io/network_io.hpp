#pragma once
// A Network's state in a checkpoint: its parameters and its buffers (non-trainable state such as
// a VQ codebook updated by EMA), both as "<prefix><name>", so a module that moves a tensor between
// the two keeps its checkpoint names.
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

}  // namespace clam
