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
#include <array>
#include <bit>
#include <cmath>
#include <cstdint>
#include <string>

namespace sta::preprocess {

namespace {
// Rows per parallel stripe: fine enough to balance two to sixteen threads.
constexpr int kRowsPerStripe = 32;

// The order statistics std::nth_element would put at index q (v.size() - 1) for q = qa and
// q = qb: one histogram of the top 12 bits of order-preserving integer keys, then
// nth_element only within the bin that holds each. The same values (an order statistic is
// unique) for about half the instructions of two nth_element calls over the 200 000
// samples. v is left unchanged.
std::pair<float, float> quantiles(const std::vector<float>& v, double qa, double qb, std::vector<float>& scratch,
                                  std::vector<uint16_t>& keys) {
  const auto index = [&](double q) { return static_cast<size_t>(std::clamp(q, 0.0, 1.0) * static_cast<double>(v.size() - 1)); };
  constexpr int kBits = 12;
  // Negative floats: all bits flipped; positive: the sign bit set. Unsigned order = float order.
  const auto bin = [](float f) {
    const auto b = std::bit_cast<uint32_t>(f);
    return (b ^ (static_cast<uint32_t>(static_cast<int32_t>(b) >> 31) | 0x80000000u)) >> (32 - kBits);
  };
  // Each sample's bin once, in a loop of its own (it vectorises; the histogram's increments
  // and the partition below do not, and computing the bin inside each of them cost twice).
  keys.resize(v.size());
  for (size_t i = 0; i < v.size(); ++i) keys[i] = static_cast<uint16_t>(bin(v[i]));
  std::array<uint32_t, 1u << kBits> hist{};
  for (const uint16_t k : keys) ++hist[k];
  const size_t ka = index(qa), kb = index(qb);
  size_t below = 0, below_a = 0, below_b = 0;
  uint32_t ba = 0, bb = 0;
  for (uint32_t i = 0; i < hist.size(); ++i) {
    if (below <= ka && ka < below + hist[i]) ba = i, below_a = below;
    if (below <= kb && kb < below + hist[i]) bb = i, below_b = below;
    below += hist[i];
  }
  // Bin a's members first, then bin b's (none again when they are the same bin), in one
  // pass: the histogram gives each bin's size.
  const size_t na = hist[ba];
  scratch.resize(na + (bb != ba ? hist[bb] : 0));
  size_t ia = 0, ib = na;
  for (size_t i = 0; i < v.size(); ++i) {
    const uint32_t k = keys[i];
    if (k == ba)
      scratch[ia++] = v[i];
    else if (k == bb)
      scratch[ib++] = v[i];
  }
  const auto select = [&](size_t first, size_t last, size_t k) {
    const auto b = scratch.begin();
    std::nth_element(b + static_cast<std::ptrdiff_t>(first), b + static_cast<std::ptrdiff_t>(first + k),
                     b + static_cast<std::ptrdiff_t>(last));
    return scratch[first + k];
  };
  const float a = select(0, na, ka - below_a);
  const float c = bb != ba ? select(na, scratch.size(), kb - below_b) : select(0, na, kb - below_b);
  return {a, c};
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
  // Whether intervals i .. i + 7 are interior ones of 16 columns each (the vector rows take
  // such eight in one step). Interior intervals are at most 16 wide (only the first and the
  // last, i = 0 and lw - 2, are wider), so eight that span 128 columns are 16 wide each.
  [[nodiscard]] bool eight_of_16(int i) const {
    return i >= 1 && i + 8 <= lw - 2 && col_start[i + 8] - col_start[i] == 128;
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

// keep * B of row y at every column into base: bilinear from the low-resolution row (bl, lw + 1
// entries), a + d * cw within each low-resolution interval of columns.
STA_SIMD_INLINE void base_row_body(const BaseGrid& g, int y, float* bl, float* base) {
  g.low_row(y, bl);
  for (int i = 0; i < g.lw; ++i) {
    const float a = bl[i], d = bl[i + 1] - bl[i];
    for (int x = g.col_start[i]; x < g.col_start[i + 1]; ++x) base[x] = a + d * g.col_weight[x];
  }
}

// The output level of a pixel from its log l and base b: T = l - b, (T - lo) * scale clamped
// to 0..255 and rounded to the nearest integer (ties to even, as cvRound) by adding and
// subtracting 1.5 * 2^23: plain arithmetic, so the vector paths do the same operations.
constexpr float kRound = 12582912.0f;
STA_SIMD_INLINE uint8_t level_u8(float l, float b, float lo, float scale) {
  const float v = std::min(std::max(((l - b) - lo) * scale, 0.0f), 255.0f);
  return static_cast<uint8_t>(static_cast<int>((v + kRound) - kRound));
}
// Pixels [x0, w) of a row: 8-bit levels, or float levels clamped to 0..1.
STA_SIMD_INLINE void levels_body(const float* l, const float* base, float lo, float scale, int x0, int w, int depth,
                                 void* out) {
  if (depth == CV_8U) {
    auto* o = static_cast<uint8_t*>(out);
    for (int x = x0; x < w; ++x) o[x] = level_u8(l[x], base[x], lo, scale);
  } else {
    auto* o = static_cast<float*>(out);
    for (int x = x0; x < w; ++x) o[x] = std::min(std::max(((l[x] - base[x]) - lo) * scale, 0.0f), 1.0f);
  }
}

// One output row: the base row, then the levels. The vector versions below do the same IEEE
// operations in the same order per pixel (no FMA: -ffp-contract=off), so every path gives
// the same bits (Tonemap.EveryInstructionSetGivesTheSameBits).
using MapRow = void (*)(const BaseGrid&, const float*, int, float, float, int, float*, float*, void*);
void map_row_sse2(const BaseGrid& g, const float* l, int y, float lo, float scale, int depth, float* bl, float* base,
                  void* out) {
  base_row_body(g, y, bl, base);
  levels_body(l, base, lo, scale, 0, g.col_start[g.lw], depth, out);
}
#if STA_SIMD_X86
// AVX2: 8 pixels per step within each interval (16 at the default block; GCC's own
// vectorisation of the interval loop spent about 4 instructions per pixel on alias checks,
// peeling and the remainder); levels 32 pixels per step (GCC's narrowing took about 28
// instructions per 8 pixels, this 9). The rounded level is an exact integer in 0..255, so
// truncation and the saturating packs keep it.
STA_TARGET_AVX2 inline __m256i level_avx2(const float* l, const float* b, __m256 lo, __m256 scale) {
  const __m256 t = _mm256_sub_ps(_mm256_loadu_ps(l), _mm256_loadu_ps(b));
  const __m256 v = _mm256_min_ps(_mm256_max_ps(_mm256_mul_ps(_mm256_sub_ps(t, lo), scale), _mm256_setzero_ps()),
                                 _mm256_set1_ps(255.0f));
  // cvtps rounds as the MXCSR says, as the scalar (v + kRound) - kRound does for v in 0..255
  // (an ulp of 1 there): the same integer in every rounding mode, in one instruction.
  return _mm256_cvtps_epi32(v);
}
// a = bl[i + k] and d = bl[i + k + 1] - bl[i + k] of eight intervals (lane k).
STA_TARGET_AVX2 inline void interval_ends8(const float* bl, int i, __m256& a8, __m256& d8) {
  a8 = _mm256_loadu_ps(bl + i);
  d8 = _mm256_sub_ps(_mm256_loadu_ps(bl + i + 1), a8);
}
STA_TARGET_AVX2 void map_row_avx2(const BaseGrid& g, const float* l, int y, float lo, float scale, int depth, float* bl,
                                  float* base, void* out) {
  g.low_row(y, bl);
  const float* cw = g.col_weight;
  for (int i = 0; i < g.lw; ++i) {
    // Eight intervals of 16 columns in a row (the interior at the default block): a and d of
    // all eight from two loads and a subtraction, each broadcast by a permute; the scalar
    // loads, the subtraction and the length test per interval cost about as much as its own
    // stores. Same operations, same bits.
    if (g.eight_of_16(i)) {
      __m256 a8, d8;
      interval_ends8(bl, i, a8, d8);
      const int x0 = g.col_start[i];
#pragma GCC unroll 8
      for (int k = 0; k < 8; ++k) {
        const __m256i lane = _mm256_set1_epi32(k);
        const __m256 va = _mm256_permutevar8x32_ps(a8, lane), vd = _mm256_permutevar8x32_ps(d8, lane);
        const int x = x0 + 16 * k;
        _mm256_storeu_ps(base + x, _mm256_add_ps(va, _mm256_mul_ps(vd, _mm256_loadu_ps(cw + x))));
        _mm256_storeu_ps(base + x + 8, _mm256_add_ps(va, _mm256_mul_ps(vd, _mm256_loadu_ps(cw + x + 8))));
      }
      i += 7;
      continue;
    }
    const float a = bl[i], d = bl[i + 1] - bl[i];
    const __m256 va = _mm256_set1_ps(a), vd = _mm256_set1_ps(d);
    int x = g.col_start[i];
    const int end = g.col_start[i + 1];
    if (end - x == 16) {  // every interval but the first and the last at the default block
      _mm256_storeu_ps(base + x, _mm256_add_ps(va, _mm256_mul_ps(vd, _mm256_loadu_ps(cw + x))));
      _mm256_storeu_ps(base + x + 8, _mm256_add_ps(va, _mm256_mul_ps(vd, _mm256_loadu_ps(cw + x + 8))));
      continue;
    }
    for (; x + 8 <= end; x += 8) _mm256_storeu_ps(base + x, _mm256_add_ps(va, _mm256_mul_ps(vd, _mm256_loadu_ps(cw + x))));
    for (; x < end; ++x) base[x] = a + d * cw[x];
  }
  const int w = g.col_start[g.lw];
  int x = 0;
  if (depth == CV_8U) {
    const __m256 vlo = _mm256_set1_ps(lo), vs = _mm256_set1_ps(scale);
    auto* o = static_cast<uint8_t*>(out);
    for (; x + 32 <= w; x += 32) {
      // packs work per 128-bit lane; the permutation puts the 4-pixel groups back in order.
      const __m256i p = _mm256_packs_epi32(level_avx2(l + x, base + x, vlo, vs), level_avx2(l + x + 8, base + x + 8, vlo, vs));
      const __m256i q =
          _mm256_packs_epi32(level_avx2(l + x + 16, base + x + 16, vlo, vs), level_avx2(l + x + 24, base + x + 24, vlo, vs));
      const __m256i bytes = _mm256_permutevar8x32_epi32(_mm256_packus_epi16(p, q), _mm256_setr_epi32(0, 4, 1, 5, 2, 6, 3, 7));
      _mm256_storeu_si256(reinterpret_cast<__m256i*>(o + x), bytes);
    }
  }
  levels_body(l, base, lo, scale, x, w, depth, out);
}
// AVX-512: 16 pixels per step, the interval's remainder and the row's tail under a mask; the
// levels leave by a saturating narrowing store (vpmovusdb).
STA_TARGET_AVX512 void map_row_avx512(const BaseGrid& g, const float* l, int y, float lo, float scale, int depth,
                                      float* bl, float* base, void* out) {
  g.low_row(y, bl);
  const float* cw = g.col_weight;
  for (int i = 0; i < g.lw; ++i) {
    // Eight 16-column intervals at once, as in map_row_avx2 (one vector each here).
    if (g.eight_of_16(i)) {
      __m256 a8, d8;
      interval_ends8(bl, i, a8, d8);
      const __m512 a16 = _mm512_zextps256_ps512(a8), d16 = _mm512_zextps256_ps512(d8);
      const int x0 = g.col_start[i];
#pragma GCC unroll 8
      for (int k = 0; k < 8; ++k) {
        const __m512i lane = _mm512_set1_epi32(k);
        const __m512 va = _mm512_permutexvar_ps(lane, a16), vd = _mm512_permutexvar_ps(lane, d16);
        const int x = x0 + 16 * k;
        _mm512_storeu_ps(base + x, _mm512_add_ps(va, _mm512_mul_ps(vd, _mm512_loadu_ps(cw + x))));
      }
      i += 7;
      continue;
    }
    const __m512 va = _mm512_set1_ps(bl[i]), vd = _mm512_set1_ps(bl[i + 1] - bl[i]);
    const int end = g.col_start[i + 1];
    for (int x = g.col_start[i]; x < end; x += 16) {
      const __mmask16 m = end - x >= 16 ? __mmask16(0xFFFF) : static_cast<__mmask16>((1u << (end - x)) - 1u);
      _mm512_mask_storeu_ps(base + x, m, _mm512_add_ps(va, _mm512_mul_ps(vd, _mm512_maskz_loadu_ps(m, cw + x))));
    }
  }
  const int w = g.col_start[g.lw];
  if (depth != CV_8U) {
    levels_body(l, base, lo, scale, 0, w, depth, out);
    return;
  }
  const __m512 vlo = _mm512_set1_ps(lo), vs = _mm512_set1_ps(scale), zero = _mm512_setzero_ps();
  const __m512 top = _mm512_set1_ps(255.0f);
  auto* o = static_cast<uint8_t*>(out);
  for (int x = 0; x < w; x += 16) {
    const __mmask16 m = w - x >= 16 ? __mmask16(0xFFFF) : static_cast<__mmask16>((1u << (w - x)) - 1u);
    const __m512 t = _mm512_sub_ps(_mm512_maskz_loadu_ps(m, l + x), _mm512_maskz_loadu_ps(m, base + x));
    const __m512 v = _mm512_min_ps(_mm512_max_ps(_mm512_mul_ps(_mm512_sub_ps(t, vlo), vs), zero), top);
    _mm512_mask_cvtusepi32_storeu_epi8(o + x, m, _mm512_cvtps_epi32(v));
  }
}
#else
void map_row_avx2(const BaseGrid& g, const float* l, int y, float lo, float scale, int depth, float* bl, float* base,
                  void* out) {
  map_row_sse2(g, l, y, lo, scale, depth, bl, base, out);
}
void map_row_avx512(const BaseGrid& g, const float* l, int y, float lo, float scale, int depth, float* bl, float* base,
                    void* out) {
  map_row_sse2(g, l, y, lo, scale, depth, bl, base, out);
}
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
  const auto [base_lo, base_hi] = quantiles(samples_, 0.01, 0.99, scratch_, keys_);
  const double base_range = (base_hi - base_lo) / kLn2;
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
  const int stride = options_.quantile_stride;
  const int sw = (w + stride - 1) / stride, sh = (h + stride - 1) / stride;
  samples_.resize(static_cast<size_t>(sw) * static_cast<size_t>(sh));
  std::vector<float> bl(static_cast<size_t>(lw) + 1);
  for (int row = 0; row < sh; ++row) {
    const int y = row * stride;
    grid.low_row(y, bl.data());
    const float* l = log.ptr<float>(y);
    const float* cw = col_weight_.data();
    float* smp = samples_.data() + static_cast<size_t>(row) * static_cast<size_t>(sw);
    for (int col = 0, x = 0; col < sw; ++col, x += stride) {
      const int i = col_x0_[static_cast<size_t>(x)];
      smp[col] = l[x] - (bl[i] + (bl[i + 1] - bl[i]) * cw[x]);
    }
  }
  const float headroom = static_cast<float>(options_.headroom_stops * kLn2);
  const auto [black, white] = quantiles(samples_, options_.black_quantile, options_.white_quantile, scratch_, keys_);
  const float lo = black - headroom;
  float hi = white + headroom;
  if (hi <= lo) hi = lo + 1.0f;  // a uniform scene: any scale will do
  st.black_log2 = lo / kLn2;
  st.white_log2 = hi / kLn2;

  // 4. map T to the output range, in stripes of rows.
  const double stripes = std::max(1, h / kRowsPerStripe);
  out.create(h, w, out_depth);
  const double top = out_depth == CV_8U ? 255.0 : 1.0;
  const double scale = top / (hi - lo);
  const simd::Isa isa = simd::isa_up_to(options_.max_isa);
  const MapRow map_row = isa == simd::Isa::kAvx512 ? map_row_avx512 : isa == simd::Isa::kAvx2 ? map_row_avx2 : map_row_sse2;
  cv::parallel_for_(cv::Range(0, h), [&](const cv::Range& r) {
    std::vector<float> low_row(static_cast<size_t>(lw) + 1), base(static_cast<size_t>(w));
    for (int y = r.start; y < r.end; ++y)
      map_row(grid, log.ptr<float>(y), y, lo, static_cast<float>(scale), out_depth, low_row.data(), base.data(), out.ptr(y));
  }, stripes);
  return st;
}

}  // namespace sta::preprocess
