#pragma once
/// @file tag_map.hpp
/// A map of tag poses in the workspace frame "ref", saved and loaded as YAML, and AprilGrid boards as rigid maps.
///
/// YAML layout (written by saveTagMap, read by loadTagMap):
///
///     frame: ref               # name of the frame the poses are expressed in
///     reference_tag: 0         # id of the tag that defines the frame (-1: none, e.g. a board frame)
///     tags:
///       - id: 3
///         size: 0.088          # outer edge of the black border [m]
///         p: [x, y, z]         # tag centre in ref [m]
///         q_wxyz: [w, x, y, z] # rotation R_ref_tag, Hamilton
///         cov: [36 values]     # 6x6 row-major covariance of T_ref_tag, tangent [dp [m]; dtheta [rad]]
///         times_seen: 120      # number of accepted updates
#include <string>
#include <vector>

#include "tagvio/core/geometry.hpp"

namespace tagvio {

struct TagMapEntry {
  int id = -1;
  double size = 0.0;            ///< tag edge (outer black border) [m]
  Pose T_ref_tag;               ///< tag pose in ref [m]
  Mat6 covariance = Mat6::Zero();  ///< of T_ref_tag, right-perturbation tangent [dp [m]; dtheta [rad]]
  int times_seen = 0;           ///< accepted updates (0 for a board or a prior)
};

struct TagMap {
  std::string frame = "ref";
  int reference_tag = -1;  ///< tag defining the frame, -1 if none
  std::vector<TagMapEntry> tags;

  /// Entry of `id` or nullptr.
  const TagMapEntry* find(int id) const;
};

/// How a loaded map enters the filter.
enum class MapPriorMode {
  Fixed,          ///< tag poses are known exactly: used in updates, never estimated (kept out of the state)
  WithCovariance  ///< tags enter the state with their stored covariance (no cross-correlation)
};

/// Write a map; throws InputError if the file cannot be written.
void saveTagMap(const TagMap& map, const std::string& path);
/// Read a map; throws InputError naming the file and line for malformed YAML, missing keys or bad values.
TagMap loadTagMap(const std::string& path);
/// Parse a map from YAML text (source_name used in error messages).
TagMap parseTagMap(const std::string& yaml_text, const std::string& source_name = "<string>");

/// Kalibr AprilGrid: rows x cols tags of edge `tag_size` [m], gap between tags spacing_ratio * tag_size.
/// Ids row-major from `first_id` (id = first_id + row * cols + col). Board frame: origin at tag 0's bottom-left
/// corner, x right (along columns), y up (along rows), z out of the board (as /work/shared/data/README.md).
struct AprilGridBoard {
  int rows = 6;
  int cols = 6;
  double tag_size = 0.088;     ///< [m]
  double spacing_ratio = 0.3;  ///< gap / tag_size [-]
  int first_id = 0;
};

/// The board as a rigid map in the board frame (zero covariance, reference_tag = -1, frame "board").
/// Tag centre = bottom-left corner + (size/2, size/2, 0); tag axes = board axes. Throws ConfigError on bad values.
TagMap aprilGridMap(const AprilGridBoard& board);

}  // namespace tagvio
