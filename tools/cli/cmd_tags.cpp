// `tagvio tags`: print-ready tag sheets (A4 PNG at a given dpi) and Kalibr AprilGrid boards.
#include <cstdio>
#include <iostream>
#include <memory>
#include <string>

#include <opencv2/imgcodecs.hpp>

#include "commands.hpp"
#include "tagvio/core/errors.hpp"
#include "tagvio/frontend/tag_sheet.hpp"

namespace tagvio::cli {
namespace {

struct TagsArgs {
  std::string family = "tag36h11";
  std::string ids = "0";
  double size_m = 0.16;
  double dpi = 300.0;
  std::string out;
  std::string grid;
  double spacing = 0.3;
};

std::string fmtMm(double mm) {
  char b[32];
  std::snprintf(b, sizeof b, "%.1f mm", mm);
  return b;
}

void writePng(const std::string& path, const cv::Mat& img) {
  bool ok = false;
  try {
    ok = cv::imwrite(path, img);
  } catch (const cv::Exception& e) {
    throw InputError(path, 0, std::string("cannot write image: ") + e.what());
  }
  if (!ok) throw InputError(path, 0, "cannot write image (unknown extension or unwritable folder)");
}

int runSheet(const TagsArgs& a) {
  TagSheetOptions o;
  o.family = a.family;
  o.ids = parseIds(a.ids);
  o.size_m = a.size_m;
  o.dpi = a.dpi;
  const TagSheet sheet = renderTagSheet(o);
  writePng(a.out, sheet.image);
  std::cout << "wrote " << a.out << ": " << sheet.ids.size() << " " << sheet.family << " tag(s) of "
            << fmtMm(sheet.tag_size_mm) << ", A4 " << sheet.image.cols << "x" << sheet.image.rows << " px at " << a.dpi
            << " dpi\n";
  return 0;
}

int runGrid(const TagsArgs& a) {
  AprilGridOptions o;
  char extra = 0;
  if (std::sscanf(a.grid.c_str(), "%dx%d%c", &o.rows, &o.cols, &extra) != 2 || o.rows < 1 || o.cols < 1)
    throw ConfigError("bad --grid '" + a.grid + "': expected RxC, e.g. 6x6");
  o.family = a.family;
  o.size_m = a.size_m;
  o.spacing = a.spacing;
  o.dpi = a.dpi;
  const AprilGridSheet grid = renderAprilGrid(o);
  writePng(a.out, grid.image);
  // the matching Kalibr target file, ready to paste
  std::cout << "wrote " << a.out << ": AprilGrid " << grid.rows << "x" << grid.cols << ", " << grid.image.cols << "x"
            << grid.image.rows << " px at " << a.dpi << " dpi\n"
            << "# Kalibr target.yaml\ntarget_type: 'aprilgrid'\ntagCols: " << grid.cols << "\ntagRows: " << grid.rows
            << "\ntagSize: " << a.size_m << "\ntagSpacing: " << a.spacing << "\n";
  return 0;
}

}  // namespace

void addTagsCommand(CLI::App& app, Action& action) {
  auto opts = std::make_shared<TagsArgs>();
  auto* sub = app.add_subcommand(
      "tags",
      "Print a tag sheet: an A4 PNG at the given dpi with tags at their true printed size, id and family under each,\n"
      "cut marks and a scale bar. With --grid, a Kalibr AprilGrid board (family aprilgrid) instead.\n"
      "Examples:\n"
      "  tagvio tags --family tag36h11 --ids 0-5,7 --size 0.04 --dpi 300 --out sheet.png\n"
      "  tagvio tags --family aprilgrid --grid 6x6 --size 0.022 --spacing 0.3 --out grid.png");
  sub->add_option("--family", opts->family, "tag family: tag36h11 | tag25h9 | tag16h5 | aprilgrid")
      ->capture_default_str();
  sub->add_option("--ids", opts->ids, "ids to print: comma-separated ids and ranges, e.g. 0-5,7 (sheet mode only)")
      ->capture_default_str();
  sub->add_option("--size", opts->size_m, "tag size [m]: outer edge of the black border")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  sub->add_option("--dpi", opts->dpi, "print resolution [dots per inch]")
      ->check(CLI::Range(50.0, 2400.0))
      ->capture_default_str();
  sub->add_option("--out", opts->out, "output PNG file")->required();
  sub->add_option("--grid", opts->grid, "make a Kalibr AprilGrid of R rows x C columns, e.g. 6x6");
  sub->add_option("--spacing", opts->spacing, "AprilGrid gap between tags / tag size (Kalibr tagSpacing)")
      ->capture_default_str();
  sub->callback([opts, sub, &action] {
    const bool grid = !opts->grid.empty();
    if (grid && sub->count("--ids")) throw CLI::ValidationError("--ids", "not used with --grid (ids are 0..R*C-1)");
    if (!grid && sub->count("--spacing")) throw CLI::ValidationError("--spacing", "only used with --grid");
    // a grid defaults to the aprilgrid family
    if (grid && !sub->count("--family")) opts->family = "aprilgrid";
    action = [opts, grid] { return grid ? runGrid(*opts) : runSheet(*opts); };
  });
}

}  // namespace tagvio::cli
