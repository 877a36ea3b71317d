#pragma once
// Seeded draws of episodes (clam-train's labelled hold-out, clam-experiment's labelled subsets):
// which episodes are held out depends on the seed, not on the order the episodes were recorded in.
#include <clam/core/rng.hpp>
#include <clam/data/trajectory_dataset.hpp>

#include <algorithm>
#include <cstdint>
#include <numeric>
#include <string_view>
#include <vector>

namespace clam::tools {

// `count` of the episode indices 0 .. n-1, drawn without replacement (partial Fisher-Yates) from
// a generator seeded by `seed` and the name of what the draw is for, in increasing order.
inline std::vector<Index> draw_episodes(Index n, Index count, std::uint64_t seed, std::string_view purpose) {
  std::uint64_t stream = 1469598103934665603ull;  // FNV-1a of the purpose: draws for different purposes differ
  for (char ch : purpose) stream = (stream ^ static_cast<unsigned char>(ch)) * 1099511628211ull;
  Rng rng(seed ^ stream);
  std::vector<Index> all(static_cast<std::size_t>(n));
  std::iota(all.begin(), all.end(), Index(0));
  count = std::clamp<Index>(count, 0, n);
  for (Index k = 0; k < count; ++k) std::swap(all[static_cast<std::size_t>(k)], all[static_cast<std::size_t>(k + Index(rng.below(std::uint64_t(n - k))))]);
  std::vector<Index> out(all.begin(), all.begin() + count);
  std::sort(out.begin(), out.end());
  return out;
}

struct EpisodeSplit {
  TrajectoryDataset<float> kept, drawn;
  std::vector<Index> drawn_episodes;  // indices into the original set
};

// Draws `count` episodes of `d` (see draw_episodes) and splits it into the rest and those.
inline EpisodeSplit split_episodes(const TrajectoryDataset<float>& d, Index count, std::uint64_t seed, std::string_view purpose) {
  EpisodeSplit s;
  s.drawn_episodes = draw_episodes(d.num_episodes(), count, seed, purpose);
  std::vector<Index> kept;
  for (Index e = 0, j = 0; e < d.num_episodes(); ++e) {
    if (j < Index(s.drawn_episodes.size()) && s.drawn_episodes[static_cast<std::size_t>(j)] == e)
      ++j;
    else
      kept.push_back(e);
  }
  s.kept = d.select(kept);
  s.drawn = d.select(s.drawn_episodes);
  return s;
}

}  // namespace clam::tools
