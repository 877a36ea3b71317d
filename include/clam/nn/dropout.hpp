#pragma once
// Inverted dropout (PyTorch semantics): in training, zero each element with probability p and
// scale survivors by 1/(1-p); in evaluation, the identity.
#include <string>

#include "../core/error.hpp"
#include "../core/layer.hpp"
#include "../core/phase_timer.hpp"

namespace clam {

template <class T = float>
class Dropout : public NoParameters {
 public:
  using Scalar = T;
  struct Config {
    double p = 0.1;
    Index features = 0;
  };
  struct Cache {
    Mat<T> mask;  // 0 or 1/(1-p); empty when the last forward was in eval mode
  };

  explicit Dropout(const Config& c) : cfg_(c) {
    require(c.p >= 0.0 && c.p < 1.0, "Dropout: p must be in [0, 1) (got " + std::to_string(c.p) + ")");
  }
  Index in_features() const { return cfg_.features; }
  Index out_features() const { return cfg_.features; }
  void set_features(Index f) { cfg_.features = f; }
  double p() const { return cfg_.p; }

  void forward(const Mat<T>& x, Mat<T>& y, Cache& c, const Context& ctx) const {
    CLAM_PHASE("dropout");
    ensure_shape(y, x.rows(), x.cols());
    if (!ctx.training || cfg_.p == 0.0) {
      c.mask.resize(0, 0);
      y = x;
      return;
    }
    if (!ctx.rng) throw ConfigError("Dropout: training mode needs Context::rng");
    ensure_shape(c.mask, x.rows(), x.cols());
    const T scale = T(1.0 / (1.0 - cfg_.p));
    for (Index i = 0; i < c.mask.size(); ++i) c.mask.data()[i] = ctx.rng->uniform() < cfg_.p ? T(0) : scale;
    y.array() = x.array() * c.mask.array();
  }
  void backward(const Mat<T>&, const Mat<T>&, const Mat<T>& dy, Mat<T>* dx, Cache& c, const Context&) {
    CLAM_PHASE("dropout");
    if (!dx) return;
    ensure_shape(*dx, dy.rows(), dy.cols());
    if (c.mask.size() == 0)
      *dx = dy;
    else
      dx->array() = dy.array() * c.mask.array();
  }

 private:
  Config cfg_;
};

}  // namespace clam
