#include "tagvio/frontend/tag_sheet.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <set>
#include <sstream>

#include <opencv2/imgproc.hpp>

#include "tagvio/core/errors.hpp"
#include "tagvio/frontend/tag_family.hpp"

namespace tagvio {
namespace {

constexpr double kPageW_mm = 210.0, kPageH_mm = 297.0;  // A4 portrait
constexpr double kMargin_mm = 10.0;
constexpr double kHeader_mm = 14.0, kFooter_mm = 16.0;   // title lines above, scale bar below the tags
constexpr double kMinDpi = 50.0, kMaxDpi = 2400.0;

std::string fmtMm(double mm) {
  char b[32];
  std::snprintf(b, sizeof b, "%.1f mm", mm);
  return b;
}

std::string fmtNumber(double v) {
  std::ostringstream s;
  s << v;
  return s.str();
}

void checkPrint(double size_m, double dpi) {
  if (!(size_m > 0) || !std::isfinite(size_m))
    throw ConfigError("tag size must be a positive number of metres (got " + fmtNumber(size_m) + ")");
  if (!(dpi >= kMinDpi && dpi <= kMaxDpi))
    throw ConfigError("print resolution must be in [" + fmtNumber(kMinDpi) + ", " + fmtNumber(kMaxDpi) +
                      "] dpi (got " + fmtNumber(dpi) + ")");
}

// page geometry in pixels; positions and lengths in mm from the top-left corner of the page
struct Page {
  double px_per_mm;
  cv::Mat img;
  explicit Page(double dpi) : px_per_mm(dpi / 25.4) {
    img = cv::Mat(px(kPageH_mm), px(kPageW_mm), CV_8UC1, cv::Scalar(255));
  }
  int px(double mm) const { return static_cast<int>(std::lround(mm * px_per_mm)); }
  // text of cap height ~h_mm with its baseline at (x_mm, y_mm)
  void text(const std::string& s, double x_mm, double y_mm, double h_mm, bool centre = false, int grey = 0) {
    int base = 0;
    const cv::Size ref = cv::getTextSize("H", cv::FONT_HERSHEY_SIMPLEX, 1.0, 1, &base);
    const double scale = h_mm * px_per_mm / ref.height;
    const int thick = std::max(1, static_cast<int>(std::lround(scale * 1.6)));
    const cv::Size sz = cv::getTextSize(s, cv::FONT_HERSHEY_SIMPLEX, scale, thick, &base);
    const int x = px(x_mm) - (centre ? sz.width / 2 : 0);
    cv::putText(img, s, cv::Point(x, px(y_mm)), cv::FONT_HERSHEY_SIMPLEX, scale, cv::Scalar(grey), thick, cv::LINE_AA);
  }
  double textWidthMm(const std::string& s, double h_mm) const {
    int base = 0;
    const cv::Size ref = cv::getTextSize("H", cv::FONT_HERSHEY_SIMPLEX, 1.0, 1, &base);
    const double scale = h_mm * px_per_mm / ref.height;
    const int thick = std::max(1, static_cast<int>(std::lround(scale * 1.6)));
    return cv::getTextSize(s, cv::FONT_HERSHEY_SIMPLEX, scale, thick, &base).width / px_per_mm;
  }
  // a square image placed with its top-left corner at (x_mm, y_mm), side side_mm (nearest-neighbour scaling keeps
  // the cells sharp; the side is exact to one pixel); returns where it went [px]
  cv::Rect paste(const cv::Mat& cells, double x_mm, double y_mm, double side_mm) {
    const int x0 = px(x_mm), y0 = px(y_mm), x1 = px(x_mm + side_mm), y1 = px(y_mm + side_mm);
    const cv::Rect where(x0, y0, x1 - x0, y1 - y0);
    cv::Mat scaled;
    cv::resize(cells, scaled, where.size(), 0, 0, cv::INTER_NEAREST);
    scaled.copyTo(img(where));
    return where;
  }
  void line(double x0, double y0, double x1, double y1, double w_mm, int grey = 0) {
    cv::line(img, cv::Point(px(x0), px(y0)), cv::Point(px(x1), px(y1)), cv::Scalar(grey),
             std::max(1, px(w_mm)));
  }
  void rect(double x0, double y0, double x1, double y1, int grey) {
    cv::rectangle(img, cv::Point(px(x0), px(y0)), cv::Point(px(x1) - 1, px(y1) - 1), cv::Scalar(grey), cv::FILLED);
  }
};

// cut marks: short lines outside the four corners of the rectangle (x, y, w, h), never inside it
void cutMarks(Page& p, double x, double y, double w_mm, double h_mm, double len = 2.5, double off = 0.8) {
  const double w = 0.2;
  for (int cx = 0; cx < 2; ++cx)
    for (int cy = 0; cy < 2; ++cy) {
      const double X = x + cx * w_mm, Y = y + cy * h_mm;
      const double sx = cx ? 1 : -1, sy = cy ? 1 : -1;
      p.line(X + sx * off, Y, X + sx * (off + len), Y, w, 90);
      p.line(X, Y + sy * off, X, Y + sy * (off + len), w, 90);
    }
}

// scale bar with 10 mm segments, left end at (x, y) [mm]; returns its length [mm]
double scaleBar(Page& p, double x, double y, double max_len) {
  const double len = max_len >= 100 ? 100 : max_len >= 50 ? 50 : std::floor(max_len / 10) * 10;
  if (len < 10) return 0;
  const double h = 2.5;
  for (int i = 0; i * 10 < len; ++i) p.rect(x + 10 * i, y, x + 10 * (i + 1), y + h, i % 2 ? 255 : 0);
  p.line(x, y, x + len, y, 0.15);
  p.line(x, y + h, x + len, y + h, 0.15);
  p.line(x, y - 1, x, y + h + 1, 0.15);
  p.line(x + len, y - 1, x + len, y + h + 1, 0.15);
  p.text(std::to_string(int(len)) + " mm: measure this bar to check the print scale", x, y + h + 5, 2.5);
  return len;
}

}  // namespace

std::vector<int> parseIds(const std::string& spec) {
  if (spec.empty()) throw ConfigError("empty id list (expected ids and ranges such as 0-5,7)");
  std::vector<int> ids;
  std::set<int> seen;
  std::stringstream ss(spec);
  std::string tok;
  auto toInt = [&](const std::string& s) {
    if (s.empty() || s.find_first_not_of("0123456789") != std::string::npos || s.size() > 6)
      throw ConfigError("bad id range '" + spec + "': '" + s + "' is not a non-negative integer");
    return std::stoi(s);
  };
  while (std::getline(ss, tok, ',')) {
    const size_t dash = tok.find('-');
    const int a = toInt(dash == std::string::npos ? tok : tok.substr(0, dash));
    const int b = dash == std::string::npos ? a : toInt(tok.substr(dash + 1));
    if (b < a) throw ConfigError("bad id range '" + tok + "' in '" + spec + "': end before start");
    for (int i = a; i <= b; ++i) {
      if (!seen.insert(i).second) throw ConfigError("tag id " + std::to_string(i) + " appears twice in '" + spec + "'");
      ids.push_back(i);
    }
  }
  if (spec.back() == ',') throw ConfigError("bad id range '" + spec + "': trailing comma");
  return ids;
}

TagSheet renderTagSheet(const TagSheetOptions& o) {
  checkPrint(o.size_m, o.dpi);
  TagFamily fam(o.family);
  if (o.ids.empty()) throw ConfigError("no tag ids to print");
  std::set<int> seen;
  for (const int id : o.ids) {
    if (id < 0 || id >= fam.numIds())
      throw ConfigError("tag id " + std::to_string(id) + " is outside family " + fam.name() + " (0.." +
                        std::to_string(fam.numIds() - 1) + ")");
    if (!seen.insert(id).second) throw ConfigError("tag id " + std::to_string(id) + " is listed twice");
  }
  const std::vector<int>& ids = o.ids;
  Page page(o.dpi);
  const double tag_mm = o.size_m * 1000.0;
  const double img_mm = tag_mm * fam.imageToTagRatio();  // white quiet zone included
  const double gap = 8.0, label_h = 3.0, label_gap = 2.0;
  const double top = kMargin_mm + kHeader_mm, bottom = kPageH_mm - kMargin_mm - kFooter_mm;
  const double avail_w = kPageW_mm - 2 * kMargin_mm, avail_h = bottom - top;
  const double cell_w = img_mm, cell_h = img_mm + label_gap + label_h;
  if (cell_w > avail_w || cell_h > avail_h)
    throw ConfigError("a " + fmtMm(tag_mm) + " " + fam.name() + " tag (" + fmtMm(img_mm) +
                      " with its quiet zone) does not fit on an A4 page: at most " +
                      fmtMm(std::min(avail_w, avail_h - label_gap - label_h) / fam.imageToTagRatio()) + " tag size");
  const int per_row = std::max(1, static_cast<int>((avail_w + gap) / (cell_w + gap)));
  const int rows = std::max(1, static_cast<int>((avail_h + gap) / (cell_h + gap)));
  if (static_cast<int>(ids.size()) > per_row * rows)
    throw ConfigError(std::to_string(ids.size()) + " tags of " + fmtMm(tag_mm) + " do not fit on one A4 page (at most " +
                      std::to_string(per_row * rows) + "); print fewer ids per sheet or a smaller tag size");

  TagSheet sheet;
  sheet.family = fam.name();
  sheet.ids = ids;
  sheet.tag_size_mm = tag_mm;
  sheet.image_size_mm = img_mm;
  sheet.px_per_mm = page.px_per_mm;

  // header: what this is and how to print it
  page.text("tagvio tag sheet: " + fam.name() + ", tag size " + fmtMm(tag_mm) + " (outer edge of the black border)",
            kMargin_mm, kMargin_mm + 4, 3.2);
  page.text("A4 at " + std::to_string(int(std::lround(o.dpi))) +
                " dpi: print at 100 % (no fit-to-page). Cut along the marks, keep the white border.",
            kMargin_mm, kMargin_mm + 9.5, 2.4, false, 60);

  // tags, row-major, centred horizontally
  const int used_cols = std::min<int>(per_row, static_cast<int>(ids.size()));
  const double x_start = kMargin_mm + (avail_w - (used_cols * cell_w + (used_cols - 1) * gap)) / 2;
  for (size_t k = 0; k < ids.size(); ++k) {
    const int r = static_cast<int>(k) / per_row, c = static_cast<int>(k) % per_row;
    const double x = x_start + c * (cell_w + gap), y = top + r * (cell_h + gap);
    sheet.tag_rects.push_back(page.paste(fam.render(ids[k], 1), x, y, img_mm));
    cutMarks(page, x, y, img_mm, img_mm);
    std::string label = fam.name() + " id " + std::to_string(ids[k]);
    double lh = label_h;
    while (page.textWidthMm(label, lh) > img_mm && lh > 1.2) lh *= 0.9;
    page.text(label, x + img_mm / 2, y + img_mm + label_gap + lh, lh, true);
  }
  scaleBar(page, kMargin_mm, kPageH_mm - kMargin_mm - kFooter_mm + 6, avail_w);
  sheet.image = page.img;
  return sheet;
}

AprilGridSheet renderAprilGrid(const AprilGridOptions& o) {
  const int R = o.rows, C = o.cols;
  if (R < 1 || C < 1)
    throw ConfigError("an AprilGrid needs at least one row and one column (got " + std::to_string(R) + "x" +
                      std::to_string(C) + ")");
  if (!(o.spacing > 0 && o.spacing <= 2))
    throw ConfigError("AprilGrid spacing must be in (0, 2] (gap / tag size; got " + fmtNumber(o.spacing) + ")");
  checkPrint(o.size_m, o.dpi);
  TagFamily fam(o.family);
  if (fam.name() != "aprilgrid")
    throw ConfigError("a Kalibr AprilGrid needs family aprilgrid (got " + fam.name() + ")");
  if (static_cast<long long>(R) * C > fam.numIds())
    throw ConfigError("AprilGrid " + std::to_string(R) + "x" + std::to_string(C) + " has more tags than family " +
                      fam.name() + " has ids (" + std::to_string(fam.numIds()) + ")");
  Page page(o.dpi);
  const double s = o.size_m * 1000.0, g = s * o.spacing;
  const double W = C * s + (C + 1) * g, H = R * s + (R + 1) * g;
  const double avail_w = kPageW_mm - 2 * kMargin_mm, avail_h = kPageH_mm - 2 * kMargin_mm - kHeader_mm - kFooter_mm;
  const std::string grid = std::to_string(R) + "x" + std::to_string(C);
  if (W > avail_w || H > avail_h)
    throw ConfigError("AprilGrid " + grid + " of " + fmtMm(s) + " tags is " + fmtMm(W) + " x " + fmtMm(H) +
                      ": does not fit on an A4 page (" + fmtMm(avail_w) + " x " + fmtMm(avail_h) + " usable)");

  AprilGridSheet sheet;
  sheet.rows = R;
  sheet.cols = C;
  sheet.tag_size_mm = s;
  sheet.gap_mm = g;
  sheet.board_width_mm = W;
  sheet.board_height_mm = H;
  sheet.px_per_mm = page.px_per_mm;

  page.text("tagvio AprilGrid (Kalibr) " + grid + ": tag size " + fmtMm(s) + ", spacing " +
                std::to_string(o.spacing).substr(0, 5) + " (gap " + fmtMm(g) + ")",
            kMargin_mm, kMargin_mm + 4, 3.2);
  page.text("A4 at " + std::to_string(int(std::lround(o.dpi))) +
                " dpi: print at 100 % and glue flat. Family aprilgrid (tag36h11 codes, 2-cell black border).",
            kMargin_mm, kMargin_mm + 9.5, 2.4, false, 60);

  const double x0 = kMargin_mm + (avail_w - W) / 2, y0 = kMargin_mm + kHeader_mm + (avail_h - H) / 2;
  // the rendered tag carries one white cell of quiet zone around the border; place the border exactly
  const double cell = s / fam.widthAtBorder();
  const double quiet = cell * (fam.totalWidth() - fam.widthAtBorder()) / 2.0;
  sheet.tag_rects.resize(static_cast<size_t>(R) * C);
  for (int r = 0; r < R; ++r)
    for (int c = 0; c < C; ++c) {
      const int id = r * C + c;
      // row 0 is the bottom row of the board
      const double x = x0 + g + c * (s + g), y = y0 + H - g - s - r * (s + g);
      page.paste(fam.render(id, 1), x - quiet, y - quiet, s + 2 * quiet);
      sheet.tag_rects[id] = cv::Rect(cv::Point(page.px(x), page.px(y)), cv::Point(page.px(x + s), page.px(y + s)));
    }
  // black squares at every crossing of the gaps (drawn after the tags; they sit in the gaps only)
  for (int r = 0; r <= R; ++r)
    for (int c = 0; c <= C; ++c) {
      const double x = x0 + c * (s + g), y = y0 + H - g - r * (s + g);
      page.rect(x, y, x + g, y + g, 0);
    }
  // small id labels in the gap under each tag, when the gap is tall enough to hold them
  if (g >= 4.0)
    for (int r = 0; r < R; ++r)
      for (int c = 0; c < C; ++c) {
        const double x = x0 + g + c * (s + g), y = y0 + H - g - r * (s + g);
        page.text(std::to_string(r * C + c), x + s / 2, y + std::min(g * 0.65, 3.0 + 0.8), std::min(2.0, g * 0.4), true,
                  110);
      }
  cutMarks(page, x0, y0, W, H, 3.0, 1.0);
  scaleBar(page, kMargin_mm, kPageH_mm - kMargin_mm - kFooter_mm + 6, avail_w);
  sheet.image = page.img;
  return sheet;
}

}  // namespace tagvio
