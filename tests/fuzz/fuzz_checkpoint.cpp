// Fuzz the run-time policy checkpoint loader: mutations of the valid policies in
// tests/fixtures/fuzz/checkpoint/ (raw bytes, bytes with the checksum recomputed, and structured
// edits of metadata, shapes, byte counts and values) must load (and then act finitely at the mean
// observation) or raise CheckpointError. Runs under ASan/UBSan in scripts/test's sanitizer build.
#include <doctest/doctest.h>

#include "fuzz/targets.hpp"
#include "support/checkpoint_craft.hpp"

using namespace clam_fuzz;
using clam::Index;
using clam::Normalizer;

namespace {
Normalizer<float> fitted(Index dim, std::uint64_t seed) {
  clam::Mat<float> x(dim, 20);
  clam::Rng r(seed);
  clam::fill_normal(x, r, 0.5, 2.0);
  Normalizer<float> n;
  n.fit(x);
  return n;
}

void write_policy_corpus() {
  const std::string dir = corpus_dir("checkpoint");
  {  // a latent policy with a decoder, a 2-step open-loop chunk and action bounds
    clam::Network<Net> pol(clam::mlp_config<float>(5, {8}, 3 * 2, 0.2), 1);
    clam::Network<Net> dec(clam::mlp_config<float>(3, {8}, 2, 0.2, clam::OutputActivation::tanh), 2);
    LatentPolicy p({.obs_dim = 5, .act_dim = 2, .latent_dim = 3, .chunk = 2, .open_loop_chunk = true, .normalize_actions = true}, fitted(5, 3), fitted(2, 4), std::move(pol), std::move(dec));
    p.set_action_bounds(clam::Vec<float>::Constant(2, -1.5f), clam::Vec<float>::Constant(2, 1.5f));
    p.save(dir + "/policy_latent.ckpt");
  }
  {  // a direct policy without action normalisation
    clam::Network<Net> pol(clam::mlp_config<float>(4, {6, 6}, 2, 0.01), 5);
    DirectPolicy p({.obs_dim = 4, .act_dim = 2, .latent_dim = 2, .chunk = 1, .open_loop_chunk = false, .normalize_actions = false}, fitted(4, 6), Normalizer<float>(), std::move(pol));
    p.save(dir + "/policy_direct.ckpt");
  }
}

// One structured edit of a parsed checkpoint (the checksum is recomputed when it is written).
void edit(clam_test::CraftedCheckpoint& c, Mutator& m) {
  switch (m.below(c.tensors.empty() ? 3 : 9)) {
    case 0:
      if (!c.meta.empty()) {
        auto& v = c.meta[m.below(c.meta.size())].second;
        v = m.coin(2) ? m.interesting_text() : m.mutate_text(v);
      }
      break;
    case 1:
      if (!c.meta.empty()) c.meta.erase(c.meta.begin() + static_cast<std::ptrdiff_t>(m.below(c.meta.size())));
      break;
    case 2:
      if (!c.meta.empty()) {
        auto& k = c.meta[m.below(c.meta.size())].first;
        k = m.mutate_text(k);
      }
      break;
    case 3: {
      auto& t = c.tensors[m.below(c.tensors.size())];
      if (!t.shape.empty()) {
        auto& d = t.shape[m.below(t.shape.size())];
        d = m.coin(2) ? m.interesting_u64() : d + m.below(3) - 1;
      }
      break;
    }
    case 4: {
      auto& t = c.tensors[m.below(c.tensors.size())];
      t.nbytes = m.coin(2) ? m.interesting_u64() : t.data.size();
      if (m.coin(2)) t.data.resize(std::min<std::size_t>(t.data.size() * 2 + 4, m.below(t.data.size() * 2 + 8)));
      break;
    }
    case 5: c.tensors[m.below(c.tensors.size())].dtype = static_cast<std::uint8_t>(m.below(7)); break;
    case 6: {  // a float's bits: NaN, Inf, huge, tiny, or random
      auto& t = c.tensors[m.below(c.tensors.size())];
      if (t.data.size() >= 4) {
        static constexpr std::uint32_t bits[] = {0x7FC00000u, 0x7F800000u, 0xFF800000u, 0x7F7FFFFFu, 0x00000001u, 0x80000000u, 0x5F000000u};
        const std::uint32_t v = m.coin(2) ? bits[m.below(std::size(bits))] : static_cast<std::uint32_t>(m.interesting_u64());
        std::memcpy(t.data.data() + 4 * m.below(t.data.size() / 4), &v, 4);
      }
      break;
    }
    case 7: c.tensors.erase(c.tensors.begin() + static_cast<std::ptrdiff_t>(m.below(c.tensors.size()))); break;
    default: {  // a tensor under another one's name, or twice
      const auto t = c.tensors[m.below(c.tensors.size())];
      if (m.coin(2)) c.tensors.push_back(t);
      else c.tensors[m.below(c.tensors.size())].data = t.data;
      break;
    }
  }
}

Bytes with_checksum(Bytes body) {
  const std::uint64_t h = clam_test::fnv1a(body.data(), body.size());
  const auto* p = reinterpret_cast<const unsigned char*>(&h);
  body.insert(body.end(), p, p + 8);
  return body;
}
}  // namespace

TEST_CASE("fuzz corpus: the policy checkpoints in tests/fixtures/fuzz/checkpoint load") {
  if (write_corpus_requested()) write_policy_corpus();
  const auto files = corpus("checkpoint", ".ckpt");
  int policies = 0;
  for (const auto& f : files)
    if (f.find("policy_") != std::string::npos) {
      INFO(f);
      CHECK(policy_checkpoint_target(read_file(f)) == 1);
      ++policies;
    }
  CHECK(policies == 2);
}

TEST_CASE("fuzz: mutated policy checkpoints load and act finitely, or raise CheckpointError") {
  std::vector<Bytes> seeds;
  for (const auto& f : corpus("checkpoint", ".ckpt"))
    if (f.find("policy_") != std::string::npos) seeds.push_back(read_file(f));
  REQUIRE(seeds.size() == 2);
  const std::uint64_t s = seed(20240617);
  Mutator m(s);
  long loaded = 0, rejected = 0;
  const long n = iterations(1500);
  for (long it = 0; it < n; ++it) {
    const Bytes& base = seeds[m.below(seeds.size())];
    Bytes b;
    const std::size_t strategy = m.below(4);
    if (strategy == 0) {
      b = m.mutate(base);  // the checksum catches nearly all of these
    } else if (strategy == 1) {
      b = with_checksum(m.mutate(Bytes(base.begin(), base.end() - 8)));
    } else {
      auto c = clam_test::CraftedCheckpoint::parse(base);
      for (std::size_t k = 0, edits = 1 + m.below(3); k < edits; ++k) edit(c, m);
      b = c.bytes();
    }
    try {
      const int ok = policy_checkpoint_target(b);
      loaded += ok;
      rejected += 2 - ok;
    } catch (const std::exception& e) {
      FAIL("seed " << s << " iteration " << it << " (strategy " << strategy << "): " << std::string(e.what()));
    }
  }
  MESSAGE("policy checkpoints: " << n << " inputs, " << loaded << " loads, " << rejected << " CheckpointErrors");
  CHECK(rejected > 0);
  CHECK(loaded > 0);  // some edits (tensor values) leave a valid policy
}
