#pragma once
// Continuous latent actions (CLAM): z = z_e, or, with gaussian = true, a diagonal Gaussian
// posterior whose IDM output is [mean; log-variance], sampled with the reparameterisation trick
// in training (z = mean in evaluation) and regularised by kl_weight * KL(q || N(0, I)).
#include <cmath>
#include <string>

#include "../core/error.hpp"
#include "../core/layer.hpp"

namespace clam {

template <class T = float>
class Continuous : public NoParameters {
 public:
  using Scalar = T;
  static constexpr bool is_discrete = false;
  struct Config {
    Index latent_dim = 0;
    bool gaussian = false;
    double kl_weight = 0.0;
  };
  struct Cache {
    Mat<T> eps;  // reparameterisation noise (training, gaussian only)
    T kl = 0;
  };

  explicit Continuous(const Config& c) : cfg_(c) {
    require(c.latent_dim > 0, "Continuous: latent_dim must be positive");
    require(c.kl_weight >= 0, "Continuous: kl_weight must be >= 0");
  }
  Index in_features() const { return cfg_.gaussian ? 2 * cfg_.latent_dim : cfg_.latent_dim; }
  Index out_features() const { return cfg_.latent_dim; }
  const Config& config() const { return cfg_; }

  void forward(const Mat<T>& ze, Mat<T>& z, Cache& c, const Context& ctx) const {
    const Index L = cfg_.latent_dim, n = ze.cols();
    ensure_shape(z, L, n);
    if (!cfg_.gaussian) {
      z = ze;
      c.kl = 0;
      return;
    }
    const auto mu = ze.topRows(L);
    const auto lv = ze.bottomRows(L);
    c.kl = T(0.5) * (mu.array().square() + lv.array().exp() - T(1) - lv.array()).sum() / T(n);
    if (ctx.training) {
      if (!ctx.rng) throw ConfigError("Continuous (gaussian): training needs Context::rng");
      ensure_shape(c.eps, L, n);
      for (Index i = 0; i < c.eps.size(); ++i) c.eps.data()[i] = T(ctx.rng->normal());
      z.array() = mu.array() + c.eps.array() * (T(0.5) * lv.array()).exp();
    } else {
      c.eps.resize(0, 0);
      z = mu;
    }
  }
  void backward(const Mat<T>& ze, const Mat<T>&, const Mat<T>& dz, Mat<T>* dze, Cache& c, const Context&) {
    if (!dze) return;
    const Index L = cfg_.latent_dim, n = ze.cols();
    ensure_shape(*dze, in_features(), n);
    if (!cfg_.gaussian) {
      *dze = dz;
      return;
    }
    const auto mu = ze.topRows(L);
    const auto lv = ze.bottomRows(L);
    const T w = T(cfg_.kl_weight) / T(n);
    dze->topRows(L) = dz + w * mu;
    if (c.eps.size() > 0)
      dze->bottomRows(L).array() = dz.array() * c.eps.array() * T(0.5) * (T(0.5) * lv.array()).exp() + w * T(0.5) * (lv.array().exp() - T(1));
    else
      dze->bottomRows(L).array() = w * T(0.5) * (lv.array().exp() - T(1));
  }
  T aux_loss(const Cache& c) const { return cfg_.gaussian ? T(cfg_.kl_weight) * c.kl : T(0); }
  bool has_aux_gradient() const { return cfg_.gaussian && cfg_.kl_weight > 0; }  // the KL term
  void update(const Mat<T>&, Cache&) {}

 private:
  Config cfg_;
};

}  // namespace clam
