#pragma once
// Vector quantisation (VQ-VAE, van den Oord et al. 2017) with an EMA codebook (VQ-VAE-2; Sonnet's
// VectorQuantizerEMA), dead-code restarts, and an optional cosine codebook (Genie-style).
//
//   s(x)      = x                       (L2 mode)     or  x / ||x||          (cosine mode)
//   c_k       = codebook column k       (L2 mode)     or  e_k / ||e_k||      (cosine mode)
//   forward:  k_n = argmin_k ||s(z_e_n) - c_k||^2 (ties: lowest k), z_n = c_{k_n}
//   backward: straight-through plus the commitment gradient,
//             dz_e = J_s^T (dz + 2 beta (s(z_e) - z) / numel),  numel = latent_dim * columns
//   aux_loss: beta * mean ||s(z_e) - sg(z)||^2 (commitment), plus, when ema = false, the codebook
//             loss mean ||sg(s(z_e)) - z||^2 (weight 1, as in VQ-VAE). "mean" is over all
//             elements, as F.mse_loss.
//
// How the codebook learns:
//  - ema = true (default): update() moves each code to the running mean of the inputs assigned to
//    it. "codebook", "ema_cluster_size" and "ema_embed_sum" are buffers (visit_buffers), not
//    parameters: checkpoints save them, no optimizer sees them (AdamW's decoupled weight decay
//    would otherwise shrink them even with zero gradients), and the quantizer has no parameters.
//  - ema = false: the codebook is the one parameter: it gets the codebook-loss gradient and is
//    optimised with the model (give it weight_decay 0, GroupRule{"<scope>.", {}, 0.0}, so it is not
//    decayed). "ema_cluster_size" stays a buffer that tracks usage (for restarts and statistics);
//    update() still has to be called (usage counts, restarts).
// Checkpoint names are the same in both modes and as when all three were parameters.
//
// One training step: forward (it is const and fills the Cache, training or not), backward,
// optimizer step, then update(z_e, cache) with the same z_e and cache. backward reads the chosen
// codes from its z argument, so in EMA mode it does not matter whether update ran before it.
//
// Dead codes: a code whose EMA assignment count falls below dead_code_threshold is restarted at a
// vector of the current batch, chosen as k-means++ does (probability proportional to the squared
// distance to the nearest code, so restarts go where the codebook represents the batch worst),
// plus noise of restart_noise times the batch RMS. The threshold is in assignments PER BATCH
// (EMA-averaged), as in vector-quantize-pytorch's threshold_ema_dead_code: with batch B and K
// codes the mean count is B / K, so B = 128, K = 128, threshold 2 keeps at most 64 codes alive
// (measured on blob data: ~94 of 128 codes restarted every update). Keep it well below B / K.
// A new or restarted code starts with a pseudo-count of max(1, threshold) and an EMA sum
// consistent with it (sum = count * code), so the next EMA step does not undo the restart.
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <span>
#include <string>
#include <type_traits>
#include <vector>

#include "../core/error.hpp"
#include "../core/layer.hpp"
#include "../io/checkpoint.hpp"

namespace clam {

template <class T = float>
class VectorQuantizer {
 public:
  using Scalar = T;
  static constexpr bool is_discrete = true;

  struct Config {
    Index latent_dim = 0;              // code width = in_features = out_features
    Index codebook_size = 128;
    double commitment = 1.0;           // beta of VQ-VAE
    bool ema = true;                   // EMA codebook (true) or codebook-loss gradient (false)
    double decay = 0.99;               // EMA decay of counts and sums
    double eps = 1e-5;                 // Laplace smoothing of the EMA counts
    double dead_code_threshold = 2.0;  // EMA assignments per batch below which a code is dead
    bool restart = true;               // restart dead codes in update()
    bool cosine = false;               // L2-normalised inputs and codes (Genie-style)
    bool data_init = true;             // k-means++ seeding from the first update's batch (both modes)
    double restart_noise = 1e-3;       // noise on restarted / seeded codes, relative to the batch RMS
    std::uint64_t seed = 0;            // for restarts and seeding
  };

  struct Cache {
    std::vector<Index> indices;    // chosen code per column
    std::vector<Index> histogram;  // assignments per code in this batch (codebook_size entries)
    T commitment_loss = 0;         // beta * mean ||s(z_e) - z||^2
    T codebook_loss = 0;           // mean ||s(z_e) - z||^2 when ema = false, else 0
    T quantization_error = 0;      // mean ||s(z_e) - z||^2
    // Scratch, kept here so that repeated forwards of one shape do not allocate.
    Mat<T> scores;      // (K, N): code . input (cosine: similarity)
    Vec<T> code_stat;   // (K): ||c_k||^2 (L2) or ||e_k|| (cosine)
    Mat<T> unit_codes;  // (D, K) cosine only
    Mat<T> unit_in;     // (D, N) cosine only: s(z_e)
    Mat<T> grad_sum;    // (D, K) cosine gradient mode only
  };

  explicit VectorQuantizer(const Config& c)
      : cfg_(c),
        codebook_(c.latent_dim, c.codebook_size),
        cluster_size_(c.codebook_size, 1),
        embed_sum_(c.latent_dim, c.ema ? c.codebook_size : 0),
        rng_(c.seed) {
    auto num = [](double v) { return std::to_string(v); };
    require(c.latent_dim > 0, "VectorQuantizer: latent_dim must be positive (got " + std::to_string(c.latent_dim) + ")");
    require(c.codebook_size > 0,
            "VectorQuantizer: codebook_size must be positive (got " + std::to_string(c.codebook_size) + ")");
    require(std::isfinite(c.commitment) && c.commitment >= 0,
            "VectorQuantizer: commitment must be finite and >= 0 (got " + num(c.commitment) + ")");
    require(c.decay >= 0 && c.decay < 1, "VectorQuantizer: decay must be in [0, 1) (got " + num(c.decay) + ")");
    require(c.eps > 0 && std::isfinite(c.eps), "VectorQuantizer: eps must be finite and > 0 (got " + num(c.eps) + ")");
    require(std::isfinite(c.dead_code_threshold) && c.dead_code_threshold >= 0,
            "VectorQuantizer: dead_code_threshold must be finite and >= 0 (got " + num(c.dead_code_threshold) + ")");
    require(std::isfinite(c.restart_noise) && c.restart_noise >= 0,
            "VectorQuantizer: restart_noise must be finite and >= 0 (got " + num(c.restart_noise) + ")");
    last_used_.assign(static_cast<std::size_t>(c.codebook_size), 0);
  }

  Index in_features() const { return cfg_.latent_dim; }
  Index out_features() const { return cfg_.latent_dim; }
  Index codebook_size() const { return cfg_.codebook_size; }
  const Config& config() const { return cfg_; }

  template <class V>
  void visit_params(V&& v) {
    if (!cfg_.ema) v("codebook", codebook_);
  }
  template <class V>
  void visit_buffers(V&& v) {
    if (cfg_.ema) v("codebook", codebook_);
    v("ema_cluster_size", cluster_size_);
    if (cfg_.ema) v("ema_embed_sum", embed_sum_);
  }

  // Codes ~ N(0, 1), as rosinality's vq-vae-2-pytorch EMA quantizer. The PyTorch VQ-VAE ports'
  // U(-1/K, 1/K) puts every code within 1/K of the origin, far inside a latent of unit scale, so
  // codes start out indistinguishable in distance and spread only as fast as the codebook loss
  // pulls them; N(0, 1) starts them at the latent's scale, and in cosine mode its directions are
  // uniform on the sphere. With data_init the first update replaces them by k-means++ seeds from
  // data, and ema_cluster_size stays 0 until then (that is how "not seeded yet" is checkpointed).
  void init(Rng& rng) {
    fill_normal(codebook_.value(), rng, 0.0, 1.0);
    if (cfg_.cosine) normalize_codes();
    if (cfg_.data_init) {
      cluster_size_.value().setZero();
      if (cfg_.ema) embed_sum_.value().setZero();
    } else {
      reset_ema_state();
    }
  }

  // Replaces the codebook (e.g. by externally computed k-means centres) and resets the EMA state
  // to match; the quantizer then counts as seeded.
  void set_codebook(const Mat<T>& codes) {
    if (codes.rows() != cfg_.latent_dim || codes.cols() != cfg_.codebook_size)
      throw ShapeError("VectorQuantizer::set_codebook: got " + detail::shape_str(codes.rows(), codes.cols()) +
                       ", expected " + detail::shape_str(cfg_.latent_dim, cfg_.codebook_size));
    codebook_.value() = codes;
    if (cfg_.cosine) normalize_codes();
    reset_ema_state();
  }

  void forward(const Mat<T>& ze, Mat<T>& z, Cache& c, const Context&) const {
    const Index D = cfg_.latent_dim, K = cfg_.codebook_size, N = ze.cols();
    if (ze.rows() != D)
      throw ShapeError("VectorQuantizer: input " + detail::shape_str(ze.rows(), ze.cols()) + " has " +
                       std::to_string(ze.rows()) + " rows, latent_dim is " + std::to_string(D));
    ensure_shape(z, D, N);
    ensure_shape(c.scores, K, N);
    ensure_shape(c.code_stat, K, 1);
    c.indices.resize(static_cast<std::size_t>(N));
    c.histogram.assign(static_cast<std::size_t>(K), 0);
    const auto& E = codebook_.value();
    if (cfg_.cosine) {
      ensure_shape(c.unit_codes, D, K);
      ensure_shape(c.unit_in, D, N);
      for (Index k = 0; k < K; ++k) {
        c.code_stat(k) = E.col(k).norm();
        c.unit_codes.col(k) = E.col(k) / std::max(c.code_stat(k), tiny());
      }
      for (Index n = 0; n < N; ++n) c.unit_in.col(n) = ze.col(n) / std::max(ze.col(n).norm(), tiny());
      c.scores.noalias() = c.unit_codes.transpose() * c.unit_in;
      for (Index n = 0; n < N; ++n) {
        Index best = 0;
        for (Index k = 1; k < K; ++k)
          if (c.scores(k, n) > c.scores(best, n)) best = k;
        c.indices[static_cast<std::size_t>(n)] = best;
        z.col(n) = c.unit_codes.col(best);
      }
    } else {
      // ||x - c||^2 = ||x||^2 - 2 c.x + ||c||^2; ||x||^2 does not change the argmin.
      for (Index k = 0; k < K; ++k) c.code_stat(k) = E.col(k).squaredNorm();
      c.scores.noalias() = E.transpose() * ze;
      for (Index n = 0; n < N; ++n) {
        Index best = 0;
        T best_d = c.code_stat(0) - T(2) * c.scores(0, n);
        for (Index k = 1; k < K; ++k) {
          const T d = c.code_stat(k) - T(2) * c.scores(k, n);
          if (d < best_d) best_d = d, best = k;
        }
        c.indices[static_cast<std::size_t>(n)] = best;
        z.col(n) = E.col(best);
      }
    }
    const Mat<T>& s = cfg_.cosine ? c.unit_in : ze;
    double sq = 0;  // the loss is summed directly, not from the expansion above, to keep its precision
    for (Index n = 0; n < N; ++n) {
      ++c.histogram[static_cast<std::size_t>(c.indices[static_cast<std::size_t>(n)])];
      sq += static_cast<double>((s.col(n) - z.col(n)).squaredNorm());
    }
    const double mse = N > 0 ? sq / static_cast<double>(D * N) : 0.0;
    c.quantization_error = T(mse);
    c.commitment_loss = T(cfg_.commitment * mse);
    c.codebook_loss = cfg_.ema ? T(0) : T(mse);
  }

  void backward(const Mat<T>& ze, const Mat<T>& z, const Mat<T>& dz, Mat<T>* dze, Cache& c, const Context&) {
    const Index D = cfg_.latent_dim, N = ze.cols();
    if (static_cast<Index>(c.indices.size()) != N || z.rows() != D || z.cols() != N || dz.rows() != D || dz.cols() != N)
      throw ShapeError("VectorQuantizer::backward: z_e " + detail::shape_str(ze.rows(), N) + ", z " +
                       detail::shape_str(z.rows(), z.cols()) + ", dz " + detail::shape_str(dz.rows(), dz.cols()) +
                       " and the cache of the last forward (" + std::to_string(c.indices.size()) + " columns) differ");
    if (dze) ensure_shape(*dze, D, N);
    if (N == 0) return;
    const T numel = T(D * N);
    if (dze) {
      const T w = T(2 * cfg_.commitment) / numel;
      if (!cfg_.cosine) {
        *dze = dz + w * (ze - z);
      } else {
        for (Index n = 0; n < N; ++n) {
          auto u = c.unit_in.col(n);
          auto g = dze->col(n);
          g = dz.col(n) + w * (u - z.col(n));
          const T r = ze.col(n).norm();
          if (r > tiny()) {
            g -= u.dot(g) * u;  // Jacobian of x / ||x||: (I - u u^T) / ||x||
            g /= r;
          } else {
            g /= tiny();
          }
        }
      }
    }
    if (cfg_.ema) return;  // EMA codebook: no gradient, by design
    auto G = codebook_.grad();
    const T w = T(2) / numel;
    if (!cfg_.cosine) {
      for (Index n = 0; n < N; ++n) G.col(c.indices[static_cast<std::size_t>(n)]) += w * (z.col(n) - ze.col(n));
      return;
    }
    const Index K = cfg_.codebook_size;
    ensure_shape(c.grad_sum, D, K);
    c.grad_sum.setZero();
    for (Index n = 0; n < N; ++n) c.grad_sum.col(c.indices[static_cast<std::size_t>(n)]) += w * (z.col(n) - c.unit_in.col(n));
    for (Index k = 0; k < K; ++k) {
      if (c.histogram[static_cast<std::size_t>(k)] == 0) continue;
      auto g = c.grad_sum.col(k);
      const auto ek = c.unit_codes.col(k);
      const T r = c.code_stat(k);
      if (r > tiny())
        G.col(k) += (g - ek.dot(g) * ek) / r;
      else
        G.col(k) += g / tiny();
    }
  }

  T aux_loss(const Cache& c) const { return c.commitment_loss + c.codebook_loss; }
  // backward adds the commitment gradient into dz_e, and the codebook-loss gradient without EMA.
  bool has_aux_gradient() const { return cfg_.commitment > 0 || !cfg_.ema; }

  // EMA update, usage counts and dead-code restarts, from the batch of the last forward.
  void update(const Mat<T>& ze, Cache& c) {
    const Index D = cfg_.latent_dim, K = cfg_.codebook_size, N = ze.cols();
    if (ze.rows() != D || static_cast<Index>(c.indices.size()) != N)
      throw ShapeError("VectorQuantizer::update: z_e " + detail::shape_str(ze.rows(), N) +
                       " is not the input of the cached forward (" + std::to_string(c.indices.size()) + " columns)");
    if (N == 0) return;
    const Mat<T>& s = cfg_.cosine ? c.unit_in : ze;
    ++steps_;
    if (cfg_.data_init && !seeded()) {
      // The cached assignment is to the random codes: seed, and let the next batch do the first EMA step.
      dead_.resize(static_cast<std::size_t>(K));
      for (Index k = 0; k < K; ++k) dead_[static_cast<std::size_t>(k)] = k;
      d2_.assign(static_cast<std::size_t>(N), std::numeric_limits<double>::infinity());
      reseed_codes(s);
      return;
    }
    auto cs = cluster_size_.value().col(0);
    const T keep = T(cfg_.decay), add = T(1.0 - cfg_.decay);
    for (Index k = 0; k < K; ++k) {
      const Index h = c.histogram[static_cast<std::size_t>(k)];
      if (h > 0) last_used_[static_cast<std::size_t>(k)] = steps_;
      cs(k) = keep * cs(k) + add * T(h);
    }
    if (cfg_.ema) {
      auto es = embed_sum_.value();
      auto E = codebook_.value();
      es *= keep;
      for (Index n = 0; n < N; ++n) es.col(c.indices[static_cast<std::size_t>(n)]) += add * s.col(n);
      // Laplace smoothing (Sonnet): every count > 0, total unchanged, so no code divides by zero.
      const T total = cs.sum(), eps = T(cfg_.eps);
      for (Index k = 0; k < K; ++k) {
        const T smoothed = (cs(k) + eps) / (total + T(K) * eps) * total;
        E.col(k) = es.col(k) / smoothed;
      }
      if (cfg_.cosine) normalize_codes();
    }
    if (cfg_.restart && cfg_.dead_code_threshold > 0) restart_dead(s, c);
  }

  // Statistics.
  // exp(entropy) of the last batch's code usage: 1 = collapsed onto one code, K = uniform.
  double perplexity(const Cache& c) const {
    Index n = 0;
    for (Index h : c.histogram) n += h;
    if (n == 0) return 0.0;
    double H = 0;
    for (Index h : c.histogram)
      if (h > 0) {
        const double p = static_cast<double>(h) / static_cast<double>(n);
        H -= p * std::log(p);
      }
    return std::exp(H);
  }
  // Fraction of codes assigned at least once in the last `window` calls of update() (0 before
  // any). Not checkpointed: after a resume it reads low until `window` updates have passed.
  double usage(Index window = 100) const {
    Index used = 0;
    for (std::int64_t t : last_used_)
      if (t > 0 && steps_ - t < window) ++used;
    return static_cast<double>(used) / static_cast<double>(cfg_.codebook_size);
  }
  const std::vector<Index>& indices(const Cache& c) const { return c.indices; }
  std::int64_t restarts() const { return restarts_; }   // codes restarted so far (seeding excluded)
  std::int64_t updates() const { return steps_; }
  // True once the codebook holds data (data_init seeding done, set_codebook, or data_init off).
  bool seeded() const { return cluster_size_.value().sum() > T(0); }

  // z for given code indices (e.g. from a discrete latent policy): codebook columns, normalised
  // in cosine mode.
  void decode(std::span<const Index> idx, Mat<T>& z) const {
    ensure_shape(z, cfg_.latent_dim, static_cast<Index>(idx.size()));
    for (std::size_t j = 0; j < idx.size(); ++j) {
      if (idx[j] < 0 || idx[j] >= cfg_.codebook_size)
        throw ShapeError("VectorQuantizer::decode: index " + std::to_string(idx[j]) + " out of range [0, " +
                         std::to_string(cfg_.codebook_size) + ")");
      auto col = z.col(static_cast<Index>(j));
      col = codebook_.value().col(idx[j]);
      if (cfg_.cosine) col /= std::max(col.norm(), tiny());
    }
  }

  Param<T>& codebook() { return codebook_; }
  const Param<T>& codebook() const { return codebook_; }
  const Param<T>& ema_cluster_size() const { return cluster_size_; }
  const Param<T>& ema_embed_sum() const { return embed_sum_; }
  // The restart generator (seeding and dead-code restarts draw from it).
  Rng& rng() { return rng_; }
  // Training state beyond the buffers: the restart generator, as "<prefix>rng", so a resumed run
  // restarts the same codes the same way (quantizer.hpp, HasTrainingState).
  void save_state(Checkpoint& ck, const std::string& prefix) const {
    const auto st = rng_.state();
    ck.put<std::uint64_t>(prefix + "rng", st.data(), {st.size()});
  }
  void load_state(const Checkpoint& ck, const std::string& prefix) {
    Rng::State st{};
    ck.get<std::uint64_t>(prefix + "rng", std::span<std::uint64_t>(st), {st.size()});
    rng_.set_state(st);
  }

 private:
  static constexpr T tiny() { return std::is_same_v<T, float> ? T(1e-12f) : T(1e-12); }
  T prior_count() const { return T(std::max(1.0, cfg_.dead_code_threshold)); }

  void normalize_codes() {
    auto E = codebook_.value();
    for (Index k = 0; k < E.cols(); ++k) E.col(k) /= std::max(E.col(k).norm(), tiny());
  }
  void reset_ema_state() {
    cluster_size_.value().setConstant(prior_count());
    if (cfg_.ema) embed_sum_.value() = prior_count() * codebook_.value();
  }

  void restart_dead(const Mat<T>& s, const Cache& c) {
    const Index K = cfg_.codebook_size, N = s.cols();
    const auto cs = cluster_size_.value().col(0);
    dead_.clear();
    for (Index k = 0; k < K; ++k)
      if (cs(k) < T(cfg_.dead_code_threshold)) dead_.push_back(k);
    if (dead_.empty()) return;
    // Continue k-means++ from the live codebook: d2 = squared distance to the (updated) assigned code.
    const auto E = codebook_.value();
    d2_.resize(static_cast<std::size_t>(N));
    for (Index n = 0; n < N; ++n) {
      const auto e = E.col(c.indices[static_cast<std::size_t>(n)]);
      d2_[static_cast<std::size_t>(n)] = cfg_.cosine ? static_cast<double>((s.col(n) - e / std::max(e.norm(), tiny())).squaredNorm())
                                                    : static_cast<double>((s.col(n) - e).squaredNorm());
    }
    restarts_ += static_cast<std::int64_t>(dead_.size());
    reseed_codes(s);
  }

  // Sets every code in dead_ to a batch vector drawn k-means++-style from d2_ (updated as it goes),
  // plus noise; resets its EMA state to the prior pseudo-count.
  void reseed_codes(const Mat<T>& s) {
    const Index D = cfg_.latent_dim, N = s.cols();
    auto E = codebook_.value();
    auto cs = cluster_size_.value().col(0);
    const double noise = cfg_.restart_noise * std::sqrt(static_cast<double>(s.squaredNorm()) / static_cast<double>(s.size()));
    for (Index k : dead_) {
      double total = 0;
      for (double d : d2_) total += d;
      Index j = 0;
      if (!(total > 0) || !std::isfinite(total)) {
        j = static_cast<Index>(rng_.below(static_cast<std::uint64_t>(N)));  // nothing to prefer: uniform
      } else {
        double u = rng_.uniform() * total;
        for (j = 0; j < N - 1; ++j) {
          u -= d2_[static_cast<std::size_t>(j)];
          if (u < 0) break;
        }
      }
      auto e = E.col(k);
      for (Index i = 0; i < D; ++i) e(i) = s(i, j) + T(noise * rng_.normal());
      if (cfg_.cosine) e /= std::max(e.norm(), tiny());
      cs(k) = prior_count();
      if (cfg_.ema) embed_sum_.value().col(k) = prior_count() * e;
      for (Index n = 0; n < N; ++n)
        d2_[static_cast<std::size_t>(n)] = std::min(d2_[static_cast<std::size_t>(n)], static_cast<double>((s.col(n) - e).squaredNorm()));
    }
  }

  Config cfg_;
  Param<T> codebook_, cluster_size_, embed_sum_;
  Rng rng_;
  std::int64_t steps_ = 0, restarts_ = 0;
  std::vector<std::int64_t> last_used_;  // update() step of each code's last assignment (0: never)
  std::vector<Index> dead_;              // scratch
  std::vector<double> d2_;               // scratch
};

}  // namespace clam
