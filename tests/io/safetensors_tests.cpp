// safetensors: the format (hand-built files read right; round trips), its strictness (every
// malformed header, offset, shape and dtype is a CheckpointError naming the file and field), the
// PyTorch layout mapping (transposed matrices, (n,) biases, F16 / BF16 widening), checkpoints
// through safetensors bit for bit, and a seeded mutation fuzz of the reader.
#include <clam/control/runtime_policy.hpp>
#include <clam/io/safetensors.hpp>
#include <clam/io/torch_layout.hpp>
#include <clam/models/mlp_variant.hpp>
#include <doctest/doctest.h>

#include <cmath>
#include <cstring>
#include <limits>
#include <random>
#include <string>
#include <vector>

#include "support/temp_dir.hpp"

using namespace clam;
using Bytes = std::vector<unsigned char>;

namespace {

// A file from a header text and a data buffer (the header length is the text's).
Bytes file_of(const std::string& header, const Bytes& data = {}) {
  const std::uint64_t n = header.size();
  Bytes b(8 + n + data.size());
  std::memcpy(b.data(), &n, 8);
  std::copy(header.begin(), header.end(), b.begin() + 8);
  std::copy(data.begin(), data.end(), b.begin() + 8 + static_cast<std::ptrdiff_t>(n));
  return b;
}
template <class T>
Bytes bytes_of(std::initializer_list<T> v) {
  Bytes b(v.size() * sizeof(T));
  std::memcpy(b.data(), std::data(v), b.size());
  return b;
}
template <class T>
std::vector<T> values_of(const SafeTensor& t) {
  std::vector<T> v(t.bytes.size() / sizeof(T));
  std::memcpy(v.data(), t.bytes.data(), t.bytes.size());
  return v;
}
// Parsing `b` fails with a CheckpointError whose message names the source and contains `what`.
void expect_rejected(const Bytes& b, const std::string& what) {
  INFO("expected an error containing: " << what);
  try {
    (void)SafeTensorsFile::parse(b, "bad.safetensors");
    FAIL("accepted");
  } catch (const CheckpointError& e) {
    const std::string m = e.what();
    INFO("message: " << m);
    CHECK(m.find("bad.safetensors") != std::string::npos);
    CHECK(m.find(what) != std::string::npos);
  }
}
const std::string kW = R"("w":{"dtype":"F32","shape":[2,3],"data_offsets":[0,24]})";
const Bytes kWData = bytes_of<float>({1, 2, 3, 4, 5, 6});

}  // namespace

TEST_CASE("safetensors: a hand-built file reads right (names, dtypes, shapes, offsets, metadata)") {
  const std::string h = R"({"__metadata__":{"format":"pt","clam":"yes"},)" + kW +
                        R"(,"b":{"dtype":"I64","shape":[2],"data_offsets":[24,40]},"s":{"dtype":"F64","shape":[],"data_offsets":[40,48]},)"
                        R"("e":{"dtype":"U8","shape":[0,5],"data_offsets":[48,48]}}   )";
  Bytes data = kWData;
  const Bytes b = bytes_of<std::int64_t>({-7, 1ll << 40}), s = bytes_of<double>({0.25});
  data.insert(data.end(), b.begin(), b.end());
  data.insert(data.end(), s.begin(), s.end());
  const auto st = SafeTensorsFile::parse(file_of(h, data), "hand.safetensors");
  CHECK(st.source() == "hand.safetensors");
  CHECK(st.metadata().size() == 2);
  CHECK(st.metadata().at("format") == "pt");
  REQUIRE(st.tensors().size() == 4);
  CHECK(st.tensor("w").dtype == "F32");
  CHECK(st.tensor("w").shape == std::vector<std::uint64_t>{2, 3});
  CHECK(values_of<float>(st.tensor("w")) == std::vector<float>{1, 2, 3, 4, 5, 6});
  CHECK(values_of<std::int64_t>(st.tensor("b")) == std::vector<std::int64_t>{-7, 1ll << 40});
  CHECK(st.tensor("s").shape.empty());
  CHECK(values_of<double>(st.tensor("s")) == std::vector<double>{0.25});
  CHECK(st.tensor("e").bytes.empty());
  CHECK_THROWS_AS((void)st.tensor("nope"), CheckpointError);
}

TEST_CASE("safetensors: serialize then parse is the identity; the header is padded to 8 bytes") {
  SafeTensorsFile st;
  st.set_metadata("kind", "test");
  st.set_metadata("unicode", "\xc3\xa9t\xc3\xa9");
  st.put("a.weight", {"F32", {2, 2}, bytes_of<float>({1, -2, 3.5f, 4})});
  st.put("a.bias", {"F64", {3}, bytes_of<double>({1e-300, -0.0, 7})});
  st.put("scalar", {"U64", {}, bytes_of<std::uint64_t>({~0ull})});
  st.put("empty", {"BF16", {4, 0}, {}});
  st.put("flags", {"BOOL", {3}, Bytes{1, 0, 1}});
  const Bytes b = st.serialize();
  std::uint64_t n;
  std::memcpy(&n, b.data(), 8);
  CHECK(n % 8 == 0);
  const auto back = SafeTensorsFile::parse(b);
  CHECK(back.metadata() == st.metadata());
  REQUIRE(back.tensors().size() == st.tensors().size());
  for (const auto& [name, t] : st.tensors()) {
    INFO(name);
    CHECK(back.tensor(name).dtype == t.dtype);
    CHECK(back.tensor(name).shape == t.shape);
    CHECK(back.tensor(name).bytes == t.bytes);
  }
  CHECK(back.serialize() == b);

  test::TempDir dir("clam_safetensors");
  st.write(dir.file("x.safetensors"));
  CHECK(SafeTensorsFile::read(dir.file("x.safetensors")).serialize() == b);
  CHECK_THROWS_AS(SafeTensorsFile::read(dir.file("missing.safetensors")), CheckpointError);
}

TEST_CASE("safetensors: put refuses inconsistent tensors") {
  SafeTensorsFile st;
  CHECK_THROWS_AS(st.put("x", {"F32", {2}, Bytes(4)}), CheckpointError);      // 8 bytes needed
  CHECK_THROWS_AS(st.put("x", {"F17", {1}, Bytes(4)}), CheckpointError);      // no such dtype
  CHECK_THROWS_AS(st.put("", {"F32", {1}, Bytes(4)}), CheckpointError);       // empty name
  CHECK_THROWS_AS(st.put("__metadata__", {"U8", {1}, Bytes(1)}), CheckpointError);
  CHECK_THROWS_AS(st.put("x", {"F32", {1ull << 40, 1ull << 40}, {}}), CheckpointError);  // overflows
}

TEST_CASE("safetensors: every malformed file is a named error") {
  const Bytes ok = file_of("{" + kW + "}", kWData);
  CHECK_NOTHROW((void)SafeTensorsFile::parse(ok));

  SUBCASE("the length prefix") {
    expect_rejected(Bytes{1, 2, 3}, "too short");
    Bytes huge = ok;
    const std::uint64_t n = SafeTensorsFile::kMaxHeaderBytes + 1;
    std::memcpy(huge.data(), &n, 8);
    expect_rejected(huge, "exceeds the format's limit");
    Bytes past = ok;
    const std::uint64_t m = ok.size() - 7;
    std::memcpy(past.data(), &m, 8);
    expect_rejected(past, "runs past the end of the file");
    expect_rejected(file_of(""), "not a JSON object");
    expect_rejected(file_of(" {}"), "must start with '{'");
  }
  SUBCASE("the JSON") {
    expect_rejected(file_of("{" + kW), "not valid JSON");
    expect_rejected(file_of("{\"w\":1} x"), "not valid JSON");
    expect_rejected(file_of("{" + kW + "}" + std::string("\0\0", 2), kWData), "not valid JSON");  // padding is spaces
    expect_rejected(file_of("{" + kW + "," + kW + "}", kWData), "duplicate key 'w'");
    expect_rejected(file_of(R"({"__metadata__":{"a":"1","a":"2"}})"), "duplicate key 'a'");
    expect_rejected(file_of(R"({"w":{"dtype":"F32","dtype":"F32","shape":[],"data_offsets":[0,4]}})", Bytes(4)), "duplicate key 'dtype'");
    expect_rejected(file_of(R"({"w":{"dtype":"F32","shape":[[[1]]],"data_offsets":[0,4]}})", Bytes(4)), "nests deeper");
    expect_rejected(file_of(R"({"__metadata__":{"a":{"b":{"c":1}}}})"), "nests deeper");
    expect_rejected(file_of("{\"w\":\"\xff\"}"), "not valid JSON");  // not UTF-8
  }
  SUBCASE("metadata") {
    expect_rejected(file_of(R"({"__metadata__":["a"]})"), "'__metadata__' is not an object");
    expect_rejected(file_of(R"({"__metadata__":{"k":3}})"), "metadata 'k' is not a string");
  }
  SUBCASE("entries") {
    expect_rejected(file_of(R"({"w":[1]})"), "tensor 'w': entry is not an object");
    expect_rejected(file_of(R"({"":{"dtype":"U8","shape":[],"data_offsets":[0,1]}})", Bytes(1)), "empty name");
    expect_rejected(file_of(R"({"w":{"dtype":"F32","shape":[1]}})"), "needs the fields");
    expect_rejected(file_of(R"({"w":{"dtype":"F32","shape":[1],"data_offsets":[0,4],"x":0}})", Bytes(4)), "unknown field 'x'");
    expect_rejected(file_of(R"({"w":{"dtype":"F24","shape":[1],"data_offsets":[0,3]}})", Bytes(3)), "unknown dtype 'F24'");
    expect_rejected(file_of(R"({"w":{"dtype":5,"shape":[1],"data_offsets":[0,4]}})", Bytes(4)), "dtype is not a string");
    expect_rejected(file_of(R"({"w":{"dtype":"F32","shape":3,"data_offsets":[0,4]}})", Bytes(4)), "shape is not an array");
    expect_rejected(file_of(R"({"w":{"dtype":"F32","shape":[-1],"data_offsets":[0,4]}})", Bytes(4)), "not a non-negative integer");
    expect_rejected(file_of(R"({"w":{"dtype":"F32","shape":[1.5],"data_offsets":[0,4]}})", Bytes(4)), "not a non-negative integer");
    expect_rejected(file_of(R"({"w":{"dtype":"F32","shape":[18446744073709551616],"data_offsets":[0,4]}})", Bytes(4)),
                    "not a non-negative integer");
    expect_rejected(file_of(R"({"w":{"dtype":"U8","shape":[1,1,1,1,1,1,1,1,1],"data_offsets":[0,1]}})", Bytes(1)), "rank 9");
    expect_rejected(file_of(R"({"w":{"dtype":"F64","shape":[4294967296,4294967296],"data_offsets":[0,8]}})", Bytes(8)), "overflows");
  }
  SUBCASE("offsets") {
    expect_rejected(file_of(R"({"w":{"dtype":"F32","shape":[1],"data_offsets":[0]}})", Bytes(4)), "not a pair");
    expect_rejected(file_of(R"({"w":{"dtype":"F32","shape":[1],"data_offsets":[0,-4]}})", Bytes(4)), "not a pair");
    expect_rejected(file_of(R"({"w":{"dtype":"F32","shape":[1],"data_offsets":[4,0]}})", Bytes(4)), "lie outside");
    expect_rejected(file_of(R"({"w":{"dtype":"F32","shape":[1],"data_offsets":[0,8]}})", Bytes(4)), "lie outside");
    expect_rejected(file_of(R"({"w":{"dtype":"F32","shape":[2],"data_offsets":[0,4]}})", Bytes(4)), "needs 8");
    const Bytes eight(8);
    expect_rejected(file_of(R"({"a":{"dtype":"F32","shape":[1],"data_offsets":[4,8]}})", eight), "a gap before it");
    expect_rejected(file_of(R"({"a":{"dtype":"F32","shape":[1],"data_offsets":[0,4]},"b":{"dtype":"F32","shape":[1],"data_offsets":[0,4]}})", eight),
                    "overlaps");
    expect_rejected(file_of(R"({"a":{"dtype":"F32","shape":[1],"data_offsets":[0,4]}})", eight), "4 data bytes after the last tensor");
  }
}

TEST_CASE("torch layout: clam matrices are transposed, (n, 1) columns become (n,), and back bit for bit") {
  Checkpoint ck;
  ck.set_meta("kind", "test");
  // A (3, 2) column-major matrix: element (i, j) = 10 i + j.
  const std::vector<float> w{0, 10, 20, 1, 11, 21};
  ck.put<float>("layer.weight", w.data(), {3, 2});
  const std::vector<float> bias{0.5f, -1, 2};
  ck.put<float>("layer.bias", bias.data(), {3, 1});
  ck.put<float>("stats.mean", bias.data(), {3});
  const std::vector<std::int64_t> table{1, 2, 3, 4, 5, 6};
  ck.put<std::int64_t>("table", table.data(), {2, 3});
  ck.put_scalar<std::uint8_t>("flag", 1);
  ck.put<double>("empty", nullptr, {0, 4});

  const SafeTensorsFile st = to_safetensors(ck);
  CHECK(st.metadata().at("kind") == "test");
  CHECK(st.tensor("layer.weight").shape == std::vector<std::uint64_t>{3, 2});
  CHECK(values_of<float>(st.tensor("layer.weight")) == std::vector<float>{0, 1, 10, 11, 20, 21});  // C order
  CHECK(st.tensor("layer.bias").shape == std::vector<std::uint64_t>{3});
  CHECK(st.tensor("stats.mean").shape == std::vector<std::uint64_t>{3});
  CHECK(values_of<std::int64_t>(st.tensor("table")) == std::vector<std::int64_t>{1, 3, 5, 2, 4, 6});
  CHECK(st.tensor("flag").dtype == "U8");
  CHECK(st.metadata().at(kColumnVectorsKey) == R"(["layer.bias"])");

  const auto round = SafeTensorsFile::parse(st.serialize(), "round.safetensors");
  const Checkpoint back = checkpoint_from_safetensors(round);
  CHECK(back.serialize() == ck.serialize());

  ck.set_meta(kColumnVectorsKey, "[]");
  CHECK_THROWS_AS(to_safetensors(ck), CheckpointError);
}

TEST_CASE("torch layout: the column-vector list is checked, and unsupported dtypes are refused by name") {
  auto with_list = [](const std::string& list) {
    SafeTensorsFile st;
    st.put("v", {"F32", {2}, bytes_of<float>({1, 2})});
    st.put("m", {"F32", {1, 2}, bytes_of<float>({1, 2})});
    st.set_metadata(kColumnVectorsKey, list);
    return SafeTensorsFile::parse(st.serialize(), "cols.safetensors");
  };
  CHECK(checkpoint_from_safetensors(with_list(R"(["v"])")).record("v").shape == std::vector<std::uint64_t>{2, 1});
  CHECK(checkpoint_from_safetensors(with_list("[]")).record("v").shape == std::vector<std::uint64_t>{2});
  for (const char* bad : {R"(["x"])", R"(["m"])", "[1]", "{}", "not json"}) {
    INFO(bad);
    CHECK_THROWS_WITH_AS(checkpoint_from_safetensors(with_list(bad)), doctest::Contains("clam.column_vectors"), CheckpointError);
  }
  SafeTensorsFile st;
  st.put("q", {"I32", {1}, Bytes(4)});
  CHECK_THROWS_WITH_AS(checkpoint_from_safetensors(st), doctest::Contains("tensor 'q' has dtype I32"), CheckpointError);
}

TEST_CASE("torch layout: F16 and BF16 widen to float exactly") {
  CHECK(detail::half_to_float(0x3C00) == 1.0f);
  CHECK(detail::half_to_float(0xC000) == -2.0f);
  CHECK(detail::half_to_float(0x7BFF) == 65504.0f);
  CHECK(detail::half_to_float(0x0001) == std::ldexp(1.0f, -24));  // smallest subnormal
  CHECK(detail::half_to_float(0x03FF) == std::ldexp(1023.0f, -24));
  CHECK(detail::half_to_float(0x3555) == 0.333251953125f);
  CHECK(std::isinf(detail::half_to_float(0x7C00)));
  CHECK(std::isnan(detail::half_to_float(0x7E00)));
  CHECK(std::signbit(detail::half_to_float(0x8000)));
  CHECK(detail::bfloat16_to_float(0x3F80) == 1.0f);
  CHECK(detail::bfloat16_to_float(0x4049) == 3.140625f);
  CHECK(detail::bfloat16_to_float(0xC2F7) == -123.5f);

  SafeTensorsFile st;
  st.put("h", {"F16", {2}, bytes_of<std::uint16_t>({0x3C00, 0xC000})});
  st.put("b", {"BF16", {1, 2}, bytes_of<std::uint16_t>({0x3F80, 0x4049})});
  const Checkpoint ck = checkpoint_from_safetensors(st);
  std::vector<float> h(2), b(2);
  ck.get<float>("h", std::span<float>(h), {2});
  ck.get<float>("b", std::span<float>(b), {1, 2});
  CHECK(h == std::vector<float>{1, -2});
  CHECK(b == std::vector<float>{1, 3.140625f});
}

TEST_CASE("torch layout: a PyTorch nn.Sequential state_dict loads into an Mlp, and save_parameters writes it back") {
  // nn.Sequential(Linear(3, 4), LeakyReLU(0.2), Linear(4, 2)): weights (out, in) in C order.
  std::vector<float> w0(12), b0(4), w2(8), b2(2);
  for (int i = 0; i < 12; ++i) w0[i] = 0.1f * float(i) - 0.5f;
  for (int i = 0; i < 4; ++i) b0[i] = 0.05f * float(i);
  for (int i = 0; i < 8; ++i) w2[i] = 0.3f - 0.07f * float(i);
  b2 = {0.25f, -0.125f};
  auto raw = [](const std::vector<float>& v) { return Bytes(reinterpret_cast<const unsigned char*>(v.data()), reinterpret_cast<const unsigned char*>(v.data() + v.size())); };
  SafeTensorsFile st;
  st.put("net.0.weight", {"F32", {4, 3}, raw(w0)});
  st.put("net.0.bias", {"F32", {4}, raw(b0)});
  st.put("net.2.weight", {"F32", {2, 4}, raw(w2)});
  st.put("net.2.bias", {"F32", {2}, raw(b2)});

  Network<MlpNet<float>> net(mlp_config<float>(3, {4}, 2, 0.2), 7);
  load_parameters(st, "net.", net.params());
  const std::vector<float> x{0.5f, -1.0f, 2.0f};
  std::vector<double> h(4), y(2);
  for (int i = 0; i < 4; ++i) {
    double a = b0[i];
    for (int j = 0; j < 3; ++j) a += double(w0[i * 3 + j]) * x[j];
    h[i] = a > 0 ? a : 0.2 * a;
  }
  for (int i = 0; i < 2; ++i) {
    y[i] = b2[i];
    for (int j = 0; j < 4; ++j) y[i] += double(w2[i * 4 + j]) * h[j];
  }
  Mat<float> in(3, 1), out;
  in << x[0], x[1], x[2];
  MlpNet<float>::Cache cache;
  net.forward(in, out, cache, Context::eval());
  CHECK(out(0, 0) == doctest::Approx(y[0]).epsilon(1e-6));
  CHECK(out(1, 0) == doctest::Approx(y[1]).epsilon(1e-6));

  SafeTensorsFile again;
  save_parameters(again, "net.", net.params());
  for (const auto& [name, t] : st.tensors()) {
    INFO(name);
    CHECK(again.tensor(name).shape == t.shape);
    CHECK(again.tensor(name).bytes == t.bytes);
  }

  // Mismatches are named, and nothing is copied unless everything fits.
  const std::vector<float> before(net.params().values(), net.params().values() + net.params().buffer_size());
  auto expect_untouched = [&](const SafeTensorsFile& bad, const std::string& what) {
    Network<MlpNet<float>> other(mlp_config<float>(3, {4}, 2, 0.2), 7);
    load_parameters(st, "net.", other.params());
    CHECK_THROWS_WITH_AS(load_parameters(bad, "net.", other.params()), doctest::Contains(what.c_str()), CheckpointError);
    CHECK(std::equal(before.begin(), before.end(), other.params().values()));
  };
  SafeTensorsFile wrong_shape = st, wrong_dtype = st, missing;
  wrong_shape.put("net.2.weight", {"F32", {4, 2}, raw(w2)});
  expect_untouched(wrong_shape, "tensor 'net.2.weight' has shape (4, 2), model expects (2, 4)");
  wrong_dtype.put("net.2.bias", {"F64", {2}, Bytes(16)});
  expect_untouched(wrong_dtype, "tensor 'net.2.bias' has dtype F64");
  missing.put("net.0.weight", st.tensor("net.0.weight"));
  expect_untouched(missing, "missing tensor 'net.0.bias'");

  // Half-precision weights widen to float.
  SafeTensorsFile half;
  for (const auto& [name, t] : st.tensors()) {
    SafeTensor h16{"BF16", t.shape, Bytes(t.bytes.size() / 2)};
    for (std::size_t i = 0; i < t.bytes.size() / 4; ++i) std::memcpy(h16.bytes.data() + 2 * i, t.bytes.data() + 4 * i + 2, 2);  // truncate
    half.put(name, h16);
  }
  Network<MlpNet<float>> hn(mlp_config<float>(3, {4}, 2, 0.2), 7);
  load_parameters(half, "net.", hn.params());
  const auto* e = hn.params().find("0.weight");
  REQUIRE(e);
  CHECK(hn.params().values()[e->offset + 4] == doctest::Approx(w0[1]).epsilon(1e-2));  // column-major (0, 1) = C-order [0][1]
}

TEST_CASE("torch layout: a run-time policy checkpoint survives export and import bit for bit and acts the same") {
  test::TempDir dir("clam_safetensors_policy");
  using Policy = RuntimePolicy<MlpNet<float>, MlpNet<float>>;
  MlpSizes s = MlpSizes::controller(5, 2);
  s.policy_hidden = {16, 16};
  s.decoder_hidden = {16, 16, 16};
  s.policy_embedding = s.decoder_embedding = 8;
  const Index latent = 4;
  Rng rng(3);
  Mat<float> obs_data(5, 50), act_data(2, 50);
  fill_uniform(obs_data, rng, -2.0, 3.0);
  fill_uniform(act_data, rng, -1.0, 1.0);
  Normalizer<float> on, an;
  on.fit(obs_data);
  an.fit(act_data);
  Policy p({.obs_dim = 5, .act_dim = 2, .latent_dim = latent, .chunk = 1, .open_loop_chunk = false, .normalize_actions = true}, on, an, Network<MlpNet<float>>(mlp_policy_config<float>(s, latent), 1),
           Network<MlpNet<float>>(mlp_decoder_config<float>(s, latent), 2));
  p.save(dir.file("policy.ckpt"));

  const SafeTensorsFile st = to_safetensors(Checkpoint::read(dir.file("policy.ckpt")));
  // PyTorch names and shapes: policy.0 is Linear(obs 5 -> embedding 8).
  CHECK(st.tensor("policy.0.weight").shape == std::vector<std::uint64_t>{8, 5});
  CHECK(st.tensor("policy.0.bias").shape == std::vector<std::uint64_t>{8});
  CHECK(st.tensor("decoder.8.weight").shape == std::vector<std::uint64_t>{2, 16});
  CHECK(st.tensor("obs_norm.mean").shape == std::vector<std::uint64_t>{5});
  CHECK(st.metadata().at("kind") == "clam-runtime-policy");
  st.write(dir.file("policy.safetensors"));

  checkpoint_from_safetensors(SafeTensorsFile::read(dir.file("policy.safetensors"))).write(dir.file("back.ckpt"));
  CHECK(Checkpoint::read(dir.file("back.ckpt")).serialize() == Checkpoint::read(dir.file("policy.ckpt")).serialize());
  Policy q = Policy::load(dir.file("back.ckpt"));
  std::vector<float> o(5), a1(2), a2(2);
  for (int k = 0; k < 5; ++k) {
    for (auto& v : o) v = static_cast<float>(rng.uniform(-3, 3));
    p.act(o, a1);
    q.act(o, a2);
    CHECK(a1 == a2);
  }
}

TEST_CASE("safetensors: seeded mutation fuzz of the reader: a file, or a CheckpointError, nothing else") {
  SafeTensorsFile base;
  base.set_metadata("kind", "clam-runtime-policy");
  base.set_metadata(kColumnVectorsKey, R"(["b"])");
  base.put("w", {"F32", {2, 3}, kWData});
  base.put("b", {"F32", {2}, bytes_of<float>({1, 2})});
  base.put("n", {"I64", {1}, bytes_of<std::int64_t>({42})});
  base.put("h", {"F16", {2, 1}, bytes_of<std::uint16_t>({0x3C00, 0x7C00})});
  const Bytes good = base.serialize();
  std::uint64_t header_len;
  std::memcpy(&header_len, good.data(), 8);

  std::mt19937_64 rng(0xC1A3);
  auto pick = [&](std::size_t lo, std::size_t hi) { return std::uniform_int_distribution<std::size_t>(lo, hi)(rng); };
  auto set_length = [](Bytes& b, std::uint64_t n) { std::memcpy(b.data(), &n, 8); };
  static const char kTokens[] = "{}[],:\"0123456789-.eE \\u_FIUBx";
  int accepted = 0, rejected = 0;
  for (int iter = 0; iter < 6000; ++iter) {
    Bytes b = good;
    std::uint64_t n = header_len;
    switch (iter % 7) {
      case 0:  // random bytes anywhere
        for (std::size_t k = pick(1, 4); k-- > 0;) b[pick(0, b.size() - 1)] = static_cast<unsigned char>(rng());
        break;
      case 1:  // JSON-ish characters inside the header
        for (std::size_t k = pick(1, 3); k-- > 0;) b[pick(8, 8 + n - 1)] = static_cast<unsigned char>(kTokens[pick(0, sizeof kTokens - 2)]);
        break;
      case 2:  // truncation
        b.resize(pick(0, b.size() - 1));
        break;
      case 3: {  // insert characters into the header and fix the length
        const std::size_t at = pick(9, 8 + n - 1), k = pick(1, 6);
        for (std::size_t j = 0; j < k; ++j) b.insert(b.begin() + at, static_cast<unsigned char>(kTokens[pick(0, sizeof kTokens - 2)]));
        set_length(b, n + k);
        break;
      }
      case 4: {  // delete a run of the header and fix the length
        const std::size_t at = pick(9, 8 + n - 2), k = std::min<std::size_t>(pick(1, 8), 8 + n - at);
        b.erase(b.begin() + at, b.begin() + at + k);
        set_length(b, n - k);
        break;
      }
      case 5:  // a wrong length prefix
        set_length(b, pick(0, 3) == 0 ? rng() : n + pick(0, 16) - 8);
        break;
      case 6: {  // duplicate a slice of the header (repeated keys, nested values) and fix the length
        const std::size_t from = pick(9, 8 + n - 2), len = std::min<std::size_t>(pick(1, 40), 8 + n - from);
        const Bytes slice(b.begin() + from, b.begin() + from + len);
        b.insert(b.begin() + pick(9, 8 + n - 1), slice.begin(), slice.end());
        set_length(b, n + len);
        break;
      }
    }
    try {
      const auto st = SafeTensorsFile::parse(b, "fuzz.safetensors");
      ++accepted;
      const Bytes again = st.serialize();  // an accepted file is a consistent one
      CHECK(SafeTensorsFile::parse(again).tensors().size() == st.tensors().size());
      try {
        (void)checkpoint_from_safetensors(st);
      } catch (const CheckpointError&) {
      }
    } catch (const CheckpointError&) {
      ++rejected;
    }
  }
  MESSAGE("fuzz: " << accepted << " accepted, " << rejected << " rejected");
  CHECK(accepted > 100);   // data-byte mutations keep a valid file
  CHECK(rejected > 3000);  // most header mutations are caught
}
