#pragma once
// FrameTokens: a stacked window column -> a sequence of frame tokens (a Layer).
//   input  (frames * frame_dim, B): column b holds frames f = 0 .. frames-1, frame_dim rows each
//   output (dim, L * B), L = frames + cls: column b*L + t is token t of sample b (tensor.hpp),
//          token t < frames is embed(frame t) + pos[t], token frames + j is cls_token[j] + pos[frames + j]
// Because storage is column-major, the (frames * frame_dim, B) input has the same bytes as an
// (frame_dim, frames * B) matrix whose column b*frames + f is frame f of sample b, so the shared
// Linear embedding runs as one product on a reinterpreting Map: no copy.
// Parameters (PyTorch-style): embed.weight (dim, frame_dim), embed.bias, cls_token (dim, cls; only
// when cls > 0), pos_embedding (dim, L). The learned tokens and the positional table are
// initialised N(0, init_std^2) (ViT's 0.02), embed as nn.Linear.
#include <string>

#include "../core/error.hpp"
#include "../core/layer.hpp"
#include "linear.hpp"

namespace clam {

template <class T = float>
class FrameTokens {
 public:
  using Scalar = T;
  struct Config {
    Index frame_dim = 0, frames = 0, dim = 0;
    Index cls = 0;          // learned summary tokens appended after the frames
    double init_std = 0.02;
  };
  struct Cache {
    Mat<T> emb;  // (dim, frames * B): embedded frames before the positional table
    Mat<T> g;    // backward scratch: dL/d(emb)
  };

  explicit FrameTokens(const Config& c)
      : cfg_(checked(c)), embed_(typename Linear<T>::Config{.in = c.frame_dim, .out = c.dim}), cls_(c.dim, c.cls), pos_(c.dim, c.frames + c.cls) {}

  Index in_features() const { return cfg_.frames * cfg_.frame_dim; }
  Index out_features() const { return cfg_.dim; }
  Index tokens() const { return cfg_.frames + cfg_.cls; }  // L, tokens per sample
  const Config& config() const { return cfg_; }

  template <class V>
  void visit_params(V&& v) {
    visit_scoped(embed_, "embed", v);
    if (cfg_.cls > 0) v("cls_token", cls_);
    v("pos_embedding", pos_);
  }
  void init(Rng& rng) {
    embed_.init(rng);
    if (cfg_.cls > 0) fill_normal(cls_.value(), rng, 0.0, cfg_.init_std);
    fill_normal(pos_.value(), rng, 0.0, cfg_.init_std);
  }

  void forward(const Mat<T>& x, Mat<T>& y, Cache& c, const Context&) const {
    check(x);
    const Index B = x.cols(), F = cfg_.frames, L = tokens(), d = cfg_.dim;
    const ConstMatMap<T> frames(x.data(), cfg_.frame_dim, F * B);
    ensure_shape(c.emb, d, F * B);
    embed_.apply(frames, c.emb);
    ensure_shape(y, d, L * B);
    for (Index b = 0; b < B; ++b) {
      y.middleCols(b * L, F) = c.emb.middleCols(b * F, F) + pos_.value().leftCols(F);
      if (cfg_.cls > 0) y.middleCols(b * L + F, cfg_.cls) = cls_.value() + pos_.value().rightCols(cfg_.cls);
    }
  }
  void backward(const Mat<T>& x, const Mat<T>&, const Mat<T>& dy, Mat<T>* dx, Cache& c, const Context&) {
    const Index B = x.cols(), F = cfg_.frames, L = tokens(), d = cfg_.dim;
    ensure_shape(c.g, d, F * B);
    for (Index b = 0; b < B; ++b) {
      c.g.middleCols(b * F, F) = dy.middleCols(b * L, F);
      pos_.grad().leftCols(F) += dy.middleCols(b * L, F);
      if (cfg_.cls > 0) {
        cls_.grad() += dy.middleCols(b * L + F, cfg_.cls);
        pos_.grad().rightCols(cfg_.cls) += dy.middleCols(b * L + F, cfg_.cls);
      }
    }
    const ConstMatMap<T> frames(x.data(), cfg_.frame_dim, F * B);
    if (!dx) return embed_.backward(frames, c.g);
    ensure_shape(*dx, x.rows(), B);
    embed_.backward(frames, c.g, MatMap<T>(dx->data(), cfg_.frame_dim, F * B));
  }

 private:
  static const Config& checked(const Config& c) {
    require(c.frame_dim > 0, "FrameTokens: frame_dim must be positive (got " + std::to_string(c.frame_dim) + ")");
    require(c.frames > 0, "FrameTokens: frames must be positive (got " + std::to_string(c.frames) + ")");
    require(c.dim > 0, "FrameTokens: dim must be positive (got " + std::to_string(c.dim) + ")");
    require(c.cls >= 0, "FrameTokens: cls must be >= 0 (got " + std::to_string(c.cls) + ")");
    return c;
  }
  void check(const Mat<T>& x) const {
    if (x.rows() != in_features())
      throw ShapeError("FrameTokens: input has " + std::to_string(x.rows()) + " rows, expected frames * frame_dim = " +
                       std::to_string(in_features()));
  }

  Config cfg_;
  Linear<T> embed_;
  Param<T> cls_, pos_;
};

}  // namespace clam
