#pragma once
// A PNG encoder for the simulator's 8-bit grey frames, faster than OpenCV's (libpng's) on them: every row is
// filtered with PNG filter type 2 ("Up", the difference to the row above; rendered frames are smooth down their
// columns) instead of libpng's per-row adaptive choice. Huffman-only compression (the simulator's default) is
// tagvio's own single-pass DEFLATE coder: blocks of 16 KiB of filtered rows, each with its own optimal dynamic
// Huffman code of the byte values (at most 15 bits), no string matching; it is several times faster than zlib's
// Huffman-only deflate and, on rendered frames, as small. Without Huffman-only, and at level 0 (stored), zlib
// deflates the rows in one call. Any PNG decoder reads the result; the pixels are exactly the input's.
#include <string>
#include <vector>

#include <opencv2/core.hpp>

namespace tagvio::sim {

/// The PNG file of an 8-bit single-channel image. `level` is zlib's [0..9] (0: stored, no compression);
/// `huffman_only` selects Huffman-only compression (no string matching: several times faster and, on rendered
/// frames, about as small) for levels 1..9, which then all give the same file; level 0 is stored either way. Throws
/// ConfigError for another image type or level.
std::vector<unsigned char> encodePngGray(const cv::Mat& gray, int level, bool huffman_only);

/// encodePngGray written to `path`; throws RuntimeFailure naming the file when it cannot be written completely.
void writePngGray(const std::string& path, const cv::Mat& gray, int level, bool huffman_only);

}  // namespace tagvio::sim
