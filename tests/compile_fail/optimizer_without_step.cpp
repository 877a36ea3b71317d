// A custom optimizer without step(ParameterSet&, lr_factor): Stage1Trainer must say so in one line.
#include <clam/models/mlp_variant.hpp>
#include <clam/train/stage1_trainer.hpp>

template <class T>
struct NoStep {
  struct Config {
    double lr = 1e-3;
  };
  explicit NoStep(const Config&) {}
  void save(clam::Checkpoint&, const std::string&) const {}
  void load(const clam::Checkpoint&, const std::string&, const clam::ParameterSet<T>&) {}
};

using Trainer = clam::Stage1Trainer<clam::MlpLatentActionModel<float>, clam::MseLoss, NoStep>;
Trainer::Config config;
