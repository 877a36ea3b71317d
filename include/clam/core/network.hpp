#pragma once
// Network<Net>: owns a layer (usually a composite) together with its parameter buffer.
// This is "one model": the unit an optimizer steps, a checkpoint stores, and a trainer holds.
#include <cstdint>
#include <string_view>
#include <utility>

#include "layer.hpp"
#include "parameters.hpp"
#include "phase_timer.hpp"

namespace clam {

// Net is any module with parameters (Scalar, Config, visit_params, init); its forward/backward
// signatures pass through, so two-input modules (decoder layers, whole models) work too.
template <class Net>
class Network {
  static_assert(HasParameters<Net>, "Network<Net>: Net must define visit_params(visitor) and init(Rng&)");

 public:
  using Scalar = typename Net::Scalar;
  using Config = typename Net::Config;

  explicit Network(const Config& cfg, std::uint64_t seed = 0) : net_(cfg) {
    bind();
    Rng rng(seed);
    net_.init(rng);
  }
  Network(const Network& o) : net_(o.net_) {
    bind();
    params_.copy_values_from(o.params_);
    buffers_.copy_values_from(o.buffers_);
  }
  Network& operator=(const Network& o) {
    if (this != &o) {
      net_ = o.net_;
      bind();
      params_.copy_values_from(o.params_);
      buffers_.copy_values_from(o.buffers_);
    }
    return *this;
  }
  Network(Network&&) noexcept = default;
  Network& operator=(Network&&) noexcept = default;

  Net& net() { return net_; }
  const Net& net() const { return net_; }
  ParameterSet<Scalar>& params() { return params_; }
  const ParameterSet<Scalar>& params() const { return params_; }
  // Non-trainable state (HasBuffers: visit_buffers); empty for most modules. Its gradient buffer
  // exists but stays zero.
  ParameterSet<Scalar>& buffers() { return buffers_; }
  const ParameterSet<Scalar>& buffers() const { return buffers_; }
  Index in_features() const { return net_.in_features(); }
  Index out_features() const { return net_.out_features(); }

  template <class... A>
  void forward(A&&... a) const {
    net_.forward(std::forward<A>(a)...);
  }
  template <class... A>
  void backward(A&&... a) {
    net_.backward(std::forward<A>(a)...);
  }
  void zero_grad() {
    CLAM_PHASE("zero_grad");
    params_.zero_grad();
  }

  // Makes this network a gradient replica of `master` (same configuration): its parameters read
  // master's values (and buffers) in place and keep their own gradients. Data-parallel training
  // runs a replica's forward and backward on part of a batch on another thread, then adds its
  // gradients to master's (ParameterSet::move_grads_from); nothing is copied per step. The binding
  // holds until master's buffers are replaced (Network assignment, a checkpoint load): bind again
  // before each use.
  void share_values_of(Network& master) {
    if (master.params_.buffer_size() != params_.buffer_size() || master.buffers_.buffer_size() != buffers_.buffer_size())
      throw ShapeError("Network::share_values_of: the two networks have different parameter layouts");
    std::size_t i = 0;
    const auto& e = params_.entries();
    net_.visit_params([&](std::string_view, Param<Scalar>& p) {
      p.bind(master.params_.values() + e[i].offset, params_.grads() + e[i].offset);
      ++i;
    });
    if constexpr (HasBuffers<Net>) {
      std::size_t j = 0;
      const auto& eb = buffers_.entries();
      net_.visit_buffers([&](std::string_view, Param<Scalar>& p) {
        p.bind(master.buffers_.values() + eb[j].offset, buffers_.grads() + eb[j].offset);
        ++j;
      });
    }
  }

 private:
  void bind() {
    params_.bind(net_);
    if constexpr (HasBuffers<Net>) buffers_.bind_visited([&](auto&& v) { net_.visit_buffers(v); });
  }
  Net net_;
  ParameterSet<Scalar> params_, buffers_;
};

}  // namespace clam
