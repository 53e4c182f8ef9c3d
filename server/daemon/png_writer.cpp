#include "server/daemon/png_writer.hpp"

#include <libdeflate.h>
#if defined(__SSE2__)
#include <emmintrin.h>
#endif
#include <zlib.h>
#include <opencv2/core/utility.hpp>

#include <algorithm>
#include <array>
#include <cstring>
#include <queue>
#include <stdexcept>
#include <string>

namespace sta::daemon {

namespace {

void put_u32(uint8_t* p, uint32_t v) {
  p[0] = static_cast<uint8_t>(v >> 24);
  p[1] = static_cast<uint8_t>(v >> 16);
  p[2] = static_cast<uint8_t>(v >> 8);
  p[3] = static_cast<uint8_t>(v);
}

// LSB-first bit packing into a buffer sized beforehand (deflate's bit order).
class BitWriter {
 public:
  explicit BitWriter(uint8_t* out) : out_(out) {}
  // Up to 32 bits at a time; the caller keeps bits_ + len within 64 by calling flush32().
  void put(uint32_t bits, int len) {
    buf_ |= static_cast<uint64_t>(bits) << bits_;
    bits_ += len;
  }
  void flush32() {
    if (bits_ >= 32) {
      const uint32_t w = static_cast<uint32_t>(buf_);
      uint8_t b[4] = {static_cast<uint8_t>(w), static_cast<uint8_t>(w >> 8), static_cast<uint8_t>(w >> 16),
                      static_cast<uint8_t>(w >> 24)};
      std::memcpy(out_ + at_, b, 4);
      at_ += 4;
      buf_ >>= 32;
      bits_ -= 32;
    }
  }
  void put_flushed(uint32_t bits, int len) {
    put(bits, len);
    flush32();
  }
  // Pads to a byte boundary and writes out what is left.
  void align() {
    while (bits_ > 0) {
      out_[at_++] = static_cast<uint8_t>(buf_);
      buf_ >>= 8;
      bits_ = std::max(0, bits_ - 8);
    }
  }
  void put_byte(uint8_t b) { out_[at_++] = b; }  // only when aligned
  size_t size() const { return at_; }

 private:
  uint8_t* out_;
  size_t at_ = 0;
  uint64_t buf_ = 0;
  int bits_ = 0;
};

// Huffman code lengths of at most max_len bits for the symbols with a nonzero count.
// When a tree comes out deeper, the counts are halved (rounding up) and it is built again:
// flatter counts give a shallower tree, and equal counts give a balanced one.
template <size_t N>
std::array<uint8_t, N> code_lengths(std::array<uint64_t, N> freq, int max_len) {
  std::array<uint8_t, N> len{};
  std::vector<int> used;
  for (size_t s = 0; s < N; ++s)
    if (freq[s] > 0) used.push_back(static_cast<int>(s));
  if (used.size() == 1) {
    // One symbol: give a second one a code too, so that the code is complete.
    const int other = used[0] == 0 ? 1 : 0;
    freq[static_cast<size_t>(other)] = 1;
    used.push_back(other);
  }
  for (;;) {
    // Nodes 0..N-1 are symbols, the rest internal; parent links give each leaf's depth.
    std::vector<int> parent(2 * N, -1);
    using Item = std::pair<uint64_t, int>;
    std::priority_queue<Item, std::vector<Item>, std::greater<>> heap;
    for (int s : used) heap.push({freq[static_cast<size_t>(s)], s});
    int next = static_cast<int>(N);
    while (heap.size() > 1) {
      const auto a = heap.top();
      heap.pop();
      const auto b = heap.top();
      heap.pop();
      parent[static_cast<size_t>(a.second)] = next;
      parent[static_cast<size_t>(b.second)] = next;
      heap.push({a.first + b.first, next++});
    }
    int deepest = 0;
    for (int s : used) {
      int d = 0;
      for (int n = s; parent[static_cast<size_t>(n)] >= 0; n = parent[static_cast<size_t>(n)]) ++d;
      len[static_cast<size_t>(s)] = static_cast<uint8_t>(d);
      deepest = std::max(deepest, d);
    }
    if (deepest <= max_len) return len;
    for (int s : used) freq[static_cast<size_t>(s)] = (freq[static_cast<size_t>(s)] + 1) / 2;
  }
}

// Canonical codes (RFC 1951 3.2.2), bit-reversed for LSB-first packing.
template <size_t N>
std::array<uint16_t, N> canonical_codes(const std::array<uint8_t, N>& len) {
  std::array<int, 16> count{};
  for (auto l : len) ++count[l];
  count[0] = 0;
  std::array<int, 16> next{};
  for (int bits = 1, code = 0; bits < 16; ++bits) {
    code = (code + count[static_cast<size_t>(bits - 1)]) << 1;
    next[static_cast<size_t>(bits)] = code;
  }
  std::array<uint16_t, N> codes{};
  for (size_t s = 0; s < N; ++s) {
    const int l = len[s];
    if (l == 0) continue;
    const int c = next[static_cast<size_t>(l)]++;
    int r = 0;
    for (int i = 0; i < l; ++i) r |= ((c >> i) & 1) << (l - 1 - i);
    codes[s] = static_cast<uint16_t>(r);
  }
  return codes;
}

// One deflate block of `data` with a dynamic Huffman code over literals only (no LZ77
// matches), or stored blocks where that would be smaller. Huffman-only coding of the
// filtered rows compresses the camera's frames as well as zlib level 1 (0.45-0.51 of raw on
// sim frames) at about ten times its speed, which keeps the archive off the result's path.
// A non-final strip ends with an empty stored block (a sync flush), so the strips' bytes
// simply concatenate into one stream. Writes at most deflate_bound(n) bytes to `out`, returns
// how many.
size_t deflate_bound(size_t n) { return n + 5 * std::max<size_t>(1, (n + 65534) / 65535) + 32; }

size_t deflate_strip(const uint8_t* data, size_t n, bool final, uint8_t* out) {
  std::array<uint64_t, 257> freq{};
  {
    std::array<std::array<uint32_t, 256>, 4> h{};  // four tables: no store-to-load stalls
    size_t i = 0;
    for (; i + 4 <= n; i += 4) {
      ++h[0][data[i]];
      ++h[1][data[i + 1]];
      ++h[2][data[i + 2]];
      ++h[3][data[i + 3]];
    }
    for (; i < n; ++i) ++h[0][data[i]];
    for (size_t s = 0; s < 256; ++s) freq[s] = uint64_t{h[0][s]} + h[1][s] + h[2][s] + h[3][s];
  }
  freq[256] = 1;  // end of block
  const auto lit_len = code_lengths(freq, 15);
  const auto lit_code = canonical_codes(lit_len);

  // Code lengths: 257 literal/length codes, then 2 distance codes of one bit (a complete
  // code every decoder accepts; no distance is ever used).
  std::array<uint8_t, 259> lengths{};
  std::copy(lit_len.begin(), lit_len.end(), lengths.begin());
  lengths[257] = lengths[258] = 1;
  std::array<uint64_t, 19> cl_freq{};
  for (auto l : lengths) ++cl_freq[l];
  const auto cl_len = code_lengths(cl_freq, 7);
  const auto cl_code = canonical_codes(cl_len);
  static constexpr std::array<int, 19> kOrder = {16, 17, 18, 0, 8, 7, 9, 6, 10, 5, 11, 4, 12, 3, 13, 2, 14, 1, 15};
  int hclen = 19;
  while (hclen > 4 && cl_len[static_cast<size_t>(kOrder[static_cast<size_t>(hclen - 1)])] == 0) --hclen;

  uint64_t header_bits = 3 + 5 + 5 + 4 + 3 * static_cast<uint64_t>(hclen);
  for (auto l : lengths) header_bits += cl_len[l];
  uint64_t data_bits = lit_len[256];
  for (size_t s = 0; s < 256; ++s) data_bits += freq[s] * lit_len[s];
  const size_t stored_blocks = std::max<size_t>(1, (n + 65534) / 65535);
  const uint64_t stored_bytes = n + 5 * stored_blocks;
  const bool huffman = (header_bits + data_bits + 7) / 8 < stored_bytes;

  BitWriter w(out);
  if (huffman) {
    w.put_flushed(final ? 1 : 0, 1);
    w.put_flushed(2, 2);  // dynamic Huffman
    w.put_flushed(257 - 257, 5);
    w.put_flushed(2 - 1, 5);
    w.put_flushed(static_cast<uint32_t>(hclen - 4), 4);
    for (int i = 0; i < hclen; ++i) w.put_flushed(cl_len[static_cast<size_t>(kOrder[static_cast<size_t>(i)])], 3);
    for (auto l : lengths) w.put_flushed(cl_code[l], cl_len[l]);
    // Code and length in one word: one load a byte. Two symbols of at most 15 bits between
    // flushes keep the buffer within 64 bits.
    std::array<uint32_t, 256> sym{};
    for (size_t s = 0; s < 256; ++s) sym[s] = lit_code[s] | uint32_t{lit_len[s]} << 16;
    size_t i = 0;
    for (; i + 2 <= n; i += 2) {
      const uint32_t a = sym[data[i]], b = sym[data[i + 1]];
      w.put(a & 0xffff, static_cast<int>(a >> 16));
      w.put(b & 0xffff, static_cast<int>(b >> 16));
      w.flush32();
    }
    for (; i < n; ++i) w.put_flushed(lit_code[data[i]], lit_len[data[i]]);
    w.put_flushed(lit_code[256], lit_len[256]);
  } else {
    for (size_t b = 0, at = 0; b < stored_blocks; ++b) {
      const size_t len = std::min<size_t>(65535, n - at);
      w.put_flushed(final && b + 1 == stored_blocks ? 1 : 0, 1);
      w.put_flushed(0, 2);
      w.align();
      for (uint8_t byte : {static_cast<uint8_t>(len), static_cast<uint8_t>(len >> 8), static_cast<uint8_t>(~len),
                           static_cast<uint8_t>(~len >> 8)})
        w.put_byte(byte);
      for (size_t k = 0; k < len; ++k) w.put_byte(data[at + k]);
      at += len;
    }
  }
  if (!final) {
    w.put_flushed(0, 3);  // empty stored block: aligns the strip's end to a byte
    w.align();
    for (uint8_t byte : {0x00, 0x00, 0xff, 0xff}) w.put_byte(byte);
  }
  w.align();
  return w.size();
}

// Sixteen bytes at a time with SSE2, which every x86-64 CPU has: the filter pass was a fifth
// of the encoding.
void swap_bytes16(const uint8_t* in, size_t n, uint8_t* out) {
  size_t k = 0;
#if defined(__SSE2__)
  for (; k + 16 <= n; k += 16) {
    const __m128i x = _mm_loadu_si128(reinterpret_cast<const __m128i*>(in + k));
    _mm_storeu_si128(reinterpret_cast<__m128i*>(out + k), _mm_or_si128(_mm_slli_epi16(x, 8), _mm_srli_epi16(x, 8)));
  }
#endif
  for (; k + 1 < n; k += 2) {
    out[k] = in[k + 1];
    out[k + 1] = in[k];
  }
}

// out[k] = line[k] - line[k - bpp] for k in [bpp, n): PNG's Sub filter.
void sub_filter(const uint8_t* line, size_t n, size_t bpp, uint8_t* out) {
  size_t k = bpp;
#if defined(__SSE2__)
  for (; k + 16 <= n; k += 16) {
    const __m128i a = _mm_loadu_si128(reinterpret_cast<const __m128i*>(line + k));
    const __m128i b = _mm_loadu_si128(reinterpret_cast<const __m128i*>(line + k - bpp));
    _mm_storeu_si128(reinterpret_cast<__m128i*>(out + k), _mm_sub_epi8(a, b));
  }
#endif
  for (; k < n; ++k) out[k] = static_cast<uint8_t>(line[k] - line[k - bpp]);
}

// Filtered scanlines of rows [r0, r1): a filter byte (1 = Sub), then each byte less the one
// a pixel before, samples big-endian and RGB as PNG wants them.
void filter_rows(const cv::Mat& image, int r0, int r1, std::vector<uint8_t>& raw) {
  const int type = image.type();
  const size_t bpp = image.elemSize();
  const size_t row = static_cast<size_t>(image.cols) * bpp;
  raw.resize(static_cast<size_t>(r1 - r0) * (row + 1));
  std::vector<uint8_t> line(row);
  for (int r = r0; r < r1; ++r) {
    const uint8_t* in = image.ptr<uint8_t>(r);
    const uint8_t* samples = line.data();
    if (type == CV_16UC1) {
      swap_bytes16(in, row, line.data());
    } else if (type == CV_8UC3) {
      for (size_t k = 0; k < row; k += 3) {
        line[k] = in[k + 2];
        line[k + 1] = in[k + 1];
        line[k + 2] = in[k];
      }
    } else {
      samples = in;
    }
    uint8_t* o = raw.data() + static_cast<size_t>(r - r0) * (row + 1);
    o[0] = 1;
    std::memcpy(o + 1, samples, bpp);
    sub_filter(samples, row, bpp, o + 1);
  }
}

}  // namespace

namespace {

// The PNG of `image` (CV_16UC1, CV_8UC1 or CV_8UC3); with `palette_rgb` (3 bytes an entry)
// a CV_8UC1 image holds palette indices.
std::vector<uint8_t> encode(const cv::Mat& image, const std::vector<uint8_t>* palette_rgb) {
  const int type = image.type();
  // Strips of about 1 MB, filtered and coded in the cache and side by side on the cores,
  // each into its own slot of one buffer, then moved together.
  const size_t row_bytes = static_cast<size_t>(image.cols) * image.elemSize() + 1;
  const int rows_per_strip = static_cast<int>(std::max<size_t>(1, (size_t{1} << 20) / row_bytes));
  const int strips = (image.rows + rows_per_strip - 1) / rows_per_strip;
  const size_t slot = deflate_bound(static_cast<size_t>(rows_per_strip) * row_bytes);
  // Signature, IHDR, PLTE when indexed, IDAT length and type, zlib header.
  const size_t plte = palette_rgb ? 12 + palette_rgb->size() : 0;
  const size_t head = 8 + 25 + plte + 8 + 2;
  std::vector<uint8_t> out(head + slot * static_cast<size_t>(strips) + 4 + 4 + 12);
  std::vector<size_t> coded(static_cast<size_t>(strips));
  std::vector<uint32_t> adler(static_cast<size_t>(strips));
  std::vector<size_t> raw_size(static_cast<size_t>(strips));
  cv::parallel_for_(cv::Range(0, strips), [&](const cv::Range& range) {
    thread_local std::vector<uint8_t> raw;  // reused: fresh pages cost more than the coding
    for (int s = range.start; s < range.end; ++s) {
      const auto k = static_cast<size_t>(s);
      filter_rows(image, s * rows_per_strip, std::min(image.rows, (s + 1) * rows_per_strip), raw);
      raw_size[k] = raw.size();
      adler[k] = libdeflate_adler32(1, raw.data(), raw.size());
      coded[k] = deflate_strip(raw.data(), raw.size(), s + 1 == strips, out.data() + head + k * slot);
    }
  });
  size_t at = head;
  uint32_t a = adler[0];
  for (size_t k = 0; k < coded.size(); ++k) {
    std::memmove(out.data() + at, out.data() + head + k * slot, coded[k]);
    at += coded[k];
    if (k > 0) a = static_cast<uint32_t>(adler32_combine(a, adler[k], static_cast<z_off_t>(raw_size[k])));
  }
  put_u32(out.data() + at, a);  // zlib trailer: Adler-32 of the filtered rows
  at += 4;

  // Signature, IHDR, PLTE, then the IDAT chunk around the zlib stream, its CRC, and IEND.
  static constexpr uint8_t kSignature[8] = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1a, '\n'};
  std::memcpy(out.data(), kSignature, 8);
  uint8_t* ihdr = out.data() + 8;
  put_u32(ihdr, 13);
  std::memcpy(ihdr + 4, "IHDR", 4);
  put_u32(ihdr + 8, static_cast<uint32_t>(image.cols));
  put_u32(ihdr + 12, static_cast<uint32_t>(image.rows));
  ihdr[16] = type == CV_16UC1 ? 16 : 8;                             // bit depth
  ihdr[17] = palette_rgb ? 3 : type == CV_8UC3 ? 2 : 0;             // colour type: indexed, RGB or gray
  ihdr[18] = ihdr[19] = ihdr[20] = 0;                               // deflate, adaptive filtering, no interlace
  put_u32(ihdr + 21, libdeflate_crc32(0, ihdr + 4, 17));
  if (palette_rgb) {
    uint8_t* p = out.data() + 33;
    put_u32(p, static_cast<uint32_t>(palette_rgb->size()));
    std::memcpy(p + 4, "PLTE", 4);
    std::memcpy(p + 8, palette_rgb->data(), palette_rgb->size());
    put_u32(p + 8 + palette_rgb->size(), libdeflate_crc32(0, p + 4, 4 + palette_rgb->size()));
  }
  uint8_t* idat = out.data() + 33 + plte;
  put_u32(idat, static_cast<uint32_t>(at - (head - 2)));
  std::memcpy(idat + 4, "IDAT", 4);
  idat[8] = 0x78;  // deflate, 32 KiB window
  idat[9] = 0x01;  // no dictionary; (0x7801 % 31 == 0)
  put_u32(out.data() + at, libdeflate_crc32(0, idat + 4, at - (head - 6)));
  at += 4;
  static constexpr uint8_t kIend[12] = {0, 0, 0, 0, 'I', 'E', 'N', 'D', 0xae, 0x42, 0x60, 0x82};
  std::memcpy(out.data() + at, kIend, 12);
  out.resize(at + 12);
  return out;
}

void check_input(const cv::Mat& image, const char* who, std::initializer_list<int> types, const char* expected) {
  if (std::find(types.begin(), types.end(), image.type()) == types.end())
    throw std::invalid_argument(std::string(who) + ": expected " + expected + ", got type " + std::to_string(image.type()));
  if (image.empty()) throw std::invalid_argument(std::string(who) + ": empty image");
}

}  // namespace

std::vector<uint8_t> encode_png(const cv::Mat& image) {
  check_input(image, "encode_png", {CV_16UC1, CV_8UC1, CV_8UC3}, "CV_16UC1, CV_8UC1 or CV_8UC3");
  return encode(image, nullptr);
}

std::vector<uint8_t> encode_overlay_png(const cv::Mat& bgr) {
  check_input(bgr, "encode_overlay_png", {CV_8UC3}, "CV_8UC3");
  // The colours that are not gray, in order of first appearance (an overlay draws a few).
  std::vector<cv::Vec3b> colours;
  const auto colour_index = [&](const cv::Vec3b& c) -> int {
    for (size_t i = 0; i < colours.size(); ++i)
      if (colours[i] == c) return static_cast<int>(i);
    return -1;
  };
  constexpr size_t kMaxColours = 16;  // beyond this the overlay is written as RGB
  for (int r = 0; r < bgr.rows && colours.size() <= kMaxColours; ++r) {
    const auto* p = bgr.ptr<cv::Vec3b>(r);
    for (int c = 0; c < bgr.cols; ++c)
      if ((p[c][0] != p[c][1] || p[c][1] != p[c][2]) && colour_index(p[c]) < 0) {
        colours.push_back(p[c]);
        if (colours.size() > kMaxColours) break;
      }
  }
  if (colours.size() > kMaxColours) return encode(bgr, nullptr);
  // Palette: `levels` grays from black to white, then the colours.
  const int levels = 256 - static_cast<int>(colours.size());
  std::vector<uint8_t> palette;
  for (int g = 0; g < levels; ++g) {
    const auto v = static_cast<uint8_t>((g * 255 + (levels - 1) / 2) / (levels - 1));
    palette.insert(palette.end(), {v, v, v});
  }
  for (const auto& c : colours) palette.insert(palette.end(), {c[2], c[1], c[0]});
  std::array<uint8_t, 256> gray_index{};
  for (int v = 0; v < 256; ++v) gray_index[static_cast<size_t>(v)] = static_cast<uint8_t>((v * (levels - 1) + 127) / 255);
  cv::Mat index(bgr.size(), CV_8UC1);
  cv::parallel_for_(cv::Range(0, bgr.rows), [&](const cv::Range& rows) {
    for (int r = rows.start; r < rows.end; ++r) {
      const auto* p = bgr.ptr<cv::Vec3b>(r);
      uint8_t* q = index.ptr<uint8_t>(r);
      for (int c = 0; c < bgr.cols; ++c)
        q[c] = p[c][0] == p[c][1] && p[c][1] == p[c][2] ? gray_index[p[c][0]]
                                                         : static_cast<uint8_t>(levels + colour_index(p[c]));
    }
  });
  return encode(index, &palette);
}

}  // namespace sta::daemon
