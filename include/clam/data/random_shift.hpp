#pragma once
// Random-shift augmentation (DrQ, Kostrikov et al. 2020): pad a frame by `pad` pixels replicating
// its border, crop it back to its size at a random offset. Equivalently every pixel moves by
// (dy, dx), each uniform in [-pad, pad], with the border replicated (FrameShift).
// Applied when a training batch is gathered (WindowSampler::next_batch), one shift per sample:
// all frames of a window move together, so the shift never looks like motion between frames.
// The shift of a sample is a function of (seed, epoch, position in the epoch) alone, so it is
// deterministic, independent of the batch size, and a resumed run (WindowSampler::seek) draws
// the same shifts as an uninterrupted one.
#include <cstdint>
#include <string>

#include "../core/error.hpp"
#include "../core/rng.hpp"
#include "frame_store.hpp"

namespace clam {

struct RandomShift {
  Index pad = 0;  // 0: off; DrQ uses 4 for 84x84 frames (also a good choice at 64x64)

  bool enabled() const { return pad > 0; }
  void validate(const FrameShape& s) const {
    require(pad >= 0, "RandomShift: pad must be >= 0 (got " + std::to_string(pad) + ")");
    require(pad < s.height && pad < s.width,
            "RandomShift: pad " + std::to_string(pad) + " must be smaller than the frame (" + s.str() + ")");
  }
  // The shift of sample `position` of epoch `epoch` of a stream seeded with `seed`.
  FrameShift draw(std::uint64_t seed, std::int64_t epoch, std::int64_t position) const {
    if (!enabled()) return {};
    // Each key is mixed through a fresh generator's seeding (splitmix64), so nearby keys give
    // unrelated streams.
    Rng by_seed(seed ^ 0x5F3A1C2B9D7E4F61ull);
    Rng by_epoch(by_seed() ^ static_cast<std::uint64_t>(epoch));
    Rng rng(by_epoch() ^ static_cast<std::uint64_t>(position));
    const auto n = static_cast<std::uint64_t>(2 * pad + 1);
    const Index dy = static_cast<Index>(rng.below(n)) - pad;
    const Index dx = static_cast<Index>(rng.below(n)) - pad;
    return {dy, dx};
  }
};

}  // namespace clam
