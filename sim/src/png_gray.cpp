#include "tagvio/sim/png_gray.hpp"

#include <algorithm>
#include <cerrno>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <memory>
#include <utility>

#include <zlib.h>

#include "tagvio/core/errors.hpp"

namespace tagvio::sim {
namespace {

void put32(std::vector<unsigned char>& o, uint32_t v) {
  for (int s = 24; s >= 0; s -= 8) o.push_back(static_cast<unsigned char>(v >> s));
}

// a chunk is its length, type, data and the CRC-32 of type and data (PNG specification, section 5.3); beginChunk
// appends a placeholder length and the type and returns where the chunk starts, endChunk (after the data has been
// appended) writes the length and appends the CRC
size_t beginChunk(std::vector<unsigned char>& o, const char* type) {
  const size_t start = o.size();
  put32(o, 0);
  o.insert(o.end(), type, type + 4);
  return start;
}

void endChunk(std::vector<unsigned char>& o, size_t start) {
  const size_t n = o.size() - start - 8;
  for (int i = 0; i < 4; ++i) o[start + static_cast<size_t>(i)] = static_cast<unsigned char>(n >> (24 - 8 * i));
  put32(o, static_cast<uint32_t>(crc32(0L, o.data() + start + 4, static_cast<uInt>(n + 4))));
}

void chunk(std::vector<unsigned char>& o, const char* type, const unsigned char* data, size_t n) {
  const size_t start = beginChunk(o, type);
  if (n) o.insert(o.end(), data, data + n);
  endChunk(o, start);
}

struct Deflater {
  z_stream z{};
  bool open = false;
  ~Deflater() {
    if (open) deflateEnd(&z);
  }
};

// ---- Huffman-only DEFLATE (RFC 1951) in a zlib stream (RFC 1950): literals and end-of-block, no matches ----

constexpr int kLitSyms = 257;    // literal/length alphabet used: the 256 byte values and end-of-block
constexpr int kEob = 256;        // end-of-block symbol
constexpr int kMaxLitBits = 15;  // longest literal/length code DEFLATE allows
constexpr int kClSyms = 19;      // code-length alphabet: lengths 0..15, repeat codes 16, 17, 18
constexpr int kMaxClBits = 7;    // code-length code lengths are sent in 3 bits
// Bytes of filtered scanlines per block, each block with its own Huffman table. 16K is about the length of zlib's
// own Huffman-only blocks (16383 literals at memLevel 8) and compresses as well: measured on 40 rendered 752x480
// frames against zlib's Z_HUFFMAN_ONLY, one table per frame is 0.8 % larger, 32K-64K blocks 0.05-0.07 %, 16K equal,
// 8K 0.2 % larger (the block headers start to count); on a frame whose statistics change every few rows (a blurred
// checkerboard of 40-pixel squares) 24K blocks are 1.6 % and 32K or more 2.4 % larger, 16K equal. A block's table
// takes about 3 us to build.
constexpr size_t kBlockBytes = size_t{16} << 10;
// the order in which the code-length code lengths are sent (RFC 1951 3.2.7)
constexpr uint8_t kClOrder[kClSyms] = {16, 17, 18, 0, 8, 7, 9, 6, 10, 5, 11, 4, 12, 3, 13, 2, 14, 1, 15};

// Optimal prefix-code lengths of at most MaxBits bits for the symbols of nonzero frequency, by package-merge: the
// list of level MaxBits holds the symbols ("leaves") sorted by frequency, the list of each shallower level merges the
// leaves with the pairwise sums ("packages") of the next deeper list; the 2m-2 lightest items of level 1 (m symbols
// used) are selected, the selected packages of a level select twice as many items of the next deeper one, and each
// level adds one bit to the leaves it selects (always the lightest ones, a prefix of the sorted leaves). The code is
// complete (Kraft sum 1). A lone used symbol would get length 1 next to a second, unused symbol of length 1 (zlib's
// inflate refuses an incomplete code-length code); neither alphabet here has fewer than two used symbols (end-of-block
// and a byte; 257 code lengths that cannot all be equal).
template <int N, int MaxBits>
void limitedCodeLengths(const uint32_t (&freq)[N], uint8_t (&len)[N]) {
  static_assert(N <= (1 << MaxBits), "more symbols than codes of MaxBits bits");
  std::fill(len, len + N, uint8_t{0});
  std::pair<uint32_t, int> leaf[N];
  int m = 0;
  for (int s = 0; s < N; ++s)
    if (freq[s]) leaf[m++] = {freq[s], s};
  if (m == 0) throw RuntimeFailure("encodePngGray: Huffman code of an empty histogram");
  if (m == 1) {
    len[leaf[0].second] = 1;
    len[leaf[0].second == 0 ? 1 : 0] = 1;
    return;
  }
  std::sort(leaf, leaf + m);
  uint64_t weight[2][2 * N];      // the lists of two adjacent levels (packages may outweigh the 32-bit total)
  bool isLeaf[MaxBits + 1][2 * N];  // per level: which list items are leaves
  int cur = 0;
  for (int i = 0; i < m; ++i) {
    weight[cur][i] = leaf[i].first;
    isLeaf[MaxBits][i] = true;
  }
  int size = m;
  for (int lev = MaxBits - 1; lev >= 1; --lev) {
    const uint64_t* deeper = weight[cur];
    uint64_t* list = weight[cur ^ 1];
    const int packages = size / 2;
    int i = 0, j = 0, k = 0;
    while (i < m || j < packages) {
      const uint64_t pw = j < packages ? deeper[2 * j] + deeper[2 * j + 1] : UINT64_MAX;
      const bool takeLeaf = i < m && leaf[i].first <= pw;
      list[k] = takeLeaf ? leaf[i].first : pw;
      isLeaf[lev][k++] = takeLeaf;
      i += takeLeaf;
      j += !takeLeaf;
    }
    size = k;
    cur ^= 1;
  }
  int take = 2 * m - 2;
  for (int lev = 1; lev <= MaxBits && take > 0; ++lev) {
    int leaves = 0;
    for (int k = 0; k < take; ++k) leaves += isLeaf[lev][k];
    for (int i = 0; i < leaves; ++i) ++len[leaf[i].second];
    take = 2 * (take - leaves);
  }
  if (take != 0) throw RuntimeFailure("encodePngGray: package-merge did not close");
}

// canonical codes for the lengths (RFC 1951 3.2.2), bit-reversed: DEFLATE packs bits from the least significant
// end but sends a Huffman code from its most significant bit
template <int N>
void canonicalCodes(const uint8_t (&len)[N], uint16_t (&code)[N]) {
  int count[16] = {};
  for (int s = 0; s < N; ++s) ++count[len[s]];
  count[0] = 0;
  uint32_t next[16] = {};
  uint32_t c = 0;
  for (int b = 1; b < 16; ++b) next[b] = c = (c + static_cast<uint32_t>(count[b - 1])) << 1;
  for (int s = 0; s < N; ++s) {
    uint32_t v = len[s] ? next[len[s]]++ : 0, r = 0;
    for (int b = 0; b < len[s]; ++b, v >>= 1) r = (r << 1) | (v & 1);
    code[s] = static_cast<uint16_t>(r);
  }
}

// one dynamic-Huffman block (BTYPE 10): its codes, its header's code-length sequence and its exact size
struct BlockPlan {
  uint32_t lit[kLitSyms];  // reversed code | length << 16
  int litMaxBits;
  uint16_t clCode[kClSyms];
  uint8_t clLen[kClSyms];
  int hclen;                       // code-length code lengths sent
  uint8_t rleSym[kLitSyms + 2];    // the code lengths, run-length coded with 16/17/18
  uint8_t rleExtra[kLitSyms + 2];  // the repeat count's extra bits
  int rleCount;
  uint64_t bits;  // the whole block: header, literals, end-of-block
};

constexpr int clExtraBits(int sym) { return sym == 16 ? 2 : sym == 17 ? 3 : sym == 18 ? 7 : 0; }

void planBlock(const unsigned char* p, size_t n, BlockPlan& b) {
  // four histograms: consecutive equal bytes (common after filter Up) would otherwise wait on one counter
  uint32_t h[4][256] = {};
  size_t i = 0;
  for (; i + 4 <= n; i += 4) {
    ++h[0][p[i]];
    ++h[1][p[i + 1]];
    ++h[2][p[i + 2]];
    ++h[3][p[i + 3]];
  }
  for (; i < n; ++i) ++h[0][p[i]];
  uint32_t freq[kLitSyms];
  for (int s = 0; s < 256; ++s) freq[s] = h[0][s] + h[1][s] + h[2][s] + h[3][s];
  freq[kEob] = 1;
  uint8_t len[kLitSyms];
  uint16_t code[kLitSyms];
  limitedCodeLengths<kLitSyms, kMaxLitBits>(freq, len);
  canonicalCodes(len, code);
  b.litMaxBits = 0;
  b.bits = 3 + 5 + 5 + 4;  // BFINAL, BTYPE, HLIT, HDIST, HCLEN
  for (int s = 0; s < kLitSyms; ++s) {
    b.lit[s] = code[s] | static_cast<uint32_t>(len[s]) << 16;
    b.litMaxBits = std::max<int>(b.litMaxBits, len[s]);
    b.bits += static_cast<uint64_t>(freq[s]) * len[s];
  }

  // The code lengths to send: 257 literal/length codes, then two distance codes of length 1. No distance code is
  // used, but HDIST >= 1 is required; RFC 1951 also allows one distance code of length 0 or 1, but the complete
  // two-code form is what zlib's deflate sends here and needs no special case in any inflater.
  uint8_t seq[kLitSyms + 2];
  std::copy(len, len + kLitSyms, seq);
  seq[kLitSyms] = seq[kLitSyms + 1] = 1;
  constexpr int kSeq = kLitSyms + 2;
  int r = 0;
  auto emit = [&](int sym, int extra) {
    b.rleSym[r] = static_cast<uint8_t>(sym);
    b.rleExtra[r++] = static_cast<uint8_t>(extra);
  };
  for (int k = 0; k < kSeq;) {
    const uint8_t v = seq[k];
    int run = 1;
    while (k + run < kSeq && seq[k + run] == v) ++run;
    k += run;
    if (v == 0) {  // zeros: 18 repeats 11..138 times, 17 repeats 3..10 times
      for (; run >= 11; run -= std::min(run, 138)) emit(18, std::min(run, 138) - 11);
      if (run >= 3) {
        emit(17, run - 3);
        run = 0;
      }
    } else {  // a length, then 16 repeats it 3..6 times
      emit(v, 0);
      for (--run; run >= 3; run -= std::min(run, 6)) emit(16, std::min(run, 6) - 3);
    }
    for (; run > 0; --run) emit(v, 0);
  }
  b.rleCount = r;

  uint32_t clFreq[kClSyms] = {};
  for (int k = 0; k < r; ++k) ++clFreq[b.rleSym[k]];
  limitedCodeLengths<kClSyms, kMaxClBits>(clFreq, b.clLen);
  canonicalCodes(b.clLen, b.clCode);
  b.hclen = kClSyms;
  while (b.hclen > 4 && b.clLen[kClOrder[b.hclen - 1]] == 0) --b.hclen;
  b.bits += 3 * static_cast<uint64_t>(b.hclen);
  for (int k = 0; k < r; ++k) b.bits += b.clLen[b.rleSym[k]] + clExtraBits(b.rleSym[k]);
}

inline void store64le(unsigned char* p, uint64_t v) {
#if defined(__BYTE_ORDER__) && __BYTE_ORDER__ == __ORDER_BIG_ENDIAN__
  v = __builtin_bswap64(v);
#endif
  std::memcpy(p, &v, 8);
}

// LSB-first bit writer: bits gather in a 64-bit accumulator, which is stored 8 bytes at a time and advanced by the
// whole bytes in it; the buffer needs 8 bytes of slack after the last byte written
struct BitWriter {
  unsigned char* out;
  uint64_t acc = 0;
  unsigned n = 0;  // bits in acc, < 32 between calls

  void put(uint32_t bits, unsigned len) {  // len <= 16
    acc |= static_cast<uint64_t>(bits) << n;
    n += len;
    if (n >= 32) flush();
  }
  void flush() {
    store64le(out, acc);
    out += n >> 3;
    acc >>= n & 56u;
    n &= 7u;
  }
};

// the literals of a block: K codes of at most 56/K bits per store (a flush leaves fewer than 8 bits in acc)
template <int K>
void putLiterals(BitWriter& w, const unsigned char* p, size_t n, const uint32_t* lit) {
  w.flush();
  unsigned char* out = w.out;
  uint64_t acc = w.acc;
  unsigned nb = w.n;
  size_t i = 0;
  for (; i + K <= n; i += K) {
    for (int k = 0; k < K; ++k) {
      const uint32_t e = lit[p[i + static_cast<size_t>(k)]];
      acc |= static_cast<uint64_t>(e & 0xffffu) << nb;
      nb += e >> 16;
    }
    store64le(out, acc);
    out += nb >> 3;
    acc >>= nb & 56u;
    nb &= 7u;
  }
  w.out = out;
  w.acc = acc;
  w.n = nb;
  for (; i < n; ++i) w.put(lit[p[i]] & 0xffffu, lit[p[i]] >> 16);
}

void writeBlock(BitWriter& w, const unsigned char* p, size_t n, const BlockPlan& b, bool last) {
  w.put((last ? 1u : 0u) | 2u << 1, 3);  // BFINAL, BTYPE 10
  w.put(kLitSyms - 257, 5);               // HLIT
  w.put(2 - 1, 5);                        // HDIST: two distance codes
  w.put(static_cast<uint32_t>(b.hclen - 4), 4);
  for (int k = 0; k < b.hclen; ++k) w.put(b.clLen[kClOrder[k]], 3);
  for (int k = 0; k < b.rleCount; ++k) {
    const int s = b.rleSym[k];
    w.put(b.clCode[s], b.clLen[s]);
    if (s >= 16) w.put(b.rleExtra[k], static_cast<unsigned>(clExtraBits(s)));
  }
  if (b.litMaxBits <= 14)
    putLiterals<4>(w, p, n, b.lit);
  else
    putLiterals<3>(w, p, n, b.lit);
  w.put(b.lit[kEob] & 0xffffu, b.lit[kEob] >> 16);
}

// appends the zlib stream of data[0, n): Huffman-only DEFLATE blocks and the Adler-32 of the data
void appendHuffmanOnlyZlib(const unsigned char* data, size_t n, std::vector<unsigned char>& o) {
  const size_t blocks = std::max<size_t>(1, (n + kBlockBytes - 1) / kBlockBytes);
  std::vector<BlockPlan> plans(blocks);
  uint64_t bits = 0;
  for (size_t k = 0; k < blocks; ++k) {
    const size_t from = k * kBlockBytes;
    planBlock(data + from, std::min(kBlockBytes, n - from), plans[k]);
    bits += plans[k].bits;
  }
  const size_t bytes = static_cast<size_t>((bits + 7) / 8);
  o.push_back(0x78);  // CMF: deflate, 32K window
  o.push_back(0x01);  // FLG: no dictionary, "fastest" level; 0x7801 is a multiple of 31
  const size_t start = o.size();
  o.reserve(start + bytes + 64);  // room for the Adler-32 and the rest of the PNG file, too
  o.resize(start + bytes + 8);
  BitWriter w{o.data() + start};
  for (size_t k = 0; k < blocks; ++k) {
    const size_t from = k * kBlockBytes;
    writeBlock(w, data + from, std::min(kBlockBytes, n - from), plans[k], k + 1 == blocks);
  }
  w.flush();
  if (w.n) ++w.out;  // the last partial byte, zero-padded
  if (w.out != o.data() + start + bytes) throw RuntimeFailure("encodePngGray: DEFLATE size mismatch");
  o.resize(start + bytes);
  uLong adler = adler32(0L, Z_NULL, 0);
  for (size_t i = 0; i < n;) {  // adler32() takes at most uInt bytes a call
    const size_t m = std::min<size_t>(n - i, size_t{1} << 30);
    adler = adler32(adler, data + i, static_cast<uInt>(m));
    i += m;
  }
  put32(o, static_cast<uint32_t>(adler));
}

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

  std::vector<unsigned char> png{137, 80, 78, 71, 13, 10, 26, 10};
  std::vector<unsigned char> ihdr;
  put32(ihdr, static_cast<uint32_t>(W));
  put32(ihdr, static_cast<uint32_t>(H));
  ihdr.insert(ihdr.end(), {8, 0, 0, 0, 0});  // 8 bits, greyscale, deflate, adaptive filtering, no interlace
  chunk(png, "IHDR", ihdr.data(), ihdr.size());
  if (huffman_only && level > 0) {
    // tagvio's own encoder, written straight into the IDAT chunk
    const size_t start = beginChunk(png, "IDAT");
    appendHuffmanOnlyZlib(raw.data(), raw.size(), png);
    endChunk(png, start);
  } else {
    Deflater d;
    if (deflateInit2(&d.z, level, Z_DEFLATED, 15, 8, Z_DEFAULT_STRATEGY) != Z_OK)
      throw RuntimeFailure("encodePngGray: zlib deflateInit2 failed");
    d.open = true;
    std::vector<unsigned char> idat(deflateBound(&d.z, static_cast<uLong>(raw.size())));
    d.z.next_in = raw.data();
    d.z.avail_in = static_cast<uInt>(raw.size());
    d.z.next_out = idat.data();
    d.z.avail_out = static_cast<uInt>(idat.size());
    if (deflate(&d.z, Z_FINISH) != Z_STREAM_END) throw RuntimeFailure("encodePngGray: zlib deflate failed");
    idat.resize(d.z.total_out);
    png.reserve(png.size() + idat.size() + 64);
    chunk(png, "IDAT", idat.data(), idat.size());
  }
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
