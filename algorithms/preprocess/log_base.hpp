// The tonemap's first stage, shared by the tonemapper and the fused merge pass: the log
// radiance ln(max(R, floor)) per pixel and its means over block x block tiles (the base at
// low resolution; tiles at the right and bottom edges average the pixels they hold). Both
// callers use these bodies in the same order (per band of `block` rows: columns summed row
// by row, then each tile's columns left to right), so the merge's fused block means and the
// tonemapper's own pass give the same bits. The log image itself is not stored: the
// tonemap's last pass takes it again from the radiance (20 MB less written and read per
// 5 Mpx bracket; the log costs less than that memory traffic).
#pragma once

#include "algorithms/common/cpu_dispatch.hpp"
#include "algorithms/common/fast_log.hpp"

#include <opencv2/core.hpp>

#include <algorithm>
#include <vector>

namespace sta::preprocess {

// The block means of the log radiance, as the merge pass can hand them to the tonemapper.
struct LogRadiance {
  cv::Mat block_mean;  // CV_32F ceil(h / block) x ceil(w / block)
  int block = 16;
  double floor = 0.0;  // e-/s
};

// ln(max(v, floor)) for floor > 0 (NaN -> floor).
STA_SIMD_INLINE float log_floor(float v, float floor) { return simd::log_positive(v > floor ? v : floor); }

// log_floor of a span, vectorised in the caller's ISA.
STA_SIMD_INLINE void log_floor_span(const float* in, float floor, int n, float* out) {
  for (int x = 0; x < n; ++x) out[x] = log_floor(in[x], floor);
}

// Column sums of a band: the first row of the band copies, the others add.
STA_SIMD_INLINE void column_sum_span(const float* row, int n, bool first, float* acc) {
  if (first)
    for (int x = 0; x < n; ++x) acc[x] = row[x];
  else
    for (int x = 0; x < n; ++x) acc[x] += row[x];
}

// Tile means of one band of `rows` rows from its column sums (w entries).
inline void block_means_of_band(const float* colsum, int w, int block, int rows, float* out) {
  const int lw = (w + block - 1) / block;
  for (int bx = 0; bx < lw; ++bx) {
    const int x0 = bx * block, x1 = std::min(w, x0 + block);
    float sum = 0.0f;
    for (int x = x0; x < x1; ++x) sum += colsum[x];
    out[bx] = sum / static_cast<float>((x1 - x0) * rows);
  }
}

}  // namespace sta::preprocess
