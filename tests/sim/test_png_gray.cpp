// The simulator's grey PNG encoder: OpenCV (libpng) decodes every file it writes to exactly the input pixels, zlib
// inflates its IDAT to exactly the filtered scanlines, and the Huffman-only path writes dynamic-Huffman blocks of
// literals that are about as small as zlib's own Huffman-only deflate.
#include <gtest/gtest.h>

#include <algorithm>
#include <cstdio>
#include <cstring>
#include <random>
#include <stdexcept>
#include <string>
#include <vector>

#include <zlib.h>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "tagvio/core/errors.hpp"
#include "tagvio/sim/png_gray.hpp"

using namespace tagvio;

namespace {

// a frame like a render: smooth shading, hard tag edges, noise, every value 0..255 somewhere
cv::Mat testImage(int w, int h, uint32_t seed) {
  cv::Mat img(h, w, CV_8UC1);
  std::mt19937 rng(seed);
  std::uniform_int_distribution<int> noise(-6, 6);
  for (int v = 0; v < h; ++v)
    for (int u = 0; u < w; ++u) {
      int x = (u * 255) / std::max(1, w - 1);
      if ((u / 7 + v / 5) % 3 == 0) x = 255 - x;
      img.at<uint8_t>(v, u) = cv::saturate_cast<uint8_t>(x + noise(rng));
    }
  return img;
}

// uniform random bytes: nothing for a Huffman code to gain
cv::Mat noiseImage(int w, int h, uint32_t seed) {
  cv::Mat img(h, w, CV_8UC1);
  std::mt19937 rng(seed);
  std::uniform_int_distribution<int> byte(0, 255);
  for (int v = 0; v < h; ++v)
    for (int u = 0; u < w; ++u) img.at<uint8_t>(v, u) = static_cast<uint8_t>(byte(rng));
  return img;
}

// closer to a rendered frame: a blurred checkerboard shaded across the image, plus a little Gaussian noise
cv::Mat renderedLike(int w, int h, uint32_t seed) {
  cv::Mat img(h, w, CV_8UC1);
  for (int v = 0; v < h; ++v)
    for (int u = 0; u < w; ++u) {
      const double shade = 0.6 + 0.4 * u / std::max(1, w);
      img.at<uint8_t>(v, u) = cv::saturate_cast<uint8_t>(((u / 40 + v / 40) % 2 ? 200 : 50) * shade);
    }
  cv::GaussianBlur(img, img, cv::Size(0, 0), 1.5);
  std::mt19937 rng(seed);
  std::normal_distribution<double> noise(0.0, 2.0);
  for (int v = 0; v < h; ++v)
    for (int u = 0; u < w; ++u) img.at<uint8_t>(v, u) = cv::saturate_cast<uint8_t>(img.at<uint8_t>(v, u) + noise(rng));
  return img;
}

// the scanlines a PNG with filter "Up" on every row holds: filter byte 2, then each pixel minus the one above it
std::vector<unsigned char> upFiltered(const cv::Mat& img) {
  std::vector<unsigned char> f;
  for (int v = 0; v < img.rows; ++v) {
    f.push_back(2);
    for (int u = 0; u < img.cols; ++u)
      f.push_back(static_cast<unsigned char>(img.at<uint8_t>(v, u) - (v ? img.at<uint8_t>(v - 1, u) : 0)));
  }
  return f;
}

uint32_t be32(const unsigned char* p) {
  return static_cast<uint32_t>(p[0]) << 24 | static_cast<uint32_t>(p[1]) << 16 | static_cast<uint32_t>(p[2]) << 8 | p[3];
}

// the IDAT data of a PNG file; throws unless the file is signature, IHDR, IDAT..., IEND, every chunk's CRC right
std::vector<unsigned char> idatOf(const std::vector<unsigned char>& png) {
  const unsigned char sig[8] = {137, 80, 78, 71, 13, 10, 26, 10};
  if (png.size() < 8 || std::memcmp(png.data(), sig, 8) != 0) throw std::runtime_error("no PNG signature");
  std::vector<unsigned char> idat;
  std::vector<std::string> types;
  for (size_t p = 8; p < png.size();) {
    if (p + 12 > png.size()) throw std::runtime_error("truncated chunk");
    const size_t n = be32(&png[p]);
    if (p + 12 + n > png.size()) throw std::runtime_error("chunk longer than the file");
    if (crc32(0L, &png[p + 4], static_cast<uInt>(n + 4)) != be32(&png[p + 8 + n])) throw std::runtime_error("bad CRC");
    types.emplace_back(reinterpret_cast<const char*>(&png[p + 4]), 4);
    if (types.back() == "IDAT") idat.insert(idat.end(), &png[p + 8], &png[p + 8] + n);
    p += 12 + n;
  }
  if (types.size() < 3 || types.front() != "IHDR" || types.back() != "IEND") throw std::runtime_error("bad chunk order");
  return idat;
}

// ---- an independent reader of DEFLATE (RFC 1951) for the encoder's blocks: dynamic Huffman, literals only ----

struct BitReader {
  const unsigned char* p;
  size_t n, pos = 0;  // pos counts bits
  int bit() {
    if (pos / 8 >= n) throw std::runtime_error("read past the end of the stream");
    const int b = (p[pos / 8] >> (pos % 8)) & 1;
    ++pos;
    return b;
  }
  int bits(int k) {  // least significant bit first
    int v = 0;
    for (int i = 0; i < k; ++i) v |= bit() << i;
    return v;
  }
};

// canonical Huffman decoding one bit at a time (RFC 1951 3.2.2); refuses over-subscribed codes
struct Huffman {
  int count[16] = {};
  std::vector<int> sorted;  // symbols by code length, then by value
  bool complete = false;    // Kraft sum exactly 1
  explicit Huffman(const std::vector<int>& len) {
    for (int l : len) ++count[l];
    count[0] = 0;
    long left = 1;
    for (int l = 1; l < 16; ++l)
      if ((left = 2 * left - count[l]) < 0) throw std::runtime_error("over-subscribed code");
    complete = left == 0;
    for (int l = 1; l < 16; ++l)
      for (size_t s = 0; s < len.size(); ++s)
        if (len[s] == l) sorted.push_back(static_cast<int>(s));
  }
  int decode(BitReader& r) const {
    int code = 0, first = 0, index = 0;
    for (int l = 1; l < 16; ++l) {
      code |= r.bit();
      if (code - first < count[l]) return sorted[static_cast<size_t>(index + code - first)];
      index += count[l];
      first = (first + count[l]) << 1;
      code <<= 1;
    }
    throw std::runtime_error("no such code");
  }
};

struct BlockInfo {
  int hlit = 0, hdist = 0;
  int maxLitBits = 0;  // longest literal/length code
  bool complete = false;  // both the code-length and the literal/length code
  size_t literals = 0;
};

// decodes a DEFLATE stream into `out`; throws on a block that is not dynamic Huffman or holds a match
std::vector<BlockInfo> readLiteralBlocks(const unsigned char* p, size_t n, std::vector<unsigned char>& out) {
  static const int order[19] = {16, 17, 18, 0, 8, 7, 9, 6, 10, 5, 11, 4, 12, 3, 13, 2, 14, 1, 15};
  BitReader r{p, n};
  std::vector<BlockInfo> blocks;
  for (bool last = false; !last;) {
    last = r.bit();
    if (r.bits(2) != 2) throw std::runtime_error("not a dynamic-Huffman block");
    BlockInfo b;
    b.hlit = r.bits(5) + 257;
    b.hdist = r.bits(5) + 1;
    const int hclen = r.bits(4) + 4;
    std::vector<int> cl(19, 0);
    for (int i = 0; i < hclen; ++i) cl[static_cast<size_t>(order[i])] = r.bits(3);
    const Huffman clCode(cl);
    std::vector<int> lens;
    while (lens.size() < static_cast<size_t>(b.hlit + b.hdist)) {
      const int s = clCode.decode(r);
      if (s < 16) {
        lens.push_back(s);
      } else if (s == 16) {
        if (lens.empty()) throw std::runtime_error("repeat without a previous length");
        lens.insert(lens.end(), static_cast<size_t>(3 + r.bits(2)), lens.back());
      } else {
        lens.insert(lens.end(), static_cast<size_t>(s == 17 ? 3 + r.bits(3) : 11 + r.bits(7)), 0);
      }
    }
    if (lens.size() != static_cast<size_t>(b.hlit + b.hdist)) throw std::runtime_error("code lengths overrun");
    const std::vector<int> litLens(lens.begin(), lens.begin() + b.hlit);
    b.maxLitBits = *std::max_element(litLens.begin(), litLens.end());
    const Huffman lit(litLens);
    b.complete = clCode.complete && lit.complete;
    for (int s; (s = lit.decode(r)) != 256; ++b.literals) {
      if (s > 256) throw std::runtime_error("a length code in a literal-only block");
      out.push_back(static_cast<unsigned char>(s));
    }
    blocks.push_back(b);
  }
  if ((r.pos + 7) / 8 != n) throw std::runtime_error("bytes after the last block");
  return blocks;
}

struct Checked {
  size_t idatBytes = 0;
  std::vector<BlockInfo> blocks;  // Huffman-only path, when read
};

// encodes img and checks the file: OpenCV decodes it to img; the IDAT is a valid zlib stream that inflates (zlib) to
// the filtered scanlines and nothing more; on the Huffman-only path (read_blocks) the blocks read as dynamic-Huffman
// literal blocks of equal length (but the last) whose literals are the scanlines
Checked expectRoundTrip(const cv::Mat& img, int level, bool huffman, bool read_blocks = true) {
  const std::string what = std::to_string(img.cols) + "x" + std::to_string(img.rows) + " level " +
                           std::to_string(level) + " huffman " + std::to_string(huffman);
  Checked c;
  const std::vector<unsigned char> png = sim::encodePngGray(img, level, huffman);
  const cv::Mat back = cv::imdecode(png, cv::IMREAD_UNCHANGED);
  EXPECT_FALSE(back.empty()) << what;
  if (back.empty()) return c;
  EXPECT_EQ(back.type(), CV_8UC1) << what;
  EXPECT_EQ(back.size(), img.size()) << what;
  if (back.size() == img.size()) {
    EXPECT_EQ(cv::norm(back, img, cv::NORM_INF), 0.0) << what;
  }

  std::vector<unsigned char> idat;
  try {
    idat = idatOf(png);
  } catch (const std::exception& e) {
    ADD_FAILURE() << what << ": " << e.what();
    return c;
  }
  c.idatBytes = idat.size();
  EXPECT_GE(idat.size(), 6u) << what;
  if (idat.size() < 6) return c;
  EXPECT_EQ(idat[0] & 0x0f, 8) << what << ": CM must be deflate";
  EXPECT_EQ((idat[0] * 256 + idat[1]) % 31, 0) << what << ": FCHECK";
  EXPECT_EQ(idat[1] & 0x20, 0) << what << ": no preset dictionary";
  const std::vector<unsigned char> want = upFiltered(img);
  std::vector<unsigned char> got(want.size() + 1);  // one byte more: an overlong stream shows
  uLongf gotLen = static_cast<uLongf>(got.size());
  uLong used = static_cast<uLong>(idat.size());
  EXPECT_EQ(uncompress2(got.data(), &gotLen, idat.data(), &used), Z_OK) << what;  // also checks the Adler-32
  EXPECT_EQ(used, idat.size()) << what << ": bytes after the zlib stream";
  got.resize(gotLen);
  EXPECT_TRUE(got == want) << what << ": inflated " << gotLen << " bytes, want " << want.size();

  if (huffman && level > 0 && read_blocks) {
    std::vector<unsigned char> lits;
    try {
      c.blocks = readLiteralBlocks(idat.data() + 2, idat.size() - 6, lits);
    } catch (const std::exception& e) {
      ADD_FAILURE() << what << ": " << e.what();
      return c;
    }
    EXPECT_TRUE(lits == want) << what;
    for (size_t k = 0; k < c.blocks.size(); ++k) {
      EXPECT_EQ(c.blocks[k].hlit, 257) << what << " block " << k;
      EXPECT_LE(c.blocks[k].maxLitBits, 15) << what << " block " << k;
      EXPECT_TRUE(c.blocks[k].complete) << what << " block " << k;
      if (k + 1 < c.blocks.size()) {
        EXPECT_EQ(c.blocks[k].literals, c.blocks[0].literals) << what << " block " << k;
      }
    }
  }
  return c;
}

// zlib's Z_HUFFMAN_ONLY deflate of the filtered scanlines at level 3: the encoder's earlier path, for comparison
size_t zlibHuffmanOnlyBytes(const cv::Mat& img) {
  std::vector<unsigned char> raw = upFiltered(img);
  z_stream z{};
  EXPECT_EQ(deflateInit2(&z, 3, Z_DEFLATED, 15, 8, Z_HUFFMAN_ONLY), Z_OK);
  std::vector<unsigned char> out(deflateBound(&z, static_cast<uLong>(raw.size())));
  z.next_in = raw.data();
  z.avail_in = static_cast<uInt>(raw.size());
  z.next_out = out.data();
  z.avail_out = static_cast<uInt>(out.size());
  EXPECT_EQ(deflate(&z, Z_FINISH), Z_STREAM_END);
  const size_t n = z.total_out;
  deflateEnd(&z);
  return n;
}

// the image whose Up-filtered residuals (pixel minus the one above, mod 256) are `r` (row-major, w*h bytes)
cv::Mat fromResiduals(int w, int h, const std::vector<unsigned char>& r) {
  cv::Mat img(h, w, CV_8UC1);
  for (int v = 0; v < h; ++v)
    for (int u = 0; u < w; ++u)
      img.at<uint8_t>(v, u) = static_cast<uint8_t>(r[static_cast<size_t>(v * w + u)] + (v ? img.at<uint8_t>(v - 1, u) : 0));
  return img;
}

}  // namespace

TEST(PngGray, DecodesToTheSamePixelsAtEveryLevelAndSize) {
  for (const cv::Size sz : {cv::Size(752, 480), cv::Size(1, 1), cv::Size(3, 7), cv::Size(641, 2)})
    for (const int level : {0, 1, 3, 9})
      for (const bool huffman : {true, false}) {
        const cv::Mat img = testImage(sz.width, sz.height, 7u + static_cast<uint32_t>(level));
        expectRoundTrip(img, level, huffman);
      }
}

// a view into a larger image (a row stride wider than the row) is encoded as the view
TEST(PngGray, EncodesARegionOfInterest) {
  const cv::Mat big = testImage(100, 60, 3);
  const cv::Mat roi = big(cv::Rect(13, 9, 41, 23));
  const cv::Mat back = cv::imdecode(sim::encodePngGray(roi, 1, true), cv::IMREAD_UNCHANGED);
  ASSERT_EQ(back.size(), roi.size());
  EXPECT_EQ(cv::norm(back, roi, cv::NORM_INF), 0.0);
  expectRoundTrip(roi, 3, true);
}

TEST(PngGray, HuffmanOnlyRoundTripsRandomImagesOfManySizes) {
  uint32_t seed = 100;
  for (const cv::Size sz : {cv::Size(1, 1), cv::Size(2, 1), cv::Size(1, 2), cv::Size(5, 3), cv::Size(64, 64),
                            cv::Size(333, 17), cv::Size(127, 129), cv::Size(1, 5000), cv::Size(5000, 1),
                            cv::Size(16383, 1), cv::Size(16384, 2), cv::Size(1000, 700)}) {
    expectRoundTrip(noiseImage(sz.width, sz.height, seed++), 3, true);
    expectRoundTrip(renderedLike(sz.width, sz.height, seed++), 3, true);
  }
}

// uniform random bytes: the file stays within 1 % of the raw scanlines (no table for a block can do much better than
// 8 bits a byte, and its header costs a little)
TEST(PngGray, HuffmanOnlyKeepsIncompressibleImagesNearTheirRawSize) {
  const cv::Mat img = noiseImage(752, 480, 42);
  const Checked c = expectRoundTrip(img, 3, true);
  const double raw = 480.0 * 753.0;  // 480 rows of a filter byte and 752 pixels
  std::printf("[ noise 752x480 ] raw %.0f bytes, IDAT %zu bytes (zlib Z_HUFFMAN_ONLY %zu)\n", raw, c.idatBytes,
              zlibHuffmanOnlyBytes(img));
  EXPECT_LE(static_cast<double>(c.idatBytes), 1.01 * raw);
  EXPECT_GT(c.blocks.size(), 1u);
}

TEST(PngGray, HuffmanOnlyRoundTripsGradientsAndConstantImages) {
  cv::Mat across(480, 752, CV_8UC1), down(480, 752, CV_8UC1), diagonal(480, 752, CV_8UC1);
  for (int v = 0; v < 480; ++v)
    for (int u = 0; u < 752; ++u) {
      across.at<uint8_t>(v, u) = static_cast<uint8_t>(u * 255 / 751);
      down.at<uint8_t>(v, u) = static_cast<uint8_t>(v * 255 / 479);
      diagonal.at<uint8_t>(v, u) = static_cast<uint8_t>((u + v) & 255);
    }
  for (const cv::Mat& img : {across, down, diagonal}) expectRoundTrip(img, 3, true);
  // constant images: up to three used symbols besides end-of-block (filter byte, the value in row 0, zero), just one
  // for the value 2 in a single row
  for (const int value : {0, 2, 128, 255})
    for (const cv::Size sz : {cv::Size(1, 1), cv::Size(752, 480), cv::Size(5000, 1), cv::Size(1, 5000)}) {
      const Checked c = expectRoundTrip(cv::Mat(sz, CV_8UC1, cv::Scalar(value)), 1, true);
      for (const BlockInfo& b : c.blocks) EXPECT_LE(b.maxLitBits, 3) << sz << " value " << value;
    }
}

// residuals with Fibonacci frequencies make an unlimited Huffman tree deeper than 15 levels; the codes must still
// be complete and at most 15 bits long (DEFLATE's limit), and the limit is reached
TEST(PngGray, HuffmanOnlyLimitsCodesTo15Bits) {
  std::vector<unsigned char> chunk;
  uint32_t a = 1, b = 1;
  for (int s = 0; s < 24; ++s, std::swap(a, b), b += a) chunk.insert(chunk.end(), a, static_cast<unsigned char>(7 * s + 3));
  std::mt19937 rng(5);
  std::vector<unsigned char> r;
  while (r.size() < 752u * 480u) {
    std::shuffle(chunk.begin(), chunk.end(), rng);
    r.insert(r.end(), chunk.begin(), chunk.end());
  }
  const Checked c = expectRoundTrip(fromResiduals(752, 480, r), 3, true);
  ASSERT_FALSE(c.blocks.empty());
  int deepest = 0;
  for (const BlockInfo& blk : c.blocks) deepest = std::max(deepest, blk.maxLitBits);
  EXPECT_EQ(deepest, 15);

  // one block (a single row of 16383 pixels, 16384 bytes with the filter byte): 8 values 3 times each, then values
  // with counts 24, 40, 64, 104, ... (a Fibonacci-like chain: an unlimited tree deeper than 15 levels), then padding
  // with one more value; most of the first 24 pixels get 15-bit codes, the longest stretch of long codes in a row
  std::vector<unsigned char> row;
  for (int s = 0; s < 8; ++s) row.insert(row.end(), 3, static_cast<unsigned char>(200 + s));
  a = 24;
  b = 40;
  for (int s = 0; row.size() + a <= 16383; ++s, std::swap(a, b), b += a)
    row.insert(row.end(), a, static_cast<unsigned char>(11 * s + 3));
  row.resize(16383, static_cast<unsigned char>(250));
  const Checked one = expectRoundTrip(fromResiduals(16383, 1, row), 3, true);
  ASSERT_EQ(one.blocks.size(), 1u);
  EXPECT_EQ(one.blocks[0].maxLitBits, 15);
}

TEST(PngGray, HuffmanOnlyRoundTripsALargeImage) {
  expectRoundTrip(renderedLike(4000, 3000, 9), 3, true, false);
}

// on a rendered-like frame the encoder is at most 2 % larger than zlib's Z_HUFFMAN_ONLY deflate
TEST(PngGray, HuffmanOnlyIsAsSmallAsZlibsOnARenderedLikeFrame) {
  const cv::Mat img = renderedLike(752, 480, 11);
  const Checked c = expectRoundTrip(img, 3, true);
  const size_t zlibBytes = zlibHuffmanOnlyBytes(img);
  std::printf("[ rendered-like 752x480 ] IDAT %zu bytes, zlib Z_HUFFMAN_ONLY %zu bytes (%+.2f %%)\n", c.idatBytes,
              zlibBytes, 100.0 * (static_cast<double>(c.idatBytes) / static_cast<double>(zlibBytes) - 1.0));
  EXPECT_GT(c.idatBytes, 0u);
  EXPECT_LE(static_cast<double>(c.idatBytes), 1.02 * static_cast<double>(zlibBytes));
}

TEST(PngGray, RefusesOtherImagesAndLevelsAndNamesAnUnwritableFile) {
  EXPECT_THROW(sim::encodePngGray(cv::Mat(4, 4, CV_8UC3, cv::Scalar(1, 2, 3)), 1, true), ConfigError);
  EXPECT_THROW(sim::encodePngGray(cv::Mat(), 1, true), ConfigError);
  EXPECT_THROW(sim::encodePngGray(cv::Mat(4, 4, CV_8UC1, cv::Scalar(9)), 10, true), ConfigError);
  try {
    sim::writePngGray("/nonexistent-dir/frame.png", cv::Mat(4, 4, CV_8UC1, cv::Scalar(9)), 1, true);
    FAIL() << "expected a RuntimeFailure";
  } catch (const RuntimeFailure& e) {
    EXPECT_NE(std::string(e.what()).find("/nonexistent-dir/frame.png"), std::string::npos) << e.what();
  }
  // a full disk: the write or the close fails, and says which file
  EXPECT_THROW(sim::writePngGray("/dev/full", testImage(64, 64, 1), 0, true), RuntimeFailure);
}
