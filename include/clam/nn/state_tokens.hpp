#pragma once
// StateTokens: a state vector -> a short sequence of tokens, so that a transformer (e.g. the ACT
// policy head) can attend to a low-dimensional state the way it attends to image tokens.
//   input  (features, B): one state per column
//   output (dim, B * tokens): column b * tokens + i is token i of state b
// Token i = W_i x + b_i: one Linear(features -> tokens * dim) whose (tokens * dim, B) output has
// the bytes of the (dim, B * tokens) token matrix, so no copy. Each token is its own learned view
// of the whole state (a split of the state into groups is the special case of a block-structured
// W), and its bias b_i is a learned per-token offset: the tokens need no positional embedding.
// Parameter names: proj.weight (tokens * dim, features), proj.bias.
#include <string>

#include "../core/error.hpp"
#include "linear.hpp"

namespace clam {

template <class T = float>
class StateTokens {
 public:
  using Scalar = T;
  struct Config {
    Index features = 0, tokens = 1, dim = 0;
  };
  struct Cache {};

  explicit StateTokens(const Config& c) : cfg_(checked(c)), proj_(typename Linear<T>::Config{c.features, c.tokens * c.dim}) {}
  Index in_features() const { return cfg_.features; }
  Index out_features() const { return cfg_.dim; }
  Index tokens() const { return cfg_.tokens; }

  template <class V>
  void visit_params(V&& v) {
    visit_scoped(proj_, "proj", v);
  }
  void init(Rng& rng) { proj_.init(rng); }

  void forward(const Mat<T>& x, Mat<T>& y, Cache&, const Context&) const {
    if (x.rows() != cfg_.features)
      throw ShapeError("StateTokens: input has " + std::to_string(x.rows()) + " rows, expected " + std::to_string(cfg_.features));
    ensure_shape(y, cfg_.dim, x.cols() * cfg_.tokens);
    MatMap<T> ym(y.data(), cfg_.tokens * cfg_.dim, x.cols());
    proj_.apply(x, ym);
  }
  void backward(const Mat<T>& x, const Mat<T>&, const Mat<T>& dy, Mat<T>* dx, Cache&, const Context&) {
    const ConstMatMap<T> g(dy.data(), cfg_.tokens * cfg_.dim, x.cols());
    proj_.weight().grad().noalias() += g * x.transpose();
    proj_.bias().grad().col(0) += g.rowwise().sum();
    if (!dx) return;
    ensure_shape(*dx, cfg_.features, x.cols());
    dx->noalias() = proj_.weight().value().transpose() * g;
  }

 private:
  static const Config& checked(const Config& c) {
    require(c.features > 0 && c.tokens > 0 && c.dim > 0, "StateTokens: features, tokens and dim must be positive (got " +
                                                             std::to_string(c.features) + ", " + std::to_string(c.tokens) + ", " +
                                                             std::to_string(c.dim) + ")");
    return c;
  }
  Config cfg_;
  Linear<T> proj_;
};

}  // namespace clam
