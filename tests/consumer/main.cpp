// A user of clam: its own layer type (ScaledTanh, y = s * tanh(x) with a learnable per-feature
// scale s), its own model built from the templates, a gradient check of both in double, a few
// AdamW steps, and a checkpoint round trip. Exits 0 when everything worked.
#include <clam/clam.hpp>
#include <clam/nn/gradient_check.hpp>

#include <cstdio>
#include <cstring>
#include <string>
#include <vector>

template <class T>
class ScaledTanh {
 public:
  using Scalar = T;
  struct Config {
    clam::Index features = 0;
  };
  struct Cache {};  // nothing to keep: backward recomputes tanh(x) from x

  explicit ScaledTanh(const Config& c) : features_(c.features), scale_(c.features, 1) {
    clam::require(c.features > 0, "ScaledTanh: features must be positive (got " + std::to_string(c.features) + ")");
  }
  clam::Index in_features() const { return features_; }
  clam::Index out_features() const { return features_; }

  template <class V>
  void visit_params(V&& v) {
    v("scale", scale_);
  }
  void init(clam::Rng&) { scale_.value().setOnes(); }

  void forward(const clam::Mat<T>& x, clam::Mat<T>& y, Cache&, const clam::Context&) const {
    clam::ensure_shape(y, x.rows(), x.cols());
    y.array() = x.array().tanh().colwise() * scale_.value().col(0).array();
  }
  // dL/ds += sum over columns of dy * tanh(x);  dL/dx = dy * s * (1 - tanh(x)^2)
  void backward(const clam::Mat<T>& x, const clam::Mat<T>&, const clam::Mat<T>& dy, clam::Mat<T>* dx, Cache&,
                const clam::Context&) {
    scale_.grad().col(0).array() += (dy.array() * x.array().tanh()).rowwise().sum();
    if (!dx) return;
    clam::ensure_shape(*dx, dy.rows(), dy.cols());
    dx->array() = (dy.array() * (T(1) - x.array().tanh().square())).colwise() * scale_.value().col(0).array();
  }

 private:
  clam::Index features_;
  clam::Param<T> scale_;
};

static_assert(clam::Layer<ScaledTanh<float>> && clam::Layer<ScaledTanh<double>>);

template <class T>
using Model = clam::Sequential<clam::Linear<T>, ScaledTanh<T>, clam::Linear<T>>;
template <class T>
typename Model<T>::Config model_config() {
  return typename Model<T>::Config({.in = 3, .out = 8}, {.features = 8}, {.in = 8, .out = 2});
}

static int failures = 0;
static void expect(bool ok, const char* what) {
  std::printf("%-60s %s\n", what, ok ? "ok" : "FAILED");
  if (!ok) ++failures;
}

int main() {
  // 1. Gradient checks in double: the layer alone (with a non-trivial scale), then the whole model.
  {
    clam::Network<ScaledTanh<double>> layer(ScaledTanh<double>::Config{.features = 5}, 1);
    clam::Rng r(2);
    clam::fill_uniform(layer.params().value_vector(), r, 0.5, 1.5);
    clam::Mat<double> x(5, 4);
    clam::fill_uniform(x, r, -2, 2);
    const auto res = clam::check_layer(layer, x);
    std::printf("check_layer(ScaledTanh): input %.2e params %.2e accumulate %.2e\n", res.input_error, res.param_error,
                res.accumulate_error);
    expect(res.max() < 1e-6, "ScaledTanh passes clam::check_layer");
    clam::Network<Model<double>> model(model_config<double>(), 3);
    clam::Mat<double> mx(3, 6);
    clam::fill_uniform(mx, r, -1, 1);
    expect(clam::check_layer(model, mx).max() < 1e-6, "Sequential<Linear, ScaledTanh, Linear> passes check_layer");
  }

  // 2. Train the float model a few AdamW steps on a fixed regression problem.
  clam::Network<Model<float>> net(model_config<float>(), 4);
  std::printf("parameters:");
  for (const auto& e : net.params().entries()) std::printf(" %s(%ld x %ld)", e.name.c_str(), long(e.rows), long(e.cols));
  std::printf("\n");
  expect(net.params().find("1.scale") != nullptr, "the user layer's parameter is named 1.scale");

  clam::Rng r(5);
  clam::Mat<float> x(3, 64), target(2, 64), pred, grad;
  clam::fill_uniform(x, r, -1, 1);
  target.row(0) = (x.row(0) - x.row(1)).array().tanh().matrix();
  target.row(1) = 0.5f * x.row(2);
  clam::AdamW<float> opt({.lr = 1e-2});
  Model<float>::Cache cache;
  const auto ctx = clam::Context::eval();
  float first = 0, last = 0;
  for (int step = 0; step < 60; ++step) {
    net.zero_grad();
    net.forward(x, pred, cache, ctx);
    const float loss = clam::MseLoss::forward_backward(pred, target, &grad);
    net.backward(x, pred, grad, nullptr, cache, ctx);
    opt.step(net.params());
    if (step == 0) first = loss;
    last = loss;
  }
  std::printf("loss %.5f -> %.5f after 60 AdamW steps\n", first, last);
  expect(last < 0.5f * first, "the loss went down");

  // 3. Checkpoint round trip through the installed headers.
  const std::string path = "clam_consumer.ckpt";
  {
    clam::Checkpoint ck;
    clam::save_parameters(ck, "model.", net.params());
    opt.save(ck, "opt.");
    ck.write(path);
  }
  clam::Network<Model<float>> loaded(model_config<float>(), 99);
  clam::AdamW<float> loaded_opt({.lr = 1e-2});
  const auto ck = clam::Checkpoint::read(path);
  clam::load_parameters(ck, "model.", loaded.params());
  loaded_opt.load(ck, "opt.", loaded.params());
  expect(std::memcmp(loaded.params().values(), net.params().values(), net.params().buffer_size() * sizeof(float)) == 0,
         "checkpoint round trip is bitwise");
  std::remove(path.c_str());

  std::printf("%s\n", failures == 0 ? "clam_consumer: all checks passed" : "clam_consumer: FAILED");
  return failures == 0 ? 0 : 1;
}
