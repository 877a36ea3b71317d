#pragma once
// A grouped bar chart saved as PNG (common/canvas.hpp): groups along x (tasks + average), one
// coloured bar per series (method), error bars, a y axis with gridlines, and a legend.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <string>
#include <vector>

#include "common/canvas.hpp"

namespace clam::experiment {

using examples::Canvas;

struct BarSeries {
  std::string name;
  std::vector<double> values, errors;  // one per group (NaN = missing)
};

// Grouped bars: groups (x labels) x series (legend). y from 0 to y_max.
inline void grouped_bar_chart(const std::string& path, const std::string& title, const std::string& y_label,
                              const std::vector<std::string>& groups, const std::vector<BarSeries>& series, double y_max = 1.0) {
  const int per_group = static_cast<int>(series.size()) * 14 + 20;
  examples::Frame f;
  f.w = f.left + f.right + std::max<int>(300, per_group * static_cast<int>(groups.size()));
  f.h = 420;
  Canvas c(f.w, f.h);
  const int y0 = f.y_bottom(), y1 = f.y_top();
  double lo = 0;
  for (const auto& s : series)
    for (double v : s.values)
      if (std::isfinite(v)) lo = std::min(lo, v);
  lo = std::floor(lo * 4) / 4;
  for (const auto& s : series)
    for (std::size_t i = 0; i < s.values.size(); ++i)
      if (std::isfinite(s.values[i])) y_max = std::max(y_max, s.values[i] + (i < s.errors.size() && std::isfinite(s.errors[i]) ? s.errors[i] : 0.0));
  y_max = std::ceil(y_max * 4) / 4;
  auto ymap = [&](double v) { return y0 - static_cast<int>((std::clamp(v, lo, y_max) - lo) / (y_max - lo) * (y0 - y1)); };
  std::vector<std::pair<int, std::string>> ticks;
  for (int k = 0; k <= 4; ++k) {
    const double v = lo + (y_max - lo) * k / 4.0;
    char buf[16];
    std::snprintf(buf, sizeof buf, "%.2f", v);
    ticks.emplace_back(ymap(v), buf);
  }
  std::vector<std::string> names;
  for (const auto& s : series) names.push_back(s.name);
  examples::draw_frame(c, f, title, y_label, ticks, names);
  c.fill(f.x_begin(), ymap(0), f.x_end(), ymap(0) + 1, {0, 0, 0});
  for (std::size_t g = 0; g < groups.size(); ++g) {
    const int gx = f.x_begin() + 10 + static_cast<int>(g) * per_group;
    for (std::size_t s = 0; s < series.size(); ++s) {
      const double v = g < series[s].values.size() ? series[s].values[g] : NAN;
      if (!std::isfinite(v)) continue;
      const int x = gx + static_cast<int>(s) * 14;
      const int yv = ymap(v), yz = ymap(0);
      c.fill(x, std::min(yv, yz), x + 12, std::max(yv, yz) + 1, examples::series_color(s));
      const double e = g < series[s].errors.size() ? series[s].errors[g] : 0;
      if (std::isfinite(e) && e > 0) {
        const int ya = ymap(v + e), yb = ymap(v - e);
        c.fill(x + 5, ya, x + 7, yb + 1, {0, 0, 0});
        c.fill(x + 2, ya, x + 10, ya + 1, {0, 0, 0});
        c.fill(x + 2, yb, x + 10, yb + 1, {0, 0, 0});
      }
    }
    const std::string& label = groups[g];
    c.text(gx + (per_group - 20 - Canvas::text_width(label)) / 2, y0 + 10, label);
  }
  c.save_png(path);
}

}  // namespace clam::experiment
