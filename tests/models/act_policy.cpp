// The ACT-style policy networks (models/act_policy.hpp): finite-difference gradients of the
// composed image and state policies, the output layout, and their configurations stored and
// rebuilt from a checkpoint (ConfigIO), with hostile stored sizes refused before anything is built.
#include "support/gradcheck.hpp"

#include <clam/io/act_policy_config_io.hpp>
#include <clam/models/act_policy.hpp>
#include <doctest/doctest.h>

#include <cstring>
#include <filesystem>

using namespace clam;

namespace {
ActPolicySizes tiny() {
  ActPolicySizes s;
  s.dim = 8;
  s.heads = 2;
  s.ff_dim = 12;
  s.layers = 2;
  s.dropout = 0.0;
  s.encoder_channels = {3, 4};
  s.encoder_blocks = 1;
  s.state_tokens = 3;
  return s;
}
template <class Net>
Checkpoint stored(const Network<Net>& net) {
  Checkpoint ck;
  ConfigIO<Net>::save(ck, "policy.config.", net.net().config());
  save_network(ck, "policy.", net);
  return ck;
}
}  // namespace

TEST_CASE("gradients: the composed ACT policies (image: IMPALA tokens -> head; state: StateTokens -> head)") {
  using gradcheck::random_input;
  using gradcheck::report;
  {
    using P = ImageActPolicy<double>;
    Network<P> net(image_act_policy_config<double>({8, 8, 3}, tiny(), 2, 3), 7);
    gradcheck::randomise(net, 8);
    report("ImageActPolicy 8x8x3, 2 stages, 2x2 tokens, k=3", check_layer(net, random_input(8 * 8 * 3, 2, 1, 0, 1)));
  }
  {
    ActPolicySizes s = tiny();
    s.token_dim = 5;  // tokens projected before the head
    s.causal = false;
    Network<ImageActPolicy<double>> net(image_act_policy_config<double>({6, 8, 2}, s, 3, 2), 9);
    gradcheck::randomise(net, 10);
    report("ImageActPolicy 6x8x2, projected tokens, not causal", check_layer(net, random_input(6 * 8 * 2, 3, 2, 0, 1)));
  }
  {
    using P = StateActPolicy<double>;
    Network<P> net(state_act_policy_config<double>(7, tiny(), 4, 5), 11);
    gradcheck::randomise(net, 12);
    report("StateActPolicy 7 -> 3 tokens, k=5", check_layer(net, random_input(7, 4, 3)));
    ActPolicySizes d = tiny();
    d.dropout = 0.2;
    Network<P> drop(state_act_policy_config<double>(7, d, 4, 5), 11);
    GradCheckOptions train;
    train.training = true;
    report("StateActPolicy with dropout (train)", check_layer(drop, random_input(7, 4, 4), train));
  }
}

TEST_CASE("the ACT policies give chunk x out outputs per sample, a sample's chunk independent of the batch") {
  Network<ImageActPolicy<float>> img(image_act_policy_config<float>({16, 16, 3}, ActPolicySizes::small(), 6, 5), 1);
  CHECK(img.in_features() == 16 * 16 * 3);
  CHECK(img.out_features() == 30);
  Mat<float> x(16 * 16 * 3, 3), y, y1;
  Rng r(2);
  fill_uniform(x, r, 0, 1);
  typename ImageActPolicy<float>::Cache c;
  img.forward(x, y, c, Context::eval());
  REQUIRE(y.rows() == 30);
  REQUIRE(y.cols() == 3);
  const Mat<float> x1 = x.col(1);
  img.forward(x1, y1, c, Context::eval());
  CHECK((y1.col(0) - y.col(1)).cwiseAbs().maxCoeff() < 1e-5f);
  // The chunk's steps differ (the queries and their positions do): not one prediction repeated.
  CHECK((y.col(0).segment(0, 6) - y.col(0).segment(6, 6)).cwiseAbs().maxCoeff() > 1e-4f);
}

TEST_CASE("ACT policy configurations round-trip through a checkpoint file and rebuild the same network") {
  const std::string path = (std::filesystem::temp_directory_path() / "clam_act_policy.ckpt").string();
  {
    ActPolicySizes s = ActPolicySizes::small();
    s.token_dim = 24;
    Network<ImageActPolicy<float>> a(image_act_policy_config<float>({12, 10, 3}, s, 4, 5), 3);
    stored(a).write(path);
    const Checkpoint ck = Checkpoint::read(path);
    const auto cfg = ConfigIO<ImageActPolicy<float>>::load(ck, "policy.config.");
    Network<ImageActPolicy<float>> b = load_network<ImageActPolicy<float>>(ck, "policy.", cfg);
    Mat<float> x(12 * 10 * 3, 2), ya, yb;
    Rng r(4);
    fill_uniform(x, r, 0, 1);
    typename ImageActPolicy<float>::Cache c;
    a.forward(x, ya, c, Context::eval());
    b.forward(x, yb, c, Context::eval());
    CHECK(std::memcmp(ya.data(), yb.data(), sizeof(float) * ya.size()) == 0);
  }
  {
    Network<StateActPolicy<float>> a(state_act_policy_config<float>(9, ActPolicySizes::small(), 3, 5), 5);
    stored(a).write(path);
    const Checkpoint ck = Checkpoint::read(path);
    Network<StateActPolicy<float>> b =
        load_network<StateActPolicy<float>>(ck, "policy.", ConfigIO<StateActPolicy<float>>::load(ck, "policy.config."));
    Mat<float> x(9, 3), ya, yb;
    Rng r(6);
    fill_normal(x, r, 0, 1);
    typename StateActPolicy<float>::Cache c;
    a.forward(x, ya, c, Context::eval());
    b.forward(x, yb, c, Context::eval());
    CHECK(std::memcmp(ya.data(), yb.data(), sizeof(float) * ya.size()) == 0);
    // The wrong policy family for the stored one is refused by name.
    CHECK_THROWS_AS(ConfigIO<ImageActPolicy<float>>::load(ck, "policy.config."), CheckpointError);
  }
  std::filesystem::remove(path);
}

TEST_CASE("stored ACT policy sizes that would build huge tables or images are refused before anything is built") {
  Network<ImageActPolicy<float>> a(image_act_policy_config<float>({8, 8, 3}, ActPolicySizes::small(), 2, 5), 3);
  const Checkpoint good = stored(a);
  auto refused = [&](const std::string& key, const std::string& value, const std::string& says) {
    Checkpoint ck = good;
    ck.set_meta("policy.config." + key, value);
    try {
      (void)ConfigIO<ImageActPolicy<float>>::load(ck, "policy.config.");
      FAIL("accepted " << key << " = " << value);
    } catch (const CheckpointError& e) {
      INFO(std::string(e.what()));
      CHECK(std::string(e.what()).find(says) != std::string::npos);
    }
  };
  refused("0.height", "1000000", "'policy.config.0.height' x 'width' x 'channels'");
  refused("0.blocks", "100000", "blocks");
  refused("1.memory_tokens", "16777216", "1.dim' x 'memory_tokens'");
  refused("1.chunk", "16777216", "1.dim' x 'chunk'");
  refused("1.layers", "5000", "layers");
  refused("0.tokens", "2", "tokens");
  refused("1.dropout", "nan", "dropout");
  refused("1.activation", "swish", "activation");
  // A stored size that passes the bounds but disagrees with the stored tensors is refused by
  // check_network (the file bounds what is allocated).
  Checkpoint ck = good;
  ck.set_meta("policy.config.1.dim", "128");
  CHECK_THROWS_AS(load_network<ImageActPolicy<float>>(ck, "policy.", ConfigIO<ImageActPolicy<float>>::load(ck, "policy.config.")),
                  CheckpointError);
}
