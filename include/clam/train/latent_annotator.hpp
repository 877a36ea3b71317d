#pragma once
// LatentAnnotator: a trained latent action model with its normalisers, as clam-annotate uses it:
// raw trajectories in, latent actions z_t and decoded actions out. TrainedPolicy::save_model
// writes one (clam-train's lam.ckpt) for every LAM variant and quantizer; load_latent_annotator
// reads it back, rebuilding the model from its stored configuration (ConfigIO, one path for every
// model: io/model_config_io.hpp).
//
// lam.ckpt: meta kind = clam-latent-action-model, method, variant (LamVariant::name), quantizer
// (its ConfigIO type: continuous, vq, fsq), lam.config.* (the model's configuration, what the
// loader builds from), sizes.* (the variant's sizes the method was configured with, a record),
// denormalize_actions; tensors lam.* (parameters and buffers), obs_norm.*, act_norm.*.
#include <memory>
#include <string>
#include <vector>

#include "../data/normalizer.hpp"
#include "../data/trajectory_dataset.hpp"
#include "../io/checkpoint.hpp"
#include "../io/model_config_io.hpp"
#include "../io/st_vivit_config_io.hpp"
#include "../models/observation_kind.hpp"
#include "../quant/fsq.hpp"
#include "lam_variants.hpp"
#include "methods/common.hpp"
#include "stage2.hpp"

namespace clam {

class LatentAnnotator {
 public:
  static constexpr const char* kKind = "clam-latent-action-model";
  virtual ~LatentAnnotator() = default;
  virtual Index obs_dim() const = 0;
  virtual Index latent_dim() const = 0;
  virtual Index act_dim() const = 0;
  virtual std::string variant() const = 0;    // LamVariant::name: mlp, transformer, st_vivit
  virtual std::string quantizer() const = 0;  // continuous, vq, fsq
  // The H x W x C frames an image model reads; {} (size 0) for a model of state vectors.
  virtual FrameShape frame_shape() const = 0;
  // For every transition of `raw` (window order): latents (latent, n) and decoded actions (act, n).
  virtual void annotate(const TrajectoryDataset<float>& raw, Mat<float>& latents, Mat<float>& actions) const = 0;
};

// The annotator of a LAM of one variant and quantizer.
template <class Variant, template <class> class Q>
class LamAnnotator final : public LatentAnnotator {
 public:
  using Lam = typename Variant::template Lam<Q>;
  using Sizes = typename Variant::Sizes;
  LamAnnotator(std::shared_ptr<const Lam> lam, Sizes sizes, Normalizer<float> on, Normalizer<float> an, bool denorm)
      : lam_(std::move(lam)), sizes_(std::move(sizes)), on_(std::move(on)), an_(std::move(an)), denorm_(denorm) {}
  Index obs_dim() const override { return lam_->obs_dim(); }
  Index latent_dim() const override { return lam_->latent_dim(); }
  Index act_dim() const override { return lam_->act_dim(); }
  std::string variant() const override { return Variant::name; }
  std::string quantizer() const override { return ConfigIO<Q<float>>::type; }
  FrameShape frame_shape() const override {
    if constexpr (TakesFrames<typename Lam::IdmNet>)
      return lam_->idm().net().frame_shape();
    else
      return {};
  }
  const Lam& model() const { return *lam_; }

  // Windows are gathered per batch (an image data set's frames converted from uint8 then, with
  // this model's per-channel normalisation whatever the data set's own: the conversion the model
  // was trained with). Data of another kind or frame shape is a DataError naming both.
  void annotate(const TrajectoryDataset<float>& raw, Mat<float>& latents, Mat<float>& actions) const override {
    require_observations_fit(*lam_, raw, "annotate: the data set");
    auto d = detail::normalized(raw.without_actions(), on_, nullptr);
    if (d.is_image()) convert_as_trained(d.frames());
    const auto ann = clam::annotate(*lam_, d, 512, /*with_observations*/ false);
    latents = ann.latents;
    typename Lam::Cache c;
    actions.resize(act_dim(), latents.cols());
    Mat<float> zb, a;
    for (Index s = 0; s < latents.cols(); s += 1024) {
      const Index n = std::min<Index>(1024, latents.cols() - s);
      zb = latents.middleCols(s, n);
      lam_->decode(zb, a, c, Context::eval());
      actions.middleCols(s, n) = a;
    }
    if (denorm_) an_.denormalize(actions);
  }

  void save(const std::string& path, const std::string& method) const {
    Checkpoint ck;
    ck.set_meta("kind", kKind);
    ck.set_meta("method", method);
    ck.set_meta("variant", Variant::name);
    ck.set_meta("quantizer", ConfigIO<Q<float>>::type);
    ConfigIO<Lam>::save(ck, "lam.config.", lam_->config());
    ConfigIO<Sizes>::save(ck, "sizes.", sizes_);
    ck.set_meta("denormalize_actions", denorm_ ? "1" : "0");
    lam_->save(ck, "lam.");
    on_.save(ck, "obs_norm.");
    an_.save(ck, "act_norm.");
    ck.write(path);
  }
  // The inverse of save(), for a checkpoint whose variant and quantizer are this type's. Every
  // stored value is checked (io/config_io.hpp), and the stored tensors against the stored
  // configuration before the model is built, so the file bounds what is allocated.
  static std::unique_ptr<LatentAnnotator> load(const Checkpoint& ck) {
    try {
      const auto cfg = ConfigIO<Lam>::load(ck, "lam.config.");
      const Sizes sizes = ConfigIO<Sizes>::load(ck, "sizes.");
      const bool denorm = detail::meta_bool(ck, "denormalize_actions");
      check_network<typename Lam::IdmNet>(ck, "lam.idm.", cfg.idm);
      check_network<typename Lam::FdmNet>(ck, "lam.fdm.", cfg.fdm);
      check_network<typename Lam::QuantNet>(ck, "lam.quantizer.", cfg.quant);
      check_network<typename Lam::DecoderNet>(ck, "lam.decoder.", cfg.decoder);
      auto lam = std::make_shared<Lam>(cfg);
      lam->load(ck, "lam.");
      Normalizer<float> on, an;
      on.load(ck, "obs_norm.", observation_norm_dim(sizes, lam->obs_dim()));
      an.load(ck, "act_norm.", lam->act_dim());
      return std::make_unique<LamAnnotator>(std::move(lam), sizes, std::move(on), std::move(an), denorm);
    } catch (const CheckpointError&) {
      throw;
    } catch (const Error& e) {
      throw CheckpointError(ck.source() + ": inconsistent latent action model (" + e.what() + ")");
    }
  }

 private:
  // What the stored observation normaliser holds: a mean and deviation per feature for states,
  // per channel for image frames (detail::fit_obs, what the run-time policy applies to a frame).
  static Index observation_norm_dim(const Sizes& s, Index obs_dim) {
    if constexpr (requires { s.frame().channels; })
      return s.frame().channels;
    else
      return obs_dim;
  }

  // u / 255, then (x - mean[c]) / std[c] with the stored per-channel statistics (identity ones
  // give bitwise u / 255: what a model trained on unnormalised frames saw).
  void convert_as_trained(FrameStore& frames) const {
    std::vector<double> mean(static_cast<std::size_t>(on_.dim())), stddev(mean.size());
    for (Index c = 0; c < on_.dim(); ++c) {
      mean[static_cast<std::size_t>(c)] = on_.mean()(c);
      stddev[static_cast<std::size_t>(c)] = on_.stddev()(c);
    }
    frames.set_channel_normalization(mean, stddev);
  }

  std::shared_ptr<const Lam> lam_;
  Sizes sizes_;
  Normalizer<float> on_, an_;
  bool denorm_;
};

namespace detail {
// f.template operator()<Q>() for a quantizer's stored type name (its ConfigIO type).
template <class F>
decltype(auto) visit_quantizer_named(const std::string& name, const std::string& where, F&& f) {
  if (name == ConfigIO<Continuous<float>>::type) return f.template operator()<Continuous>();
  if (name == ConfigIO<VectorQuantizer<float>>::type) return f.template operator()<VectorQuantizer>();
  if (name == ConfigIO<Fsq<float>>::type) return f.template operator()<Fsq>();
  throw CheckpointError(where + ": unknown quantizer '" + name + "' (known: continuous, vq, fsq)");
}
inline Backbone backbone_named(const std::string& name, const std::string& where) {
  std::string known;
  for (Backbone b : kBackbones) {
    const std::string n = visit_backbone(b, []<class V>() { return std::string(V::name); });
    if (n == name) return b;
    known += (known.empty() ? "" : ", ") + n;
  }
  throw CheckpointError(where + ": unknown latent action model variant '" + name + "' (known: " + known + ")");
}
}  // namespace detail

// Loads a model written by TrainedPolicy::save_model (clam-train's lam.ckpt).
inline std::unique_ptr<LatentAnnotator> load_latent_annotator(const std::string& path) {
  const Checkpoint ck = Checkpoint::read(path);
  if (!ck.has_meta("kind") || ck.meta("kind") != LatentAnnotator::kKind)
    throw CheckpointError(path + ": not a clam latent action model checkpoint (write one with clam-train)");
  if (!ck.has_meta("variant"))
    throw CheckpointError(path + ": no 'variant' metadata: written by an earlier clam (its lam.ckpt layout); train it again");
  const Backbone b = detail::backbone_named(ck.meta("variant"), path);
  return visit_backbone(b, [&]<class Variant>() {
    return detail::visit_quantizer_named(ck.meta("quantizer"), path,
                                         [&]<template <class> class Q>() { return LamAnnotator<Variant, Q>::load(ck); });
  });
}

}  // namespace clam
