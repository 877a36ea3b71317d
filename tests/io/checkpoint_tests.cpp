// Checkpoints: bitwise round trip, parameters + optimizer state, resume == uninterrupted training,
// a corruption sweep (truncation at every byte, byte flips, wrong shape / dtype / version, missing
// tensor, bad magic) that always ends in CheckpointError naming the file and never changes the
// model, and the atomic write.
#include <clam/clam.hpp>
#include <clam/io/config_io.hpp>
#include <doctest/doctest.h>

#include <sys/stat.h>
#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <string>
#include <vector>

using namespace clam;
namespace fs = std::filesystem;

namespace {
using Bytes = std::vector<unsigned char>;

// A scratch directory, removed at the end of the test case.
struct TempDir {
  fs::path path;
  TempDir() {
    static int counter = 0;
    path = fs::temp_directory_path() / ("clam_io_test_" + std::to_string(::getpid()) + "_" + std::to_string(counter++));
    fs::remove_all(path);
    fs::create_directories(path);
  }
  ~TempDir() {
    std::error_code ec;
    fs::permissions(path, fs::perms::owner_all, fs::perm_options::add, ec);
    fs::remove_all(path, ec);
  }
  std::string file(const std::string& name) const { return (path / name).string(); }
};

Bytes read_bytes(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  return Bytes((std::istreambuf_iterator<char>(f)), std::istreambuf_iterator<char>());
}
void write_bytes(const std::string& path, const Bytes& b, std::size_t n) {
  // Unlink first: truncating an existing file makes ext4 flush it on close (auto_da_alloc), which
  // would turn the sweeps' thousands of rewrites into thousands of disk flushes.
  ::unlink(path.c_str());
  std::ofstream f(path, std::ios::binary | std::ios::trunc);
  f.write(reinterpret_cast<const char*>(b.data()), static_cast<std::streamsize>(n));
}
void write_bytes(const std::string& path, const Bytes& b) { write_bytes(path, b, b.size()); }

// The format's checksum (FNV-1a 64 over every byte before it), to build files that are
// structurally wrong but pass the checksum.
std::uint64_t fnv1a(const unsigned char* p, std::size_t n) {
  std::uint64_t h = 1469598103934665603ull;
  for (std::size_t i = 0; i < n; ++i) {
    h ^= p[i];
    h *= 1099511628211ull;
  }
  return h;
}
Bytes with_checksum(Bytes body) {
  const std::uint64_t h = fnv1a(body.data(), body.size());
  unsigned char t[8];
  std::memcpy(t, &h, 8);
  body.insert(body.end(), t, t + 8);
  return body;
}
Bytes body_of(const Bytes& file) { return Bytes(file.begin(), file.end() - 8); }

bool same_bytes(const void* a, const void* b, std::size_t n) { return std::memcmp(a, b, n) == 0; }
template <class T>
std::vector<T> snapshot(const ParameterSet<T>& p) {
  return std::vector<T>(p.values(), p.values() + p.buffer_size());
}
template <class T>
bool unchanged(const ParameterSet<T>& p, const std::vector<T>& snap) {
  return snap.size() == p.buffer_size() && same_bytes(p.values(), snap.data(), snap.size() * sizeof(T));
}
template <class Opt>
Bytes optimizer_bytes(const Opt& opt) {
  Checkpoint ck;
  opt.save(ck, "opt.");
  return ck.serialize();
}

// Saves / restores a model and its optimizer under the names "model.*" and "opt.*".
template <class N, class Opt>
void save_all(const std::string& path, const N& net, const Opt& opt) {
  Checkpoint ck;
  ck.set_meta("format", "clam-test");
  save_parameters(ck, "model.", net.params());
  opt.save(ck, "opt.");
  ck.write(path);
}
// Transactional: the optimizer state is staged in a copy, the parameters are validated in full
// before anything is copied, and the staged state is committed last. A failure anywhere leaves both
// the model and the optimizer as they were.
template <class N, class Opt>
void load_all(const std::string& path, N& net, Opt& opt) {
  const Checkpoint ck = Checkpoint::read(path);
  Opt staged = opt;
  staged.load(ck, "opt.", net.params());
  load_parameters(ck, "model.", net.params());
  opt = std::move(staged);
}

// Runs f, which must throw CheckpointError whose message contains every one of `needles`.
template <class F>
void expect_checkpoint_error(F&& f, std::initializer_list<std::string> needles) {
  try {
    f();
    FAIL("no exception");
  } catch (const CheckpointError& e) {
    const std::string msg = e.what();
    for (const auto& n : needles) {
      INFO("message: " << msg << "  expected to contain: " << n);
      CHECK(msg.find(n) != std::string::npos);
    }
  } catch (const std::exception& e) {
    FAIL("wrong exception type: " << e.what());
  }
}

using Small = Sequential<Linear<float>, Gelu<float>, Linear<float>>;
Small::Config small_config(Index in = 3, Index hidden = 4, Index out = 2) { return Small::Config({in, hidden}, {}, {hidden, out}); }

// One training step on a fixed batch (for filling optimizer state).
template <class N, class Opt>
void step_once(N& net, Opt& opt, std::uint64_t seed) {
  Rng r(seed);
  Mat<float> x(net.in_features(), 5), y, target(net.out_features(), 5), g;
  fill_uniform(x, r, -1, 1);
  fill_uniform(target, r, -1, 1);
  typename std::decay_t<decltype(net.net())>::Cache c;
  net.zero_grad();
  net.forward(x, y, c, Context::eval());
  MseLoss::forward_backward(y, target, &g);
  net.backward(x, y, g, nullptr, c, Context::eval());
  opt.step(net.params());
}
}  // namespace

// ---------------------------------------------------------------- round trip

TEST_CASE("Checkpoint: file round trip is bitwise (every dtype, odd shapes, special floats, metadata)") {
  TempDir dir;
  Checkpoint ck;
  ck.set_meta("model", "clam-test");
  ck.set_meta("empty", "");
  ck.set_meta("bytes", std::string("a\0b\xff", 4));
  const float qnan = std::numeric_limits<float>::quiet_NaN();
  std::uint32_t payload_bits = 0x7fc00123u;  // a NaN with a payload: must survive bit for bit
  float payload;
  std::memcpy(&payload, &payload_bits, 4);
  const float f32[6] = {1.5f, -0.0f, std::numeric_limits<float>::infinity(), qnan, payload, std::numeric_limits<float>::denorm_min()};
  const double f64[3] = {M_PI, -1e-308, std::numeric_limits<double>::max()};
  const std::int64_t i64[2] = {-1, std::numeric_limits<std::int64_t>::min()};
  const std::uint8_t u8[5] = {0, 1, 127, 128, 255};
  const std::uint64_t u64[1] = {~0ull};
  ck.put<float>("f32", f32, {2, 3});
  ck.put<double>("f64", f64, {3, 1, 1});
  ck.put<std::int64_t>("i64", i64, {2});
  ck.put<std::uint8_t>("u8", u8, {5});
  ck.put<std::uint64_t>("u64", u64, {1});
  ck.put<float>("empty", nullptr, {0, 7});
  double scalar = 2.25;
  ck.put<double>("rank0", &scalar, {});
  ck.put_scalar<std::int64_t>("step", 12345);

  const std::string path = dir.file("rt.ckpt");
  ck.write(path);
  const Bytes file = read_bytes(path);
  CHECK(file == ck.serialize());
  const Checkpoint back = Checkpoint::read(path);
  CHECK(back.source() == path);
  CHECK(back.meta() == ck.meta());
  REQUIRE(back.tensors().size() == ck.tensors().size());
  for (const auto& [name, r] : ck.tensors()) {
    INFO(name);
    REQUIRE(back.has(name));
    const auto& b = back.record(name);
    CHECK(b.dtype == r.dtype);
    CHECK(b.shape == r.shape);
    CHECK(b.bytes == r.bytes);
  }
  CHECK(back.serialize() == file);  // re-serialising gives the same bytes
  float out[6];
  back.get<float>("f32", std::span<float>(out), {2, 3});
  CHECK(same_bytes(out, f32, sizeof f32));
  CHECK(back.get_scalar<std::int64_t>("step") == 12345);
  CHECK(back.record("empty").numel() == 0);
  CHECK(back.record("rank0").shape.empty());
  // In-memory parse of the same bytes.
  CHECK(Checkpoint::parse(file).serialize() == file);
}

TEST_CASE("Checkpoint: parameters and optimizer state (AdamW, Sgd) round trip bitwise and continue identically") {
  TempDir dir;
  Network<Small> net(small_config(), 1);
  AdamW<float> opt({.lr = 1e-2, .beta1 = 0.9, .beta2 = 0.999, .eps = 1e-8, .weight_decay = 0.05});
  opt.add_group({"2.", 3e-3, 0.0});
  for (int s = 0; s < 3; ++s) step_once(net, opt, 100 + s);
  const std::string path = dir.file("model.ckpt");
  save_all(path, net, opt);

  Network<Small> fresh(small_config(), 999);  // different initial values
  AdamW<float> fresh_opt({.lr = 1e-2, .beta1 = 0.9, .beta2 = 0.999, .eps = 1e-8, .weight_decay = 0.05});
  fresh_opt.add_group({"2.", 3e-3, 0.0});  // groups are configuration, not state
  CHECK_FALSE(unchanged(fresh.params(), snapshot(net.params())));
  load_all(path, fresh, fresh_opt);
  CHECK(unchanged(fresh.params(), snapshot(net.params())));
  CHECK(fresh_opt.steps() == 3);
  CHECK(optimizer_bytes(fresh_opt) == optimizer_bytes(opt));
  step_once(net, opt, 7);
  step_once(fresh, fresh_opt, 7);
  CHECK(unchanged(fresh.params(), snapshot(net.params())));

  // Sgd with momentum: the momentum buffer is the state.
  Network<Small> a(small_config(), 2), b(small_config(), 3);
  Sgd<float> sa({.lr = 0.1, .momentum = 0.9}), sb({.lr = 0.1, .momentum = 0.9});
  step_once(a, sa, 1);
  step_once(a, sa, 2);
  save_all(dir.file("sgd.ckpt"), a, sa);
  load_all(dir.file("sgd.ckpt"), b, sb);
  CHECK(sb.steps() == 2);
  step_once(a, sa, 3);
  step_once(b, sb, 3);
  CHECK(unchanged(b.params(), snapshot(a.params())));

  // A checkpoint written before the optimizer's first step loads too.
  Network<Small> c(small_config(), 4), d(small_config(), 5);
  AdamW<float> oc, od;
  save_all(dir.file("step0.ckpt"), c, oc);
  load_all(dir.file("step0.ckpt"), d, od);
  CHECK(unchanged(d.params(), snapshot(c.params())));
  step_once(c, oc, 9);
  step_once(d, od, 9);
  CHECK(unchanged(d.params(), snapshot(c.params())));
}

// ---------------------------------------------------------------- resume == uninterrupted

namespace {
using Drop = Sequential<Linear<float>, Relu<float>, Dropout<float>, Linear<float>>;
Drop::Config drop_config() { return Drop::Config({.in = 6, .out = 24}, {}, {.p = 0.2}, {.in = 24, .out = 3}); }

struct Trainer {
  Network<Drop> net{drop_config(), 11};
  AdamW<float> opt{{2e-3, 0.9, 0.999, 1e-8, 0.01}};
  Rng data_rng{21}, drop_rng{31};
  LrSchedule sched = LrSchedule::warmup_cosine(5, 40, 0.1);
  Drop::Cache cache;
  Mat<float> x{6, 16}, target{3, 16}, y, g;
  std::int64_t step = 0;
  Trainer() { opt.add_group({"3.", std::nullopt, 0.0}); }

  void train(int n) {
    for (int i = 0; i < n; ++i, ++step) {
      fill_uniform(x, data_rng, -1, 1);  // a fresh batch from the data stream
      target.row(0) = x.row(0).array().sin().matrix();
      target.row(1) = (x.row(1).array() * x.row(2).array()).matrix();
      target.row(2) = x.row(3) - x.row(4);
      const Context ctx = Context::train(drop_rng);
      net.zero_grad();
      net.forward(x, y, cache, ctx);
      MseLoss::forward_backward(y, target, &g);
      net.backward(x, y, g, nullptr, cache, ctx);
      clip_grad_norm(0.5f, net.params());
      opt.step(net.params(), sched.factor(step));
    }
  }
  void save(const std::string& path) const {
    Checkpoint ck;
    save_parameters(ck, "model.", net.params());
    opt.save(ck, "opt.");
    const auto ds = data_rng.state(), rs = drop_rng.state();
    ck.put<std::uint64_t>("rng.data", ds.data(), {ds.size()});
    ck.put<std::uint64_t>("rng.dropout", rs.data(), {rs.size()});
    ck.put_scalar<std::int64_t>("step", step);
    ck.write(path);
  }
  void load(const std::string& path) {
    const Checkpoint ck = Checkpoint::read(path);
    Rng::State d{}, r{};
    ck.get<std::uint64_t>("rng.data", std::span<std::uint64_t>(d), {d.size()});
    ck.get<std::uint64_t>("rng.dropout", std::span<std::uint64_t>(r), {r.size()});
    const auto s = ck.get_scalar<std::int64_t>("step");
    opt.load(ck, "opt.", net.params());
    load_parameters(ck, "model.", net.params());
    data_rng.set_state(d);
    drop_rng.set_state(r);
    step = s;
  }
};
}  // namespace

TEST_CASE("resume == uninterrupted: 2N steps equal N steps, checkpoint to a file, load into fresh objects, N more") {
  TempDir dir;
  const int N = 20;
  Trainer straight;
  straight.train(2 * N);

  std::string path = dir.file("resume.ckpt");
  {
    Trainer first;
    first.train(N);
    first.save(path);
  }  // everything of the first run is gone
  Trainer resumed;  // fresh objects (same construction, so different from the saved state until load)
  CHECK_FALSE(unchanged(resumed.net.params(), snapshot(straight.net.params())));
  resumed.load(path);
  CHECK(resumed.step == N);
  resumed.train(N);
  CHECK(resumed.step == 2 * N);
  CHECK(unchanged(resumed.net.params(), snapshot(straight.net.params())));
  CHECK(optimizer_bytes(resumed.opt) == optimizer_bytes(straight.opt));
  CHECK(resumed.drop_rng() == straight.drop_rng());

  // Control: without the optimizer state the run diverges, so the test above is not vacuous.
  Trainer partial;
  {
    const Checkpoint ck = Checkpoint::read(path);
    load_parameters(ck, "model.", partial.net.params());
  }
  partial.train(N);
  CHECK_FALSE(unchanged(partial.net.params(), snapshot(straight.net.params())));
}

// ---------------------------------------------------------------- corruption sweep

namespace {
// The small checkpoint of the sweep: Linear(3 -> 2) and its AdamW state after one step.
struct SweepModel {
  Network<Linear<float>> net{Linear<float>::Config{.in = 3, .out = 2}, 5};
  AdamW<float> opt;
  SweepModel() { step_once(net, opt, 1); }
};
}  // namespace

TEST_CASE("corruption sweep: truncation at every byte and byte flips always end in CheckpointError naming the file") {
  TempDir dir;
  SweepModel src;
  const std::string good = dir.file("good.ckpt");
  save_all(good, src.net, src.opt);
  const Bytes file = read_bytes(good);
  std::printf("corruption sweep over a %zu-byte checkpoint\n", file.size());

  SweepModel target;  // a different model that must stay untouched by every failed load
  target.net.params().values()[0] = 0.125f;
  const auto snap = snapshot(target.net.params());
  const Bytes opt_before = optimizer_bytes(target.opt);
  const std::string bad = dir.file("bad.ckpt");
  long failures = 0;
  auto expect_fail = [&](const Bytes& b, std::size_t n, const std::string& what) {
    write_bytes(bad, b, n);
    INFO(what);
    expect_checkpoint_error([&] { load_all(bad, target.net, target.opt); }, {bad});
    ++failures;
    REQUIRE(unchanged(target.net.params(), snap));
    REQUIRE(optimizer_bytes(target.opt) == opt_before);
  };

  for (std::size_t n = 0; n < file.size(); ++n) expect_fail(file, n, "truncated to " + std::to_string(n) + " bytes");
  Rng r(77);
  for (std::size_t i = 0; i < file.size(); ++i) {
    Bytes b = file;
    b[i] ^= 0xFF;
    expect_fail(b, b.size(), "byte " + std::to_string(i) + " xor 0xFF");
    b = file;
    b[i] ^= static_cast<unsigned char>(1u << r.below(8));
    expect_fail(b, b.size(), "byte " + std::to_string(i) + " one bit flipped");
  }
  // The intact file still loads (the sweep did not test a broken loader).
  load_all(good, target.net, target.opt);
  CHECK(unchanged(target.net.params(), snapshot(src.net.params())));
  std::printf("  %ld corrupted files, all rejected with CheckpointError\n", failures);
}

TEST_CASE("structural sweep: corruptions that pass the checksum never crash and never half-load") {
  // The checksum alone would catch every case above; here it is recomputed after the damage so the
  // parser's own bounds checks are exercised (under ASan in CI).
  TempDir dir;
  SweepModel src;
  const std::string good = dir.file("good.ckpt");
  save_all(good, src.net, src.opt);
  const Bytes body = body_of(read_bytes(good));
  const std::string bad = dir.file("bad.ckpt");
  SweepModel target;
  const auto snap = snapshot(target.net.params());

  for (std::size_t n = 0; n < body.size(); ++n) {  // every truncation, checksum fixed up
    write_bytes(bad, with_checksum(Bytes(body.begin(), body.begin() + static_cast<std::ptrdiff_t>(n))));
    INFO("body truncated to " << n);
    expect_checkpoint_error([&] { load_all(bad, target.net, target.opt); }, {bad});
    REQUIRE(unchanged(target.net.params(), snap));
  }
  long loaded = 0, rejected = 0;
  for (std::size_t i = 0; i < body.size(); ++i)
    for (unsigned char mask : {0xFF, 0x01, 0x80}) {
      Bytes b = body;
      b[i] ^= mask;
      write_bytes(bad, with_checksum(b));
      SweepModel fresh;
      const auto fsnap = snapshot(fresh.net.params());
      try {
        load_all(bad, fresh.net, fresh.opt);  // a flip inside tensor data is still a valid file
        ++loaded;
      } catch (const CheckpointError& e) {
        ++rejected;
        INFO("byte " << i << " ^ " << int(mask) << ": " << e.what());
        CHECK(std::string(e.what()).find(bad) != std::string::npos);
        REQUIRE(unchanged(fresh.net.params(), fsnap));
      } catch (const std::exception& e) {
        FAIL("byte " << i << " ^ " << int(mask) << ": wrong exception type: " << e.what());
      }
    }
  std::printf("structural sweep: %zu truncations rejected; %ld flips rejected, %ld loaded (flips in tensor data)\n",
              body.size(), rejected, loaded);
  CHECK(rejected > 0);
}

TEST_CASE("specific errors: wrong shape, wrong dtype, wrong version, missing tensor, bad magic, and more") {
  TempDir dir;
  SweepModel src;
  const std::string path = dir.file("m.ckpt");
  save_all(path, src.net, src.opt);
  const Bytes file = read_bytes(path);

  SUBCASE("wrong shape: Linear(3->2) into Linear(4->2)") {
    Network<Linear<float>> other(Linear<float>::Config{.in = 4, .out = 2}, 1);
    const auto snap = snapshot(other.params());
    expect_checkpoint_error([&] { load_parameters(Checkpoint::read(path), "model.", other.params()); },
                            {path, "'model.weight'", "(2, 3)", "(2, 4)"});
    CHECK(unchanged(other.params(), snap));
    AdamW<float> o;  // (both layouts pad to 32 floats, so the optimizer state itself would fit)
    const Bytes before = optimizer_bytes(o);
    expect_checkpoint_error([&] { load_all(path, other, o); }, {path, "'model.weight'"});  // after staging the optimizer
    CHECK(unchanged(other.params(), snap));
    CHECK(optimizer_bytes(o) == before);
  }
  SUBCASE("a destination buffer that disagrees with the requested shape is refused, not overrun") {
    Checkpoint ck;
    const std::vector<float> six(6, 1.0f);
    ck.put<float>("t", six.data(), {2, 3});
    std::vector<float> small(4, 0.0f);
    CHECK_THROWS_AS(ck.get<float>("t", std::span<float>(small), {2, 3}), ShapeError);
    CHECK(small == std::vector<float>(4, 0.0f));
  }
  SUBCASE("optimizer state of another dtype is refused even when saved before the first step") {
    Checkpoint ck;
    AdamW<double>().save(ck, "opt.");
    AdamW<float> of;
    CHECK_THROWS_AS(of.load(ck, "opt.", src.net.params()), CheckpointError);
  }
  SUBCASE("optimizer state of the wrong size") {
    Network<Linear<float>> big(Linear<float>::Config{.in = 20, .out = 2}, 1);
    AdamW<float> o;
    const Bytes before = optimizer_bytes(o);
    expect_checkpoint_error([&] { o.load(Checkpoint::read(path), "opt.", big.params()); }, {path, "'opt.m'", "(32)"});
    CHECK(optimizer_bytes(o) == before);
  }
  SUBCASE("wrong shape in a later tensor: nothing is copied, not even the tensors before it") {
    Checkpoint ck = Checkpoint::read(path);
    ck.put<float>("model.bias", std::vector<float>(3, 1.0f).data(), {3, 1});  // weight fine, bias wrong
    const std::string p2 = dir.file("bias.ckpt");
    ck.write(p2);
    Network<Linear<float>> other(Linear<float>::Config{.in = 3, .out = 2}, 8);
    const auto snap = snapshot(other.params());
    expect_checkpoint_error([&] { load_parameters(Checkpoint::read(p2), "model.", other.params()); }, {p2, "'model.bias'"});
    CHECK(unchanged(other.params(), snap));
  }
  SUBCASE("wrong dtype: a float64 checkpoint into a float32 model") {
    Network<Linear<double>> dnet(Linear<double>::Config{.in = 3, .out = 2}, 1);
    Checkpoint ck;
    save_parameters(ck, "model.", dnet.params());
    const std::string p2 = dir.file("f64.ckpt");
    ck.write(p2);
    Network<Linear<float>> fnet(Linear<float>::Config{.in = 3, .out = 2}, 2);
    const auto snap = snapshot(fnet.params());
    expect_checkpoint_error([&] { load_parameters(Checkpoint::read(p2), "model.", fnet.params()); },
                            {p2, "'model.", "float64", "float32"});
    CHECK(unchanged(fnet.params(), snap));
    expect_checkpoint_error([&] { (void)Checkpoint::read(path).get_scalar<double>("opt.t"); }, {path, "'opt.t'", "int64"});
  }
  SUBCASE("wrong version") {
    Bytes b = body_of(file);
    const std::uint32_t v = 2;
    std::memcpy(b.data() + 8, &v, 4);
    const std::string p2 = dir.file("v2.ckpt");
    write_bytes(p2, with_checksum(b));
    expect_checkpoint_error([&] { (void)Checkpoint::read(p2); }, {p2, "version 2"});
  }
  SUBCASE("missing tensor") {
    Checkpoint ck;
    ck.put<float>("model.weight", src.net.params().values(), {2, 3});
    const std::string p2 = dir.file("missing.ckpt");
    ck.write(p2);
    Network<Linear<float>> other(Linear<float>::Config{.in = 3, .out = 2}, 3);
    const auto snap = snapshot(other.params());
    expect_checkpoint_error([&] { load_parameters(Checkpoint::read(p2), "model.", other.params()); }, {p2, "missing tensor 'model.bias'"});
    CHECK(unchanged(other.params(), snap));
    expect_checkpoint_error([&] { (void)Checkpoint::read(p2).meta("format"); }, {p2, "'format'"});
  }
  SUBCASE("bad magic, empty file, missing file, trailing bytes, checksum") {
    Bytes b = file;
    b[0] = 'X';
    const std::string p2 = dir.file("magic.ckpt");
    write_bytes(p2, b);
    expect_checkpoint_error([&] { (void)Checkpoint::read(p2); }, {p2, "bad magic"});
    write_bytes(p2, Bytes{});
    expect_checkpoint_error([&] { (void)Checkpoint::read(p2); }, {p2, "too short"});
    expect_checkpoint_error([&] { (void)Checkpoint::read(dir.file("nope.ckpt")); }, {dir.file("nope.ckpt"), "cannot open"});
    Bytes t = body_of(file);
    t.push_back(0);
    write_bytes(p2, with_checksum(t));
    expect_checkpoint_error([&] { (void)Checkpoint::read(p2); }, {p2, "trailing"});
    b = file;
    b[b.size() / 2] ^= 1;
    write_bytes(p2, b);
    expect_checkpoint_error([&] { (void)Checkpoint::read(p2); }, {p2, "checksum"});
  }
  SUBCASE("a shape whose byte count overflows 64 bits is rejected") {
    // One float64 tensor of shape (2^61): 2^61 * 8 bytes wraps to 0 in 64-bit arithmetic, so a file
    // claiming 0 data bytes must still be rejected.
    for (const std::vector<std::uint64_t>& dims : {std::vector<std::uint64_t>{1ull << 61}, std::vector<std::uint64_t>{1ull << 31, 1ull << 31}}) {
      Bytes b(Checkpoint::kMagic, Checkpoint::kMagic + 8);
      auto u32 = [&](std::uint32_t v) { b.insert(b.end(), reinterpret_cast<unsigned char*>(&v), reinterpret_cast<unsigned char*>(&v) + 4); };
      auto u64 = [&](std::uint64_t v) { b.insert(b.end(), reinterpret_cast<unsigned char*>(&v), reinterpret_cast<unsigned char*>(&v) + 8); };
      u32(1);  // version
      u32(0);  // metadata
      u32(1);  // tensors
      u32(1);
      b.push_back('x');
      b.push_back(static_cast<unsigned char>(DType::f64));
      b.push_back(static_cast<unsigned char>(dims.size()));
      for (auto d : dims) u64(d);
      u64(0);  // nbytes
      const std::string p2 = dir.file("overflow.ckpt");
      write_bytes(p2, with_checksum(b));
      expect_checkpoint_error([&] { (void)Checkpoint::read(p2); }, {p2, "'x'"});
    }
  }
}

// ---------------------------------------------------------------- atomic write

TEST_CASE("atomic write: no temp file left behind; unwritable destinations raise CheckpointError") {
  TempDir dir;
  SweepModel m;
  auto leftovers = [&] {
    int n = 0;
    for (const auto& e : fs::directory_iterator(dir.path))
      if (e.path().filename().string().find(".tmp.") != std::string::npos) ++n;
    return n;
  };
  const std::string path = dir.file("a.ckpt");
  save_all(path, m.net, m.opt);
  CHECK(fs::exists(path));
  CHECK(leftovers() == 0);
  // Overwriting replaces the content in one step.
  Checkpoint ck2;
  ck2.set_meta("second", "yes");
  ck2.write(path);
  CHECK(leftovers() == 0);
  CHECK(Checkpoint::read(path).has_meta("second"));
  CHECK(read_bytes(path) == ck2.serialize());

  // A relative path in the current directory works (the directory fsync uses ".").
  {
    const fs::path cwd = fs::current_path();
    fs::current_path(dir.path);
    ck2.write("relative.ckpt");
    fs::current_path(cwd);
    CHECK(fs::exists(dir.path / "relative.ckpt"));
    CHECK(leftovers() == 0);
  }

  const std::string missing_dir = dir.file("no/such/dir/x.ckpt");
  expect_checkpoint_error([&] { ck2.write(missing_dir); }, {missing_dir});
  write_bytes(dir.file("plain"), Bytes{1, 2, 3});
  const std::string under_file = dir.file("plain/x.ckpt");  // parent is a regular file
  expect_checkpoint_error([&] { ck2.write(under_file); }, {under_file});
  fs::create_directories(dir.path / "isdir.ckpt");
  const std::string onto_dir = dir.file("isdir.ckpt");  // rename onto a directory fails
  expect_checkpoint_error([&] { ck2.write(onto_dir); }, {onto_dir});
  CHECK(leftovers() == 0);  // the failed rename removed its temp file

  if (::geteuid() != 0) {  // root ignores directory permissions
    const fs::path ro = dir.path / "readonly";
    fs::create_directories(ro);
    const std::string old_path = (ro / "keep.ckpt").string();
    save_all(old_path, m.net, m.opt);
    const Bytes old = read_bytes(old_path);
    fs::permissions(ro, fs::perms::owner_read | fs::perms::owner_exec);
    expect_checkpoint_error([&] { ck2.write(old_path); }, {old_path});
    fs::permissions(ro, fs::perms::owner_all);
    CHECK(read_bytes(old_path) == old);  // the old checkpoint is intact
  } else {
    MESSAGE("running as root: the read-only directory case is skipped");
  }
}

// ---------------------------------------------------------------- sizes and values from files

namespace {
// A layer with one parameter of any (even absurd) shape: what a configuration read from a
// crafted file could ask for.
struct OddShape {
  using Scalar = float;
  struct Config {
    Index rows = 1, cols = 1;
  };
  explicit OddShape(const Config& c) : w(c.rows, c.cols) {}
  template <class V>
  void visit_params(V&& v) {
    v("w", w);
  }
  void init(Rng&) {}
  Param<float> w;
};
}  // namespace

TEST_CASE("parameter buffers: a shape whose size or offset overflows is a ShapeError, not a wrapped allocation") {
  const Index big = std::numeric_limits<Index>::max();
  for (const auto& [r, c] : std::vector<std::pair<Index, Index>>{{big, 2}, {2, big}, {Index(1) << 32, Index(1) << 32}, {-1, 4}, {4, -1}, {big, 1}}) {
    INFO("shape (" << r << ", " << c << ")");
    OddShape layer(OddShape::Config{r, c});
    CHECK_THROWS_WITH_AS((void)ParameterSet<float>::layout(layer), doctest::Contains("parameter 'w'"), ShapeError);
    CHECK_THROWS_AS(Network<OddShape>(OddShape::Config{r, c}), ShapeError);
  }
  OddShape fine(OddShape::Config{3, 5});
  const auto entries = ParameterSet<float>::layout(fine);
  REQUIRE(entries.size() == 1);
  CHECK(entries[0].size() == 15);
  Checkpoint ck;
  CHECK_THROWS_AS(ck.put<float>("x", nullptr, {std::uint64_t(1) << 62, 8}), ShapeError);  // 2^65 elements
  CHECK_THROWS_AS(ck.put<double>("x", nullptr, {std::uint64_t(1) << 61}), ShapeError);    // 2^64 bytes
}

TEST_CASE("load_network checks the stored tensors against a configuration before building it") {
  TempDir dir;
  Network<Small> src(small_config(), 3);
  Checkpoint ck;
  save_parameters(ck, "net.", src.params());
  const Checkpoint read = Checkpoint::parse(ck.serialize(), "mem.ckpt");
  auto loaded = load_network<Small>(read, "net.", small_config());
  CHECK(unchanged(loaded.params(), snapshot(src.params())));
  // A configuration 2^24 wide would need 2^26 floats; the file holds 26: refused, nothing built.
  expect_checkpoint_error([&] { (void)load_network<Small>(read, "net.", small_config(3, Index(1) << 24)); },
                          {"mem.ckpt", "'net.0.weight'", "(16777216, 3)"});
  // A configuration the layers themselves refuse names the network.
  expect_checkpoint_error([&] { (void)load_network<Small>(read, "net.", small_config(0)); }, {"mem.ckpt", "'net.'", "positive"});
  expect_checkpoint_error([&] { (void)load_network<OddShape>(read, "net.", {Index(1) << 40, Index(1) << 40}); }, {"mem.ckpt", "'net.'"});
}

TEST_CASE("NaN or Inf in stored parameters is refused naming the tensor; the model stays untouched") {
  Network<Small> src(small_config(), 3), dst(small_config(), 4);
  const auto snap = snapshot(dst.params());
  for (float bad : {std::numeric_limits<float>::quiet_NaN(), std::numeric_limits<float>::infinity(), -std::numeric_limits<float>::infinity()}) {
    Network<Small> poisoned = src;
    poisoned.params().values()[poisoned.params().find("2.bias")->offset + 1] = bad;
    Checkpoint ck;
    save_parameters(ck, "net.", poisoned.params());
    const Checkpoint read = Checkpoint::parse(ck.serialize(), "nan.ckpt");
    expect_checkpoint_error([&] { load_parameters(read, "net.", dst.params()); }, {"nan.ckpt", "'net.2.bias'", "non-finite", "index 1"});
    CHECK(unchanged(dst.params(), snap));
    expect_checkpoint_error([&] { (void)load_network<Small>(read, "net.", small_config()); }, {"nan.ckpt", "'net.2.bias'"});
  }
}

TEST_CASE("stored configurations: strict sizes, finite numbers, and the slope round-trips exactly") {
  using Mlp3 = Mlp<float, LeakyRelu>;
  Mlp3::Config c;
  c.in = 5;
  c.hidden = {7, 9};
  c.out = 2;
  c.activation.negative_slope = 0.123456789;  // std::to_string would keep 0.123457
  Checkpoint ck;
  ConfigIO<Mlp3>::save(ck, "m.", c);
  const auto back = ConfigIO<Mlp3>::load(Checkpoint::parse(ck.serialize(), "cfg.ckpt"), "m.");
  CHECK(back.activation.negative_slope == c.activation.negative_slope);
  CHECK(back.hidden == c.hidden);
  c.hidden.clear();  // no hidden layer: stored as "" and read back as none
  ConfigIO<Mlp3>::save(ck, "m.", c);
  CHECK(ConfigIO<Mlp3>::load(Checkpoint::parse(ck.serialize(), "cfg.ckpt"), "m.").hidden.empty());
  auto refused = [&](const std::string& key, const std::string& value) {
    Checkpoint bad = Checkpoint::parse(ck.serialize(), "cfg.ckpt");
    bad.set_meta(key, value);
    INFO(key << " = '" << value << "'");
    expect_checkpoint_error([&] { (void)ConfigIO<Mlp3>::load(bad, "m."); }, {"cfg.ckpt", "'" + key + "'"});
  };
  for (const std::string v : {"0", "-3", "16777217", "9223372036854775807", "99999999999999999999", "+5", "5 ", "0x10", "5.0", ""}) {
    refused("m.in", v);
    refused("m.out", v);
  }
  for (const std::string v : {"7,", ",7", "7,,9", "7,0", "7;9", "16777217"}) refused("m.hidden", v);
  for (const std::string v : {"nan", "NaN", "inf", "-inf", "1e400", "0.1.2", "0.2 ", ""}) refused("m.negative_slope", v);
  {
    std::string many;
    for (int i = 0; i < 1025; ++i) many += (i ? ",1" : "1");
    refused("m.hidden", many);
  }
}
