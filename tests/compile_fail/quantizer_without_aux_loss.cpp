// A quantizer without aux_loss(cache): LatentActionModel must name the missing member in one line.
#include <clam/models/latent_action_model.hpp>
#include <clam/models/mlp_variant.hpp>

template <class T>
struct Clipped : clam::NoParameters {
  using Scalar = T;
  static constexpr bool is_discrete = false;
  struct Config {
    clam::Index latent_dim = 4;
  };
  struct Cache {};
  explicit Clipped(const Config& c) : d(c.latent_dim) {}
  clam::Index in_features() const { return d; }
  clam::Index out_features() const { return d; }
  void forward(const clam::Mat<T>& ze, clam::Mat<T>& z, Cache&, const clam::Context&) const { z = ze.cwiseMax(T(-1)).cwiseMin(T(1)); }
  void backward(const clam::Mat<T>&, const clam::Mat<T>&, const clam::Mat<T>& dz, clam::Mat<T>* dze, Cache&, const clam::Context&) {
    if (dze) *dze = dz;
  }
  void update(const clam::Mat<T>&, Cache&) {}
  clam::Index d;
};

using Lam = clam::LatentActionModel<clam::MlpNet<float>, clam::MlpNet<float>, Clipped<float>, clam::MlpNet<float>>;
Lam::Config config;
