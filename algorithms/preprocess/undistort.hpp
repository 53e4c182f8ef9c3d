// Distortion correction: an undistorted image with the SAME intrinsics (fx, fy, cx, cy)
// and no distortion, so that a pixel of it equals sta::undistort_pixel of the distorted
// pixel. The remap table is built once per camera model, in OpenCV's fixed-point form
// (source pixel + 1/32 px fraction). On a CPU with AVX2, 8-bit images (what the detectors
// take) are remapped here with OpenCV's bilinear weights and rounding: the output equals
// cv::remap's bit for bit. The map is smooth, so eight neighbouring output pixels read from
// a 16-pixel window of one or two source row pairs: the table stores per block of 8 outputs
// the window's corner and per pixel 2 bytes (offset in the window, fraction), 2.5 bytes per
// pixel instead of OpenCV's 6, and the loop picks the source pixels from the window by byte
// shuffles instead of gathers, two neighbouring window blocks (16 outputs, 16-bit lanes) per
// AVX2 step and four per AVX-512 step (a pair table holds both windows' offsets). Blocks the
// window does not hold, or that touch the border, are done pixel by pixel. Other depths and
// CPUs go through cv::remap.
#pragma once

#include "algorithms/model/icd_types.hpp"

#include <opencv2/core.hpp>

#include <cstdint>
#include <vector>

namespace sta::preprocess {

class Undistorter {
 public:
  explicit Undistorter(const CameraModel& camera);

  // in: the camera's size, any depth OpenCV remaps (CV_8U, CV_16U, CV_32F); outside the
  // distorted image the output is 0. out is reused. Rows are split over OpenCV's thread pool.
  void apply(const cv::Mat& in, cv::Mat& out) const;
  [[nodiscard]] cv::Size size() const { return size_; }

  // How the 8-output blocks of the compact table are remapped (the tests check each occurs).
  struct BlockCounts {
    int64_t window = 0;       // vector path, one source row pair
    int64_t window_rows = 0;  // vector path, the next row pair for some pixels
    int64_t border = 0;       // pixel by pixel with border checks (the image's edge)
    int64_t raw = 0;          // pixel by pixel from the full table (the window does not hold them)
  };
  [[nodiscard]] BlockCounts block_counts() const;

  // One 8-output block of the compact table: the source window's top-left pixel and how the
  // block is done (Kind). Each pixel's code: bits 0-3 x offset in the window, bit 4 the next
  // row pair, bits 5-14 OpenCV's fraction index (32 * y fraction + x fraction).
  enum class Kind : uint8_t { kWindow, kWindowRows, kBorder, kRaw };
  struct Block {
    int16_t sx0 = 0, sy0 = 0;
    Kind kind = Kind::kRaw;
  };
  // Blocks 2i and 2i + 1 of a row when both are window blocks: a = offset of A's window in a
  // continuous image | kRowsA / kRowsB (that block reads the next row pair), b = B's offset.
  // kSingle: not both window blocks, each is done by its kind.
  struct Pair {
    static constexpr uint32_t kSingle = 1u << 31, kRowsA = 1u << 30, kRowsB = 1u << 29, kOffset = kRowsB - 1;
    uint32_t a = kSingle, b = 0;
  };

 private:
  cv::Size size_;
  cv::Mat map_xy_;   // CV_16SC2 integer source positions
  cv::Mat map_frac_; // CV_16UC1 interpolation table index: 32 * y fraction + x fraction
  int blocks_per_row_ = 0;
  std::vector<Block> blocks_;   // blocks_per_row_ per output row
  std::vector<uint16_t> codes_; // 8 per block
  std::vector<Pair> pairs_;     // blocks_per_row_ / 2 per output row
};

}  // namespace sta::preprocess
