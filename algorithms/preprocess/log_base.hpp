// The tonemap's first stage, shared by the tonemapper and the fused merge pass: the log
// radiance ln(max(R, floor)) per pixel and its means over block x block tiles (the base at
// low resolution; tiles at the right and bottom edges average the pixels they hold). Both
// callers use these bodies in the same order (per band of `block` rows: columns summed row
// by row, then each tile's columns left to right), so the merge's fused output and the
// tonemapper's own pass give the same bits.
#pragma once

#include "algorithms/common/cpu_dispatch.hpp"
#include "algorithms/common/fast_log.hpp"

#include <opencv2/core.hpp>

#include <algorithm>
#include <vector>

namespace sta::preprocess {

// The log radiance and its block means, as the merge pass can hand them to the tonemapper.
struct LogRadiance {
  cv::Mat log;         // CV_32F ln(max(R, floor))
  cv::Mat block_mean;  // CV_32F ceil(h / block) x ceil(w / block)
  int block = 16;
  double floor = 0.0;  // e-/s
};

// ln(max(in, floor)) for floor > 0 (NaN -> floor), vectorised in the caller's ISA, with the
// short polynomial (fast_log.hpp, kLogPolyShort: within 1.4e-6 of ln, ample for a tonemap;
// merge_kernel.inc uses the same one).
STA_SIMD_INLINE void log_floor_span(const float* in, float floor, int n, float* out) {
  for (int x = 0; x < n; ++x) out[x] = simd::log_positive_with<simd::kLogPolyShort>(in[x] > floor ? in[x] : floor);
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
