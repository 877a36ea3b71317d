#pragma once
// A small CNN image encoder in the style of the IMPALA network (Espeholt et al. 2018), trained
// from scratch: no pretrained weights (the paper's ImageNet ResNet18 stem) can be downloaded here.
//   stage i:  conv 3x3 (stride 1, padding 1) C_{i-1} -> C_i, max-pool 3x3 stride 2 padding 1,
//             `blocks` ConvResidualBlocks; default channels 16, 32, 32 (IMPALA's), two blocks each.
//   64x64x3 -> 32x32x16 -> 16x16x32 -> 8x8x32.
// Input: NHWC images (H*W*C, B) (layout: conv2d.hpp), pixels already scaled (e.g. to [0, 1]).
// Output, by Config::output:
//   flat:   relu(feature map) flattened, then Linear(Ho*Wo*C -> out): (out, B), an embedding;
//   tokens: relu(feature map) as a token sequence (C, B * tokens()), column b*tokens() + y*Wo + x,
//           the same bytes as the feature map (the paper's ResNet stem gives 7x7 such tokens);
//           with out > 0 each token is also projected by Linear(C -> out).
// Parameter names: stages.<i>.conv.*, stages.<i>.res<j>.conv0.*, .conv1.*, then head.* (flat)
// or proj.* (tokens, out > 0).
#include <string>
#include <vector>

#include "../core/error.hpp"
#include "../core/layer.hpp"
#include "conv2d.hpp"
#include "conv_residual_block.hpp"
#include "linear.hpp"
#include "max_pool2d.hpp"

namespace clam {

// One IMPALA stage: conv, max-pool, residual blocks.
template <class T = float>
class ImpalaStage {
 public:
  using Scalar = T;
  struct Config {
    Index height = 0, width = 0, in_channels = 0, out_channels = 0, blocks = 2;
  };
  struct Cache {
    typename Conv2d<T>::Cache conv;
    typename MaxPool2d<T>::Cache pool;
    std::vector<typename ConvResidualBlock<T>::Cache> res;
    Mat<T> conv_out, pool_out;
    std::vector<Mat<T>> res_out;  // outputs of all blocks but the last (that one is y)
    Mat<T> g[2];
  };

  explicit ImpalaStage(const Config& c)
      : cfg_(c),
        conv_(typename Conv2d<T>::Config{c.height, c.width, c.in_channels, c.out_channels, 3, 1, 1, true}),
        pool_(typename MaxPool2d<T>::Config{c.height, c.width, c.out_channels, 3, 2, 1}) {
    require(c.blocks >= 0, "ImpalaStage: blocks must be >= 0 (got " + std::to_string(c.blocks) + ")");
    for (Index i = 0; i < c.blocks; ++i)
      res_.emplace_back(typename ConvResidualBlock<T>::Config{pool_.out_height(), pool_.out_width(), c.out_channels});
  }
  Index in_features() const { return conv_.in_features(); }
  Index out_features() const { return pool_.out_features(); }
  Index out_height() const { return pool_.out_height(); }
  Index out_width() const { return pool_.out_width(); }

  template <class V>
  void visit_params(V&& v) {
    visit_scoped(conv_, "conv", v);
    for (std::size_t j = 0; j < res_.size(); ++j) visit_scoped(res_[j], "res" + std::to_string(j), v);
  }
  void init(Rng& rng) {
    conv_.init(rng);
    for (auto& r : res_) r.init(rng);
  }

  void forward(const Mat<T>& x, Mat<T>& y, Cache& c, const Context& ctx) const {
    conv_.forward(x, c.conv_out, c.conv, ctx);
    const std::size_t n = res_.size();
    c.res.resize(n);
    c.res_out.resize(n > 0 ? n - 1 : 0);
    if (n == 0) {
      pool_.forward(c.conv_out, y, c.pool, ctx);
      return;
    }
    pool_.forward(c.conv_out, c.pool_out, c.pool, ctx);
    const Mat<T>* in = &c.pool_out;
    for (std::size_t j = 0; j < n; ++j) {
      Mat<T>& out = j + 1 == n ? y : c.res_out[j];
      res_[j].forward(*in, out, c.res[j], ctx);
      in = &out;
    }
  }
  void backward(const Mat<T>& x, const Mat<T>& y, const Mat<T>& dy, Mat<T>* dx, Cache& c, const Context& ctx) {
    const std::size_t n = res_.size();
    const Mat<T>* g = &dy;
    int buf = 0;
    for (std::size_t j = n; j-- > 0;) {
      const Mat<T>& in = j == 0 ? c.pool_out : c.res_out[j - 1];
      const Mat<T>& out = j + 1 == n ? y : c.res_out[j];
      res_[j].backward(in, out, *g, &c.g[buf], c.res[j], ctx);
      g = &c.g[buf];
      buf ^= 1;
    }
    pool_.backward(c.conv_out, n == 0 ? y : c.pool_out, *g, &c.g[buf], c.pool, ctx);
    conv_.backward(x, c.conv_out, c.g[buf], dx, c.conv, ctx);
  }

 private:
  Config cfg_;
  Conv2d<T> conv_;
  MaxPool2d<T> pool_;
  std::vector<ConvResidualBlock<T>> res_;
};

template <class T = float>
class ImpalaEncoder {
 public:
  using Scalar = T;
  enum class Output { flat, tokens };
  struct Config {
    Index height = 64, width = 64, channels = 3;
    std::vector<Index> stage_channels{16, 32, 32};
    Index blocks = 2;               // residual blocks per stage
    Output output = Output::flat;
    Index out = 256;                // flat: embedding width; tokens: token width (0: the last stage's channels)
  };
  struct Cache {
    std::vector<typename ImpalaStage<T>::Cache> stages;
    std::vector<Mat<T>> stage_out;
    Mat<T> act, g[2];  // relu(feature map); backward scratch
  };

  explicit ImpalaEncoder(const Config& c) : cfg_(checked(c)) {
    Index h = c.height, w = c.width, ch = c.channels;
    for (Index out_ch : c.stage_channels) {
      stages_.emplace_back(typename ImpalaStage<T>::Config{h, w, ch, out_ch, c.blocks});
      h = stages_.back().out_height();
      w = stages_.back().out_width();
      ch = out_ch;
    }
    map_h_ = h;
    map_w_ = w;
    map_c_ = ch;
    if (c.output == Output::flat)
      head_.emplace_back(typename Linear<T>::Config{h * w * ch, c.out});
    else if (c.out > 0)
      head_.emplace_back(typename Linear<T>::Config{ch, c.out});
  }

  Index in_features() const { return cfg_.height * cfg_.width * cfg_.channels; }
  // Rows of the output: the embedding width (flat) or the token width (tokens).
  Index out_features() const { return head_.empty() ? map_c_ : cfg_.out; }
  // Output columns per image: 1 (flat) or Ho*Wo (tokens).
  Index tokens() const { return cfg_.output == Output::flat ? 1 : map_h_ * map_w_; }
  Index map_height() const { return map_h_; }
  Index map_width() const { return map_w_; }
  Index map_channels() const { return map_c_; }
  const Config& config() const { return cfg_; }

  template <class V>
  void visit_params(V&& v) {
    for (std::size_t i = 0; i < stages_.size(); ++i) visit_scoped(stages_[i], "stages." + std::to_string(i), v);
    if (!head_.empty()) visit_scoped(head_[0], cfg_.output == Output::flat ? "head" : "proj", v);
  }
  void init(Rng& rng) {
    for (auto& s : stages_) s.init(rng);
    for (auto& h : head_) h.init(rng);
  }

  void forward(const Mat<T>& x, Mat<T>& y, Cache& c, const Context& ctx) const {
    if (x.rows() != in_features())
      throw ShapeError("ImpalaEncoder: input has " + std::to_string(x.rows()) + " rows, expected H*W*C = " + std::to_string(in_features()));
    const std::size_t n = stages_.size();
    c.stages.resize(n);
    c.stage_out.resize(n);
    const Mat<T>* in = &x;
    for (std::size_t i = 0; i < n; ++i) {
      stages_[i].forward(*in, c.stage_out[i], c.stages[i], ctx);
      in = &c.stage_out[i];
    }
    const Index B = x.cols();
    if (head_.empty()) {  // tokens without projection: y is the relu'd map, reinterpreted
      ensure_shape(y, map_c_, B * tokens());
      ConstMatMap<T> map(in->data(), map_c_, B * tokens());
      y.array() = map.array().max(T(0));
      return;
    }
    ensure_shape(c.act, in->rows(), in->cols());
    c.act.array() = in->array().max(T(0));
    if (cfg_.output == Output::flat) {
      ensure_shape(y, cfg_.out, B);
      head_[0].apply(c.act, y);
    } else {
      ensure_shape(y, cfg_.out, B * tokens());
      head_[0].apply(ConstMatMap<T>(c.act.data(), map_c_, B * tokens()), y);
    }
  }

  void backward(const Mat<T>& x, const Mat<T>&, const Mat<T>& dy, Mat<T>* dx, Cache& c, const Context& ctx) {
    const std::size_t n = stages_.size();
    const Mat<T>& map = c.stage_out[n - 1];
    const Index B = x.cols();
    // g[0] := dL/d(feature map) through relu and the head.
    ensure_shape(c.g[0], map.rows(), map.cols());
    if (head_.empty()) {
      c.g[0].array() = ConstMatMap<T>(dy.data(), map.rows(), B).array();
    } else {
      Linear<T>& h = head_[0];
      const Index cols = cfg_.output == Output::flat ? B : B * tokens();
      const Index in = cfg_.output == Output::flat ? map.rows() : map_c_;
      const ConstMatMap<T> a(c.act.data(), in, cols);
      h.weight().grad().noalias() += dy * a.transpose();
      h.bias().grad().col(0) += dy.rowwise().sum();
      MatMap<T>(c.g[0].data(), in, cols).noalias() = h.weight().value().transpose() * dy;
    }
    c.g[0].array() *= (map.array() > T(0)).template cast<T>();
    int buf = 0;
    for (std::size_t i = n; i-- > 0;) {
      const Mat<T>& in = i == 0 ? x : c.stage_out[i - 1];
      Mat<T>* d = i == 0 ? dx : &c.g[buf ^ 1];
      stages_[i].backward(in, c.stage_out[i], c.g[buf], d, c.stages[i], ctx);
      if (i == 0) break;
      buf ^= 1;
    }
  }

 private:
  static const Config& checked(const Config& c) {
    auto need = [](bool ok, const std::string& m) { require(ok, "ImpalaEncoder: " + m); };
    need(c.height > 0 && c.width > 0 && c.channels > 0, "height, width and channels must be positive");
    need(!c.stage_channels.empty(), "stage_channels must name at least one stage");
    for (Index ch : c.stage_channels) need(ch > 0, "every stage needs a positive channel count (got " + std::to_string(ch) + ")");
    need(c.blocks >= 0, "blocks must be >= 0 (got " + std::to_string(c.blocks) + ")");
    need(c.output == Output::tokens ? c.out >= 0 : c.out > 0,
         "out must be positive for a flat embedding, >= 0 for tokens (got " + std::to_string(c.out) + ")");
    return c;
  }

  Config cfg_;
  std::vector<ImpalaStage<T>> stages_;
  std::vector<Linear<T>> head_;  // zero or one layer
  Index map_h_ = 0, map_w_ = 0, map_c_ = 0;
};

}  // namespace clam
