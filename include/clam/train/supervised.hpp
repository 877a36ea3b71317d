#pragma once
// SupervisedTrainer<Net, Loss, Optim>: minibatch regression of targets Y (out, n) from inputs
// X (in, n). Trains the latent policy (stage 2), the BC / VPT / BC-Expert policies, the VPT IDM,
// the LAPA action head and a post-hoc action decoder. Seeded shuffling, warm-up, clipping.
// Inputs and targets come from matrices or from a BatchSource that gathers them per batch.
// In OpenMP builds an update is data-parallel (Config::threads), as Stage1Trainer's: the batch's
// columns are split over the threads, each computes its part's gradients on a gradient replica of
// the network (Network::share_values_of) with its own dropout stream, and one clipped update is
// made from their sum (the full batch's gradient to float rounding; the loss is a mean over
// columns). Masked batches, EIGEN_USE_BLAS and phase-timing builds, and batches under 16 columns
// stay on one thread.
#include <algorithm>
#include <cstdint>
#include <numeric>
#include <string>
#include <vector>

#include "../core/error.hpp"
#include "../core/gemm.hpp"
#include "../core/gradient_replicas.hpp"
#include "../core/parallel.hpp"
#include "../core/network.hpp"
#include "../core/layer.hpp"
#include "../loss/loss.hpp"
#include "../loss/mse.hpp"
#include "../optim/adam.hpp"
#include "../optim/clip.hpp"
#include "../optim/optimizer.hpp"
#include "../optim/scaled_step.hpp"
#include "../optim/schedule.hpp"
#include "policy_batches.hpp"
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
    // Threads of a data-parallel update (OpenMP builds only): 0 = OpenMP's count, 1 = one thread.
    int threads = 0;
    std::string name = "supervised";
    LogOptions log{};
  };

  SupervisedTrainer(Network<Net>& net, Config cfg) : net_(&net), cfg_(std::move(cfg)), opt_(cfg_.optim) {
    require(cfg_.steps >= 0, cfg_.name + ": steps must be >= 0");
    require(cfg_.batch_size > 0, cfg_.name + ": batch_size must be positive (got " + std::to_string(cfg_.batch_size) + ")");
    require(cfg_.threads >= 0, cfg_.name + ": threads must be >= 0 (0: OpenMP's count; got " + std::to_string(cfg_.threads) + ")");
  }
  Optimizer& optimizer() { return opt_; }
  // Threads the last update ran its passes on (1 unless it was data-parallel).
  int last_step_threads() const { return last_threads_; }

  // One update on the batch (xb, yb) (and the loss weights `mask`, if given), with learning-rate
  // factor `lr_factor` and `drop_rng` for dropout: what fit() does per step, for callers that
  // batch their own data. Returns the batch's loss.
  double step(const Mat<T>& xb, const Mat<T>& yb, const Mat<T>* mask, double lr_factor, Rng& drop_rng) {
    double loss = 0;
    last_threads_ = mask ? 1 : data_parallel_workers(xb.cols());
    if (last_threads_ > 1) {
      loss = data_parallel_pass(last_threads_, xb, yb, drop_rng);
    } else {
      net_->zero_grad();
      const Context ctx = Context::train(drop_rng);
      net_->forward(xb, pred_, cache_, ctx);
      if (mask) {
        if constexpr (requires { Loss::template forward_backward<T>(pred_, yb, &grad_, T(1), mask); })
          loss = Loss::template forward_backward<T>(pred_, yb, &grad_, T(1), mask);
        else
          throw ConfigError(cfg_.name + ": the loss takes no mask, and this batch source is masked");
      } else {
        loss = Loss::template forward_backward<T>(pred_, yb, &grad_);
      }
      net_->backward(xb, pred_, grad_, nullptr, cache_, ctx);
    }
    // clip_grad_norm folded into the update (optim/scaled_step.hpp)
    const T coef = cfg_.clip > 0 ? clip_coefficient(T(cfg_.clip), grad_norm(net_->params())) : T(1);
    step_scaled(opt_, net_->params(), lr_factor, coef);
    return loss;
  }

  // Returns the final running-average loss.
  double fit(const Mat<T>& X, const Mat<T>& Y) {
    if (X.cols() != Y.cols() || X.cols() == 0)
      throw ShapeError(cfg_.name + ": " + std::to_string(X.cols()) + " inputs vs " + std::to_string(Y.cols()) + " targets");
    return fit(MatrixBatches<T>(X, Y));
  }
  // From any BatchSource (policy_batches.hpp): minibatches gathered as they are drawn, e.g.
  // image frames converted from uint8 per batch; a masked source's mask weights the loss.
  template <class Source>
    requires BatchSource<Source, T>
  double fit(const Source& src) {
    if (src.size() == 0) throw ShapeError(cfg_.name + ": no training samples");
    if (src.input_rows() != net_->in_features() || src.target_rows() != net_->out_features())
      throw ShapeError(cfg_.name + ": data is " + std::to_string(src.input_rows()) + " -> " + std::to_string(src.target_rows()) +
                       ", network is " + std::to_string(net_->in_features()) + " -> " + std::to_string(net_->out_features()));
    const Index n = src.size(), b = std::min<Index>(cfg_.batch_size, n);
    std::vector<Index> order(static_cast<std::size_t>(n)), ids(static_cast<std::size_t>(b));
    std::iota(order.begin(), order.end(), Index(0));
    Rng rng(cfg_.seed), drop_rng(cfg_.seed ^ 0xD1B54A32D192ED03ull);
    std::size_t pos = order.size();
    const LrSchedule sched = cfg_.warmup_steps > 0 ? LrSchedule::linear_warmup(cfg_.warmup_steps) : LrSchedule::constant();
    ProgressLog log(cfg_.name, cfg_.steps, {"loss"}, cfg_.log.every, cfg_.log.csv, cfg_.log.quiet ? nullptr : stderr);
    Mat<T> xb, yb, mask;
    double avg = 0;
    for (std::int64_t step = 0; step < cfg_.steps; ++step) {
      for (Index j = 0; j < b; ++j) {
        if (pos == order.size()) {
          for (std::size_t i = order.size(); i > 1; --i) std::swap(order[i - 1], order[rng.below(i)]);
          pos = 0;
        }
        ids[static_cast<std::size_t>(j)] = order[pos++];
      }
      src.gather(ids, xb, yb, src.masked() ? &mask : nullptr);
      const double loss = this->step(xb, yb, src.masked() ? &mask : nullptr, sched.factor(step), drop_rng);
      avg = step == 0 ? loss : 0.98 * avg + 0.02 * loss;
      log.log(step + 1, {loss});
    }
    return avg;
  }

 private:
  int data_parallel_workers(Index columns) const {
#if defined(_OPENMP) && !defined(CLAM_PHASE_TIMING) && !defined(EIGEN_USE_BLAS)
    constexpr Index kMinColumns = 8;  // per thread
    const int want = cfg_.threads > 0 ? cfg_.threads : parallel::workers_for(std::size_t(1) << 20);
    return static_cast<int>(std::max<Index>(1, std::min<Index>(want, columns / kMinColumns)));
#else
    (void)columns;
    return 1;
#endif
  }
  struct Part {
    Rng rng{0};
    typename Net::Cache cache;
    Mat<T> x, y, pred, grad;
    double loss = 0;
  };
  // Forward and backward of the batch split by columns over `workers` threads; the network's
  // gradients end up as the sum of the parts'. Returns the column-weighted mean loss.
  double data_parallel_pass(int workers, const Mat<T>& xb, const Mat<T>& yb, Rng& drop_rng) {
    const auto W = static_cast<std::size_t>(workers);
    const bool replicas_zero = replicas_.prepare(*net_, W);
    parts_.resize(W);
    for (std::size_t w = 0; w < W; ++w) parts_[w].rng = Rng(drop_rng());
    const Index B = xb.cols();
    auto first = [&](std::size_t w) { return B * static_cast<Index>(w) / workers; };
    parallel::for_tasks(W, workers, [&](std::size_t w, int) {
      Part& p = parts_[w];
      const SingleThreadedProducts one_thread;  // this part's products on this thread
      Network<Net>& m = w == 0 ? *net_ : replicas_[w];
      if (w == 0 || !replicas_zero) m.zero_grad();  // the network's own on thread 0
      const Index b0 = first(w), n = first(w + 1) - b0;
      p.x = xb.middleCols(b0, n);
      p.y = yb.middleCols(b0, n);
      const Context ctx = Context::train(p.rng);
      m.forward(p.x, p.pred, p.cache, ctx);
      p.loss = Loss::template forward_backward<T>(p.pred, p.y, &p.grad, T(n) / T(B));
      m.backward(p.x, p.pred, p.grad, nullptr, p.cache, ctx);
    });
    double loss = 0;
    for (std::size_t w = 0; w < W; ++w) loss += double(first(w + 1) - first(w)) / double(B) * parts_[w].loss;
    for (std::size_t w = 1; w < W; ++w) net_->params().move_grads_from(replicas_[w].params());
    replicas_.summed();
    return loss;
  }

  Network<Net>* net_;
  Config cfg_;
  Optimizer opt_;
  Mat<T> pred_, grad_;
  typename Net::Cache cache_;
  GradientReplicas<Network<Net>> replicas_;  // data-parallel updates: the networks of threads 1 .. workers - 1
  std::vector<Part> parts_;
  int last_threads_ = 1;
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
