#include "tagvio/sim/png_gray.hpp"

#include <cerrno>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <memory>

#include <zlib.h>

#include "tagvio/core/errors.hpp"

namespace tagvio::sim {
namespace {

void put32(std::vector<unsigned char>& o, uint32_t v) {
  for (int s = 24; s >= 0; s -= 8) o.push_back(static_cast<unsigned char>(v >> s));
}

// length, type, data, CRC-32 of type and data (PNG specification, section 5.3)
void chunk(std::vector<unsigned char>& o, const char* type, const unsigned char* data, size_t n) {
  put32(o, static_cast<uint32_t>(n));
  const size_t start = o.size();
  o.insert(o.end(), type, type + 4);
  if (n) o.insert(o.end(), data, data + n);
  put32(o, static_cast<uint32_t>(crc32(0L, o.data() + start, static_cast<uInt>(n + 4))));
}

struct Deflater {
  z_stream z{};
  bool open = false;
  ~Deflater() {
    if (open) deflateEnd(&z);
  }
};

}  // namespace

std::vector<unsigned char> encodePngGray(const cv::Mat& gray, int level, bool huffman_only) {
  if (gray.type() != CV_8UC1 || gray.empty())
    throw ConfigError("encodePngGray: expected a non-empty 8-bit single-channel image");
  if (level < 0 || level > 9) throw ConfigError("png compression must be in [0, 9], got " + std::to_string(level));
  const size_t W = static_cast<size_t>(gray.cols), H = static_cast<size_t>(gray.rows);
  // filtered scanlines: a filter-type byte, then each pixel minus the one above it (mod 256; row 0: minus 0)
  std::vector<unsigned char> raw(H * (W + 1));
  for (size_t v = 0; v < H; ++v) {
    unsigned char* r = &raw[v * (W + 1)];
    const unsigned char* p = gray.ptr<unsigned char>(static_cast<int>(v));
    r[0] = 2;
    if (v == 0) {
      std::memcpy(r + 1, p, W);
    } else {
      const unsigned char* up = gray.ptr<unsigned char>(static_cast<int>(v - 1));
      for (size_t u = 0; u < W; ++u) r[1 + u] = static_cast<unsigned char>(p[u] - up[u]);
    }
  }
  Deflater d;
  if (deflateInit2(&d.z, level, Z_DEFLATED, 15, 8, huffman_only && level > 0 ? Z_HUFFMAN_ONLY : Z_DEFAULT_STRATEGY) !=
      Z_OK)
    throw RuntimeFailure("encodePngGray: zlib deflateInit2 failed");
  d.open = true;
  std::vector<unsigned char> idat(deflateBound(&d.z, static_cast<uLong>(raw.size())));
  d.z.next_in = raw.data();
  d.z.avail_in = static_cast<uInt>(raw.size());
  d.z.next_out = idat.data();
  d.z.avail_out = static_cast<uInt>(idat.size());
  if (deflate(&d.z, Z_FINISH) != Z_STREAM_END) throw RuntimeFailure("encodePngGray: zlib deflate failed");
  idat.resize(d.z.total_out);

  std::vector<unsigned char> png{137, 80, 78, 71, 13, 10, 26, 10};
  png.reserve(idat.size() + 64);
  std::vector<unsigned char> ihdr;
  put32(ihdr, static_cast<uint32_t>(W));
  put32(ihdr, static_cast<uint32_t>(H));
  ihdr.insert(ihdr.end(), {8, 0, 0, 0, 0});  // 8 bits, greyscale, deflate, adaptive filtering, no interlace
  chunk(png, "IHDR", ihdr.data(), ihdr.size());
  chunk(png, "IDAT", idat.data(), idat.size());
  chunk(png, "IEND", nullptr, 0);
  return png;
}

void writePngGray(const std::string& path, const cv::Mat& gray, int level, bool huffman_only) {
  const std::vector<unsigned char> png = encodePngGray(gray, level, huffman_only);
  std::unique_ptr<std::FILE, int (*)(std::FILE*)> f(std::fopen(path.c_str(), "wb"), &std::fclose);
  if (!f) throw RuntimeFailure("cannot write " + path + ": " + std::strerror(errno));
  if (std::fwrite(png.data(), 1, png.size(), f.get()) != png.size())
    throw RuntimeFailure("cannot write " + path + ": " + std::strerror(errno));
  if (std::fclose(f.release()) != 0) throw RuntimeFailure("cannot write " + path + ": " + std::strerror(errno));
}

}  // namespace tagvio::sim
