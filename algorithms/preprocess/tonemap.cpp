#include "algorithms/preprocess/tonemap.hpp"

#include "algorithms/preprocess/log_base.hpp"
#include "algorithms/preprocess/sensor_model.hpp"
#include "algorithms/common/cpu_dispatch.hpp"
#include "algorithms/common/fast_log.hpp"

#include <opencv2/core/utility.hpp>
#include <opencv2/imgproc.hpp>

#if STA_SIMD_X86
#include <immintrin.h>
#endif

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <string>

namespace sta::preprocess {

namespace {
// Rows per parallel stripe: fine enough to balance two to sixteen threads.
constexpr int kRowsPerStripe = 32;

float quantile(std::vector<float>& v, double q) {
  const auto k = static_cast<size_t>(std::clamp(q, 0.0, 1.0) * static_cast<double>(v.size() - 1));
  std::nth_element(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(k), v.end());
  return v[k];
}

// The base at full resolution, row by row: keep * B bilinearly upsampled from low_blur.
struct BaseGrid {
  const cv::Mat* low_blur;
  const int* col_start;  // lw + 1 entries
  const int* col_x0;
  const float* col_weight;
  int lw, lh;
  double sy;
  float keep;

  // keep * B of row y at the low-resolution columns, into bl (lw + 1 entries).
  void low_row(int y, float* bl) const {
    const double ly = std::clamp((y + 0.5) / sy - 0.5, 0.0, lh - 1.0);
    const int y0 = std::min(static_cast<int>(ly), std::max(lh - 2, 0));
    const int y1 = std::min(y0 + 1, lh - 1);
    const float fy = static_cast<float>(ly - y0);
    const float* r0 = low_blur->ptr<float>(y0);
    const float* r1 = low_blur->ptr<float>(y1);
    for (int i = 0; i < lw; ++i) bl[i] = keep * ((1.0f - fy) * r0[i] + fy * r1[i]);
    bl[lw] = bl[lw - 1];  // x0 + 1 stays in range when lw == 1
  }
};

// One band of `rows` rows from y0: log rows and their block means (log_base.hpp), in the
// caller's ISA.
STA_SIMD_INLINE void log_band_body(const cv::Mat& radiance, float floor, int y0, int rows, int block, cv::Mat& log,
                                   float* colsum, float* block_mean) {
  const int w = radiance.cols;
  for (int y = y0; y < y0 + rows; ++y) {
    log_floor_span(radiance.ptr<float>(y), floor, w, log.ptr<float>(y));
    column_sum_span(log.ptr<float>(y), w, y == y0, colsum);
  }
  block_means_of_band(colsum, w, block, rows, block_mean);
}
void log_band_sse2(const cv::Mat& r, float f, int y0, int n, int b, cv::Mat& l, float* c, float* m) {
  log_band_body(r, f, y0, n, b, l, c, m);
}
STA_TARGET_AVX2 void log_band_avx2(const cv::Mat& r, float f, int y0, int n, int b, cv::Mat& l, float* c, float* m) {
  log_band_body(r, f, y0, n, b, l, c, m);
}

// (t - lo) * scale rounded to the nearest integer (ties to even, as cvRound) and saturated to
// 0..255. Adding and subtracting 1.5 * 2^23 rounds a float in that range in the current
// (nearest) mode with plain arithmetic, so the loop vectorises on every x86-64.
STA_SIMD_INLINE void to_u8_body(const float* t, float lo, float scale, int w, uint8_t* out) {
  constexpr float kRound = 12582912.0f;
  for (int x = 0; x < w; ++x) {
    const float v = std::min(std::max((t[x] - lo) * scale, 0.0f), 255.0f);
    out[x] = static_cast<uint8_t>(static_cast<int>((v + kRound) - kRound));
  }
}
void to_u8_sse2(const float* t, float lo, float scale, int w, uint8_t* out) { to_u8_body(t, lo, scale, w, out); }
#if STA_SIMD_X86
// The same operations as to_u8_body, 32 pixels per step: the compiler's own narrowing of
// to_u8_body took about 28 instructions per 8 pixels, this takes 9. The rounded value is an
// exact integer in 0..255, so truncation and the saturating packs keep it unchanged.
STA_TARGET_AVX2 inline __m256i u8_level_avx2(const float* p, __m256 lo, __m256 scale) {
  const __m256 v = _mm256_min_ps(_mm256_max_ps(_mm256_mul_ps(_mm256_sub_ps(_mm256_loadu_ps(p), lo), scale), _mm256_setzero_ps()),
                                 _mm256_set1_ps(255.0f));
  const __m256 round = _mm256_set1_ps(12582912.0f);
  return _mm256_cvttps_epi32(_mm256_sub_ps(_mm256_add_ps(v, round), round));
}
STA_TARGET_AVX2 void to_u8_avx2(const float* t, float lo, float scale, int w, uint8_t* out) {
  const __m256 vlo = _mm256_set1_ps(lo), vs = _mm256_set1_ps(scale);
  int x = 0;
  for (; x + 32 <= w; x += 32) {
    // packs work per 128-bit lane; the permutation puts the 4-pixel groups back in order.
    const __m256i a = _mm256_packs_epi32(u8_level_avx2(t + x, vlo, vs), u8_level_avx2(t + x + 8, vlo, vs));
    const __m256i b = _mm256_packs_epi32(u8_level_avx2(t + x + 16, vlo, vs), u8_level_avx2(t + x + 24, vlo, vs));
    const __m256i bytes = _mm256_permutevar8x32_epi32(_mm256_packus_epi16(a, b), _mm256_setr_epi32(0, 4, 1, 5, 2, 6, 3, 7));
    _mm256_storeu_si256(reinterpret_cast<__m256i*>(out + x), bytes);
  }
  to_u8_body(t + x, lo, scale, w - x, out + x);
}
#else
void to_u8_avx2(const float* t, float lo, float scale, int w, uint8_t* out) { to_u8_body(t, lo, scale, w, out); }
#endif

// T = log - keep * B for row y into t; the same body for the x86-64 baseline and AVX2.
STA_SIMD_INLINE void t_row_body(const BaseGrid& g, const float* l, int y, float* bl, float* t) {
  g.low_row(y, bl);
  const float* cw = g.col_weight;
  for (int i = 0; i < g.lw; ++i) {
    const float a = bl[i], d = bl[i + 1] - bl[i];
    for (int x = g.col_start[i]; x < g.col_start[i + 1]; ++x) t[x] = l[x] - (a + d * cw[x]);
  }
}
void t_rows_sse2(const BaseGrid& g, const float* l, int y, float* bl, float* t) { t_row_body(g, l, y, bl, t); }
#if STA_SIMD_X86
// The same operations as t_row_body, 8 pixels per step within each low-resolution interval
// (16 pixels at the default block): GCC's own vectorisation of the interval loop spent about
// 4 instructions per pixel on alias checks, peeling and the remainder, this about 1.
STA_TARGET_AVX2 void t_rows_avx2(const BaseGrid& g, const float* l, int y, float* bl, float* t) {
  g.low_row(y, bl);
  const float* cw = g.col_weight;
  for (int i = 0; i < g.lw; ++i) {
    const float a = bl[i], d = bl[i + 1] - bl[i];
    const __m256 va = _mm256_set1_ps(a), vd = _mm256_set1_ps(d);
    int x = g.col_start[i];
    const int end = g.col_start[i + 1];
    for (; x + 8 <= end; x += 8)
      _mm256_storeu_ps(t + x, _mm256_sub_ps(_mm256_loadu_ps(l + x), _mm256_add_ps(va, _mm256_mul_ps(vd, _mm256_loadu_ps(cw + x)))));
    for (; x < end; ++x) t[x] = l[x] - (a + d * cw[x]);
  }
}
#else
void t_rows_avx2(const BaseGrid& g, const float* l, int y, float* bl, float* t) { t_row_body(g, l, y, bl, t); }
#endif
}  // namespace

Tonemapper::Tonemapper(TonemapOptions options) : options_(options) {
  if (options_.base_block_px < 1) throw PreprocessError("tonemap option base_block_px must be >= 1");
  if (!(options_.base_sigma_px > 0)) throw PreprocessError("tonemap option base_sigma_px must be > 0");
  if (!(options_.base_range_stops > 0)) throw PreprocessError("tonemap option base_range_stops must be > 0");
  if (!(options_.black_quantile >= 0 && options_.black_quantile < options_.white_quantile &&
        options_.white_quantile <= 1))
    throw PreprocessError("tonemap options need 0 <= black_quantile < white_quantile <= 1");
  if (!(options_.base_edge_stops > 0)) throw PreprocessError("tonemap option base_edge_stops must be > 0");
  if (!(options_.headroom_stops >= 0)) throw PreprocessError("tonemap option headroom_stops must be >= 0");
  if (options_.quantile_stride < 1) throw PreprocessError("tonemap option quantile_stride must be >= 1");
}

TonemapStats Tonemapper::apply(const cv::Mat& radiance, double floor, cv::Mat& out, int out_depth) {
  if (radiance.empty() || radiance.type() != CV_32FC1)
    throw PreprocessError("tonemap input must be a non-empty CV_32F radiance image");
  if (out_depth != CV_32F && out_depth != CV_8U) throw PreprocessError("tonemap output depth must be CV_32F or CV_8U");
  if (!(floor > 0 && std::isfinite(floor))) throw PreprocessError("tonemap radiance floor must be > 0");
  const int w = radiance.cols, h = radiance.rows;

  // 1. log radiance (natural log inside; the options are in stops = log2 units) and its block
  // means, the base at low resolution, in one pass: each band of `b` rows is logged and summed
  // column-wise while it is still in cache (cv::resize INTER_AREA read the whole log image
  // back). Bands over OpenCV's thread pool; a band's sums are its own, so any split gives the
  // same bits. The merge pass can do this itself (HdrMerger::merge with a LogRadiance).
  const int b = options_.base_block_px;
  const int lw = (w + b - 1) / b, lh = (h + b - 1) / b;
  log_.create(h, w, CV_32F);
  low_.create(lh, lw, CV_32F);
  const auto log_band = simd::avx2_available() ? log_band_avx2 : log_band_sse2;
  cv::parallel_for_(cv::Range(0, lh), [&](const cv::Range& r) {
    std::vector<float> colsum(static_cast<size_t>(w));
    for (int by = r.start; by < r.end; ++by)
      log_band(radiance, static_cast<float>(floor), by * b, std::min(h, by * b + b) - by * b, b, log_, colsum.data(),
               low_.ptr<float>(by));
  }, std::max(1, lh / 2));
  return finish(log_, low_, out, out_depth);
}

TonemapStats Tonemapper::apply_log(const LogRadiance& log, cv::Mat& out, int out_depth) {
  if (out_depth != CV_32F && out_depth != CV_8U) throw PreprocessError("tonemap output depth must be CV_32F or CV_8U");
  if (log.log.empty() || log.log.type() != CV_32FC1) throw PreprocessError("tonemap log radiance must be a non-empty CV_32F image");
  const int b = options_.base_block_px;
  if (log.block != b)
    throw PreprocessError("log radiance has block means over " + std::to_string(log.block) + " px but the tonemap's base_block_px is " +
                          std::to_string(b));
  const cv::Size low((log.log.cols + b - 1) / b, (log.log.rows + b - 1) / b);
  if (log.block_mean.type() != CV_32FC1 || log.block_mean.size() != low)
    throw PreprocessError("log radiance block means must be CV_32F of " + std::to_string(low.width) + "x" +
                          std::to_string(low.height));
  return finish(log.log, log.block_mean, out, out_depth);
}

TonemapStats Tonemapper::finish(const cv::Mat& log, const cv::Mat& low, cv::Mat& out, int out_depth) {
  const int w = log.cols, h = log.rows;
  const int b = options_.base_block_px;
  const int lw = low.cols, lh = low.rows;
  constexpr double kLn2 = 0.69314718055994531;

  // 2. the base: edge-aware at low resolution: a shadow boundary (many stops) stays a step in the base
  // instead of leaking a ramp tens of pixels into the regions on either side, where a ramp
  // would tilt the edges of bolts near it.
  const double sigma_low = options_.base_sigma_px / b;
  cv::bilateralFilter(low, low_blur_, -1, options_.base_edge_stops * kLn2, sigma_low, cv::BORDER_REPLICATE);

  TonemapStats st;
  samples_.assign(low_blur_.begin<float>(), low_blur_.end<float>());
  const double base_range = (quantile(samples_, 0.99) - quantile(samples_, 0.01)) / kLn2;
  st.base_compression = base_range > options_.base_range_stops ? options_.base_range_stops / base_range : 1.0;
  const float keep = static_cast<float>(1.0 - st.base_compression);  // share of B removed

  // Bilinear upsampling (pixel centres aligned, as cv::resize INTER_LINEAR): columns are
  // grouped by their left low-resolution neighbour so the inner loops are contiguous.
  const double sx = static_cast<double>(w) / lw, sy = static_cast<double>(h) / lh;
  col_weight_.resize(w);
  col_x0_.resize(w);
  col_start_.assign(static_cast<size_t>(lw) + 1, w);
  for (int x = w - 1; x >= 0; --x) {
    const double lx = std::clamp((x + 0.5) / sx - 0.5, 0.0, lw - 1.0);
    const int x0 = std::min(static_cast<int>(lx), std::max(lw - 2, 0));
    col_start_[x0] = x;
    col_x0_[x] = x0;
    col_weight_[x] = lw > 1 ? static_cast<float>(lx - x0) : 0.0f;
  }
  for (int i = lw - 1; i >= 0; --i) col_start_[i] = std::min(col_start_[i], col_start_[i + 1]);
  BaseGrid grid{&low_blur_, col_start_.data(), col_x0_.data(), col_weight_.data(), lw, lh, sy, keep};

  // 3. black and white points from a subsample of T (only the sampled pixels are computed,
  // by the same arithmetic as the full rows below).
  samples_.clear();
  const int stride = options_.quantile_stride;
  std::vector<float> bl(static_cast<size_t>(lw) + 1);
  for (int y = 0; y < h; y += stride) {
    grid.low_row(y, bl.data());
    const float* l = log.ptr<float>(y);
    const float* cw = col_weight_.data();
    for (int x = 0; x < w; x += stride) {
      const int i = col_x0_[x];
      samples_.push_back(l[x] - (bl[i] + (bl[i + 1] - bl[i]) * cw[x]));
    }
  }
  const float headroom = static_cast<float>(options_.headroom_stops * kLn2);
  const float lo = quantile(samples_, options_.black_quantile) - headroom;
  float hi = quantile(samples_, options_.white_quantile) + headroom;
  if (hi <= lo) hi = lo + 1.0f;  // a uniform scene: any scale will do
  st.black_log2 = lo / kLn2;
  st.white_log2 = hi / kLn2;

  // 4. map T to the output range, in stripes of rows.
  const double stripes = std::max(1, h / kRowsPerStripe);
  out.create(h, w, out_depth);
  const double top = out_depth == CV_8U ? 255.0 : 1.0;
  const double scale = top / (hi - lo);
  const auto t_rows = simd::avx2_available() ? t_rows_avx2 : t_rows_sse2;
  const auto to_u8 = simd::avx2_available() ? to_u8_avx2 : to_u8_sse2;
  cv::parallel_for_(cv::Range(0, h), [&](const cv::Range& r) {
    std::vector<float> low_row(static_cast<size_t>(lw) + 1), t(static_cast<size_t>(w));
    for (int y = r.start; y < r.end; ++y) {
      t_rows(grid, log.ptr<float>(y), y, low_row.data(), t.data());
      if (out_depth == CV_8U) {
        to_u8(t.data(), lo, static_cast<float>(scale), w, out.ptr<uint8_t>(y));
      } else {
        float* o = out.ptr<float>(y);
        const float fs = static_cast<float>(scale), flo = lo;
        for (int x = 0; x < w; ++x) o[x] = std::min(std::max((t[static_cast<size_t>(x)] - flo) * fs, 0.0f), 1.0f);
      }
    }
  }, stripes);
  return st;
}

}  // namespace sta::preprocess
