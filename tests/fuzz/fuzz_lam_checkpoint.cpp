// Fuzz clam-annotate's loader (load_latent_annotator, lam.ckpt): structured and raw mutations of
// the continuous, VQ and Transformer models in tests/fixtures/fuzz/checkpoint/ must load (and
// annotate) or raise CheckpointError.
#include <doctest/doctest.h>

#include "fuzz/lam_target.hpp"
#include "support/checkpoint_craft.hpp"

using namespace clam_fuzz;

namespace {
clam::MlpSizes tiny_sizes() {
  return {.obs_dim = 3, .act_dim = 2, .context = 1, .latent_dim = 2, .idm_hidden = {6}, .fdm_hidden = {6}, .decoder_embedding = 4,
          .decoder_hidden = {4}};
}
clam::Normalizer<float> unit(clam::Index dim) { return clam::Normalizer<float>(dim); }

void write_lam_corpus() {
  const std::string dir = corpus_dir("checkpoint");
  const auto s = tiny_sizes();
  {
    using A = clam::LamAnnotator<clam::LamVariant<clam::Backbone::mlp>, clam::Continuous>;
    auto lam = std::make_shared<A::Lam>(clam::mlp_clam_config<float>(s), 7);
    A(lam, s, unit(3), unit(2), true).save(dir + "/lam_continuous.ckpt", "clam-mlp");
  }
  {
    using A = clam::LamAnnotator<clam::LamVariant<clam::Backbone::mlp>, clam::VectorQuantizer>;
    typename clam::VectorQuantizer<float>::Config qc;
    qc.latent_dim = s.latent_dim;
    qc.codebook_size = 4;
    auto lam = std::make_shared<A::Lam>(clam::mlp_lam_config<float, clam::VectorQuantizer>(s, qc), 8);
    A(lam, s, unit(3), unit(2), false).save(dir + "/lam_vq.ckpt", "lapo");
  }
  {
    using A = clam::LamAnnotator<clam::LamVariant<clam::Backbone::transformer>, clam::Continuous>;
    clam::TransformerSizes t{.shared = s, .dim = 4, .heads = 2, .ff_dim = 8, .encoder_layers = 1, .decoder_layers = 1, .dropout = 0.0};
    auto lam = std::make_shared<A::Lam>(clam::transformer_clam_config<float>(t), 9);
    A(lam, t, unit(3), unit(2), true).save(dir + "/lam_transformer.ckpt", "clam-transformer");
  }
}
}  // namespace

TEST_CASE("fuzz corpus: the latent action models in tests/fixtures/fuzz/checkpoint load") {
  if (write_corpus_requested()) write_lam_corpus();
  ScratchDir tmp("lam_corpus");
  int models = 0;
  for (const auto& f : corpus("checkpoint", ".ckpt"))
    if (f.find("lam_") != std::string::npos) {
      INFO(f);
      CHECK(lam_checkpoint_target(read_file(f), tmp.file("lam.ckpt")));
      ++models;
    }
  CHECK(models == 3);
}

TEST_CASE("fuzz: mutated latent action model checkpoints load and annotate, or raise CheckpointError") {
  std::vector<Bytes> seeds;
  for (const auto& f : corpus("checkpoint", ".ckpt"))
    if (f.find("lam_") != std::string::npos) seeds.push_back(read_file(f));
  REQUIRE(seeds.size() == 3);
  ScratchDir tmp("lam");
  const std::string path = tmp.file("lam.ckpt");
  const std::uint64_t s = seed(20240618);
  Mutator m(s);
  long loaded = 0, rejected = 0;
  const long n = iterations(400);
  for (long it = 0; it < n; ++it) {
    auto c = clam_test::CraftedCheckpoint::parse(seeds[m.below(seeds.size())]);
    Bytes b;
    if (m.coin(4)) {
      const Bytes whole = c.bytes();
      Bytes body = m.mutate(Bytes(whole.begin(), whole.end() - 8));
      const std::uint64_t h = clam_test::fnv1a(body.data(), body.size());
      body.insert(body.end(), reinterpret_cast<const unsigned char*>(&h), reinterpret_cast<const unsigned char*>(&h) + 8);
      b = std::move(body);
    } else {
      // The stored configuration (lam.config.*) is what the loader builds the model from.
      for (std::size_t k = 0, edits = 1 + m.below(2); k < edits; ++k) {
        if (m.coin(3) && !c.tensors.empty()) {
          auto& t = c.tensors[m.below(c.tensors.size())];
          if (!t.shape.empty()) t.shape[m.below(t.shape.size())] = m.interesting_u64();
        } else {
          auto& v = c.meta[m.below(c.meta.size())].second;
          v = m.coin(2) ? m.interesting_text() : m.mutate_text(v);
        }
      }
      b = c.bytes();
    }
    try {
      (lam_checkpoint_target(b, path) ? loaded : rejected)++;
    } catch (const std::exception& e) {
      FAIL("seed " << s << " iteration " << it << ": " << std::string(e.what()));
    }
  }
  MESSAGE("latent action models: " << n << " inputs, " << loaded << " loaded, " << rejected << " CheckpointErrors");
  CHECK(rejected > 0);
}
