#include "tagvio/eval/chart.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "tagvio/core/errors.hpp"

namespace tagvio::eval {
namespace {

// matplotlib's "tab10" colours (BGR), so these plots read like the python ones
const cv::Scalar kPalette[] = {{180, 119, 31}, {14, 127, 255}, {44, 160, 44},  {40, 39, 214},   {189, 103, 148},
                               {75, 86, 140},  {194, 119, 227}, {127, 127, 127}, {34, 189, 188}, {207, 190, 23}};
cv::Scalar colour(size_t i) { return kPalette[i % (sizeof kPalette / sizeof kPalette[0])]; }

const cv::Scalar kBlack(0, 0, 0), kWhite(255, 255, 255), kGrid(225, 225, 225), kFrame(90, 90, 90);
constexpr int kFont = cv::FONT_HERSHEY_SIMPLEX;
constexpr double kSmall = 0.36, kLarge = 0.42;
constexpr int kShift = 3;  // sub-pixel bits of the drawn polylines
constexpr double kSub = 1 << kShift;

int textWidth(const std::string& s, double scale) {
  int base = 0;
  return cv::getTextSize(s, kFont, scale, 1, &base).width;
}

void text(cv::Mat& img, const std::string& s, int x, int y, double scale, const cv::Scalar& c = kBlack) {
  cv::putText(img, s, {x, y}, kFont, scale, c, 1, cv::LINE_AA);
}

std::string number(double v, double step) {
  if (std::abs(v) < 1e-9 * std::abs(step)) v = 0.0;
  char buf[32];
  std::snprintf(buf, sizeof buf, "%g", v);
  return buf;
}

std::vector<std::string> wrap(const std::string& s, size_t width) {
  std::vector<std::string> lines;
  std::string line, word;
  auto flush_word = [&] {
    if (word.empty()) return;
    if (!line.empty() && line.size() + 1 + word.size() > width) {
      lines.push_back(line);
      line.clear();
    }
    line += (line.empty() ? "" : " ") + word;
    word.clear();
  };
  for (char ch : s) {
    if (ch == ' ' || ch == '\n') flush_word();
    else word += ch;
  }
  flush_word();
  if (!line.empty()) lines.push_back(line);
  return lines;
}

// one panel's mapping from data to pixels of its plotting area
struct Axes {
  double x0, x1, y0, y1;
  bool log_y;
  int w, h;
  double px(double x) const { return (x - x0) / (x1 - x0) * w; }
  double py(double y) const {
    const double f = log_y ? (std::log10(std::max(y, 1e-300)) - std::log10(y0)) / (std::log10(y1) - std::log10(y0))
                           : (y - y0) / (y1 - y0);
    return (1.0 - f) * h;
  }
  // sub-pixel point, clamped so that far-off samples stay representable (OpenCV clips the rest)
  cv::Point at(double x, double y) const {
    auto c = [](double v) { return int(std::lround(std::clamp(v, -1e5, 1e5) * kSub)); };
    return {c(px(x)), c(py(y))};
  }
};

std::vector<double> logTicks(double lo, double hi) {
  std::vector<double> t;
  const int k0 = int(std::floor(std::log10(lo))), k1 = int(std::ceil(std::log10(hi)));
  const bool fine = k1 - k0 <= 2;  // few decades: 1, 2, 5 of each
  for (int k = k0; k <= k1; ++k)
    for (double m : fine ? std::vector<double>{1, 2, 5} : std::vector<double>{1}) {
      const double v = m * std::pow(10.0, k);
      if (v >= lo * (1 - 1e-9) && v <= hi * (1 + 1e-9)) t.push_back(v);
    }
  return t;
}

void dashedLine(cv::Mat& img, double y, int w) {
  for (int x = 0; x < w; x += 10) cv::line(img, {x, int(std::lround(y))}, {std::min(w, x + 6), int(std::lround(y))},
                                           kBlack, 1, cv::LINE_AA);
}

void drawBand(cv::Mat& area, const Axes& ax, const ChartBand& b, const cv::Scalar& c) {
  const size_t n = std::min({b.x.size(), b.lo.size(), b.hi.size()});
  if (n == 0) return;
  // steps centred on the samples: each sample owns the x interval between its neighbours' midpoints
  cv::Mat over = area.clone();
  for (size_t i = 0; i < n; ++i) {
    if (!std::isfinite(b.lo[i]) || !std::isfinite(b.hi[i])) continue;
    const double xl = i > 0 ? 0.5 * (b.x[i - 1] + b.x[i]) : b.x[i];
    const double xr = i + 1 < n ? 0.5 * (b.x[i] + b.x[i + 1]) : b.x[i];
    std::vector<cv::Point> q = {ax.at(xl, b.hi[i]), ax.at(xr, b.hi[i]), ax.at(xr, b.lo[i]), ax.at(xl, b.lo[i])};
    cv::fillConvexPoly(over, q, c, cv::LINE_AA, kShift);
  }
  cv::addWeighted(over, 0.25, area, 0.75, 0.0, area);
}

void drawLine(cv::Mat& area, const Axes& ax, const ChartLine& l, const cv::Scalar& c) {
  std::vector<cv::Point> run;
  auto flush = [&] {
    if (run.size() >= 2) cv::polylines(area, run, false, c, 1, cv::LINE_AA, kShift);
    run.clear();
  };
  for (size_t i = 0; i < std::min(l.x.size(), l.y.size()); ++i) {
    if (!std::isfinite(l.x[i]) || !std::isfinite(l.y[i]) || (ax.log_y && l.y[i] <= 0)) {
      flush();
      continue;
    }
    run.push_back(ax.at(l.x[i], l.y[i]));
  }
  flush();
}

// the legend in the upper right corner of the plotting area: a row of entries, wrapped when too wide
void drawLegend(cv::Mat& area, const ChartPanel& p) {
  struct Entry {
    std::string label;
    cv::Scalar c;
    bool band;
  };
  std::vector<Entry> e;
  for (size_t i = 0; i < p.lines.size(); ++i)
    if (!p.lines[i].label.empty()) e.push_back({p.lines[i].label, colour(i), false});
  for (size_t i = 0; i < p.bands.size(); ++i)
    if (!p.bands[i].label.empty()) e.push_back({p.bands[i].label, colour(i), true});
  if (e.empty()) return;
  const int sample = 18, gap = 12, row_h = 14, pad = 5;
  std::vector<std::vector<size_t>> rows(1);
  std::vector<int> widths(1, 0);
  const int max_w = area.cols * 2 / 3;
  for (size_t i = 0; i < e.size(); ++i) {
    const int w = sample + 4 + textWidth(e[i].label, kSmall) + gap;
    if (!rows.back().empty() && widths.back() + w > max_w) {
      rows.emplace_back();
      widths.push_back(0);
    }
    rows.back().push_back(i);
    widths.back() += w;
  }
  const int box_w = *std::max_element(widths.begin(), widths.end()) - gap + 2 * pad;
  const int box_h = int(rows.size()) * row_h + 2 * pad - 2;
  const cv::Rect box(area.cols - box_w - 6, 6, box_w, box_h);
  cv::rectangle(area, box, kWhite, cv::FILLED);
  cv::rectangle(area, box, kGrid, 1);
  for (size_t r = 0; r < rows.size(); ++r) {
    int x = box.x + pad;
    const int y = box.y + pad + int(r) * row_h + row_h / 2;
    for (size_t i : rows[r]) {
      if (e[i].band) {
        cv::Mat patch = area(cv::Rect(x, y - 4, sample, 9));
        cv::Mat fill(patch.size(), patch.type(), e[i].c);
        cv::addWeighted(fill, 0.25, patch, 0.75, 0.0, patch);
      } else {
        cv::line(area, {x, y}, {x + sample, y}, e[i].c, 1, cv::LINE_AA);
      }
      text(area, e[i].label, x + sample + 4, y + 4, kSmall);
      x += sample + 4 + textWidth(e[i].label, kSmall) + gap;
    }
  }
}

}  // namespace

std::vector<double> niceTicks(double lo, double hi, int target) {
  std::vector<double> t;
  if (!(hi > lo) || !std::isfinite(lo) || !std::isfinite(hi)) return t;
  const double raw = (hi - lo) / std::max(1, target);
  const double mag = std::pow(10.0, std::floor(std::log10(raw)));
  const double f = raw / mag;
  const double step = (f < 1.5 ? 1.0 : f < 3.0 ? 2.0 : f < 7.0 ? 5.0 : 10.0) * mag;
  for (double k = std::ceil(lo / step - 1e-9); k * step <= hi + 1e-9 * step; k += 1.0) t.push_back(k * step);
  return t;
}

void writeChart(const std::vector<ChartPanel>& panels, const ChartOptions& o, const std::string& path) {
  if (panels.empty()) throw ConfigError("chart " + path + ": no panels");
  for (const auto& p : panels)
    if (!(p.y_max > p.y_min) || (p.log_y && !(p.y_min > 0)))
      throw ConfigError("chart " + path + ": panel '" + p.title + "' has an empty y range");
  // the shared x range: every sample of every panel, padded by 3 %
  double x0 = std::numeric_limits<double>::infinity(), x1 = -x0;
  auto span = [&](const std::vector<double>& xs) {
    for (double x : xs)
      if (std::isfinite(x)) x0 = std::min(x0, x), x1 = std::max(x1, x);
  };
  for (const auto& p : panels) {
    for (const auto& l : p.lines) span(l.x);
    for (const auto& b : p.bands) span(b.x);
  }
  if (!(x1 > x0)) {  // no samples, or one x: a unit range around it
    x0 = std::isfinite(x0) ? x0 - 0.5 : 0.0;
    x1 = x0 + 1.0;
  }
  const double pad = 0.03 * (x1 - x0);
  x0 -= pad;
  x1 += pad;
  const std::vector<double> xticks = niceTicks(x0, x1, 7);

  const int left = 64, right = 14, gap = 12, head = 18, line_h = 16;
  const std::vector<std::string> title = wrap(o.title, 110);
  const int top = 16 + int(title.size()) * line_h;
  const int w = o.width_px - left - right, h = o.panel_height_px;
  const int height = top + int(panels.size()) * (head + h + gap) + 36;
  cv::Mat img(height, o.width_px, CV_8UC3, kWhite);
  for (size_t i = 0; i < title.size(); ++i)
    text(img, title[i], (o.width_px - textWidth(title[i], kLarge)) / 2, 8 + int(i + 1) * line_h - 4, kLarge);

  for (size_t k = 0; k < panels.size(); ++k) {
    const ChartPanel& p = panels[k];
    const int y_top = top + int(k) * (head + h + gap) + head;
    text(img, p.title, left + (w - textWidth(p.title, kLarge)) / 2, y_top - 6, kLarge);
    cv::Mat area = img(cv::Rect(left, y_top, w, h));
    const Axes ax{x0, x1, p.y_min, p.y_max, p.log_y, w, h};
    const std::vector<double> yticks = p.log_y ? logTicks(p.y_min, p.y_max) : niceTicks(p.y_min, p.y_max, 4);
    for (double x : xticks) cv::line(area, {int(std::lround(ax.px(x))), 0}, {int(std::lround(ax.px(x))), h}, kGrid);
    for (double y : yticks) cv::line(area, {0, int(std::lround(ax.py(y)))}, {w, int(std::lround(ax.py(y)))}, kGrid);
    for (size_t i = 0; i < p.bands.size(); ++i) drawBand(area, ax, p.bands[i], colour(i));
    if (p.has_reference) dashedLine(area, ax.py(p.reference), w);
    for (size_t i = 0; i < p.lines.size(); ++i) drawLine(area, ax, p.lines[i], colour(i));
    drawLegend(area, p);
    cv::rectangle(img, cv::Rect(left - 1, y_top - 1, w + 2, h + 2), kFrame, 1);
    // ticks and their labels: y on every panel, x labels on the bottom one
    const double ystep = yticks.size() >= 2 ? yticks[1] - yticks[0] : 1.0;
    for (double y : yticks) {
      const int yy = y_top + int(std::lround(ax.py(y)));
      cv::line(img, {left - 5, yy}, {left - 1, yy}, kFrame);
      const std::string s = number(y, p.log_y ? y : ystep);
      text(img, s, left - 8 - textWidth(s, kSmall), yy + 4, kSmall);
    }
    const double xstep = xticks.size() >= 2 ? xticks[1] - xticks[0] : 1.0;
    for (double x : xticks) {
      const int xx = left + int(std::lround(ax.px(x)));
      cv::line(img, {xx, y_top + h + 1}, {xx, y_top + h + 4}, kFrame);
      if (k + 1 == panels.size()) {
        const std::string s = number(x, xstep);
        text(img, s, xx - textWidth(s, kSmall) / 2, y_top + h + 16, kSmall);
      }
    }
    // the y label, turned a quarter to read upwards
    if (!p.y_label.empty()) {
      const int tw = textWidth(p.y_label, kSmall);
      cv::Mat label(14, tw + 4, CV_8UC3, kWhite);
      text(label, p.y_label, 2, 10, kSmall);
      cv::rotate(label, label, cv::ROTATE_90_COUNTERCLOCKWISE);
      const int yy = std::max(0, y_top + (h - label.rows) / 2);
      const cv::Rect r(4, yy, label.cols, std::min(label.rows, img.rows - yy));
      cv::Mat dst = img(r);
      cv::min(dst, label(cv::Rect(0, 0, r.width, r.height)), dst);
    }
  }
  if (!o.x_label.empty())
    text(img, o.x_label, left + (w - textWidth(o.x_label, kLarge)) / 2, height - 6, kLarge);
  bool ok = false;
  try {
    ok = cv::imwrite(path, img);
  } catch (const cv::Exception& e) {
    throw RuntimeFailure("cannot write " + path + ": " + e.what());
  }
  if (!ok) throw RuntimeFailure("cannot write " + path);
}

}  // namespace tagvio::eval
