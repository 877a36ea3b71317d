#pragma once
// An RGB raster for the examples' charts (experiment/bar_chart.hpp, common/line_chart.hpp):
// rectangles, lines, text in a built-in 5x7 pixel font (upper-case ASCII), saved as PNG; and the
// parts every chart shares (a series palette, a frame with title, y grid, axis and legend).
#include <algorithm>
#include <array>
#include <cstdint>
#include <cstdlib>
#include <string>
#include <utility>
#include <vector>

#include "common/png.hpp"

namespace clam::examples {

using Color = std::array<std::uint8_t, 3>;

// The series colours (matplotlib's tab10, then the light half of tab20), cycling.
inline Color series_color(std::size_t i) {
  // The light half is there because the ablation charts have up to 12 series.
  static constexpr Color palette[] = {{31, 119, 180},  {255, 127, 14},  {44, 160, 44},   {214, 39, 40},   {148, 103, 189},
                                      {140, 86, 75},   {227, 119, 194}, {127, 127, 127}, {188, 189, 34},  {23, 190, 207},
                                      {174, 199, 232}, {255, 187, 120}, {152, 223, 138}, {255, 152, 150}, {197, 176, 213},
                                      {196, 156, 148}, {247, 182, 210}, {199, 199, 199}, {219, 219, 141}, {158, 218, 229}};
  return palette[i % 20];
}

class Canvas {
 public:
  Canvas(int w, int h) : w_(w), h_(h), px_(static_cast<std::size_t>(w) * static_cast<std::size_t>(h) * 3, 255) {}
  int width() const { return w_; }
  int height() const { return h_; }
  const std::vector<std::uint8_t>& pixels() const { return px_; }
  void fill(int x0, int y0, int x1, int y1, Color c) {
    for (int y = std::max(0, y0); y < std::min(h_, y1); ++y)
      for (int x = std::max(0, x0); x < std::min(w_, x1); ++x)
        for (int k = 0; k < 3; ++k) px_[(static_cast<std::size_t>(y) * w_ + x) * 3 + k] = c[static_cast<std::size_t>(k)];
  }
  // A line `thickness` pixels wide from (x0, y0) to (x1, y1) (Bresenham).
  void line(int x0, int y0, int x1, int y1, Color c, int thickness = 1) {
    const int dx = std::abs(x1 - x0), dy = -std::abs(y1 - y0), sx = x0 < x1 ? 1 : -1, sy = y0 < y1 ? 1 : -1;
    for (int err = dx + dy;;) {
      fill(x0 - thickness / 2, y0 - thickness / 2, x0 - thickness / 2 + thickness, y0 - thickness / 2 + thickness, c);
      if (x0 == x1 && y0 == y1) break;
      const int e2 = 2 * err;
      if (e2 >= dy) {
        err += dy;
        x0 += sx;
      }
      if (e2 <= dx) {
        err += dx;
        y0 += sy;
      }
    }
  }
  // Text at (x, y) top-left, scale s (pixels per font dot); returns the width drawn.
  int text(int x, int y, const std::string& s, int scale = 1, Color c = {0, 0, 0}) {
    int cx = x;
    for (char ch : s) {
      const auto& g = glyph(ch);
      for (int row = 0; row < 7; ++row)
        for (int col = 0; col < 5; ++col)
          if (g[static_cast<std::size_t>(row)] & (0x10 >> col)) fill(cx + col * scale, y + row * scale, cx + (col + 1) * scale, y + (row + 1) * scale, c);
      cx += 6 * scale;
    }
    return cx - x;
  }
  static int text_width(const std::string& s, int scale = 1) { return static_cast<int>(s.size()) * 6 * scale; }
  void save_png(const std::string& path) const { png::write(path, px_, w_, h_, 3); }

 private:
  // 5x7 glyphs, one byte per row, bit 4 = leftmost column.
  static const std::array<std::uint8_t, 7>& glyph(char ch) {
    static const std::array<std::uint8_t, 7> blank{};
    struct G {
      char c;
      std::array<std::uint8_t, 7> rows;
    };
    static const G font[] = {
        {'0', {0x0E, 0x11, 0x13, 0x15, 0x19, 0x11, 0x0E}}, {'1', {0x04, 0x0C, 0x04, 0x04, 0x04, 0x04, 0x0E}},
        {'2', {0x0E, 0x11, 0x01, 0x02, 0x04, 0x08, 0x1F}}, {'3', {0x1F, 0x02, 0x04, 0x02, 0x01, 0x11, 0x0E}},
        {'4', {0x02, 0x06, 0x0A, 0x12, 0x1F, 0x02, 0x02}}, {'5', {0x1F, 0x10, 0x1E, 0x01, 0x01, 0x11, 0x0E}},
        {'6', {0x06, 0x08, 0x10, 0x1E, 0x11, 0x11, 0x0E}}, {'7', {0x1F, 0x01, 0x02, 0x04, 0x08, 0x08, 0x08}},
        {'8', {0x0E, 0x11, 0x11, 0x0E, 0x11, 0x11, 0x0E}}, {'9', {0x0E, 0x11, 0x11, 0x0F, 0x01, 0x02, 0x0C}},
        {'A', {0x0E, 0x11, 0x11, 0x1F, 0x11, 0x11, 0x11}}, {'B', {0x1E, 0x11, 0x11, 0x1E, 0x11, 0x11, 0x1E}},
        {'C', {0x0E, 0x11, 0x10, 0x10, 0x10, 0x11, 0x0E}}, {'D', {0x1C, 0x12, 0x11, 0x11, 0x11, 0x12, 0x1C}},
        {'E', {0x1F, 0x10, 0x10, 0x1E, 0x10, 0x10, 0x1F}}, {'F', {0x1F, 0x10, 0x10, 0x1E, 0x10, 0x10, 0x10}},
        {'G', {0x0E, 0x11, 0x10, 0x17, 0x11, 0x11, 0x0F}}, {'H', {0x11, 0x11, 0x11, 0x1F, 0x11, 0x11, 0x11}},
        {'I', {0x0E, 0x04, 0x04, 0x04, 0x04, 0x04, 0x0E}}, {'J', {0x07, 0x02, 0x02, 0x02, 0x02, 0x12, 0x0C}},
        {'K', {0x11, 0x12, 0x14, 0x18, 0x14, 0x12, 0x11}}, {'L', {0x10, 0x10, 0x10, 0x10, 0x10, 0x10, 0x1F}},
        {'M', {0x11, 0x1B, 0x15, 0x15, 0x11, 0x11, 0x11}}, {'N', {0x11, 0x11, 0x19, 0x15, 0x13, 0x11, 0x11}},
        {'O', {0x0E, 0x11, 0x11, 0x11, 0x11, 0x11, 0x0E}}, {'P', {0x1E, 0x11, 0x11, 0x1E, 0x10, 0x10, 0x10}},
        {'Q', {0x0E, 0x11, 0x11, 0x11, 0x15, 0x12, 0x0D}}, {'R', {0x1E, 0x11, 0x11, 0x1E, 0x14, 0x12, 0x11}},
        {'S', {0x0F, 0x10, 0x10, 0x0E, 0x01, 0x01, 0x1E}}, {'T', {0x1F, 0x04, 0x04, 0x04, 0x04, 0x04, 0x04}},
        {'U', {0x11, 0x11, 0x11, 0x11, 0x11, 0x11, 0x0E}}, {'V', {0x11, 0x11, 0x11, 0x11, 0x11, 0x0A, 0x04}},
        {'W', {0x11, 0x11, 0x11, 0x15, 0x15, 0x15, 0x0A}}, {'X', {0x11, 0x11, 0x0A, 0x04, 0x0A, 0x11, 0x11}},
        {'Y', {0x11, 0x11, 0x11, 0x0A, 0x04, 0x04, 0x04}}, {'Z', {0x1F, 0x01, 0x02, 0x04, 0x08, 0x10, 0x1F}},
        {'-', {0x00, 0x00, 0x00, 0x1F, 0x00, 0x00, 0x00}}, {'.', {0x00, 0x00, 0x00, 0x00, 0x00, 0x0C, 0x0C}},
        {'+', {0x00, 0x04, 0x04, 0x1F, 0x04, 0x04, 0x00}}, {'_', {0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x1F}},
        {'/', {0x00, 0x01, 0x02, 0x04, 0x08, 0x10, 0x00}}, {'(', {0x02, 0x04, 0x08, 0x08, 0x08, 0x04, 0x02}},
        {')', {0x08, 0x04, 0x02, 0x02, 0x02, 0x04, 0x08}}, {':', {0x00, 0x0C, 0x0C, 0x00, 0x0C, 0x0C, 0x00}},
        {'%', {0x18, 0x19, 0x02, 0x04, 0x08, 0x13, 0x03}}, {'=', {0x00, 0x00, 0x1F, 0x00, 0x1F, 0x00, 0x00}},
        {',', {0x00, 0x00, 0x00, 0x00, 0x0C, 0x04, 0x08}},
    };
    const char u = (ch >= 'a' && ch <= 'z') ? char(ch - 'a' + 'A') : ch;
    for (const auto& g : font)
      if (g.c == u) return g.rows;
    return blank;
  }
  int w_, h_;
  std::vector<std::uint8_t> px_;
};

// The plot area of a chart: margins around it inside a w x h canvas.
struct Frame {
  int w = 0, h = 0;
  int left = 70, right = 200, top = 50, bottom = 60;
  int x_begin() const { return left; }
  int x_end() const { return w - right; }
  int y_bottom() const { return h - bottom; }
  int y_top() const { return top; }
};

// Title, horizontal grid lines with their labels (pixel row, text), the y axis, the y label and
// a legend of coloured swatches (series_color order) right of the plot area.
inline void draw_frame(Canvas& c, const Frame& f, const std::string& title, const std::string& y_label,
                       const std::vector<std::pair<int, std::string>>& y_ticks, const std::vector<std::string>& legend) {
  c.text((f.w - Canvas::text_width(title, 2)) / 2, 12, title, 2);
  for (const auto& [y, label] : y_ticks) {
    c.fill(f.x_begin(), y, f.x_end(), y + 1, {220, 220, 220});
    c.text(f.x_begin() - 8 - Canvas::text_width(label), y - 3, label);
  }
  c.fill(f.x_begin(), f.y_top(), f.x_begin() + 1, f.y_bottom(), {0, 0, 0});
  c.text(8, f.top - 20, y_label);
  for (std::size_t s = 0; s < legend.size(); ++s) {
    const int y = f.top + 10 + static_cast<int>(s) * 18;
    c.fill(f.x_end() + 15, y, f.x_end() + 27, y + 10, series_color(s));
    c.text(f.x_end() + 33, y + 2, legend[s]);
  }
}

}  // namespace clam::examples
