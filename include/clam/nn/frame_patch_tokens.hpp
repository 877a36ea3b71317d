#pragma once
// FramePatchTokens: a window column of image frames -> space-time tokens (a Layer): the front end
// of the ST-ViViT IDM and FDM.
//   input  (frames * H*W*C, B): column b holds frames f = 0 .. frames-1 one after the other, each
//          in (row, column, channel) order (a WindowSampler column)
//   output (dim, B * frames * S), S = num_patches + cls tokens per frame, frame-major
//          (space_time_attention.hpp): column (b * frames + f) * S + s is token s of frame f;
//          s < num_patches is the linear embedding of patch s (PatchGrid raster order), the
//          last `cls` tokens of each frame are learned CLS tokens; all plus a learned position
//          table pos[:, f * S + s] (one entry per space-time position: the paper's "learned").
// The frames of consecutive columns are consecutive images in memory, so the patches are cut
// straight from the window buffer (no copy of the window). embed() / embed_backward() take a
// column stride, for a caller whose frames are the top rows of a taller column (the FDM's
// [context frames; z] input).
// Parameters (PyTorch-style): patch_embed.proj.{weight (dim, P*P*C), bias} as PatchEmbedding's,
// cls_token (dim, cls; only when cls > 0) and pos_embedding (dim, frames * S), N(0, init_std^2).
#include <string>

#include "../core/error.hpp"
#include "../core/layer.hpp"
#include "linear.hpp"
#include "patch_grid.hpp"

namespace clam {

template <class T = float>
class FramePatchTokens {
 public:
  using Scalar = T;
  struct Config {
    Index height = 64, width = 64, channels = 3, patch = 16;
    Index frames = 0, dim = 0;
    Index cls = 1;  // CLS tokens per frame
    double init_std = 0.02;
  };
  struct Cache {
    Mat<T> patches, emb;  // (P*P*C, B*frames*np) cut from the input; their embedding (dim, B*frames*np)
    Mat<T> g, dpatches;   // backward: dL/d(emb), dL/d(patches)
  };

  explicit FramePatchTokens(const Config& c)
      : cfg_(checked(c)),
        grid_{c.height, c.width, c.channels, c.patch},
        proj_(typename Linear<T>::Config{grid_.patch_size(), c.dim}),
        cls_(c.dim, c.cls),
        pos_(c.dim, c.frames * (grid_.num_patches() + c.cls)) {}

  Index in_features() const { return cfg_.frames * grid_.image_size(); }
  Index out_features() const { return cfg_.dim; }
  Index num_patches() const { return grid_.num_patches(); }
  Index tokens_per_frame() const { return grid_.num_patches() + cfg_.cls; }  // S
  Index tokens() const { return cfg_.frames * tokens_per_frame(); }          // per sample
  const PatchGrid& grid() const { return grid_; }
  const Config& config() const { return cfg_; }

  template <class V>
  void visit_params(V&& v) {
    visit_scoped(proj_, "patch_embed.proj", v);
    if (cfg_.cls > 0) v("cls_token", cls_);
    v("pos_embedding", pos_);
  }
  void init(Rng& rng) {
    proj_.init(rng);
    if (cfg_.cls > 0) fill_normal(cls_.value(), rng, 0.0, cfg_.init_std);
    fill_normal(pos_.value(), rng, 0.0, cfg_.init_std);
  }

  void forward(const Mat<T>& x, Mat<T>& y, Cache& c, const Context&) const {
    if (x.rows() != in_features())
      throw ShapeError("FramePatchTokens: input has " + std::to_string(x.rows()) + " rows, expected frames * H*W*C = " +
                       std::to_string(in_features()));
    embed(x.data(), x.cols(), x.rows(), y, c);
  }
  void backward(const Mat<T>& x, const Mat<T>&, const Mat<T>& dy, Mat<T>* dx, Cache& c, const Context&) {
    if (dx) ensure_shape(*dx, in_features(), x.cols());
    embed_backward(dy, dx ? dx->data() : nullptr, x.cols(), x.rows(), c);
  }

  // Tokens of B columns whose frames start at x + b * stride (stride >= in_features()).
  void embed(const T* x, Index B, Index stride, Mat<T>& y, Cache& c) const {
    const Index F = cfg_.frames, np = num_patches(), S = tokens_per_frame(), L = tokens(), ps = grid_.patch_size();
    ensure_shape(c.patches, ps, B * F * np);
    for (Index b = 0; b < B; ++b) grid_.patchify(x + b * stride, F, c.patches.data() + b * F * np * ps);
    ensure_shape(c.emb, cfg_.dim, B * F * np);
    proj_.apply(c.patches, c.emb);
    ensure_shape(y, cfg_.dim, B * L);
    for (Index g = 0; g < B * F; ++g) {
      y.middleCols(g * S, np) = c.emb.middleCols(g * np, np);
      if (cfg_.cls > 0) y.middleCols(g * S + np, cfg_.cls) = cls_.value();
    }
    for (Index b = 0; b < B; ++b) y.middleCols(b * L, L) += pos_.value();
  }
  // ADDS the parameter gradients for dL/dy; writes dL/dx at dx + b * stride when dx is given
  // (the in_features() rows of each column; rows below them are not touched).
  void embed_backward(const Mat<T>& dy, T* dx, Index B, Index stride, Cache& c) {
    const Index F = cfg_.frames, np = num_patches(), S = tokens_per_frame(), L = tokens(), ps = grid_.patch_size();
    ensure_shape(c.g, cfg_.dim, B * F * np);
    for (Index g = 0; g < B * F; ++g) {
      c.g.middleCols(g * np, np) = dy.middleCols(g * S, np);
      if (cfg_.cls > 0) cls_.grad() += dy.middleCols(g * S + np, cfg_.cls);
    }
    for (Index b = 0; b < B; ++b) pos_.grad() += dy.middleCols(b * L, L);
    proj_.weight().grad().noalias() += c.g * c.patches.transpose();
    proj_.bias().grad().col(0) += c.g.rowwise().sum();
    if (!dx) return;
    ensure_shape(c.dpatches, ps, B * F * np);
    c.dpatches.noalias() = proj_.weight().value().transpose() * c.g;
    for (Index b = 0; b < B; ++b) grid_.unpatchify(c.dpatches.data() + b * F * np * ps, F, dx + b * stride);
  }

 private:
  static const Config& checked(const Config& c) {
    PatchGrid{c.height, c.width, c.channels, c.patch}.validate("FramePatchTokens");
    require(c.frames > 0, "FramePatchTokens: frames must be positive (got " + std::to_string(c.frames) + ")");
    require(c.dim > 0, "FramePatchTokens: dim must be positive (got " + std::to_string(c.dim) + ")");
    require(c.cls >= 0, "FramePatchTokens: cls must be >= 0 (got " + std::to_string(c.cls) + ")");
    return c;
  }

  Config cfg_;
  PatchGrid grid_;
  Linear<T> proj_;
  Param<T> cls_, pos_;
};

}  // namespace clam
