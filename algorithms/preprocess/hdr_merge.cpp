#include "algorithms/preprocess/hdr_merge.hpp"

#include "algorithms/common/cpu_dispatch.hpp"
#include "algorithms/common/stream_store.hpp"
#include "algorithms/preprocess/log_base.hpp"

#include <opencv2/core/utility.hpp>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <numeric>
#include <string>

namespace sta::preprocess {

using simd::avx2_available;

namespace {
std::string size_text(const cv::Size& s) { return std::to_string(s.width) + "x" + std::to_string(s.height); }
}  // namespace

void validate_bracket(std::span<const cv::Mat> frames, std::span<const double> exposures_us, cv::Size expected) {
  if (frames.empty()) throw PreprocessError("bracket has no frames");
  if (frames.size() != exposures_us.size())
    throw PreprocessError("bracket has " + std::to_string(frames.size()) + " frames but " +
                          std::to_string(exposures_us.size()) + " exposures");
  for (size_t i = 0; i < frames.size(); ++i) {
    const std::string name = "frame " + std::to_string(i);
    if (frames[i].empty()) throw PreprocessError(name + " is empty");
    if (frames[i].type() != CV_16UC1)
      throw PreprocessError(name + " must be a 16-bit single-channel image of raw DN (CV_16UC1)");
    if (frames[i].size() != frames[0].size())
      throw PreprocessError(name + " is " + size_text(frames[i].size()) + " but frame 0 is " +
                            size_text(frames[0].size()) + ": all frames of a bracket must have the same size");
    if (!(std::isfinite(exposures_us[i]) && exposures_us[i] > 0.0))
      throw PreprocessError("exposure of " + name + " is " + std::to_string(exposures_us[i]) +
                            " us: it must be > 0");
  }
  if (!expected.empty() && frames[0].size() != expected)
    throw PreprocessError("frames are " + size_text(frames[0].size()) + " but the camera model is " +
                          size_text(expected));
}

HdrMerger::HdrMerger(const SensorModel& sensor, MergeOptions options) : sensor_(sensor), options_(options) {
  if (!(options_.predicted_saturation_fraction > 0.0 && options_.predicted_saturation_fraction <= 1.0))
    throw PreprocessError("merge option predicted_saturation_fraction must lie in (0, 1]");
  if (!(options_.dark_snr >= 0.0)) throw PreprocessError("merge option dark_snr must be >= 0");
}

namespace {

// Per-frame constants, in the order of increasing exposure.
struct FrameConst {
  const cv::Mat* image;
  float offset;      // DN: black + dark current
  float t;           // us
  float e_per_us;    // gain / t: signal DN -> electrons per microsecond
  float var0;        // e^2: read + quantisation + dark shot noise
  float pred_limit;  // signal DN of the previous frame above which this frame is not used
  float sat_dn;      // raw DN at or above which the frame itself is clipped
};

struct MergeConst {
  const FrameConst* fc;
  int n;
  float gain, dark_limit_dn, sat_lower_bound;
  bool fixed;  // MergeOptions::fixed_count_loops
};

// Pixels per chunk of a row: the chunk's work buffers (5 + n floats per pixel) stay in L1.
constexpr int kChunk = 256;
// Rows per parallel stripe: fine enough to balance two to sixteen threads.
constexpr int kRowsPerStripe = 32;

struct RowCounts {
  int saturated = 0, dark = 0;
};

// One frame's term of the inverse-variance weighted mean with the shared estimate R^:
// w_i R_i = t_i^2 / var_i * s_e,i / t_i and w_i = t_i^2 / var_i, var_i = R^ t_i + var0_i
// (e^2); an unused frame adds 0. One home for the fixed-count and the general loops.
STA_SIMD_INLINE void weighted_sum_step(const FrameConst& c, bool used, float rhat, float s_e, float& num, float& den) {
  const float inv_var = (used ? 1.0f : 0.0f) / (rhat * c.t + c.var0);
  num += c.t * s_e * inv_var;
  den += c.t * c.t * inv_var;
}

// The merged radiance (e-/s) from the sums, or the saturation lower bound where no frame was
// used (den is then exactly 0).
STA_SIMD_INLINE float radiance_of(float num, float den, float sat_lower_bound) {
  return den > 0.0f ? std::max(num / std::max(den, 1e-30f), 0.0f) * 1e6f : sat_lower_bound;
}

// Pixels [x0, x0 + len) of row y. ws holds (5 + n) * kChunk floats.
// All buffers are float; the selects are arithmetic blends with a 0/1 factor here and
// ternaries in merge_chunk_n (the same values: u * a + (1 - u) * b is exactly a or b for
// finite a, b), which vectorise as blends under -fno-trapping-math (the build's flag).
STA_SIMD_INLINE RowCounts merge_chunk(const MergeConst& mc, const uint16_t* const* dn_rows, int len, const float* inv_resp,
                                      float* out, uint8_t* fl, float* ws) {
  float* prev = ws;
  float* rhat = ws + kChunk;
  float* best = ws + 2 * kChunk;
  float* num = ws + 3 * kChunk;
  float* den = ws + 4 * kChunk;
  const int n = mc.n;
  // Pass 1, shortest to longest: which frames are used, and R^ from the longest used one.
  for (int k = 0; k < n; ++k) {
    const FrameConst& c = mc.fc[k];
    const uint16_t* dn = dn_rows[k];
    float* used = ws + static_cast<size_t>(5 + k) * kChunk;
    const float off = c.offset, sat = c.sat_dn, pred = c.pred_limit, e_per_us = c.e_per_us;
    if (k == 0) {
      for (int x = 0; x < len; ++x) {
        const float v = static_cast<float>(dn[x]);
        const float s = v - off;
        const float u = static_cast<float>(v < sat);
        used[x] = u;
        prev[x] = u * s + (1.0f - u) * 1e30f;  // an unused frame predicts "saturated" for the next
        rhat[x] = u * s * e_per_us;
        best[x] = u * s;
      }
    } else {
      for (int x = 0; x < len; ++x) {
        const float v = static_cast<float>(dn[x]);
        const float s = v - off;
        const float u = static_cast<float>(prev[x] < pred) * static_cast<float>(v < sat);
        used[x] = u;
        prev[x] = u * s + (1.0f - u) * 1e30f;
        rhat[x] = u * (s * e_per_us) + (1.0f - u) * rhat[x];
        best[x] = u * s + (1.0f - u) * best[x];
      }
    }
  }
  // Pass 2: inverse-variance weights with the shared estimate R^.
  for (int x = 0; x < len; ++x) {
    num[x] = 0.0f;
    den[x] = 0.0f;
    rhat[x] = std::max(rhat[x], 0.0f);
  }
  const float gain = mc.gain;
  for (int k = 0; k < n; ++k) {
    const FrameConst& c = mc.fc[k];
    const uint16_t* dn = dn_rows[k];
    const float* used = ws + static_cast<size_t>(5 + k) * kChunk;
    const float off = c.offset;
    for (int x = 0; x < len; ++x)
      weighted_sum_step(c, used[x] != 0.0f, rhat[x], (static_cast<float>(dn[x]) - off) * gain, num[x], den[x]);
  }
  // Pass 3: radiance (e-/s at the optical centre, flat-fielded), then flags.
  const float sat_lower_bound = mc.sat_lower_bound;
  for (int x = 0; x < len; ++x) out[x] = radiance_of(num[x], den[x], sat_lower_bound);
  if (inv_resp)
    for (int x = 0; x < len; ++x) out[x] *= inv_resp[x];
  RowCounts rc;
  static_assert(kPixelSaturated == 1 && kPixelDark == 2);
  const float dark_limit = mc.dark_limit_dn;
  for (int x = 0; x < len; ++x) {
    const int sat = den[x] <= 0.0f;
    const int dark = (1 - sat) & static_cast<int>(best[x] < dark_limit);
    fl[x] = static_cast<uint8_t>(sat + 2 * dark);
    rc.saturated += sat;
    rc.dark += dark;
  }
  return rc;
}

// The same arithmetic as merge_chunk, in the same order per pixel, for a bracket of exactly
// N frames: pixel-outer and frame-inner, so that each frame's DN is read and converted once
// and the per-frame terms stay in registers instead of passing through the work buffers.
template <int N, bool Flat>
STA_SIMD_INLINE RowCounts merge_chunk_n(const MergeConst& mc, const uint16_t* const* dn_rows, int len,
                                        const float* inv_resp, float* out, uint8_t* fl) {
  const uint16_t* dn[N];
  float off[N], sat[N], pred[N], e_per_us[N];
  FrameConst fc[N];  // local copies: the byte stores to fl could alias mc.fc's floats
  for (int k = 0; k < N; ++k) {
    fc[k] = mc.fc[k];
    dn[k] = dn_rows[k];
    off[k] = mc.fc[k].offset;
    sat[k] = mc.fc[k].sat_dn;
    pred[k] = mc.fc[k].pred_limit;
    e_per_us[k] = mc.fc[k].e_per_us;
  }
  const float gain = mc.gain, sat_lower_bound = mc.sat_lower_bound, dark_limit = mc.dark_limit_dn;
  int n_sat = 0, n_dark = 0;
  // The frames' rows, the flat row and the outputs are distinct arrays.
#pragma GCC ivdep
  for (int x = 0; x < len; ++x) {
    float s[N];
    bool used[N];
    const float v0 = static_cast<float>(dn[0][x]);
    s[0] = v0 - off[0];
    used[0] = v0 < sat[0];
    float prev = used[0] ? s[0] : 1e30f;
    float rhat = used[0] ? s[0] * e_per_us[0] : 0.0f;
    float best = used[0] ? s[0] : 0.0f;
#pragma GCC unroll 8
    for (int k = 1; k < N; ++k) {
      const float v = static_cast<float>(dn[k][x]);
      s[k] = v - off[k];
      const bool u = (prev < pred[k]) & (v < sat[k]);
      used[k] = u;
      prev = u ? s[k] : 1e30f;
      rhat = u ? s[k] * e_per_us[k] : rhat;
      best = u ? s[k] : best;
    }
    float num = 0.0f, den = 0.0f;
    rhat = std::max(rhat, 0.0f);
#pragma GCC unroll 8
    for (int k = 0; k < N; ++k) weighted_sum_step(fc[k], used[k], rhat, s[k] * gain, num, den);
    float r = radiance_of(num, den, sat_lower_bound);
    if constexpr (Flat) r *= inv_resp[x];
    out[x] = r;
    const int is_sat = den <= 0.0f;
    const int dark = (1 - is_sat) & static_cast<int>(best < dark_limit);
    fl[x] = static_cast<uint8_t>(is_sat + 2 * dark);
    n_sat += is_sat;
    n_dark += dark;
  }
  return {n_sat, n_dark};
}

template <int N>
STA_SIMD_INLINE RowCounts merge_chunk_n(const MergeConst& mc, const uint16_t* const* dn_rows, int len,
                                        const float* inv_resp, float* out, uint8_t* fl) {
  return inv_resp ? merge_chunk_n<N, true>(mc, dn_rows, len, inv_resp, out, fl)
                  : merge_chunk_n<N, false>(mc, dn_rows, len, inv_resp, out, fl);
}

// The chunk with the loop for the bracket's frame count, or the general one.
STA_SIMD_INLINE RowCounts merge_any_chunk(const MergeConst& mc, bool fixed, const uint16_t* const* dn_rows, int len,
                                          const float* inv_resp, float* out, uint8_t* fl, float* ws) {
  if (fixed) switch (mc.n) {
      case 1: return merge_chunk_n<1>(mc, dn_rows, len, inv_resp, out, fl);
      case 2: return merge_chunk_n<2>(mc, dn_rows, len, inv_resp, out, fl);
      case 3: return merge_chunk_n<3>(mc, dn_rows, len, inv_resp, out, fl);
      case 4: return merge_chunk_n<4>(mc, dn_rows, len, inv_resp, out, fl);
      case 5: return merge_chunk_n<5>(mc, dn_rows, len, inv_resp, out, fl);
      case 6: return merge_chunk_n<6>(mc, dn_rows, len, inv_resp, out, fl);
      case 7: return merge_chunk_n<7>(mc, dn_rows, len, inv_resp, out, fl);
      case 8: return merge_chunk_n<8>(mc, dn_rows, len, inv_resp, out, fl);
      default: break;
    }
  return merge_chunk(mc, dn_rows, len, inv_resp, out, fl, ws);
}

// Rows [y0, y1) (whole bands of log->block rows when log is set): the same loop body
// compiled for the x86-64 baseline and for AVX2. With `log`, each chunk's radiance is logged
// and summed into the band's column sums while it is still in L1.
// Finished rows out by streaming stores, 8 floats per store on the AVX2 path.
template <bool Avx2>
STA_SIMD_INLINE void stream_out(const float* src, float* dst, int n) {
  if constexpr (Avx2)
    simd::stream_copy_avx2(src, dst, n);
  else
    simd::stream_copy(src, dst, n);
}

template <bool Avx2>
STA_SIMD_INLINE RowCounts merge_rows_body(const MergeConst& mc, int y0, int y1, const FlatField* flat, cv::Mat& radiance,
                                          cv::Mat& flags, LogRadiance* log) {
  std::vector<float> ws(static_cast<size_t>(7 + mc.n) * kChunk);
  float* rad = ws.data() + static_cast<size_t>(5 + mc.n) * kChunk;  // the chunk's radiance
  float* lg = rad + kChunk;                                         // and its log
  std::vector<const uint16_t*> dn(static_cast<size_t>(mc.n));
  const int w = radiance.cols, h = radiance.rows;
  std::vector<float> colsum(log ? static_cast<size_t>(w) : 0);
  const float floor = log ? static_cast<float>(log->floor) : 0.0f;
  RowCounts total;
  for (int y = y0; y < y1; ++y) {
    const float* inv_resp = flat ? flat->inverse_response.ptr<float>(y) : nullptr;
    float* out = radiance.ptr<float>(y);
    uint8_t* fl = flags.ptr<uint8_t>(y);
    const bool band_start = log && y % log->block == 0;
    for (int x0 = 0; x0 < w; x0 += kChunk) {
      for (int k = 0; k < mc.n; ++k) dn[static_cast<size_t>(k)] = mc.fc[k].image->ptr<uint16_t>(y) + x0;
      const int len = std::min(kChunk, w - x0);
      // The chunk is finished in L1 and streamed out: radiance and log are written once and
      // not read back by this pass.
      const RowCounts rc =
          merge_any_chunk(mc, mc.fixed, dn.data(), len, inv_resp ? inv_resp + x0 : nullptr, rad, fl + x0, ws.data());
      total.saturated += rc.saturated;
      total.dark += rc.dark;
      stream_out<Avx2>(rad, out + x0, len);
      if (log) {
        log_floor_span(rad, floor, len, lg);
        column_sum_span(lg, len, band_start, colsum.data() + x0);
        stream_out<Avx2>(lg, log->log.ptr<float>(y) + x0, len);
      }
    }
    if (log && (y % log->block == log->block - 1 || y == h - 1)) {
      const int by = y / log->block;
      block_means_of_band(colsum.data(), w, log->block, y - by * log->block + 1, log->block_mean.ptr<float>(by));
    }
  }
  simd::stream_fence();  // the streamed rows are visible before the pool's join
  return total;
}

RowCounts merge_rows_sse2(const MergeConst& mc, int y0, int y1, const FlatField* flat, cv::Mat& radiance, cv::Mat& flags,
                          LogRadiance* log) {
  return merge_rows_body<false>(mc, y0, y1, flat, radiance, flags, log);
}
STA_TARGET_AVX2 RowCounts merge_rows_avx2(const MergeConst& mc, int y0, int y1, const FlatField* flat, cv::Mat& radiance,
                                          cv::Mat& flags, LogRadiance* log) {
  return merge_rows_body<true>(mc, y0, y1, flat, radiance, flags, log);
}

}  // namespace

MergeStats HdrMerger::merge(std::span<const cv::Mat> frames, std::span<const double> exposures_us,
                            const FlatField* flat, cv::Mat& radiance, cv::Mat& flags, LogRadiance* log) {
  validate_bracket(frames, exposures_us);
  if (log && log->block < 1) throw PreprocessError("log radiance block must be >= 1 pixel");
  const cv::Size size = frames[0].size();
  if (flat && flat->inverse_response.size() != size)
    throw PreprocessError("flat-field map is " + size_text(flat->inverse_response.size()) + " but the frames are " +
                          size_text(size));
  const int n = static_cast<int>(frames.size());

  std::vector<int> order(static_cast<size_t>(n));
  std::iota(order.begin(), order.end(), 0);
  std::stable_sort(order.begin(), order.end(), [&](int a, int b) { return exposures_us[a] < exposures_us[b]; });

  std::vector<FrameConst> fc(static_cast<size_t>(n));  // n is a handful; one small allocation per call, not per pixel
  const double sat_dn = sensor_.saturation_dn();
  for (int k = 0; k < n; ++k) {
    const int i = order[static_cast<size_t>(k)];
    const double t = exposures_us[i];
    FrameConst& c = fc[static_cast<size_t>(k)];
    c.image = &frames[i];
    c.offset = static_cast<float>(sensor_.offset_dn(t));
    c.t = static_cast<float>(t);
    c.e_per_us = static_cast<float>(sensor_.gain_e_per_dn / t);
    c.var0 = static_cast<float>(sensor_.signal_independent_variance_e2(t));
    c.sat_dn = static_cast<float>(sat_dn);
    const double clip_signal = sensor_.clip_dn - sensor_.offset_dn(t);
    c.pred_limit = k == 0 ? 0.0f
                          : static_cast<float>(options_.predicted_saturation_fraction * clip_signal *
                                               exposures_us[order[static_cast<size_t>(k - 1)]] / t);
  }
  MergeConst mc;
  mc.fc = fc.data();
  mc.n = n;
  mc.gain = static_cast<float>(sensor_.gain_e_per_dn);
  mc.fixed = options_.fixed_count_loops;
  mc.dark_limit_dn =
      static_cast<float>(sensor_.signal_for_snr_dn(options_.dark_snr, exposures_us[order[static_cast<size_t>(n - 1)]]));
  mc.sat_lower_bound = static_cast<float>((sat_dn - fc[0].offset) * fc[0].e_per_us * 1e6);

  radiance.create(size, CV_32F);
  flags.create(size, CV_8U);

  MergeStats stats;
  stats.pixels = static_cast<int64_t>(size.area());
  stats.radiance_floor_e_per_s =
      std::sqrt(sensor_.signal_independent_variance_e2(fc[static_cast<size_t>(n - 1)].t)) / fc[static_cast<size_t>(n - 1)].t * 1e6;

  if (log) {
    log->floor = stats.radiance_floor_e_per_s;
    log->log.create(size, CV_32F);
    log->block_mean.create((size.height + log->block - 1) / log->block, (size.width + log->block - 1) / log->block, CV_32F);
  }

  // Bands of rows over OpenCV's thread pool (cv::setNumThreads; one thread runs them in
  // turn). Pixels are independent, the counts integers and a band's block sums its own: any
  // split gives the same result.
  const auto rows = avx2_available() ? merge_rows_avx2 : merge_rows_sse2;
  const int band = log ? log->block : 1;
  const int bands = (size.height + band - 1) / band;
  std::atomic<int64_t> saturated{0}, dark{0};
  cv::parallel_for_(cv::Range(0, bands), [&](const cv::Range& r) {
    const RowCounts rc = rows(mc, r.start * band, std::min(size.height, r.end * band), flat, radiance, flags, log);
    saturated += rc.saturated;
    dark += rc.dark;
  }, std::max(1, size.height / kRowsPerStripe));
  stats.saturated_everywhere = saturated;
  stats.dark_everywhere = dark;
  if (stats.saturated_everywhere == stats.pixels)
    throw PreprocessError("all " + std::to_string(n) + " frames are saturated everywhere (shortest exposure " +
                          std::to_string(fc[0].t) + " us): nothing to merge");
  return stats;
}

}  // namespace sta::preprocess
