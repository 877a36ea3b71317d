#pragma once
// RuntimePolicy<PolicyNet, DecoderNet>: what a controller #includes. One object holds the
// observation normaliser, the latent policy pi(z | o), the action decoder p(a | z) and the action
// de-normaliser and bounds; act() is Algorithm 2's loop body: z = pi(o), a = p(z).
// With DecoderNet = void it is a direct policy o -> a (the BC, VPT and DynaMo baselines).
// Image policies (Spec::frame set) take a camera frame as H*W*C uint8 bytes and convert it inside
// exactly as FrameStore converts training frames: u / 255, then per channel (x - mean[c]) / std[c]
// with the observation normaliser's C entries (identity: plain u / 255).
// A policy that predicts a chunk of k steps executes it in one of three ways (ChunkExecution,
// stored in the checkpoint as the default, changeable at run time): the first step only (re-plan
// every call), open loop (all k steps, then re-plan), or ACT's temporal ensembling (re-plan every
// call; the action for time t is the mean of every prediction made for t, weighted by
// w_i = exp(-m i) with w_0 the oldest prediction; m = Spec::ensemble_decay, 0.01 by default).
// act() allocates nothing after construction, also in OpenMP builds where Eigen threads its
// products: its products run on the calling thread (SingleThreadedProducts). It runs the policy
// with Context::inference(): the weights are this object's and fixed, so layers may reuse tables
// derived from them (an ACT head folds its memory projection into its keys and values). Saved and loaded as one checkpoint that also
// stores the network configurations, so load() needs no sizes from the caller.
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <optional>
#include <span>
#include <string>
#include <type_traits>
#include <variant>
#include <vector>

#include "../core/checked_size.hpp"
#include "../core/error.hpp"
#include "../core/gemm.hpp"
#include "../core/network.hpp"
#include "../data/frame_store.hpp"
#include "../data/normalizer.hpp"
#include "../io/checkpoint.hpp"
#include "../io/config_io.hpp"
#include "action_policy.hpp"

namespace clam {

enum class ChunkExecution { first_step, open_loop, temporal_ensemble };

namespace detail {
// H*W*C of a frame a stored image policy reads (a 1024 x 1024 x 4 frame).
inline constexpr Index kMaxPolicyFrame = Index(1) << 22;
}  // namespace detail

template <class PolicyNet, class DecoderNet = void>
class RuntimePolicy : public ActionPolicy<typename PolicyNet::Scalar> {
 public:
  using T = typename PolicyNet::Scalar;
  static constexpr bool has_decoder = !std::is_void_v<DecoderNet>;
  static constexpr const char* kKind = "clam-runtime-policy";

  struct Spec {
    Index obs_dim = 0, act_dim = 0;
    Index latent_dim = 0;  // policy output per step (latent with a decoder, else act_dim)
    Index chunk = 1;       // steps predicted per policy call
    bool open_loop_chunk = false;  // execute the whole chunk before re-planning (else first step only)
    bool normalize_actions = true;
    bool temporal_ensemble = false;  // ACT's temporal ensembling (excludes open_loop_chunk)
    double ensemble_decay = 0.01;    // m in w_i = exp(-m i)
    FrameShape frame{};              // set: an image policy (obs_dim = H*W*C, obs_norm has C entries)

    ChunkExecution execution() const {
      return temporal_ensemble ? ChunkExecution::temporal_ensemble : open_loop_chunk ? ChunkExecution::open_loop : ChunkExecution::first_step;
    }
    bool images() const { return frame.size() > 0; }
  };

  // A direct policy o -> a (DecoderNet = void).
  RuntimePolicy(Spec spec, Normalizer<T> obs_norm, Normalizer<T> act_norm, Network<PolicyNet> policy)
    requires(!has_decoder)
      : spec_(spec), obs_norm_(std::move(obs_norm)), act_norm_(std::move(act_norm)), policy_(std::move(policy)) {
    validate("RuntimePolicy");
    allocate();
  }
  // A latent policy with its action decoder (a Network<DecoderNet>).
  template <class D>
    requires(has_decoder && std::is_same_v<D, DecoderNet>)
  RuntimePolicy(Spec spec, Normalizer<T> obs_norm, Normalizer<T> act_norm, Network<PolicyNet> policy, Network<D> decoder)
      : spec_(spec), obs_norm_(std::move(obs_norm)), act_norm_(std::move(act_norm)), policy_(std::move(policy)), decoder_(std::move(decoder)) {
    validate("RuntimePolicy");
    allocate();
  }
  // The two mistakes the type can tell at compile time, each with its own message (a decoder
  // would otherwise be dropped, or the call fail deep inside).
  template <class D>
    requires(!has_decoder)
  RuntimePolicy(Spec, Normalizer<T>, Normalizer<T>, Network<PolicyNet>, D&&) {
    static_assert(sizeof(D) == 0,
                  "RuntimePolicy<PolicyNet> is declared without an action decoder (DecoderNet = void): declare "
                  "RuntimePolicy<PolicyNet, DecoderNet> to pass one");
  }
  template <class D = void>
    requires(has_decoder)
  RuntimePolicy(Spec, Normalizer<T>, Normalizer<T>, Network<PolicyNet>) {
    static_assert(sizeof(D*) == 0, "RuntimePolicy<PolicyNet, DecoderNet> needs its action decoder: pass a Network<DecoderNet>");
  }

  Index obs_dim() const override { return spec_.obs_dim; }
  Index act_dim() const override { return spec_.act_dim; }
  const Spec& spec() const { return spec_; }
  // Read-only: act() keeps tables derived from the policy's weights (Context::inference), which
  // changing them behind its back would leave stale.
  const Network<PolicyNet>& policy() const { return policy_; }
  const Normalizer<T>& obs_normalizer() const { return obs_norm_; }
  // Actions are clamped into [low, high] after de-normalisation (a robot command out of limits
  // is never produced).
  void set_action_bounds(Vec<T> low, Vec<T> high) {
    if (low.size() != spec_.act_dim || high.size() != spec_.act_dim || (low.array() > high.array()).any())
      throw ConfigError("RuntimePolicy::set_action_bounds: need act_dim values with low <= high");
    low_ = std::move(low);
    high_ = std::move(high);
  }
  void reset() override {
    pending_ = 0;
    planned_ = 0;
  }
  bool takes_frames() const override { return spec_.images(); }
  ChunkExecution chunk_execution() const { return spec_.execution(); }
  // Changes how chunks are executed (and starts a new episode). Allocates nothing.
  void set_chunk_execution(ChunkExecution e) {
    spec_.open_loop_chunk = e == ChunkExecution::open_loop;
    spec_.temporal_ensemble = e == ChunkExecution::temporal_ensemble;
    reset();
  }

  // A state policy: the raw state vector (obs_dim values).
  void act(std::span<const T> observation, std::span<T> action) override {
    if (spec_.images())
      throw ShapeError("RuntimePolicy::act: this policy reads " + spec_.frame.str() + " uint8 frames; pass the frame's bytes");
    check_sizes(observation.size(), action.size(), "values");
    const SingleThreadedProducts one_thread;  // no OpenMP team, no allocation (core/gemm.hpp)
    if (plans_now()) {
      const Eigen::Map<const Vec<T>> o(observation.data(), spec_.obs_dim);
      auto col = obs_.col(0);
      obs_norm_.normalize_vector(o, col);
      plan();
    }
    emit(action);
  }
  // An image policy: one camera frame, H*W*C bytes in (row, column, channel) order.
  void act(std::span<const std::uint8_t> frame, std::span<T> action) override {
    if (!spec_.images())
      throw ShapeError("RuntimePolicy::act: this policy reads state vectors of " + std::to_string(spec_.obs_dim) + " values, not frames");
    check_sizes(frame.size(), action.size(), "bytes");
    const SingleThreadedProducts one_thread;  // no OpenMP team, no allocation (core/gemm.hpp)
    T* x = obs_.data();
    const Index C = spec_.frame.channels, D = spec_.obs_dim;
    if (plans_now()) {
      for (Index k = 0, c = 0; k < D; ++k, c = c + 1 == C ? 0 : c + 1) x[k] = lut_[static_cast<std::size_t>(c * 256 + frame[static_cast<std::size_t>(k)])];
      plan();
    }
    emit(action);
  }

  void save(const std::string& path) const {
    Checkpoint ck;
    ck.set_meta("kind", kKind);
    ck.set_meta("obs_dim", std::to_string(spec_.obs_dim));
    ck.set_meta("act_dim", std::to_string(spec_.act_dim));
    ck.set_meta("latent_dim", std::to_string(spec_.latent_dim));
    ck.set_meta("chunk", std::to_string(spec_.chunk));
    ck.set_meta("open_loop_chunk", spec_.open_loop_chunk ? "1" : "0");
    ck.set_meta("normalize_actions", spec_.normalize_actions ? "1" : "0");
    ck.set_meta("has_decoder", has_decoder ? "1" : "0");
    ck.set_meta("temporal_ensemble", spec_.temporal_ensemble ? "1" : "0");
    ck.set_meta("ensemble_decay", detail::format_double(spec_.ensemble_decay));
    if (spec_.images()) {
      ck.set_meta("frame_height", std::to_string(spec_.frame.height));
      ck.set_meta("frame_width", std::to_string(spec_.frame.width));
      ck.set_meta("frame_channels", std::to_string(spec_.frame.channels));
    }
    ConfigIO<PolicyNet>::save(ck, "policy.config.", policy_.net().config());
    save_parameters(ck, "policy.", policy_.params());
    if constexpr (has_decoder) {
      ConfigIO<DecoderNet>::save(ck, "decoder.config.", decoder_->net().config());
      save_parameters(ck, "decoder.", decoder_->params());
    }
    obs_norm_.save(ck, "obs_norm.");
    act_norm_.save(ck, "act_norm.");
    if (low_.size()) {
      ck.put<T>("action_low", low_.data(), {static_cast<std::uint64_t>(low_.size())});
      ck.put<T>("action_high", high_.data(), {static_cast<std::uint64_t>(high_.size())});
    }
    ck.write(path);
  }

  static RuntimePolicy load(const std::string& path) { return load(Checkpoint::read(path)); }

  // Everything read from the file is checked before it is used: sizes are integers in
  // [1, kMaxFileDim], flags 0 or 1, numbers finite; the stored tensors must match the stored
  // configurations before any network is built (so the file bounds what is allocated) and hold
  // only finite values; the policy must give a finite action at the mean observation (a mid-grey frame for images). Any failure
  // is a CheckpointError naming the file and the key or tensor.
  static RuntimePolicy load(const Checkpoint& ck) {
    const std::string& path = ck.source();
    if (!ck.has_meta("kind") || ck.meta("kind") != kKind) throw CheckpointError(path + ": not a clam run-time policy checkpoint");
    if (detail::meta_bool(ck, "has_decoder") != has_decoder)
      throw CheckpointError(path + ": policy " + (has_decoder ? "without" : "with") + " an action decoder, this type expects the other");
    Spec s;
    s.obs_dim = detail::meta_size(ck, "obs_dim");
    s.act_dim = detail::meta_size(ck, "act_dim");
    s.latent_dim = detail::meta_size(ck, "latent_dim");
    s.chunk = detail::meta_size(ck, "chunk");
    s.open_loop_chunk = detail::meta_bool(ck, "open_loop_chunk");
    s.normalize_actions = detail::meta_bool(ck, "normalize_actions");
    // Written since chunk execution and image policies exist; older files mean their defaults.
    if (ck.has_meta("temporal_ensemble")) s.temporal_ensemble = detail::meta_bool(ck, "temporal_ensemble");
    if (ck.has_meta("ensemble_decay")) s.ensemble_decay = detail::meta_double(ck, "ensemble_decay");
    if (s.ensemble_decay < 0) throw CheckpointError(path + ": metadata 'ensemble_decay' is negative");
    if (s.temporal_ensemble && s.open_loop_chunk) throw CheckpointError(path + ": metadata asks for both open-loop chunks and temporal ensembling");
    if (ck.has_meta("frame_height") || ck.has_meta("frame_width") || ck.has_meta("frame_channels")) {
      s.frame = {detail::meta_size(ck, "frame_height"), detail::meta_size(ck, "frame_width"),
                 detail::meta_size(ck, "frame_channels", 1, FrameStore::kMaxChannels)};
      Index pixels = 0;
      if (!checked_mul(s.frame.height, s.frame.width, pixels) || !checked_mul(pixels, s.frame.channels, pixels) ||
          pixels > detail::kMaxPolicyFrame)
        throw CheckpointError(path + ": metadata frame_height x frame_width x frame_channels exceeds " +
                              std::to_string(detail::kMaxPolicyFrame) + " values");
      if (pixels != s.obs_dim)
        throw CheckpointError(path + ": metadata 'obs_dim' is " + std::to_string(s.obs_dim) + ", the frame " + s.frame.str() + " has " +
                              std::to_string(pixels) + " values");
    }
    try {
      Network<PolicyNet> policy = load_network<PolicyNet>(ck, "policy.", ConfigIO<PolicyNet>::load(ck, "policy.config."));
      Normalizer<T> on, an;
      on.load(ck, "obs_norm.", s.images() ? s.frame.channels : s.obs_dim);
      an.load(ck, "act_norm.", s.act_dim);
      auto finish = [&](RuntimePolicy p) {
        if (ck.has("action_low") || ck.has("action_high")) {
          Vec<T> lo(s.act_dim), hi(s.act_dim);
          for (auto [name, v] : {std::pair<const char*, Vec<T>*>{"action_low", &lo}, {"action_high", &hi}}) {
            ck.get<T>(name, std::span<T>(v->data(), s.act_dim), {static_cast<std::uint64_t>(s.act_dim)});
            require_finite(ck, name);
          }
          p.set_action_bounds(lo, hi);
        }
        p.require_finite_action_at_mean();
        return p;
      };
      if constexpr (has_decoder) {
        Network<DecoderNet> dec = load_network<DecoderNet>(ck, "decoder.", ConfigIO<DecoderNet>::load(ck, "decoder.config."));
        return finish(RuntimePolicy(s, on, an, std::move(policy), std::move(dec)));
      } else {
        return finish(RuntimePolicy(s, on, an, std::move(policy)));
      }
    } catch (const CheckpointError&) {
      throw;
    } catch (const Error& e) {
      throw CheckpointError(path + ": inconsistent run-time policy (" + e.what() + ")");
    }
  }

 private:
  void validate(const std::string& who) const {
    auto fail = [&](const std::string& m) { throw ConfigError(who + ": " + m); };
    if (spec_.obs_dim <= 0 || spec_.act_dim <= 0 || spec_.latent_dim <= 0 || spec_.chunk <= 0) fail("sizes must be positive");
    if (spec_.temporal_ensemble && spec_.open_loop_chunk) fail("open_loop_chunk and temporal_ensemble exclude each other");
    if (!(spec_.ensemble_decay >= 0) || !std::isfinite(spec_.ensemble_decay)) fail("ensemble_decay must be finite and >= 0");
    if (spec_.frame.height < 0 || spec_.frame.width < 0 || spec_.frame.channels < 0) fail("frame sizes must be >= 0");
    if (spec_.images() && spec_.frame.size() != spec_.obs_dim)
      fail("obs_dim " + std::to_string(spec_.obs_dim) + " is not the frame's H*W*C (" + spec_.frame.str() + ")");
    if (spec_.images() && spec_.frame.channels > FrameStore::kMaxChannels) fail("at most " + std::to_string(FrameStore::kMaxChannels) + " channels");
    if (policy_.in_features() != spec_.obs_dim) fail("policy takes " + std::to_string(policy_.in_features()) + " inputs, obs_dim is " + std::to_string(spec_.obs_dim));
    Index per_call = 0;
    if (!checked_mul(spec_.latent_dim, spec_.chunk, per_call)) fail("latent_dim x chunk overflows");
    if (policy_.out_features() != per_call)
      fail("policy gives " + std::to_string(policy_.out_features()) + " outputs, expected latent_dim x chunk = " + std::to_string(per_call));
    if constexpr (has_decoder) {
      if (decoder_->in_features() != spec_.latent_dim) fail("decoder input does not match latent_dim");
      if (decoder_->out_features() != spec_.act_dim) fail("decoder output does not match act_dim");
    } else if (spec_.latent_dim != spec_.act_dim) {
      fail("a policy without decoder must output act_dim values per step");
    }
    const Index norm_dim = spec_.images() ? spec_.frame.channels : spec_.obs_dim;
    if (obs_norm_.dim() != norm_dim)
      fail("observation normaliser has " + std::to_string(obs_norm_.dim()) + " entries, expected " + std::to_string(norm_dim) +
           (spec_.images() ? " (one per channel)" : ""));
    if (spec_.normalize_actions && act_norm_.dim() != spec_.act_dim) fail("action normaliser has the wrong size");
  }
  // A loaded policy whose weights are finite can still overflow float; probe it once where its
  // inputs are most typical.
  void require_finite_action_at_mean() {
    Vec<T> a(spec_.act_dim);
    const std::span<T> out(a.data(), static_cast<std::size_t>(a.size()));
    if (spec_.images()) {
      const std::vector<std::uint8_t> grey(static_cast<std::size_t>(spec_.obs_dim), 128);  // a mid-grey frame
      act(std::span<const std::uint8_t>(grey), out);
    } else {
      const Vec<T> o = obs_norm_.mean();
      act(std::span<const T>(o.data(), static_cast<std::size_t>(o.size())), out);
    }
    reset();
    if (!a.allFinite()) throw ConfigError("the policy gives a non-finite action at the mean observation");
  }
  void check_sizes(std::size_t obs, std::size_t act, const char* unit) const {
    if (static_cast<Index>(obs) != spec_.obs_dim || static_cast<Index>(act) != spec_.act_dim)
      throw ShapeError("RuntimePolicy::act: observation has " + std::to_string(obs) + " " + unit + " (expected " +
                       std::to_string(spec_.obs_dim) + "), action has room for " + std::to_string(act) + " (expected " +
                       std::to_string(spec_.act_dim) + ")");
  }
  bool plans_now() const { return spec_.temporal_ensemble || pending_ == 0; }
  // Runs the policy on obs_ (already converted). Temporal ensembling keeps every chunk as k
  // actions (decoded at once) in a ring of the last k plans.
  void plan() {
    const Context ctx = Context::inference();
    policy_.forward(obs_, out_, policy_cache_, ctx);
    next_ = 0;
    pending_ = spec_.open_loop_chunk ? spec_.chunk : 1;
    if (!spec_.temporal_ensemble) return;
    const Index A = spec_.act_dim, k = spec_.chunk;
    auto slot = ring_.col(planned_ % k);
    if constexpr (has_decoder) {
      chunk_ = MatMap<T>(out_.data(), spec_.latent_dim, k);
      decoder_->forward(chunk_, chunk_out_, chunk_cache_, ctx);
      slot = MatMap<T>(chunk_out_.data(), A * k, 1);
    } else {
      slot = out_.col(0);
    }
    ++planned_;
  }
  // Writes the action for this call: step next_ of the current plan, or the ensemble.
  void emit(std::span<T> action) {
    Eigen::Map<Vec<T>> out(action.data(), spec_.act_dim);
    const Index A = spec_.act_dim;
    if (spec_.temporal_ensemble) {
      // Plans made j calls ago (j < min(planned, k)) predicted this step as their step j; the
      // oldest gets weight exp(0), the next exp(-m), ...
      const Index k = spec_.chunk, n = std::min(planned_, k);
      mix_.setZero();
      T total = 0;
      for (Index j = 0; j < n; ++j) {
        const T w = weights_(n - 1 - j);
        mix_ += w * ring_.col((planned_ - 1 - j) % k).segment(j * A, A);
        total += w;
      }
      mix_ /= total;
      finish(mix_, out);
      return;
    }
    const Context ctx = Context::eval();
    step_.col(0) = out_.col(0).segment(next_ * spec_.latent_dim, spec_.latent_dim);
    ++next_;
    --pending_;
    const Mat<T>* a = &step_;
    if constexpr (has_decoder) {
      decoder_->forward(step_, dec_out_, decoder_cache_, ctx);
      a = &dec_out_;
    }
    finish(a->col(0), out);
  }
  // De-normalises and clamps a (normalised) action into `out`.
  template <class In>
  void finish(const In& a, Eigen::Map<Vec<T>>& out) const {
    if (spec_.normalize_actions)
      act_norm_.denormalize_vector(a, out);
    else
      out = a;
    if (low_.size()) out = out.cwiseMax(low_).cwiseMin(high_);
  }
  // Every buffer act() touches is sized here, and one warm-up call sizes the layer caches.
  void allocate() {
    obs_.setZero(spec_.obs_dim, 1);
    step_.setZero(spec_.latent_dim, 1);
    const Context ctx = Context::inference();  // the warm-up also computes the layers' weight tables
    policy_.forward(obs_, out_, policy_cache_, ctx);
    if constexpr (has_decoder) decoder_->forward(step_, dec_out_, decoder_cache_, ctx);
    if (!spec_.normalize_actions && act_norm_.dim() == 0) act_norm_ = Normalizer<T>(spec_.act_dim);
    // Temporal ensembling: the ring of the last k plans as actions, the chunk decoded at once
    // (its own buffers and cache: a batch of k, so the per-step shapes never change).
    const Index A = spec_.act_dim, k = spec_.chunk;
    ring_.setZero(A * k, k);
    mix_.setZero(A);
    weights_.resize(k);
    for (Index i = 0; i < k; ++i) weights_(i) = T(std::exp(-spec_.ensemble_decay * double(i)));
    if constexpr (has_decoder) {
      chunk_.setZero(spec_.latent_dim, k);
      decoder_->forward(chunk_, chunk_out_, chunk_cache_, ctx);
    }
    if (spec_.images()) {  // u -> (u / 255 - mean[c]) / std[c], bitwise FrameStore's conversion
      const Index C = spec_.frame.channels;
      lut_.resize(static_cast<std::size_t>(256 * C));
      for (Index c = 0; c < C; ++c)
        for (int u = 0; u < 256; ++u)
          lut_[static_cast<std::size_t>(c * 256 + u)] = (T(u) / T(255) - obs_norm_.mean()(c)) / obs_norm_.stddev()(c);
    }
  }

  using DecoderHolder = std::conditional_t<has_decoder, Network<std::conditional_t<has_decoder, DecoderNet, PolicyNet>>, std::monostate>;
  using DecoderCache = std::conditional_t<has_decoder, typename std::conditional_t<has_decoder, DecoderNet, PolicyNet>::Cache, std::monostate>;

  Spec spec_;
  Normalizer<T> obs_norm_, act_norm_;
  Network<PolicyNet> policy_;
  std::optional<DecoderHolder> decoder_;
  typename PolicyNet::Cache policy_cache_;
  DecoderCache decoder_cache_;
  DecoderCache chunk_cache_;
  Mat<T> obs_, out_, step_, dec_out_, ring_, chunk_, chunk_out_;
  Vec<T> low_, high_, mix_, weights_;
  std::vector<T> lut_;  // image policies: 256 entries per channel
  Index next_ = 0, pending_ = 0, planned_ = 0;
};

}  // namespace clam
