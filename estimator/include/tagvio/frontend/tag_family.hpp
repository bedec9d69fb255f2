#pragma once
/// @file tag_family.hpp
/// AprilTag families as owning RAII handles, and the tag's image generated from the library's code tables.
///
/// Supported names: `tag36h11` (default), `tag25h9`, `tag16h5`, and `aprilgrid` (alias `aprilgrid36h11`):
/// Kalibr's AprilGrid variant of tag36h11 with a two-cell black border (`width_at_border = 10`,
/// `total_width = 12`, every bit moved in by one cell).
///
/// Tag size (AprilTag's definition) is the outer edge of the black border: `widthAtBorder()` cells.
/// The generated image is `totalWidth()` cells wide and includes the white quiet zone.
#include <memory>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

struct apriltag_family;

namespace tagvio {

class TagFamily {
 public:
  /// Create a family by name; throws ConfigError for an unknown name (listing the known ones).
  explicit TagFamily(const std::string& name);
  ~TagFamily();
  TagFamily(TagFamily&&) noexcept;
  TagFamily& operator=(TagFamily&&) noexcept;
  TagFamily(const TagFamily&) = delete;
  TagFamily& operator=(const TagFamily&) = delete;

  /// Canonical name (`tag36h11`, `tag25h9`, `tag16h5`, `aprilgrid`).
  const std::string& name() const { return name_; }
  /// Number of ids in the family (valid ids are 0 .. numIds()-1).
  int numIds() const;
  /// Cells across the outer edge of the black border (= the tag size).
  int widthAtBorder() const;
  /// Cells of the black border's thickness: 1 for AprilTag's families, 2 for aprilgrid.
  int blackBorderCells() const { return name_ == "aprilgrid" ? 2 : 1; }
  /// Cells across the whole generated image, white quiet zone included.
  int totalWidth() const;
  /// Image side / tag size.
  double imageToTagRatio() const { return double(totalWidth()) / widthAtBorder(); }
  /// Tag `id` as CV_8UC1 (0 black, 255 white), totalWidth()*pixels_per_cell square, row 0 at the top.
  /// Throws ConfigError for an id outside the family.
  cv::Mat render(int id, int pixels_per_cell) const;
  /// The raw AprilTag handle (owned by this object) for the detector.
  apriltag_family* raw() const { return fam_; }

  /// All names accepted by the constructor.
  static std::vector<std::string> knownNames();

 private:
  std::string name_;
  apriltag_family* fam_ = nullptr;
  void (*destroy_)(apriltag_family*) = nullptr;
};

}  // namespace tagvio
