// A loss whose forward_backward is not a template on the scalar type: SupervisedTrainer must say
// what the slot expects in one line.
#include <clam/models/mlp_variant.hpp>
#include <clam/train/supervised.hpp>

struct FloatOnlyLoss {
  static float forward_backward(const clam::Mat<float>& pred, const clam::Mat<float>& target, clam::Mat<float>* grad, float scale = 1) {
    if (grad) *grad = scale * (pred - target);
    return 0.5f * (pred - target).squaredNorm();
  }
};

using Trainer = clam::SupervisedTrainer<clam::MlpNet<float>, FloatOnlyLoss>;
Trainer::Config config;
