#pragma once
// The Layer concept: what a type must provide to be composed by Sequential, Residual, Repeat,
// Network and the models. See docs/architecture.md, "How to add a layer".
#include <concepts>
#include <string_view>

#include "context.hpp"
#include "parameters.hpp"
#include "rng.hpp"
#include "tensor.hpp"

namespace clam {

namespace detail {
template <class T>
struct ParamProbe {
  void operator()(std::string_view, Param<T>&) const {}
};
}  // namespace detail

// Requirements, each named so a compile error says which one a user type misses:
//  - Scalar, Config and Cache member types; constructible from Config;
//  - in_features() / out_features(): rows of the input and output matrices;
//  - visit_params(v): calls v(name, Param<Scalar>&) for every parameter;
//  - init(rng): PyTorch-compatible default initialisation of the parameters;
//  - forward(x, y, cache, ctx) const: y = f(x); in training mode it stores in `cache` what
//    backward needs. It never touches the parameters, so threads can share a layer.
//  - backward(x, y, dy, dx, cache, ctx): ADDS dL/dparams into the gradients and writes dL/dx
//    into *dx (dx may be nullptr when the caller needs no input gradient).
template <class L>
concept HasLayerTypes = requires {
  typename L::Scalar;
  typename L::Config;
  typename L::Cache;
};
template <class L>
concept HasFeatureCounts = requires(const L& l) {
  { l.in_features() } -> std::convertible_to<Index>;
  { l.out_features() } -> std::convertible_to<Index>;
};
template <class L>
concept HasParameters = requires(L& l, Rng& rng) {
  l.visit_params(detail::ParamProbe<typename L::Scalar>{});
  l.init(rng);
};
// Optional: visit_buffers(v) calls v(name, Param<Scalar>&) for every tensor that is state but
// not trained by gradient (a VQ codebook updated by EMA, usage counts). Network keeps them in a
// second buffer (buffers()): checkpoints save them, optimizers and clipping never see them.
template <class L>
concept HasBuffers = requires(L& l) { l.visit_buffers(detail::ParamProbe<typename L::Scalar>{}); };
template <class L>
concept HasForwardBackward = requires(L& l, const L& cl, const Mat<typename L::Scalar>& x, Mat<typename L::Scalar>& y,
                                      Mat<typename L::Scalar>* dx, typename L::Cache& c, const Context& ctx) {
  cl.forward(x, y, c, ctx);
  l.backward(x, x, x, dx, c, ctx);
};

template <class L>
concept Layer = HasLayerTypes<L> && std::constructible_from<L, const typename L::Config&> && HasFeatureCounts<L> &&
                HasParameters<L> && HasForwardBackward<L>;

// Use in templates to turn a concept failure into one readable line.
#define CLAM_REQUIRE_LAYER(L)                                                                                      \
  static_assert(::clam::HasLayerTypes<L>, #L " must define member types Scalar, Config and Cache");               \
  static_assert(::clam::HasFeatureCounts<L>, #L " must define in_features() and out_features()");                 \
  static_assert(::clam::HasParameters<L>, #L " must define visit_params(visitor) and init(Rng&)");                 \
  static_assert(::clam::HasForwardBackward<L>,                                                                     \
                #L " must define forward(x, y, cache, ctx) const and backward(x, y, dy, dx*, cache, ctx)")

// A layer without parameters can inherit this for the parameter part of the concept.
struct NoParameters {
  template <class V>
  void visit_params(V&&) {}
  void init(Rng&) {}
};

}  // namespace clam
