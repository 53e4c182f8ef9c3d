#include "server/daemon/png_writer.hpp"

#include <libdeflate.h>

#include <array>
#include <cstring>
#include <memory>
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

// length, type, data, CRC-32 of type and data.
void put_chunk(std::vector<uint8_t>& out, const char type[4], const uint8_t* data, size_t n) {
  const size_t at = out.size();
  out.resize(at + 12 + n);
  uint8_t* p = out.data() + at;
  put_u32(p, static_cast<uint32_t>(n));
  std::memcpy(p + 4, type, 4);
  if (n > 0) std::memcpy(p + 8, data, n);
  put_u32(p + 8 + n, libdeflate_crc32(0, p + 4, n + 4));
}

}  // namespace

std::vector<uint8_t> encode_png(const cv::Mat& image) {
  const int type = image.type();
  if (type != CV_16UC1 && type != CV_8UC1 && type != CV_8UC3)
    throw std::invalid_argument("encode_png: expected CV_16UC1, CV_8UC1 or CV_8UC3, got type " + std::to_string(type));
  if (image.empty()) throw std::invalid_argument("encode_png: empty image");
  const size_t bpp = image.elemSize();  // bytes per pixel
  const size_t row = static_cast<size_t>(image.cols) * bpp;
  // Filtered scanlines: a filter byte (1 = Sub), then each byte less the one a pixel before,
  // samples big-endian and RGB as PNG wants them.
  std::vector<uint8_t> raw(static_cast<size_t>(image.rows) * (row + 1));
  std::vector<uint8_t> line(row);
  for (int r = 0; r < image.rows; ++r) {
    const uint8_t* in = image.ptr<uint8_t>(r);
    if (type == CV_16UC1) {
      for (size_t k = 0; k < row; k += 2) {
        line[k] = in[k + 1];
        line[k + 1] = in[k];
      }
    } else if (type == CV_8UC3) {
      for (size_t k = 0; k < row; k += 3) {
        line[k] = in[k + 2];
        line[k + 1] = in[k + 1];
        line[k + 2] = in[k];
      }
    } else {
      std::copy(in, in + row, line.begin());
    }
    uint8_t* o = raw.data() + static_cast<size_t>(r) * (row + 1);
    o[0] = 1;
    for (size_t k = 0; k < bpp; ++k) o[1 + k] = line[k];
    for (size_t k = bpp; k < row; ++k) o[1 + k] = static_cast<uint8_t>(line[k] - line[k - bpp]);
  }
  // Level 1: what cv::imencode uses by default (Z_BEST_SPEED).
  const std::unique_ptr<libdeflate_compressor, decltype(&libdeflate_free_compressor)> c(libdeflate_alloc_compressor(1),
                                                                                      &libdeflate_free_compressor);
  if (!c) throw std::runtime_error("encode_png: cannot allocate a compressor");
  std::vector<uint8_t> z(libdeflate_zlib_compress_bound(c.get(), raw.size()));
  const size_t zn = libdeflate_zlib_compress(c.get(), raw.data(), raw.size(), z.data(), z.size());
  if (zn == 0) throw std::runtime_error("encode_png: compression failed");

  std::vector<uint8_t> out = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1a, '\n'};
  out.reserve(zn + 64);
  std::array<uint8_t, 13> ihdr{};
  put_u32(ihdr.data(), static_cast<uint32_t>(image.cols));
  put_u32(ihdr.data() + 4, static_cast<uint32_t>(image.rows));
  ihdr[8] = type == CV_16UC1 ? 16 : 8;  // bit depth
  ihdr[9] = type == CV_8UC3 ? 2 : 0;    // colour type: RGB or gray; then deflate, adaptive filtering, no interlace
  put_chunk(out, "IHDR", ihdr.data(), ihdr.size());
  put_chunk(out, "IDAT", z.data(), zn);
  put_chunk(out, "IEND", nullptr, 0);
  return out;
}

}  // namespace sta::daemon
