// ST-ViViT-CLAM on a tiny synthetic video (tests/support/moving_square_video.hpp): a bright
// square moved by a 2-D action and a distractor circling on its own, 24x24x3 frames cut into 9
// patches of 8x8. Stage 1 (IDM + FDM + joint action decoder, Algorithm 1) from pixels, the small
// preset's widths (dim 64, 4 heads, ff 128, 2 + 2 blocks, latent 8); the decoded actions of
// held-out windows must reach R^2 >= 0.9. Measured (Release, loaded 2-core VM): 400 steps of
// batch 32, about 30 s of CPU time, R^2 0.99; the action loss starts to fall after ~150 steps, so
// far fewer steps fail. Tuned for a short test, not the paper's recipe: LAM lr 1e-3, decoder
// every step (K = 1), beta 1 (with the image default 0.01 the same run reached R^2 0.95: less
// margin).
// Under AddressSanitizer (about 13x slower here) the same test runs on 16x16 frames (4 patches of
// 8x8, a 5-pixel square) with batch 16: a quarter of the tokens x samples. The assertion is the
// same; it reaches R^2 0.98 (Release: 8 s of CPU time; ASan: about 100 s).
// CLAM_VIVIT_VIDEO_STEPS / CLAM_VIVIT_VIDEO_BATCH / CLAM_VIVIT_VIDEO_BETA_X100 override the step
// count, batch size and 100 * beta, CLAM_VIVIT_VIDEO_LOG=1 prints progress (for tuning; the
// assertion stays).
#include <clam/models/st_vivit_variant.hpp>
#include <clam/train/metrics.hpp>
#include <clam/train/stage1_trainer.hpp>
#include <doctest/doctest.h>

#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <numeric>

#include "support/moving_square_video.hpp"

using namespace clam;

namespace {
long env_or(const char* name, long fallback) {
  const char* v = std::getenv(name);
  return v && *v ? std::strtol(v, nullptr, 10) : fallback;
}
}  // namespace

TEST_CASE("ST-ViViT-CLAM decodes the moving square's actions from pixels (held-out R^2 >= 0.9)") {
  test::MovingSquareVideo video;
#if defined(__SANITIZE_ADDRESS__)
  constexpr bool kCheaper = true;
#else
  constexpr bool kCheaper = false;
#endif
  video.size = kCheaper ? 16 : 24;
  video.square = kCheaper ? 5 : 6;
  Rng rng(11);
  const auto unlabeled = video.make(60, rng).without_actions();
  const auto labeled = video.make(20, rng);
  const auto holdout = video.make(10, rng);

  StVivitSizes s = StVivitSizes::small({video.size, video.size, 3}, 2);
  s.patch = 8;  // 9 patches of 8x8 (ASan: 4; the paper: 16 of 16x16 on 64x64)
  using Lam = StVivitLatentActionModel<float>;
  Lam lam(st_vivit_clam_config<float>(s), 3);

  Stage1Trainer<Lam>::Config tc;
  tc.steps = env_or("CLAM_VIVIT_VIDEO_STEPS", 400);
  tc.batch_size = tc.decoder_batch_size = env_or("CLAM_VIVIT_VIDEO_BATCH", kCheaper ? 16 : 32);
  tc.beta = env_or("CLAM_VIVIT_VIDEO_BETA_X100", 100) / 100.0;
  tc.lam_optim.lr = 1e-3;
  tc.decoder_every = 1;
  tc.log.quiet = env_or("CLAM_VIVIT_VIDEO_LOG", 0) == 0;
  tc.log.every = 50;
  Stage1Trainer<Lam> trainer(lam, unlabeled, labeled, tc);
  const auto t0 = std::chrono::steady_clock::now();
  trainer.run();
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();

  WindowSampler<float> eval(holdout, lam.context());
  std::vector<Index> ids(static_cast<std::size_t>(eval.size()));
  std::iota(ids.begin(), ids.end(), Index(0));
  Mat<float> windows, actions, decoded;
  eval.gather(ids, windows, &actions);
  Lam::Cache cache;
  lam.encode(windows, cache, Context::eval());
  lam.decode(cache.z, decoded, cache, Context::eval());
  const RegressionScore score = regression_score(decoded, actions);
  std::printf("st-vivit video: %lldx%lld frames, %lld steps, batch %lld, %.1f s (%.1f ms/step): recon %.5f, action %.4f, held-out decoded R^2 %.4f (%lld windows)\n",
              static_cast<long long>(video.size), static_cast<long long>(video.size), static_cast<long long>(tc.steps),
              static_cast<long long>(tc.batch_size), seconds, 1000 * seconds / double(tc.steps),
              trainer.stats().recon, trainer.stats().action, score.r2, static_cast<long long>(score.count));
  CHECK(score.r2 >= 0.9);
}
