#pragma once
// Position-wise feed-forward block: linear1 -> activation -> dropout -> linear2
// (the names PyTorch's Transformer layers use).
#include "activations.hpp"
#include "dropout.hpp"
#include "linear.hpp"
#include "../core/phase_timer.hpp"

namespace clam {

enum class FfnActivation { relu, gelu, gelu_tanh };

template <class T = float>
class FeedForward {
 public:
  using Scalar = T;
  struct Config {
    Index dim = 0, hidden = 0;
    FfnActivation activation = FfnActivation::relu;
    double dropout = 0.0;
  };
  struct Cache {
    Mat<T> h, a, ad;  // linear1 output, activation output, after dropout (only when it drops)
    Mat<T> dh, da;
    typename Dropout<T>::Cache drop;
  };

  explicit FeedForward(const Config& c)
      : cfg_(c),
        l1_(typename Linear<T>::Config{c.dim, c.hidden}),
        l2_(typename Linear<T>::Config{c.hidden, c.dim}),
        relu_(),
        gelu_(typename Gelu<T>::Config{0, c.activation == FfnActivation::gelu_tanh ? GeluApproximation::tanh
                                                                                    : GeluApproximation::none}),
        drop_(typename Dropout<T>::Config{c.dropout, c.hidden}) {}
  Index in_features() const { return cfg_.dim; }
  Index out_features() const { return cfg_.dim; }

  template <class V>
  void visit_params(V&& v) {
    visit_scoped(l1_, "linear1", v);
    visit_scoped(l2_, "linear2", v);
  }
  void init(Rng& rng) {
    l1_.init(rng);
    l2_.init(rng);
  }
  void forward(const Mat<T>& x, Mat<T>& y, Cache& c, const Context& ctx) const {
    typename Linear<T>::Cache lc;
    l1_.forward(x, c.h, lc, ctx);
    {
      CLAM_PHASE("activation fwd");
      if (cfg_.activation == FfnActivation::relu) {
        typename Relu<T>::Cache ac;
        relu_.forward(c.h, c.a, ac, ctx);
      } else {
        typename Gelu<T>::Cache ac;
        gelu_.forward(c.h, c.a, ac, ctx);
      }
    }
    l2_.forward(drop_.apply(c.a, c.ad, c.drop, ctx), y, lc, ctx);  // c.a itself when nothing is dropped
  }
  void backward(const Mat<T>& x, const Mat<T>& y, const Mat<T>& dy, Mat<T>* dx, Cache& c, const Context& ctx) {
    typename Linear<T>::Cache lc;
    const bool dropped = Dropout<T>::dropped(c.drop);
    l2_.backward(dropped ? c.ad : c.a, y, dy, &c.da, lc, ctx);
    // d(activation output): da itself, or dh when dropout scaled it; the activation's gradient goes to the other
    const Mat<T>& g = drop_.apply_backward(c.da, c.dh, c.drop);
    Mat<T>& dpre = dropped ? c.da : c.dh;
    {
      CLAM_PHASE("activation bwd");
      if (cfg_.activation == FfnActivation::relu) {
        typename Relu<T>::Cache ac;
        relu_.backward(c.h, c.a, g, &dpre, ac, ctx);
      } else {
        typename Gelu<T>::Cache ac;
        gelu_.backward(c.h, c.a, g, &dpre, ac, ctx);
      }
    }
    l1_.backward(x, c.h, dpre, dx, lc, ctx);
  }

 private:
  Config cfg_;
  Linear<T> l1_, l2_;
  Relu<T> relu_;
  Gelu<T> gelu_;
  Dropout<T> drop_;
};

}  // namespace clam
