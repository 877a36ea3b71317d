// Outputs and gradients against PyTorch (fixtures from tests/fixtures/gen_torch_fixtures.py, see
// tests/fixtures/torch/README.md): Linear, LayerNorm, GELU (erf, tanh), MultiHeadAttention (self,
// causal, key padding, cross), Transformer encoder layers (post- and pre-norm), a Transformer
// decoder layer, and the MSE / cosine / cross-entropy losses. Everything in double; tolerance 1e-10
// relative to the tensor's largest magnitude.
//
// Layouts: the fixtures are row-major (B, L, D) / (N, D), which is byte for byte our column-major
// (D, B*L) with column b*L + t, so activations are mapped without reordering. PyTorch Linear weights
// (out, in) row-major are transposed into our column-major (out, in). Parameter names are PyTorch's
// state_dict names; the test checks that the two name sets are identical.
//
// Masked attention: we give a query whose keys are all masked an all-zero attention row, PyTorch
// gives NaN. No fixture has such a query (causal query 0 sees key 0; every padded sequence keeps
// at least one key), so every position is well defined and compared; our behaviour for the fully
// masked case is checked separately at the end.
#include "support/torch_fixtures.hpp"

#include <cmath>
#include <cstdio>
#include <set>
#include <string>
#include <vector>

using namespace clam;
using M = Mat<double>;

namespace {
constexpr double kTol = 1e-10;
torchfx::Fixtures g_fx("torch");
const std::set<std::string> kNotParams{"x", "memory", "y", "gy", "attn", "attn_mask", "key_padding_mask", "tgt_mask"};

xt::xarray<double> load(const std::string& c, const std::string& tensor) { return g_fx.load(c, tensor); }
M load_cols(const std::string& c, const std::string& tensor, Index features) { return g_fx.load_cols(c, tensor, features); }
void expect_close(const std::string& what, const M& ours, const M& ref) { g_fx.expect_close(what, ours, ref, kTol); }
void load_state(const std::string& c, ParameterSet<double>& params) { g_fx.load_state(c, params, kNotParams); }
void expect_param_grads(const std::string& c, const ParameterSet<double>& params) { g_fx.expect_param_grads(c, params, kTol); }

// A one-input module: load parameters, forward, compare y; backward with the fixture's gy,
// compare the input gradient and every parameter gradient.
template <class L>
void layer_case(const std::string& c, const typename L::Config& cfg, Index in, Index out, const Context& ctx,
                typename L::Cache* cache_out = nullptr, Network<L>* net_out = nullptr) {
  Network<L> net(cfg, 0);
  load_state(c, net.params());
  const M x = load_cols(c, "x", in);
  M y, dx;
  typename L::Cache cache;
  net.forward(x, y, cache, ctx);
  expect_close(c + " y", y, load_cols(c, "y", out));
  const M gy = load_cols(c, "gy", out);
  net.zero_grad();
  net.backward(x, y, gy, &dx, cache, ctx);
  expect_close(c + " dx", dx, load_cols(c, "grad_x", in));
  expect_param_grads(c, net.params());
  if (cache_out) *cache_out = cache;
  if (net_out) *net_out = net;
}

// attn (B, H, L, S) row-major is, block by block, our probabilities (S, L) column-major.
void expect_attention(const std::string& c, const MultiHeadAttention<double>::Cache& cache, Index S) {
  expect_close(c + " attention probabilities", cache.probs, load_cols(c, "attn", S));
}
}  // namespace

TEST_CASE("PyTorch reference: Linear") {
  layer_case<Linear<double>>("linear", {5, 4}, 5, 4, Context::eval());
}

TEST_CASE("PyTorch reference: LayerNorm") {
  layer_case<LayerNorm<double>>("layernorm", {6, 1e-5}, 6, 6, Context::eval());
}

TEST_CASE("PyTorch reference: GELU (erf and tanh)") {
  layer_case<Gelu<double>>("gelu_erf", {7, GeluApproximation::none}, 7, 7, Context::eval());
  layer_case<Gelu<double>>("gelu_tanh", {7, GeluApproximation::tanh}, 7, 7, Context::eval());
}

TEST_CASE("PyTorch reference: MultiHeadAttention self, causal, key padding") {
  using A = MultiHeadAttention<double>;
  {
    A::Cache c;
    layer_case<A>("mha_self", {8, 2}, 8, 8, Context::eval(5), &c);
    expect_attention("mha_self", c, 5);
  }
  {
    // Our causal rule (key i hidden from query j when i > j) is PyTorch's attn_mask[j, i] = i > j.
    const auto mask = load("mha_causal", "attn_mask");
    for (std::size_t q = 0; q < 5; ++q)
      for (std::size_t k = 0; k < 5; ++k) CHECK(mask(q, k) == (k > q ? 1.0 : 0.0));
    A::Cache c;
    layer_case<A>("mha_causal", {8, 2, true}, 8, 8, Context::eval(5), &c);
    expect_attention("mha_causal", c, 5);
  }
  {
    // key_padding_mask (B, S) row-major is our PaddingMask (S, B).
    const auto kpm = load("mha_padding", "key_padding_mask");
    REQUIRE(kpm.dimension() == 2);
    PaddingMask pad(5, 3);
    for (Index b = 0; b < 3; ++b)
      for (Index k = 0; k < 5; ++k) pad(k, b) = kpm(static_cast<std::size_t>(b), static_cast<std::size_t>(k)) != 0.0;
    CHECK(pad.cast<int>().sum() == 3);
    Context ctx = Context::eval(5);
    ctx.key_padding = &pad;
    A::Cache c;
    // Padded QUERY positions are ordinary queries in both libraries (they attend to the valid keys).
    layer_case<A>("mha_padding", {8, 2}, 8, 8, ctx, &c);
    expect_attention("mha_padding", c, 5);
  }
}

TEST_CASE("PyTorch reference: MultiHeadAttention cross-attention") {
  using A = MultiHeadAttention<double>;
  const std::string c = "mha_cross";
  Network<A> net(A::Config{.dim = 8, .heads = 2}, 0);
  load_state(c, net.params());
  const M x = load_cols(c, "x", 8), mem = load_cols(c, "memory", 8);
  REQUIRE(x.cols() == 12);
  REQUIRE(mem.cols() == 18);
  Context ctx = Context::eval(4);
  ctx.memory_seq_len = 6;
  A::Cache cache;
  M y, dx, dmem;
  net.net().forward_cross(x, mem, y, cache, ctx);
  expect_close(c + " y", y, load_cols(c, "y", 8));
  expect_attention(c, cache, 6);
  net.zero_grad();
  net.net().backward_cross(x, mem, load_cols(c, "gy", 8), &dx, &dmem, cache, ctx);
  expect_close(c + " dx", dx, load_cols(c, "grad_x", 8));
  expect_close(c + " dmemory", dmem, load_cols(c, "grad_memory", 8));
  expect_param_grads(c, net.params());
}

TEST_CASE("PyTorch reference: TransformerEncoderLayer post-norm (GELU) and pre-norm (ReLU)") {
  using E = TransformerEncoderLayer<double>;
  layer_case<E>("enc_post", {8, 2, 16, 0.0, FfnActivation::gelu, false}, 8, 8, Context::eval(5));
  layer_case<E>("enc_pre", {8, 2, 16, 0.0, FfnActivation::relu, true}, 8, 8, Context::eval(5));
  // Training mode with dropout 0 is the same computation (PyTorch ran the fixtures in train mode).
  Rng rng(1);
  layer_case<E>("enc_post", {8, 2, 16, 0.0, FfnActivation::gelu, false}, 8, 8, Context::train(rng, 5));
}

TEST_CASE("PyTorch reference: TransformerDecoderLayer post-norm, causal self-attention, cross-attention") {
  using D = TransformerDecoderLayer<double>;
  const std::string c = "dec_post";
  const auto mask = load(c, "tgt_mask");
  for (std::size_t q = 0; q < 4; ++q)
    for (std::size_t k = 0; k < 4; ++k) CHECK(mask(q, k) == (k > q ? 1.0 : 0.0));
  Network<D> net(D::Config{.dim = 8, .heads = 2, .ff_dim = 16, .dropout = 0.0, .activation = FfnActivation::gelu, .norm_first = false, .causal = true}, 0);
  load_state(c, net.params());
  const M x = load_cols(c, "x", 8), mem = load_cols(c, "memory", 8);
  Context ctx = Context::eval(4);
  ctx.memory_seq_len = 6;
  D::Cache cache;
  M y, dx, dmem;
  net.forward(x, mem, y, cache, ctx);
  expect_close(c + " y", y, load_cols(c, "y", 8));
  net.zero_grad();
  net.backward(x, mem, y, load_cols(c, "gy", 8), &dx, &dmem, cache, ctx);
  expect_close(c + " dx", dx, load_cols(c, "grad_x", 8));
  expect_close(c + " dmemory", dmem, load_cols(c, "grad_memory", 8));
  expect_param_grads(c, net.params());
}

TEST_CASE("PyTorch reference: MSE, cosine and cross-entropy losses") {
  {
    const M pred = load_cols("mse", "pred", 5), target = load_cols("mse", "target", 5);
    M g;
    const double loss = MseLoss::forward_backward(pred, target, &g);
    expect_close("mse loss", M::Constant(1, 1, loss), M::Constant(1, 1, load("mse", "loss")(0)));
    expect_close("mse d/dpred", g, load_cols("mse", "grad_pred", 5));
  }
  {
    // The target is a constant for CosineLoss (stop-gradient), so only grad_a is compared.
    const M a = load_cols("cosine", "a", 8), b = load_cols("cosine", "b", 8);
    M g;
    const double loss = CosineLoss::forward_backward(a, b, &g);
    expect_close("cosine loss", M::Constant(1, 1, loss), M::Constant(1, 1, load("cosine", "loss")(0)));
    expect_close("cosine d/da", g, load_cols("cosine", "grad_a", 8));
  }
  {
    const M logits = load_cols("cross_entropy", "logits", 5);
    const auto t = load("cross_entropy", "targets");
    std::vector<Index> targets;
    for (double v : t) targets.push_back(static_cast<Index>(v));
    REQUIRE(targets == std::vector<Index>{1, 0, 4, 2});
    M g;
    const double loss = CrossEntropyLoss::forward_backward<double>(logits, targets, &g);
    expect_close("cross_entropy loss", M::Constant(1, 1, loss), M::Constant(1, 1, load("cross_entropy", "loss")(0)));
    expect_close("cross_entropy d/dlogits", g, load_cols("cross_entropy", "grad_logits", 5));
  }
}

TEST_CASE("fully masked queries: clam gives a zero attention row (PyTorch: NaN)") {
  using A = MultiHeadAttention<double>;
  Network<A> net(A::Config{.dim = 8, .heads = 2}, 3);
  Rng r(4);
  fill_uniform(net.params().value_vector(), r, -0.5, 0.5);
  M x(8, 10), y;
  fill_uniform(x, r, -1, 1);
  PaddingMask pad = PaddingMask::Zero(5, 2);
  pad.col(1).setOnes();  // every key of sequence 1 is padding
  Context ctx = Context::eval(5);
  ctx.key_padding = &pad;
  A::Cache c;
  net.forward(x, y, c, ctx);
  CHECK(y.allFinite());
  CHECK(c.probs.middleCols(1 * 2 * 5, 2 * 5).isZero());  // both heads of sequence 1
  // With no value mixed in, the output is out_proj's bias.
  const auto* bias = net.params().find("out_proj.bias");
  REQUIRE(bias != nullptr);
  const Eigen::Map<const Vec<double>> b(net.params().values() + bias->offset, 8);
  for (Index t = 5; t < 10; ++t) CHECK((y.col(t) - b).cwiseAbs().maxCoeff() < 1e-15);
  CHECK(!y.middleCols(0, 5).isZero());
}

TEST_CASE("worst relative error against PyTorch") {
  std::printf("torch reference: worst relative error %.2e, max abs diff %.2e (tolerance %.0e)\n", g_fx.worst_rel(), g_fx.worst_abs(), kTol);
  CHECK(g_fx.worst_rel() < kTol);
}
