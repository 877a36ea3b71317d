#pragma once
// Network<Net>: owns a layer (usually a composite) together with its parameter buffer.
// This is "one model": the unit an optimizer steps, a checkpoint stores, and a trainer holds.
#include <cstdint>
#include <utility>

#include "layer.hpp"
#include "parameters.hpp"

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
  void zero_grad() { params_.zero_grad(); }

 private:
  void bind() {
    params_.bind(net_);
    if constexpr (HasBuffers<Net>) buffers_.bind_visited([&](auto&& v) { net_.visit_buffers(v); });
  }
  Net net_;
  ParameterSet<Scalar> params_, buffers_;
};

}  // namespace clam
