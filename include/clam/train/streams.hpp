#pragma once
// Named random streams of the methods (train/methods/*.hpp): every network a method creates and
// every trainer it runs draws from its own seed, derived from MethodConfig::seed and the stream's
// name, so adding a part to one method never shifts another part's numbers. A network and the
// trainer that fits it share a stream (initialisation and shuffling use different generators
// inside; see SupervisedTrainer). The values are those of the first release: results stay the same.
#include <cstdint>

namespace clam {

enum class Stream : std::uint64_t {
  bc_policy = 7,             // the BC policy of bc, bc-expert and vpt
  dynamo_encoder = 21,       // DynaMo's observation encoder
  dynamo_idm = 22,           // DynaMo's latent inverse dynamics model
  dynamo_fdm = 23,           // DynaMo's forward dynamics model
  dynamo_head = 24,          // DynaMo's BC head on frozen embeddings
  vpt_idm = 31,              // VPT's supervised IDM o_{t-H..t+1} -> a_t
  lapa_latent_policy = 41,   // LAPA's latent pretraining o_t -> z_t
  lapa_policy = 42,          // LAPA's policy with the fresh action head, fine-tuned
  latent_policy = 51,        // stage 2: the latent policy o_t -> z_t .. z_{t+chunk-1}
};

inline std::uint64_t derive_seed(std::uint64_t seed, Stream s) { return seed * 1000 + static_cast<std::uint64_t>(s); }

}  // namespace clam
