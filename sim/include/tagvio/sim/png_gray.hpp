#pragma once
// A PNG encoder for the simulator's 8-bit grey frames, faster than OpenCV's (libpng's) on them: every row is
// filtered with PNG filter type 2 ("Up", the difference to the row above; rendered frames are smooth down their
// columns) instead of libpng's per-row adaptive choice, and deflated by zlib in one call. Any PNG decoder reads the
// result; the pixels are exactly the input's.
#include <string>
#include <vector>

#include <opencv2/core.hpp>

namespace tagvio::sim {

/// The PNG file of an 8-bit single-channel image. `level` is zlib's [0..9] (0: stored, no compression);
/// `huffman_only` selects zlib's Huffman-only strategy (no string matching: several times faster and, on rendered
/// frames, about as small). Throws ConfigError for another image type or level.
std::vector<unsigned char> encodePngGray(const cv::Mat& gray, int level, bool huffman_only);

/// encodePngGray written to `path`; throws RuntimeFailure naming the file when it cannot be written completely.
void writePngGray(const std::string& path, const cv::Mat& gray, int level, bool huffman_only);

}  // namespace tagvio::sim
