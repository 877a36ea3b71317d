#pragma once
// Stage1Trainer<Lam, Loss, Optim>: Algorithm 1, stage 1 (latent action model + action decoder).
//   for iter = 1 .. N_C:
//     update IDM and FDM with L_recon on a D_unlabeled batch                     (every step)
//     if iter % K == 0: update decoder AND IDM with beta * L_action on D_labeled  (joint training)
// With joint training the decoder term is added to the same step's LAM loss (L_CLAM = L_recon +
// beta L_action), so one clipped LAM update sees both; the decoder has its own optimizer. With
// joint = false (the LAPO-style ablation) stage 1 is reconstruction only and
// train_decoder_frozen() fits the decoder afterwards on a frozen IDM.
// Defaults follow the reference implementation: LAM AdamW 3e-4 / wd 1e-3 with linear warm-up,
// decoder AdamW 1e-3 / wd 0.01, gradient clip 1.0, batch 128, K = 2, beta = 1.
// Data-parallel steps (OpenMP builds, Config::threads): the batch's columns are split over the
// threads; each thread runs the forward and backward passes of its columns on a gradient replica
// of the model (LatentActionModel::share_values_of: the same parameter values, its own gradients,
// caches and dropout stream), with its products on its own thread; the replicas' gradients are
// added to the model's and the clipped update is made once, as on one thread. The loss of each
// part is weighted by its share of the columns, so the summed gradient is the full batch's (the
// losses are means over columns). Results depend on the thread count (sums in another order,
// other dropout draws), not on timing. Kept on one thread: quantizers with buffers or training
// state (a VQ codebook updated from the whole batch's z_e), quantizers with an auxiliary gradient
// (its 1 / batch factor is per part), EIGEN_USE_BLAS builds (the BLAS threads each product and is
// never called from a parallel region), phase-timing builds, and batches too small to split.
#include <algorithm>
#include <cstdint>
#include <string>
#include <vector>

#include "../core/error.hpp"
#include "../core/gemm.hpp"
#include "../core/gradient_replicas.hpp"
#include "../core/parallel.hpp"
#include "../core/phase_timer.hpp"
#include "../data/window_sampler.hpp"
#include "../io/checkpoint.hpp"
#include "../loss/loss.hpp"
#include "../loss/mse.hpp"
#include "../models/observation_kind.hpp"
#include "../optim/adam.hpp"
#include "../optim/clip.hpp"
#include "../optim/optimizer.hpp"
#include "../optim/scaled_step.hpp"
#include "../optim/schedule.hpp"
#include "../quant/quantizer.hpp"
#include "progress.hpp"

namespace clam {

struct Stage1Stats {
  std::int64_t step = 0;
  double recon = 0, aux = 0, action = 0;  // running averages
};

template <class Lam, class Loss = MseLoss, template <class> class Optim = AdamW>
class Stage1Trainer {
 public:
  using T = typename Lam::Scalar;
  using Optimizer = Optim<T>;
  CLAM_REQUIRE_LOSS(Loss, T);
  CLAM_REQUIRE_RESUMABLE_OPTIMIZER(Optim<T>, T);

  struct Config {
    std::int64_t steps = 10000;  // N_C
    Index batch_size = 128, decoder_batch_size = 128;
    Index decoder_every = 2;     // K
    double beta = 1.0;           // weight of the action-decoder loss
    bool joint = true;           // joint training of decoder and IDM
    typename Optimizer::Config lam_optim = detail::optim_defaults<typename Optimizer::Config>(3e-4, 1e-3);
    typename Optimizer::Config decoder_optim = detail::optim_defaults<typename Optimizer::Config>(1e-3, 0.01);
    std::int64_t warmup_steps = 0;  // reference: 25k at 500k steps
    double warmup_start = 1e-3;
    double clip = 1.0;
    std::uint64_t seed = 0;
    // Image data: random-shift augmentation of every training batch, one shift per window
    // (data/random_shift.hpp; pad 0 = off). Held-out scoring and annotation are never shifted.
    RandomShift shift{};
    // Threads of a data-parallel step (OpenMP builds only; see the top of this file): 0 = OpenMP's
    // own count (omp_get_max_threads), 1 = one thread. Without OpenMP every step runs on one.
    int threads = 0;
    LogOptions log{};
  };

  // `unlabeled` and `labeled` must outlive the trainer (the samplers keep references).
  Stage1Trainer(Lam& lam, const TrajectoryDataset<T>& unlabeled, const TrajectoryDataset<T>& labeled, Config cfg)
      : lam_(&lam), cfg_(std::move(cfg)), unl_(unlabeled, lam.context(), cfg_.seed * 2 + 1, cfg_.shift),
        lab_(labeled, lam.context(), cfg_.seed * 2 + 2, cfg_.shift), idm_opt_(cfg_.lam_optim), fdm_opt_(cfg_.lam_optim),
        quant_opt_(cfg_.lam_optim), dec_opt_(cfg_.decoder_optim), rng_(cfg_.seed ^ 0x5851F42D4C957F2Dull) {
    require(cfg_.steps >= 0, "Stage1Trainer: steps must be >= 0");
    require(cfg_.batch_size > 0 && cfg_.decoder_batch_size > 0, "Stage1Trainer: batch sizes must be positive");
    require(cfg_.decoder_every >= 1, "Stage1Trainer: decoder_every (K) must be >= 1 (got " + std::to_string(cfg_.decoder_every) + ")");
    require(cfg_.beta >= 0, "Stage1Trainer: beta must be >= 0");
    require(cfg_.clip >= 0, "Stage1Trainer: clip must be >= 0");
    require(cfg_.threads >= 0, "Stage1Trainer: threads must be >= 0 (0: OpenMP's count; got " + std::to_string(cfg_.threads) + ")");
    require_observations_fit(lam, unlabeled, "Stage1Trainer: the unlabelled set");
    require_observations_fit(lam, labeled, "Stage1Trainer: the labelled set");
    if (labeled.act_dim() != lam.act_dim())
      throw DataError("Stage1Trainer: the labelled set must have " + std::to_string(lam.act_dim()) + " action features (got " +
                      std::to_string(labeled.act_dim()) + ")");
    sched_ = cfg_.warmup_steps > 0 ? LrSchedule::linear_warmup(cfg_.warmup_steps, cfg_.warmup_start) : LrSchedule::constant();
  }

  const Config& config() const { return cfg_; }
  std::int64_t step() const { return step_; }
  const Stage1Stats& stats() const { return stats_; }
  // Threads the last train_step() ran its passes on (1 unless it was data-parallel).
  int last_step_threads() const { return last_threads_; }

  // One iteration of Algorithm 1 (1-based iteration number = step() after the call). The
  // clipping is folded into the optimizer updates (optim/scaled_step.hpp), and the decoder's
  // gradients are zeroed only on the steps that use them: after a step the gradient buffers hold
  // the unclipped gradients of the last step that computed them.
  void train_step() {
    ++step_;
    const bool decoder_step = step_ % cfg_.decoder_every == 0;
    const bool decoder_update = decoder_step && cfg_.joint;
    last_threads_ = data_parallel_workers();
    if (last_threads_ == 1) zero_grads(*lam_, decoder_update);  // data-parallel: each part zeroes its own, on its thread
    {
      CLAM_PHASE("gather batch");
      unl_.next_batch(cfg_.batch_size, window_);
    }
    T aux = 0, recon = 0, action = 0;
    if (const int workers = last_threads_; workers > 1) {
      {
        CLAM_PHASE("gather batch");
        if (decoder_update) lab_.next_batch(cfg_.decoder_batch_size, lab_window_, &lab_actions_);
      }
      data_parallel_passes(workers, decoder_update, recon, aux, action);
    } else {
      const Context ctx = Context::train(rng_);
      recon = lam_->template reconstruction_pass<Loss>(window_, cache_, ctx, T(1), &aux);
      lam_->quantizer().net().update(cache_.z_e, cache_.quant);
      if (decoder_update) {
        {
          CLAM_PHASE("gather batch");
          lab_.next_batch(cfg_.decoder_batch_size, lab_window_, &lab_actions_);
        }
        action = lam_->template action_pass<Loss>(lab_window_, lab_actions_, cache_, ctx, T(cfg_.beta), true);
      }
    }
    const double f = sched_.factor(step_ - 1);
    // A quantizer with parameters (a VQ codebook learned by gradient) is stepped with the LAM;
    // buffers (an EMA codebook) never are.
    const bool step_quant = lam_->quantizer().params().count() > 0;
    T coef = T(1);  // clip_grad_norm's factor over IDM + FDM (+ quantizer)
    if (cfg_.clip > 0)
      coef = clip_coefficient(T(cfg_.clip), step_quant ? grad_norm(lam_->idm().params(), lam_->fdm().params(), lam_->quantizer().params())
                                                       : grad_norm(lam_->idm().params(), lam_->fdm().params()));
    step_scaled(idm_opt_, lam_->idm().params(), f, coef);
    step_scaled(fdm_opt_, lam_->fdm().params(), f, coef);
    if (step_quant) step_scaled(quant_opt_, lam_->quantizer().params(), f, coef);
    if (decoder_update) step_decoder();
    const double a = 0.98;
    stats_.step = step_;
    stats_.recon = step_ == 1 ? recon : a * stats_.recon + (1 - a) * recon;
    stats_.aux = step_ == 1 ? aux : a * stats_.aux + (1 - a) * aux;
    if (decoder_update) stats_.action = stats_.action == 0 ? action : a * stats_.action + (1 - a) * action;
  }

  // Runs until cfg.steps (continuing from a resumed step), with progress and optional CSV.
  void run() {
    ProgressLog log("stage1", cfg_.steps, {"recon", "aux", "action"}, cfg_.log.every, cfg_.log.csv, cfg_.log.quiet ? nullptr : stderr);
    log.set_first_step(step_ + 1);
    while (step_ < cfg_.steps) {
      train_step();
      log.log(step_, {stats_.recon, stats_.aux, stats_.action});
    }
  }

  // No joint training: fit the decoder on z from the frozen IDM (as many decoder updates as joint
  // training would have made, N_C / K, unless given).
  void train_decoder_frozen(std::int64_t steps = -1) {
    if (steps < 0) steps = cfg_.steps / cfg_.decoder_every;
    ProgressLog log("decoder", steps, {"action"}, cfg_.log.every, "", cfg_.log.quiet ? nullptr : stderr);
    for (std::int64_t s = 0; s < steps; ++s) {
      const Context ctx = Context::eval();  // the LAM is frozen: no dropout, no VQ update
      lam_->decoder().zero_grad();
      lab_.next_batch(cfg_.decoder_batch_size, lab_window_, &lab_actions_);
      const T loss = lam_->template action_pass<Loss>(lab_window_, lab_actions_, cache_, ctx, T(cfg_.beta), false);
      step_decoder();
      stats_.action = s == 0 ? loss : 0.98 * stats_.action + 0.02 * loss;
      log.log(s + 1, {stats_.action});
    }
  }

  // Everything needed to resume exactly: parameters, optimizer states, step, sampler positions, RNG.
  void save(Checkpoint& ck) const {
    ck.set_meta("kind", "clam-stage1-state");
    lam_->save(ck, "lam.");
    idm_opt_.save(ck, "optim.idm.");
    fdm_opt_.save(ck, "optim.fdm.");
    quant_opt_.save(ck, "optim.quantizer.");
    dec_opt_.save(ck, "optim.decoder.");
    ck.put_scalar<std::int64_t>("trainer.step", step_);
    const std::int64_t pos[4] = {unl_.epoch(), unl_.position(), lab_.epoch(), lab_.position()};
    ck.put<std::int64_t>("trainer.sampler_positions", pos, {4});
    const auto rs = rng_.state();
    ck.put<std::uint64_t>("trainer.rng", rs.data(), {rs.size()});
    if constexpr (HasTrainingState<Quant>) lam_->quantizer().net().save_state(ck, kQuantizerState);
    const double st[3] = {stats_.recon, stats_.aux, stats_.action};
    ck.put<double>("trainer.stats", st, {3});
  }
  void save(const std::string& path) const {
    Checkpoint ck;
    save(ck);
    ck.write(path);
  }
  void load(const Checkpoint& ck) {
    if (!ck.has_meta("kind") || ck.meta("kind") != "clam-stage1-state")
      throw CheckpointError(ck.source() + ": not a stage-1 training state checkpoint");
    // Read everything first; the model is changed only when all of it is valid.
    std::int64_t pos[4];
    Rng::State rs{};
    double st[3];
    const auto step = ck.get_scalar<std::int64_t>("trainer.step");
    ck.get<std::int64_t>("trainer.sampler_positions", std::span<std::int64_t>(pos, 4), {4});
    ck.get<std::uint64_t>("trainer.rng", std::span<std::uint64_t>(rs), {rs.size()});
    if constexpr (HasTrainingState<Quant>) {  // validated on a copy: nothing changes if it is bad
      Quant probe = lam_->quantizer().net();
      probe.load_state(ck, kQuantizerState);
    }
    ck.get<double>("trainer.stats", std::span<double>(st, 3), {3});
    Optimizer io = idm_opt_, fo = fdm_opt_, qo = quant_opt_, dop = dec_opt_;
    io.load(ck, "optim.idm.", lam_->idm().params());
    fo.load(ck, "optim.fdm.", lam_->fdm().params());
    qo.load(ck, "optim.quantizer.", lam_->quantizer().params());
    dop.load(ck, "optim.decoder.", lam_->decoder().params());
    lam_->load(ck, "lam.");
    idm_opt_ = io;
    fdm_opt_ = fo;
    quant_opt_ = qo;
    dec_opt_ = dop;
    step_ = step;
    unl_.seek(pos[0], pos[1]);
    lab_.seek(pos[2], pos[3]);
    rng_.set_state(rs);
    if constexpr (HasTrainingState<Quant>) lam_->quantizer().net().load_state(ck, kQuantizerState);
    stats_ = {step, st[0], st[1], st[2]};
  }
  void load(const std::string& path) { load(Checkpoint::read(path)); }

 private:
  // Quantizers with training state of their own (VectorQuantizer's restart generator) save it
  // with the training state, so a resumed run restarts the same codes the same way. The prefix
  // keeps the name of earlier checkpoints: "trainer.quantizer_rng".
  using Quant = typename Lam::QuantNet;
  static constexpr const char* kQuantizerState = "trainer.quantizer_";
  // Threads for this step's passes (1: the plain path).
  int data_parallel_workers() const {
#if defined(_OPENMP) && !defined(CLAM_PHASE_TIMING) && !defined(EIGEN_USE_BLAS)
    if constexpr (requires(Lam& l) { l.share_values_of(l); }) {
      if (HasBuffers<Quant> || HasTrainingState<Quant> || quantizer_has_aux_gradient(lam_->quantizer().net())) return 1;
      constexpr Index kMinColumns = 8;  // per thread: fewer and the split costs more than it gains
      const Index most = std::min(cfg_.batch_size, cfg_.decoder_batch_size) / kMinColumns;
      const int want = cfg_.threads > 0 ? cfg_.threads : parallel::workers_for(std::size_t(1) << 20);
      return static_cast<int>(std::max<Index>(1, std::min<Index>(want, most)));
    }
#endif
    return 1;
  }

  // The gradients this step accumulates into (the decoder's only on the steps that update it).
  static void zero_grads(Lam& m, bool decoder_update) {
    m.idm().zero_grad();
    m.fdm().zero_grad();
    m.quantizer().zero_grad();
    if (decoder_update) m.decoder().zero_grad();
  }
  // One thread's share of a data-parallel step.
  struct Part {
    Rng rng{0};
    typename Lam::Cache cache;
    Mat<T> window, lab_window, lab_actions;
    T recon = 0, aux = 0, action = 0;
  };
  // The reconstruction pass (and, on a decoder step, the joint action pass) over window_ (and
  // lab_window_) split by columns over `workers` threads; the model's gradients end up as the
  // sum of all parts', recon / aux / action as the column-weighted means.
  void data_parallel_passes(int workers, bool decoder_update, T& recon, T& aux, T& action) {
    if constexpr (requires(Lam& l) { l.share_values_of(l); }) {
      const auto W = static_cast<std::size_t>(workers);
      const bool replicas_zero = replicas_.prepare(*lam_, W);
      parts_.resize(W);
      for (std::size_t w = 0; w < W; ++w) parts_[w].rng = Rng(rng_());  // each part its own dropout stream
      const Index B = window_.cols(), BL = decoder_update ? lab_window_.cols() : 0;
      auto first = [&](Index n, std::size_t w) { return n * static_cast<Index>(w) / workers; };
      parallel::for_tasks(W, workers, [&](std::size_t w, int) {
        Part& p = parts_[w];
        const SingleThreadedProducts one_thread;  // this part's products on this thread
        Lam& m = w == 0 ? *lam_ : replicas_[w];
        if (w == 0)
          zero_grads(m, decoder_update);  // the model's own, on thread 0
        else if (!replicas_zero)
          zero_grads(m, true);
        const Context ctx = Context::train(p.rng);
        const Index b0 = first(B, w), n = first(B, w + 1) - b0;
        p.window = window_.middleCols(b0, n);
        p.recon = m.template reconstruction_pass<Loss>(p.window, p.cache, ctx, T(n) / T(B), &p.aux);
        p.action = 0;
        if (decoder_update) {
          const Index l0 = first(BL, w), nl = first(BL, w + 1) - l0;
          p.lab_window = lab_window_.middleCols(l0, nl);
          p.lab_actions = lab_actions_.middleCols(l0, nl);
          p.action = m.template action_pass<Loss>(p.lab_window, p.lab_actions, p.cache, ctx, T(cfg_.beta) * T(nl) / T(BL), true);
        }
      });
      recon = aux = action = 0;
      for (std::size_t w = 0; w < W; ++w) {
        const T share = T(first(B, w + 1) - first(B, w)) / T(B);
        recon += share * parts_[w].recon;
        aux += share * parts_[w].aux;
        if (decoder_update) action += T(first(BL, w + 1) - first(BL, w)) / T(BL) * parts_[w].action;
      }
      for (std::size_t w = 1; w < W; ++w) {
        Lam& r = replicas_[w];
        lam_->idm().params().move_grads_from(r.idm().params());
        lam_->fdm().params().move_grads_from(r.fdm().params());
        lam_->quantizer().params().move_grads_from(r.quantizer().params());
        if (decoder_update) lam_->decoder().params().move_grads_from(r.decoder().params());  // else untouched: still zero
      }
      replicas_.summed();
    } else {
      (void)workers;
      (void)decoder_update;
      (void)recon;
      (void)aux;
      (void)action;
    }
  }

  // The decoder's clipped update (its own norm and optimizer).
  void step_decoder() {
    const T coef = cfg_.clip > 0 ? clip_coefficient(T(cfg_.clip), grad_norm(lam_->decoder().params())) : T(1);
    step_scaled(dec_opt_, lam_->decoder().params(), 1.0, coef);
  }
  Lam* lam_;
  Config cfg_;
  WindowSampler<T> unl_, lab_;
  Optimizer idm_opt_, fdm_opt_, quant_opt_, dec_opt_;
  LrSchedule sched_ = LrSchedule::constant();
  Rng rng_;
  std::int64_t step_ = 0;
  Stage1Stats stats_;
  typename Lam::Cache cache_;
  Mat<T> window_, lab_window_, lab_actions_;
  GradientReplicas<Lam> replicas_;  // data-parallel steps: the models of threads 1 .. workers - 1
  std::vector<Part> parts_;
  int last_threads_ = 1;
};

}  // namespace clam
