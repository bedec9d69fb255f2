#pragma once
/// @file tag_sheet.hpp
/// Print-ready tag pages, rendered as A4 portrait images at a given resolution with every tag at its true
/// printed size: a sheet of separate tags (family and id under each, cut marks, a scale bar), and a Kalibr
/// AprilGrid board (black squares at the gap crossings, as Kalibr's own target generator draws them).
///
/// The page is CV_8UC1 (0 black, 255 white), `round(297 mm * dpi / 25.4)` rows by `round(210 mm * dpi / 25.4)`
/// columns; print it at 100 % (no fit-to-page). Tag size is AprilTag's: the outer edge of the black border.
/// Tags are scaled from their cells with nearest-neighbour sampling, so each edge is exact to one pixel.
/// Writing the image to a file is left to the caller.
#include <string>
#include <vector>

#include <opencv2/core.hpp>

namespace tagvio {

/// A sheet of separate tags, laid out in rows.
struct TagSheetOptions {
  std::string family = "tag36h11";  ///< tag36h11 | tag25h9 | tag16h5 | aprilgrid (see TagFamily)
  std::vector<int> ids = {0};       ///< ids to print, row-major from the top left; each once, inside the family
  double size_m = 0.16;             ///< tag size [m]: outer edge of the black border
  double dpi = 300.0;               ///< print resolution [dots per inch], 50 .. 2400
};

/// A rendered tag sheet.
struct TagSheet {
  cv::Mat image;                    ///< the A4 page, CV_8UC1
  std::string family;               ///< canonical family name (TagFamily::name())
  std::vector<int> ids;             ///< the ids printed, in layout order
  double tag_size_mm = 0;           ///< printed tag size [mm]: outer edge of the black border
  double image_size_mm = 0;         ///< printed side of each tag's image, white quiet zone included [mm]
  double px_per_mm = 0;             ///< page resolution [px / mm] (= dpi / 25.4)
  std::vector<cv::Rect> tag_rects;  ///< each tag's image on the page [px], quiet zone included; same order as ids
};

/// A Kalibr AprilGrid: rows x cols tags, tag id = row * cols + col with row 0 at the bottom of the board, a gap of
/// spacing * size between neighbouring tags and around the board, a black square of side gap at every gap crossing.
/// The matching Kalibr target.yaml is `tagRows: rows, tagCols: cols, tagSize: size_m, tagSpacing: spacing`.
struct AprilGridOptions {
  std::string family = "aprilgrid";  ///< must name the aprilgrid family (or its alias aprilgrid36h11)
  int rows = 6;                      ///< tag rows (Kalibr tagRows), >= 1
  int cols = 6;                      ///< tag columns (Kalibr tagCols), >= 1
  double size_m = 0.022;             ///< tag size [m]: outer edge of the black border (Kalibr tagSize)
  double spacing = 0.3;              ///< gap between tags / tag size (Kalibr tagSpacing), in (0, 2]
  double dpi = 300.0;                ///< print resolution [dots per inch], 50 .. 2400
};

/// A rendered AprilGrid page.
struct AprilGridSheet {
  cv::Mat image;                    ///< the A4 page, CV_8UC1
  int rows = 0, cols = 0;           ///< as requested
  double tag_size_mm = 0;           ///< printed tag size [mm]: outer edge of the black border
  double gap_mm = 0;                ///< printed gap between tags [mm] (= spacing * tag size)
  double board_width_mm = 0;        ///< printed board, outer gaps included [mm]: cols * size + (cols + 1) * gap
  double board_height_mm = 0;       ///< likewise rows * size + (rows + 1) * gap [mm]
  double px_per_mm = 0;             ///< page resolution [px / mm] (= dpi / 25.4)
  std::vector<cv::Rect> tag_rects;  ///< each tag's black square on the page [px, to one pixel], indexed by id
};

/// Parse an id list such as `0-5,7` into {0, 1, 2, 3, 4, 5, 7}: comma-separated non-negative integers and
/// inclusive ranges `a-b` with a <= b, each id once, no empty items. Throws ConfigError naming the bad item.
std::vector<int> parseIds(const std::string& spec);

/// Render a tag sheet. Throws ConfigError for an unknown family, an id outside the family or given twice, a size or
/// dpi out of range, or tags that do not fit on one page (the message says the largest size or count that fits).
TagSheet renderTagSheet(const TagSheetOptions& options);

/// Render an AprilGrid board. Throws ConfigError for a family other than aprilgrid, bad rows, cols, spacing, size or
/// dpi, more tags than the family has ids, or a board that does not fit on the page.
AprilGridSheet renderAprilGrid(const AprilGridOptions& options);

}  // namespace tagvio
