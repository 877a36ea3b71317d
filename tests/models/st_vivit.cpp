// ST-ViViT-CLAM: gradient checks of its front end, IDM and FDM (double, small sizes); the FDM
// never sees o_{t+1} (negative control) while the IDM does; it composes with LatentActionModel,
// Continuous and VectorQuantizer, Stage1Trainer and checkpoints like the other variants; and an
// image model given state data is a named error.
#include <clam/models/st_vivit_variant.hpp>
#include <clam/nn/gradient_check.hpp>
#include <clam/quant/vector_quantizer.hpp>
#include <clam/train/stage1_trainer.hpp>
#include <doctest/doctest.h>

#include <cstdio>

using namespace clam;
using M = Mat<double>;

namespace {
M random_input(Index rows, Index cols, std::uint64_t seed, double lo = 0, double hi = 1) {
  Rng r(seed);
  M x(rows, cols);
  fill_uniform(x, r, lo, hi);
  return x;
}
void report(const char* name, const GradCheckResult& r) {
  std::printf("gradcheck %-40s input %.2e  params %.2e  accumulate %.2e\n", name, r.input_error, r.param_error, r.accumulate_error);
  INFO(name << ": " << r.worst);
  CHECK(r.input_error < 1e-6);
  CHECK(r.param_error < 1e-6);
  CHECK(r.accumulate_error < 1e-12);
}
// 8x8x3 frames, patch 4: 4 patches per frame; dim 8, 2 heads, 2 blocks; context 1 (3 frames).
StVivitSizes tiny_sizes() {
  StVivitSizes s = StVivitSizes::small({8, 8, 3}, 2);
  s.patch = 4;
  s.dim = 8;
  s.heads = 2;
  s.ff_dim = 12;
  s.encoder_layers = s.decoder_layers = 2;
  s.shared.latent_dim = 3;
  s.shared.decoder_embedding = 8;
  s.shared.decoder_hidden = {8};
  return s;
}
}  // namespace

TEST_CASE("gradients: FramePatchTokens, StVivitIdm, StVivitFdm (double)") {
  {
    Network<FramePatchTokens<double>> net(FramePatchTokens<double>::Config{8, 8, 3, 4, 3, 6, 1}, 3);
    report("FramePatchTokens (3 frames + CLS)", check_layer(net, random_input(3 * 192, 2, 1)));
    Network<FramePatchTokens<double>> plain(FramePatchTokens<double>::Config{8, 4, 2, 2, 2, 5, 0}, 4);
    report("FramePatchTokens (2 frames, no CLS)", check_layer(plain, random_input(2 * 64, 3, 2)));
  }
  const StVivitSizes s = tiny_sizes();
  {
    Network<StVivitIdm<double>> idm(st_vivit_idm_config<double>(s, 3), 5);
    report("StVivitIdm", check_layer(idm, random_input(3 * 192, 2, 6)));
    StVivitSizes c = s;
    c.idm_causal = true;
    c.norm_first = true;
    Network<StVivitIdm<double>> causal(st_vivit_idm_config<double>(c, 3), 7);
    report("StVivitIdm (causal, pre-norm)", check_layer(causal, random_input(3 * 192, 2, 8)));
  }
  {
    Network<StVivitFdm<double>> fdm(st_vivit_fdm_config<double>(s, 3), 9);
    M x = random_input(2 * 192 + 3, 2, 10);
    report("StVivitFdm", check_layer(fdm, x));
    StVivitSizes c = s;
    c.shared.context = 2;  // three context frames: the causal temporal mask matters
    c.dropout = 0.2;
    Network<StVivitFdm<double>> deep(st_vivit_fdm_config<double>(c, 3), 11);
    GradCheckOptions train;
    train.training = true;  // dropout with a fixed seed per evaluation
    report("StVivitFdm (context 2, dropout, training)", check_layer(deep, random_input(3 * 192 + 3, 2, 12), train));
  }
}

TEST_CASE("the FDM never sees o_{t+1}: its output ignores it, the IDM's does not") {
  const StVivitSizes s = tiny_sizes();
  StVivitLatentActionModel<double> lam(st_vivit_clam_config<double>(s), 3);
  const Index D = 192;
  const M w = random_input(3 * D, 4, 20);
  M w2 = w;
  w2.bottomRows(D) = random_input(D, 4, 21);  // another o_{t+1}
  typename StVivitLatentActionModel<double>::Cache c;
  const Context ev = Context::eval();
  lam.encode(w, c, ev);
  const M z = c.z;
  lam.predict_next(w, c, ev);
  const M o_hat = c.o_hat;
  lam.encode(w2, c, ev);
  const M z2 = c.z;
  CHECK((z2 - z).cwiseAbs().maxCoeff() > 1e-6);  // the IDM reads o_{t+1}
  c.z = z;                                        // same latent, other target frame
  lam.predict_next(w2, c, ev);
  CHECK(c.o_hat == o_hat);  // bitwise: nothing of o_{t+1} reaches the FDM
  // Positive controls: the FDM does read its context frames and z.
  M w3 = w;
  w3.middleRows(D, D) = random_input(D, 4, 22);  // another o_t
  lam.predict_next(w3, c, ev);
  CHECK((c.o_hat - o_hat).cwiseAbs().maxCoeff() > 1e-6);
  c.z = z2;
  lam.predict_next(w, c, ev);
  CHECK((c.o_hat - o_hat).cwiseAbs().maxCoeff() > 1e-6);
}

TEST_CASE("ST-ViViT composes with LatentActionModel, both quantizers, Stage1Trainer and checkpoints") {
  StVivitSizes s = tiny_sizes();
  s.shared.latent_dim = 4;
  // Image data: 3 episodes of 8x8x3 frames, 2-D actions.
  TrajectoryDataset<float> data({8, 8, 3}, 2);
  Rng r(4);
  for (int e = 0; e < 3; ++e) {
    FrameMat f(192, 6);
    for (Index i = 0; i < f.size(); ++i) f.data()[i] = static_cast<std::uint8_t>(r.below(256));
    Mat<float> a(2, 6);
    fill_uniform(a, r, -1, 1);
    data.add_episode_frames(f, &a);
  }
  Stage1Trainer<StVivitLatentActionModel<float>>::Config tc;
  tc.steps = 4;
  tc.batch_size = tc.decoder_batch_size = 5;
  tc.beta = kImageDecoderLossWeight;
  tc.log.quiet = true;
  {
    StVivitLatentActionModel<float> lam(st_vivit_clam_config<float>(s), 1);
    CHECK(lam.obs_dim() == 192);
    CHECK(lam.window_rows() == 3 * 192);
    Stage1Trainer<StVivitLatentActionModel<float>> tr(lam, data, data, tc);
    tr.run();
    CHECK(tr.step() == 4);
    CHECK(std::isfinite(tr.stats().recon));
    CHECK(tr.stats().action > 0);
    Checkpoint ck;
    lam.save(ck);
    StVivitLatentActionModel<float> back(st_vivit_clam_config<float>(s), 9);
    back.load(Checkpoint::parse(ck.serialize()));
    CHECK(std::equal(back.idm().params().values(), back.idm().params().values() + back.idm().params().buffer_size(), lam.idm().params().values()));
    // A state data set is refused by name, before any step.
    TrajectoryDataset<float> states({192}, 2);
    const Mat<float> a4 = data.actions().leftCols(4), a6 = data.actions().leftCols(6);
    states.add_episode(Mat<float>::Zero(192, 4), &a4);
    CHECK_THROWS_WITH_AS(Stage1Trainer<StVivitLatentActionModel<float>>(lam, states, data, tc),
                         doctest::Contains("the unlabelled set holds 192 state features, but the model reads 8x8x3 uint8 frames"), DataError);
    TrajectoryDataset<float> other({4, 16, 3}, 2);  // same pixel count, other frame
    other.add_episode_frames(data.frames().frames(0, 6), &a6);
    CHECK_THROWS_WITH_AS(Stage1Trainer<StVivitLatentActionModel<float>>(lam, data, other, tc),
                         doctest::Contains("the labelled set holds 4x16x3 uint8 frames, but the model reads 8x8x3"), DataError);
  }
  {
    typename VectorQuantizer<float>::Config qc;
    qc.latent_dim = 4;
    qc.codebook_size = 8;
    StVivitLatentActionModel<float, VectorQuantizer> lam(st_vivit_lam_config<float, VectorQuantizer>(s, qc), 2);
    Stage1Trainer<StVivitLatentActionModel<float, VectorQuantizer>>::Config vc;
    vc.steps = 3;
    vc.batch_size = vc.decoder_batch_size = 5;
    vc.joint = false;
    vc.log.quiet = true;
    Stage1Trainer<StVivitLatentActionModel<float, VectorQuantizer>> tr(lam, data, data, vc);
    tr.run();
    tr.train_decoder_frozen(2);
    CHECK(std::isfinite(tr.stats().recon));
  }
  // Sizes are checked with the field named.
  StVivitSizes bad = s;
  bad.shared.obs_dim = 17;
  CHECK_THROWS_WITH_AS(st_vivit_clam_config<float>(bad), doctest::Contains("shared.obs_dim is 17 but 8x8x3 frames have 192"), ConfigError);
  bad = s;
  bad.patch = 3;
  CHECK_THROWS_WITH_AS(StVivitLatentActionModel<float>(st_vivit_clam_config<float>(bad)), doctest::Contains("patch size 3 must divide"), ConfigError);
}
