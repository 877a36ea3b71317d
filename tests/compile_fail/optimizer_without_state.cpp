// An optimizer that can step but not save or load its state: SupervisedTrainer accepts it (it
// never checkpoints), Stage1Trainer (which resumes) must refuse it in one line.
#include <clam/models/mlp_variant.hpp>
#include <clam/train/stage1_trainer.hpp>
#include <clam/train/supervised.hpp>

template <class T>
struct Stateless {
  struct Config {
    double lr = 1e-3;
  };
  explicit Stateless(const Config& c) : lr(c.lr) {}
  void step(clam::ParameterSet<T>& p, double f) { p.value_vector() -= T(lr * f) * p.grad_vector(); }
  double lr;
};

using Fine = clam::SupervisedTrainer<clam::MlpNet<float>, clam::MseLoss, Stateless>;
Fine::Config fine_config;
using Trainer = clam::Stage1Trainer<clam::MlpLatentActionModel<float>, clam::MseLoss, Stateless>;
Trainer::Config config;
