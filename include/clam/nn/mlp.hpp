#pragma once
// Mlp<T, Act>: Linear -> Act -> ... -> Linear [-> output activation], depth and widths from Config.
// The workhorse of the MLP variants (IDM, FDM, action decoder, latent policy). Parameter names
// follow a PyTorch nn.Sequential of Linear and activation modules: "0.weight", "2.weight", ...
#include <string>
#include <vector>

#include "../core/error.hpp"
#include "activations.hpp"
#include "linear.hpp"
#include "../core/phase_timer.hpp"

namespace clam {

enum class OutputActivation { none, tanh };

template <class T = float, template <class> class Act = LeakyRelu>
class Mlp {
 public:
  using Scalar = T;
  using Activation = Act<T>;
  struct Config {
    Index in = 0;
    std::vector<Index> hidden;
    Index out = 0;
    typename Activation::Config activation{};
    OutputActivation output = OutputActivation::none;
  };
  struct Cache {
    std::vector<Mat<T>> pre, post;  // per hidden layer: Linear output, activation output
    // Backward scratch, one buffer per hidden layer (dL/d post, dL/d pre) and one for the tanh: each
    // keeps its shape from step to step, so steady-state backward passes never reallocate (two
    // shared buffers were resized, i.e. freed and allocated again, whenever hidden widths differ).
    std::vector<Mat<T>> gpost, gpre;
    Mat<T> out_grad;
    typename Activation::Cache act;
  };

  explicit Mlp(const Config& c) : cfg_(c), act_(c.activation) {
    require(c.in > 0 && c.out > 0, "Mlp: in and out must be positive (got in=" + std::to_string(c.in) +
                                       ", out=" + std::to_string(c.out) + ")");
    Index prev = c.in;
    for (std::size_t i = 0; i < c.hidden.size(); ++i) {
      require(c.hidden[i] > 0, "Mlp: hidden[" + std::to_string(i) + "] must be positive");
      linears_.emplace_back(typename Linear<T>::Config{prev, c.hidden[i]});
      prev = c.hidden[i];
    }
    linears_.emplace_back(typename Linear<T>::Config{prev, c.out});
  }
  Index in_features() const { return cfg_.in; }
  Index out_features() const { return cfg_.out; }
  const Config& config() const { return cfg_; }
  std::size_t depth() const { return linears_.size(); }
  Linear<T>& linear(std::size_t i) { return linears_[i]; }

  template <class V>
  void visit_params(V&& v) {
    for (std::size_t i = 0; i < linears_.size(); ++i) visit_scoped(linears_[i], std::to_string(2 * i), v);
  }
  void init(Rng& rng) {
    for (auto& l : linears_) l.init(rng);
  }

  void forward(const Mat<T>& x, Mat<T>& y, Cache& c, const Context& ctx) const {
    const std::size_t H = linears_.size() - 1;
    c.pre.resize(H);
    c.post.resize(H);
    const Mat<T>* in = &x;
    typename Linear<T>::Cache lc;
    for (std::size_t i = 0; i < H; ++i) {
      linears_[i].forward(*in, c.pre[i], lc, ctx);
      CLAM_PHASE("activation fwd");
      act_.forward(c.pre[i], c.post[i], c.act, ctx);
      in = &c.post[i];
    }
    linears_[H].forward(*in, y, lc, ctx);
    if (cfg_.output == OutputActivation::tanh) {
      CLAM_PHASE("activation fwd");
      y.array() = y.array().tanh();
    }
  }

  void backward(const Mat<T>& x, const Mat<T>& y, const Mat<T>& dy, Mat<T>* dx, Cache& c, const Context& ctx) {
    const std::size_t H = linears_.size() - 1;
    typename Linear<T>::Cache lc;
    const Mat<T>* g = &dy;
    if (cfg_.output == OutputActivation::tanh) {
      CLAM_PHASE("activation bwd");
      ensure_shape(c.out_grad, dy.rows(), dy.cols());
      c.out_grad.array() = dy.array() * (T(1) - y.array().square());
      g = &c.out_grad;
    }
    c.gpost.resize(H);
    c.gpre.resize(H);
    for (std::size_t k = H + 1; k-- > 0;) {
      const Mat<T>& in = k == 0 ? x : c.post[k - 1];
      if (k == 0) {
        linears_[0].backward(in, y, *g, dx, lc, ctx);
      } else {
        // dL/d post[k-1], then through the activation dL/d pre[k-1].
        linears_[k].backward(in, y, *g, &c.gpost[k - 1], lc, ctx);
        CLAM_PHASE("activation bwd");
        act_.backward(c.pre[k - 1], c.post[k - 1], c.gpost[k - 1], &c.gpre[k - 1], c.act, ctx);
        g = &c.gpre[k - 1];
      }
    }
  }

 private:
  Config cfg_;
  std::vector<Linear<T>> linears_;
  Activation act_;
};

}  // namespace clam
