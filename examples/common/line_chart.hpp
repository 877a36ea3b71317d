#pragma once
// A line chart saved as PNG (common/canvas.hpp): one polyline per series over a shared x axis,
// y linear or, for positive values spanning more than two decades, log10 (loss curves).
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <string>
#include <vector>

#include "common/canvas.hpp"

namespace clam::examples {

struct LineSeries {
  std::string name;
  std::vector<double> x, y;  // equal lengths; non-finite points are skipped
};

inline void line_chart(const std::string& path, const std::string& title, const std::string& x_label, const std::string& y_label,
                       const std::vector<LineSeries>& series) {
  Frame f;
  f.w = 760;
  f.h = 420;
  double xlo = std::numeric_limits<double>::infinity(), xhi = -xlo, ylo = xlo, yhi = -xlo;
  for (const auto& s : series)
    for (std::size_t i = 0; i < std::min(s.x.size(), s.y.size()); ++i)
      if (std::isfinite(s.x[i]) && std::isfinite(s.y[i])) {
        xlo = std::min(xlo, s.x[i]);
        xhi = std::max(xhi, s.x[i]);
        ylo = std::min(ylo, s.y[i]);
        yhi = std::max(yhi, s.y[i]);
      }
  if (!(xlo <= xhi)) xlo = 0, xhi = 1, ylo = 0, yhi = 1;  // nothing to draw: an empty frame
  if (xhi == xlo) xhi = xlo + 1;
  const bool log_y = ylo > 0 && yhi / ylo > 100;
  auto ty = [&](double v) { return log_y ? std::log10(v) : v; };
  double lo = ty(ylo), hi = ty(yhi);
  if (hi == lo) hi = lo + 1;
  if (log_y) lo = std::floor(lo), hi = std::ceil(hi);
  const int y0 = f.y_bottom(), y1 = f.y_top(), x0 = f.x_begin(), x1 = f.x_end();
  auto xmap = [&](double v) { return x0 + static_cast<int>((v - xlo) / (xhi - xlo) * (x1 - x0)); };
  auto ymap = [&](double v) { return y0 - static_cast<int>((ty(v) - lo) / (hi - lo) * (y0 - y1)); };
  Canvas c(f.w, f.h);
  std::vector<std::pair<int, std::string>> ticks;
  for (int k = 0; k <= 4; ++k) {
    const double t = lo + (hi - lo) * k / 4.0;
    char buf[24];
    std::snprintf(buf, sizeof buf, "%.3g", log_y ? std::pow(10.0, t) : t);
    ticks.emplace_back(y0 - static_cast<int>((t - lo) / (hi - lo) * (y0 - y1)), buf);
  }
  std::vector<std::string> names;
  for (const auto& s : series) names.push_back(s.name);
  draw_frame(c, f, title, log_y ? y_label + " (LOG)" : y_label, ticks, names);
  c.fill(x0, y0, x1, y0 + 1, {0, 0, 0});
  for (int k = 0; k <= 4; ++k) {
    char buf[24];
    std::snprintf(buf, sizeof buf, "%.6g", xlo + (xhi - xlo) * k / 4.0);
    const int x = x0 + (x1 - x0) * k / 4;
    c.fill(x, y0, x + 1, y0 + 4, {0, 0, 0});
    c.text(x - Canvas::text_width(buf) / 2, y0 + 8, buf);
  }
  c.text((x0 + x1 - Canvas::text_width(x_label)) / 2, y0 + 24, x_label);
  for (std::size_t s = 0; s < series.size(); ++s) {
    bool have = false;
    int px = 0, py = 0;
    for (std::size_t i = 0; i < std::min(series[s].x.size(), series[s].y.size()); ++i) {
      const double xv = series[s].x[i], yv = series[s].y[i];
      if (!std::isfinite(xv) || !std::isfinite(yv) || (log_y && yv <= 0)) {
        have = false;
        continue;
      }
      const int qx = xmap(xv), qy = ymap(yv);
      if (have) c.line(px, py, qx, qy, series_color(s), 2);
      px = qx;
      py = qy;
      have = true;
    }
  }
  c.save_png(path);
}

}  // namespace clam::examples
