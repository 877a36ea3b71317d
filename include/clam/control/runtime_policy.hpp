#pragma once
// RuntimePolicy<PolicyNet, DecoderNet>: what a controller #includes. One object holds the
// observation normaliser, the latent policy pi(z | o), the action decoder p(a | z) and the action
// de-normaliser and bounds; act() is Algorithm 2's loop body: z = pi(o), a = p(z).
// With DecoderNet = void it is a direct policy o -> a (the BC, VPT and DynaMo baselines).
// act() allocates nothing after construction. Saved and loaded as one checkpoint that also
// stores the network configurations, so load() needs no sizes from the caller.
#include <algorithm>
#include <optional>
#include <span>
#include <string>
#include <type_traits>
#include <variant>

#include "../core/checked_size.hpp"
#include "../core/error.hpp"
#include "../core/network.hpp"
#include "../data/normalizer.hpp"
#include "../io/checkpoint.hpp"
#include "../io/config_io.hpp"
#include "action_policy.hpp"

namespace clam {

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
  Network<PolicyNet>& policy() { return policy_; }
  const Normalizer<T>& obs_normalizer() const { return obs_norm_; }
  // Actions are clamped into [low, high] after de-normalisation (a robot command out of limits
  // is never produced).
  void set_action_bounds(Vec<T> low, Vec<T> high) {
    if (low.size() != spec_.act_dim || high.size() != spec_.act_dim || (low.array() > high.array()).any())
      throw ConfigError("RuntimePolicy::set_action_bounds: need act_dim values with low <= high");
    low_ = std::move(low);
    high_ = std::move(high);
  }
  void reset() override { pending_ = 0; }

  void act(std::span<const T> observation, std::span<T> action) override {
    if (static_cast<Index>(observation.size()) != spec_.obs_dim || static_cast<Index>(action.size()) != spec_.act_dim)
      throw ShapeError("RuntimePolicy::act: observation has " + std::to_string(observation.size()) + " values (expected " +
                       std::to_string(spec_.obs_dim) + "), action has room for " + std::to_string(action.size()) +
                       " (expected " + std::to_string(spec_.act_dim) + ")");
    const Context ctx = Context::eval();
    if (pending_ == 0) {
      const Eigen::Map<const Vec<T>> o(observation.data(), spec_.obs_dim);
      auto col = obs_.col(0);
      obs_norm_.normalize_vector(o, col);
      policy_.forward(obs_, out_, policy_cache_, ctx);
      next_ = 0;
      pending_ = spec_.open_loop_chunk ? spec_.chunk : 1;
    }
    step_.col(0) = out_.col(0).segment(next_ * spec_.latent_dim, spec_.latent_dim);
    ++next_;
    --pending_;
    const Mat<T>* a = &step_;
    if constexpr (has_decoder) {
      decoder_->forward(step_, dec_out_, decoder_cache_, ctx);
      a = &dec_out_;
    }
    Eigen::Map<Vec<T>> out(action.data(), spec_.act_dim);
    if (spec_.normalize_actions)
      act_norm_.denormalize_vector(a->col(0), out);
    else
      out = a->col(0);
    if (low_.size()) out = out.cwiseMax(low_).cwiseMin(high_);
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
  // only finite values; the policy must give a finite action at the mean observation. Any failure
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
    try {
      Network<PolicyNet> policy = load_network<PolicyNet>(ck, "policy.", ConfigIO<PolicyNet>::load(ck, "policy.config."));
      Normalizer<T> on, an;
      on.load(ck, "obs_norm.", s.obs_dim);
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
    if (obs_norm_.dim() != spec_.obs_dim) fail("observation normaliser has the wrong size");
    if (spec_.normalize_actions && act_norm_.dim() != spec_.act_dim) fail("action normaliser has the wrong size");
  }
  // A loaded policy whose weights are finite can still overflow float; probe it once where its
  // inputs are most typical.
  void require_finite_action_at_mean() {
    Vec<T> a(spec_.act_dim);
    const Vec<T> o = obs_norm_.mean();
    act(std::span<const T>(o.data(), static_cast<std::size_t>(o.size())), std::span<T>(a.data(), static_cast<std::size_t>(a.size())));
    reset();
    if (!a.allFinite()) throw ConfigError("the policy gives a non-finite action at the mean observation");
  }
  // Every buffer act() touches is sized here, and one warm-up call sizes the layer caches.
  void allocate() {
    obs_.setZero(spec_.obs_dim, 1);
    step_.setZero(spec_.latent_dim, 1);
    const Context ctx = Context::eval();
    policy_.forward(obs_, out_, policy_cache_, ctx);
    if constexpr (has_decoder) decoder_->forward(step_, dec_out_, decoder_cache_, ctx);
    if (!spec_.normalize_actions && act_norm_.dim() == 0) act_norm_ = Normalizer<T>(spec_.act_dim);
  }

  using DecoderHolder = std::conditional_t<has_decoder, Network<std::conditional_t<has_decoder, DecoderNet, PolicyNet>>, std::monostate>;
  using DecoderCache = std::conditional_t<has_decoder, typename std::conditional_t<has_decoder, DecoderNet, PolicyNet>::Cache, std::monostate>;

  Spec spec_;
  Normalizer<T> obs_norm_, act_norm_;
  Network<PolicyNet> policy_;
  std::optional<DecoderHolder> decoder_;
  typename PolicyNet::Cache policy_cache_;
  DecoderCache decoder_cache_;
  Mat<T> obs_, out_, step_, dec_out_;
  Vec<T> low_, high_;
  Index next_ = 0, pending_ = 0;
};

}  // namespace clam
