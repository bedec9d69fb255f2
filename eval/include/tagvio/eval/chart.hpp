#pragma once
/// @file chart.hpp
/// Line charts drawn with OpenCV: panels stacked over one shared x axis, each with lines, shaded bands, a dashed
/// reference level, a linear or log y axis and a legend. For plots on the critical path of a command (the Monte
/// Carlo ANEES plot takes ~20 ms this way, ~0.9 s with python and matplotlib); the slower, richer plots stay in the
/// python scripts of tools/.
#include <string>
#include <vector>

namespace tagvio::eval {

struct ChartLine {
  std::string label;  ///< empty: not in the legend
  std::vector<double> x, y;
};

/// A shaded band lo(x)..hi(x), drawn as steps centred on the samples.
struct ChartBand {
  std::string label;
  std::vector<double> x, lo, hi;
};

struct ChartPanel {
  std::string title;
  std::string y_label;
  std::vector<ChartBand> bands;  ///< drawn first, under the lines
  std::vector<ChartLine> lines;  ///< coloured in order from a ten-colour palette
  double reference = 0.0;        ///< a dashed black level at this y, when has_reference
  bool has_reference = false;
  bool log_y = false;
  double y_min = 0.0, y_max = 1.0;  ///< the y range (both > 0 for a log axis)
};

struct ChartOptions {
  int width_px = 760;
  int panel_height_px = 170;  ///< the plotting area of each panel
  std::string x_label;
  std::string title;          ///< wrapped above the panels
};

/// Draws the panels top to bottom and writes the PNG `path`. Throws RuntimeFailure naming the file if it cannot be
/// written, ConfigError for an empty or inverted y range. Non-finite samples break a line.
void writeChart(const std::vector<ChartPanel>& panels, const ChartOptions& options, const std::string& path);

/// Tick positions for [lo, hi]: 1, 2 or 5 times a power of ten apart, about `target` of them, inside the range.
std::vector<double> niceTicks(double lo, double hi, int target = 5);

}  // namespace tagvio::eval
