// Tonemapping of linear radiance to the range the detectors take: float 0..1 (CV_32F) or
// 8-bit 0..255 (CV_8U), both monotone in radiance within any neighbourhood.
//
// T = log(max(R, floor)) - (1 - c) * B (options in stops), where B is the log radiance averaged at low
// resolution (block means, then a wide edge-aware bilateral filter) and interpolated back. The base keeps a
// compressed share c of the large-scale range (sunlit vs shadowed regions) while the
// detail L - B (bolt head vs socket, edges) keeps its full log contrast everywhere. The
// black and white points are quantiles of T, widened by a headroom. B is smooth at the scale of base_sigma_px,
// far larger than an edge, so it adds a locally linear ramp that does not move edges.
#pragma once

#include "algorithms/preprocess/log_base.hpp"

#include <opencv2/core.hpp>

#include <cstdint>
#include <vector>

namespace sta::preprocess {

struct TonemapOptions {
  int base_block_px = 16;          // the base is computed at 1/16 resolution
  double base_sigma_px = 64.0;     // full-resolution pixels; larger than any bolt or slot
  double base_edge_stops = 2.5;    // range sigma of the base's bilateral filter (log2 units)
  double base_range_stops = 3.0;   // the base's 1..99 % range is compressed to at most this
  // Black and white points: quantiles of T widened by a headroom, so that structure just
  // beyond the quantiles is not clipped (a clipped edge profile would move the edge).
  double black_quantile = 0.001;
  double white_quantile = 0.999;
  double headroom_stops = 1.0;     // specular glints more than this above the quantile clip
  int quantile_stride = 5;         // quantiles from every 5th pixel of every 5th row
  // The best instruction set the row loops may use (simd::best_isa() caps it further): every
  // level gives the same bits (tested); the option is there for that test.
  simd::Isa max_isa = simd::Isa::kAvx512;
};

struct TonemapStats {
  double base_compression = 1.0;   // c
  double black_log2 = 0.0, white_log2 = 0.0;
};

class Tonemapper {
 public:
  explicit Tonemapper(TonemapOptions options = {});

  // radiance: CV_32F (any positive unit); floor: radiance below it is treated as the floor
  // (the noise-equivalent radiance keeps the log from amplifying noise). out_depth CV_32F
  // (0..1) or CV_8U (0..255). Buffers are reused across calls of the same size.
  TonemapStats apply(const cv::Mat& radiance, double floor, cv::Mat& out, int out_depth = CV_32F);
  // The same from the log radiance and block means the merge pass made (HdrMerger::merge with
  // a LogRadiance): the same bits as apply() on that merge's radiance and floor. Its block
  // must be options.base_block_px.
  TonemapStats apply_log(const LogRadiance& log, cv::Mat& out, int out_depth = CV_32F);

 private:
  TonemapStats finish(const cv::Mat& log, const cv::Mat& low, cv::Mat& out, int out_depth);

  TonemapOptions options_;
  cv::Mat log_, low_, low_blur_;
  std::vector<float> samples_, scratch_, col_weight_;
  std::vector<uint16_t> keys_;  // the quantiles' bin of each sample
  std::vector<int> col_start_;  // first full-resolution column of each low-resolution interval
  std::vector<int> col_x0_;     // low-resolution interval of each full-resolution column
};

}  // namespace sta::preprocess
