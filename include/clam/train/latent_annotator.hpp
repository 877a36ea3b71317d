#pragma once
// LatentAnnotator: a trained latent action model with its normalisers, as clam-annotate uses it:
// raw trajectories in, latent actions z_t and decoded actions out. TrainedPolicy::save_model
// writes one (clam-train's lam.ckpt); load_latent_annotator reads it back.
#include <memory>
#include <string>

#include "../data/normalizer.hpp"
#include "../data/trajectory_dataset.hpp"
#include "../io/checkpoint.hpp"
#include "../io/config_io.hpp"
#include "../models/mlp_variant.hpp"
#include "../quant/continuous.hpp"
#include "../quant/vector_quantizer.hpp"
#include "methods/common.hpp"
#include "stage2.hpp"

namespace clam {

// Annotates raw trajectories with a trained latent action model (what clam-annotate runs).
class LatentAnnotator {
 public:
  virtual ~LatentAnnotator() = default;
  virtual Index obs_dim() const = 0;
  virtual Index latent_dim() const = 0;
  virtual Index act_dim() const = 0;
  // For every transition of `raw` (window order): latents (latent, n) and decoded actions (act, n).
  virtual void annotate(const TrajectoryDataset<float>& raw, Mat<float>& latents, Mat<float>& actions) const = 0;
};

namespace detail {
inline void save_sizes(Checkpoint& ck, const MlpSizes& s) {
  ck.set_meta("sizes.obs_dim", std::to_string(s.obs_dim));
  ck.set_meta("sizes.act_dim", std::to_string(s.act_dim));
  ck.set_meta("sizes.context", std::to_string(s.context));
  ck.set_meta("sizes.latent_dim", std::to_string(s.latent_dim));
  ck.set_meta("sizes.idm_hidden", join_ints(s.idm_hidden));
  ck.set_meta("sizes.fdm_hidden", join_ints(s.fdm_hidden));
  ck.set_meta("sizes.decoder_embedding", std::to_string(s.decoder_embedding));
  ck.set_meta("sizes.decoder_hidden", join_ints(s.decoder_hidden));
  ck.set_meta("sizes.negative_slope", std::to_string(s.negative_slope));
  ck.set_meta("sizes.tanh_actions", s.tanh_actions ? "1" : "0");
}
inline MlpSizes load_sizes(const Checkpoint& ck) {
  MlpSizes s;
  const std::string w = ck.source() + ": metadata ";
  s.obs_dim = meta_index(ck, "sizes.obs_dim");
  s.act_dim = meta_index(ck, "sizes.act_dim");
  s.context = std::stoll(ck.meta("sizes.context"));
  s.latent_dim = meta_index(ck, "sizes.latent_dim");
  s.idm_hidden = split_ints(ck.meta("sizes.idm_hidden"), w + "sizes.idm_hidden");
  s.fdm_hidden = split_ints(ck.meta("sizes.fdm_hidden"), w + "sizes.fdm_hidden");
  s.decoder_embedding = meta_index(ck, "sizes.decoder_embedding");
  s.decoder_hidden = split_ints(ck.meta("sizes.decoder_hidden"), w + "sizes.decoder_hidden");
  s.negative_slope = meta_double(ck, "sizes.negative_slope");
  s.tanh_actions = ck.meta("sizes.tanh_actions") == "1";
  return s;
}

template <template <class> class Q>
class MlpLatentAnnotator final : public LatentAnnotator {
 public:
  using Lam = MlpLatentActionModel<float, Q>;
  MlpLatentAnnotator(std::shared_ptr<Lam> lam, Normalizer<float> on, Normalizer<float> an, bool denorm)
      : lam_(std::move(lam)), on_(std::move(on)), an_(std::move(an)), denorm_(denorm) {}
  Index obs_dim() const override { return lam_->obs_dim(); }
  Index latent_dim() const override { return lam_->latent_dim(); }
  Index act_dim() const override { return lam_->act_dim(); }
  void annotate(const TrajectoryDataset<float>& raw, Mat<float>& latents, Mat<float>& actions) const override {
    if (raw.obs_dim() != obs_dim())
      throw DataError("annotate: data has " + std::to_string(raw.obs_dim()) + " observation features, the model " + std::to_string(obs_dim()));
    const auto d = normalized(raw.without_actions(), on_, nullptr);
    const auto ann = clam::annotate(*lam_, d);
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
  void save(const std::string& path, const std::string& method, const MlpSizes& s, const typename Q<float>::Config& qc) const {
    Checkpoint ck;
    ck.set_meta("kind", "clam-latent-action-model");
    ck.set_meta("method", method);
    save_sizes(ck, s);
    if constexpr (std::is_same_v<Q<float>, Continuous<float>>) {
      ck.set_meta("quantizer", "continuous");
    } else {
      ck.set_meta("quantizer", "vq");
      ck.set_meta("vq.codebook_size", std::to_string(qc.codebook_size));
      ck.set_meta("vq.commitment", std::to_string(qc.commitment));
    }
    ck.set_meta("denormalize_actions", denorm_ ? "1" : "0");
    lam_->save(ck, "lam.");
    on_.save(ck, "obs_norm.");
    an_.save(ck, "act_norm.");
    ck.write(path);
  }

 private:
  std::shared_ptr<Lam> lam_;
  Normalizer<float> on_, an_;
  bool denorm_;
};
}  // namespace detail

// Loads a model written by TrainedPolicy::save_model (clam-train's lam.ckpt).
inline std::unique_ptr<LatentAnnotator> load_latent_annotator(const std::string& path) {
  using namespace detail;
  const Checkpoint ck = Checkpoint::read(path);
  if (!ck.has_meta("kind") || ck.meta("kind") != "clam-latent-action-model")
    throw CheckpointError(path + ": not a clam latent action model checkpoint (write one with clam-train)");
  const MlpSizes s = load_sizes(ck);
  Normalizer<float> on, an;
  on.load(ck, "obs_norm.", s.obs_dim);
  an.load(ck, "act_norm.", s.act_dim);
  const bool denorm = ck.meta("denormalize_actions") == "1";
  const std::string q = ck.meta("quantizer");
  if (q == "continuous") {
    auto lam = std::make_shared<MlpLatentActionModel<float, Continuous>>(mlp_clam_config<float>(s));
    lam->load(ck, "lam.");
    return std::make_unique<MlpLatentAnnotator<Continuous>>(lam, on, an, denorm);
  }
  if (q == "vq") {
    typename VectorQuantizer<float>::Config qc;
    qc.latent_dim = s.latent_dim;
    qc.codebook_size = meta_index(ck, "vq.codebook_size");
    qc.commitment = meta_double(ck, "vq.commitment");
    auto lam = std::make_shared<MlpLatentActionModel<float, VectorQuantizer>>(mlp_lam_config<float, VectorQuantizer>(s, qc));
    lam->load(ck, "lam.");
    return std::make_unique<MlpLatentAnnotator<VectorQuantizer>>(lam, on, an, denorm);
  }
  throw CheckpointError(path + ": unknown quantizer '" + q + "'");
}

}  // namespace clam
