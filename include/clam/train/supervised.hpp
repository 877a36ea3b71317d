#pragma once
// SupervisedTrainer<Net, Loss, Optim>: minibatch regression of targets Y (out, n) from inputs
// X (in, n). Trains the latent policy (stage 2), the BC / VPT / BC-Expert policies, the VPT IDM,
// the LAPA action head and a post-hoc action decoder. Seeded shuffling, warm-up, clipping.
#include <cstdint>
#include <numeric>
#include <string>
#include <vector>

#include "../core/error.hpp"
#include "../core/network.hpp"
#include "../core/layer.hpp"
#include "../loss/loss.hpp"
#include "../loss/mse.hpp"
#include "../optim/adam.hpp"
#include "../optim/clip.hpp"
#include "../optim/optimizer.hpp"
#include "../optim/schedule.hpp"
#include "progress.hpp"

namespace clam {

template <class Net, class Loss = MseLoss, template <class> class Optim = AdamW>
class SupervisedTrainer {
 public:
  using T = typename Net::Scalar;
  using Optimizer = Optim<T>;
  CLAM_REQUIRE_LAYER(Net);
  CLAM_REQUIRE_LOSS(Loss, T);
  CLAM_REQUIRE_OPTIMIZER(Optim<T>, T);

  struct Config {
    std::int64_t steps = 1000;
    Index batch_size = 128;
    typename Optimizer::Config optim{};
    std::int64_t warmup_steps = 0;
    double clip = 1.0;  // 0 disables clipping
    std::uint64_t seed = 0;
    std::string name = "supervised";
    LogOptions log{};
  };

  SupervisedTrainer(Network<Net>& net, Config cfg) : net_(&net), cfg_(std::move(cfg)), opt_(cfg_.optim) {
    require(cfg_.steps >= 0, cfg_.name + ": steps must be >= 0");
    require(cfg_.batch_size > 0, cfg_.name + ": batch_size must be positive (got " + std::to_string(cfg_.batch_size) + ")");
  }
  Optimizer& optimizer() { return opt_; }

  // Returns the final running-average loss.
  double fit(const Mat<T>& X, const Mat<T>& Y) {
    if (X.cols() != Y.cols() || X.cols() == 0)
      throw ShapeError(cfg_.name + ": " + std::to_string(X.cols()) + " inputs vs " + std::to_string(Y.cols()) + " targets");
    if (X.rows() != net_->in_features() || Y.rows() != net_->out_features())
      throw ShapeError(cfg_.name + ": data is " + std::to_string(X.rows()) + " -> " + std::to_string(Y.rows()) + ", network is " +
                       std::to_string(net_->in_features()) + " -> " + std::to_string(net_->out_features()));
    const Index n = X.cols(), b = std::min<Index>(cfg_.batch_size, n);
    std::vector<Index> order(static_cast<std::size_t>(n));
    std::iota(order.begin(), order.end(), Index(0));
    Rng rng(cfg_.seed), drop_rng(cfg_.seed ^ 0xD1B54A32D192ED03ull);
    std::size_t pos = order.size();
    const LrSchedule sched = cfg_.warmup_steps > 0 ? LrSchedule::linear_warmup(cfg_.warmup_steps) : LrSchedule::constant();
    ProgressLog log(cfg_.name, cfg_.steps, {"loss"}, cfg_.log.every, cfg_.log.csv, cfg_.log.quiet ? nullptr : stderr);
    Mat<T> xb(X.rows(), b), yb(Y.rows(), b), pred, grad;
    typename Net::Cache cache;
    double avg = 0;
    for (std::int64_t step = 0; step < cfg_.steps; ++step) {
      for (Index j = 0; j < b; ++j) {
        if (pos == order.size()) {
          for (std::size_t i = order.size(); i > 1; --i) std::swap(order[i - 1], order[rng.below(i)]);
          pos = 0;
        }
        const Index k = order[pos++];
        xb.col(j) = X.col(k);
        yb.col(j) = Y.col(k);
      }
      const Context ctx = Context::train(drop_rng);
      net_->zero_grad();
      net_->forward(xb, pred, cache, ctx);
      const double loss = Loss::template forward_backward<T>(pred, yb, &grad);
      net_->backward(xb, pred, grad, nullptr, cache, ctx);
      if (cfg_.clip > 0) clip_grad_norm(T(cfg_.clip), net_->params());
      opt_.step(net_->params(), sched.factor(step));
      avg = step == 0 ? loss : 0.98 * avg + 0.02 * loss;
      log.log(step + 1, {loss});
    }
    return avg;
  }

 private:
  Network<Net>* net_;
  Config cfg_;
  Optimizer opt_;
};

// Batched evaluation-mode prediction over all columns of X.
template <class Net>
Mat<typename Net::Scalar> predict(const Network<Net>& net, const Mat<typename Net::Scalar>& X, Index batch = 1024) {
  using T = typename Net::Scalar;
  Mat<T> out(net.out_features(), X.cols()), xb, yb;
  typename Net::Cache cache;
  for (Index s = 0; s < X.cols(); s += batch) {
    const Index n = std::min(batch, X.cols() - s);
    xb = X.middleCols(s, n);
    net.forward(xb, yb, cache, Context::eval());
    out.middleCols(s, n) = yb;
  }
  return out;
}

}  // namespace clam
