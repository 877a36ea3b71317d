#pragma once
// PatchGrid: how an image column is cut into non-overlapping P x P patches and put back.
//   image   (H*W*C, B): pixels in (row, col, channel) order, channel fastest (NHWC, the bytes of a
//           uint8 (N, H, W, C) .npy frame array after conversion)
//   patches (P*P*C, B * num_patches): column b * num_patches + p is patch p (raster order over the
//           (H/P) x (W/P) grid) of image b, flattened in the same (row, col, channel) order.
// One patch row is P*C contiguous values in both layouts, so both directions copy runs of P*C.
// PatchEmbedding (image -> tokens) and PatchUnembedding (tokens -> image) share this layout.
#include <algorithm>
#include <string>

#include "../core/error.hpp"
#include "../core/tensor.hpp"

namespace clam {

struct PatchGrid {
  Index height = 64, width = 64, channels = 3, patch = 16;

  // Throws ConfigError naming `who` when the patch does not tile the image.
  void validate(const char* who) const {
    require(height > 0 && width > 0 && channels > 0,
            std::string(who) + ": image size must be positive (got " + std::to_string(height) + "x" + std::to_string(width) + "x" +
                std::to_string(channels) + ")");
    require(patch > 0 && height % patch == 0 && width % patch == 0,
            std::string(who) + ": patch size " + std::to_string(patch) + " must divide the image size " + std::to_string(height) +
                "x" + std::to_string(width));
  }
  Index image_size() const { return height * width * channels; }
  Index patch_size() const { return patch * patch * channels; }
  Index num_patches() const { return (height / patch) * (width / patch); }

  // patches (patch_size, B * num_patches) from images (image_size, B); both contiguous.
  template <class T>
  void patchify(const T* images, Index B, T* patches) const {
    copy_runs(B, [&](const Index pix, const Index k, const Index run) { std::copy_n(images + pix, run, patches + k); });
  }
  // The exact inverse: images (image_size, B) from patches (patch_size, B * num_patches).
  template <class T>
  void unpatchify(const T* patches, Index B, T* images) const {
    copy_runs(B, [&](const Index pix, const Index k, const Index run) { std::copy_n(patches + k, run, images + pix); });
  }

 private:
  // f(offset in the image buffer, offset in the patch buffer, run length) for every patch row.
  template <class F>
  void copy_runs(Index B, F&& f) const {
    const Index P = patch, C = channels, pw = width / P, np = num_patches(), run = P * C;
    for (Index b = 0; b < B; ++b)
      for (Index p = 0; p < np; ++p) {
        const Index r0 = (p / pw) * P, c0 = (p % pw) * P;
        for (Index r = 0; r < P; ++r) f(b * image_size() + ((r0 + r) * width + c0) * C, (b * np + p) * patch_size() + r * run, run);
      }
  }
};

}  // namespace clam
