#include "algorithms/preprocess/frame_statistics.hpp"

#include <algorithm>
#include <cmath>

#include <opencv2/core/utility.hpp>

namespace sta::preprocess {

FrameStatisticsCalculator::FrameStatisticsCalculator(const SensorModel& sensor, StatisticsOptions options)
    : sensor_(sensor), options_(options), histogram_(65536, 0) {
  if (!(options_.highlight_clip_fraction >= 0 && options_.highlight_clip_fraction < 1))
    throw PreprocessError("exposure option highlight_clip_fraction must lie in [0, 1)");
  if (!(options_.shadow_fraction >= 0 && options_.shadow_fraction < 1))
    throw PreprocessError("exposure option shadow_fraction must lie in [0, 1)");
  if (!(options_.shadow_snr > 0)) throw PreprocessError("exposure option shadow_snr must be > 0");
}

// The histogram is counted by row bands in parallel, each band into four sub-histograms
// taken in turn by consecutive pixels: runs of equal DN (flat sky, saturated glints)
// otherwise chain every increment on the previous one's store. The bands' counts are summed
// afterwards, so the result is the plain count whatever the thread count.
void FrameStatisticsCalculator::count_histogram(const cv::Mat& dn) {
  constexpr int kWays = 4;
  constexpr size_t span = 65536;
  constexpr int kMinBandRows = 256;  // a band's zeroing and merge (1 MiB) must stay small beside its count
  const int bands = std::clamp(std::min(cv::getNumThreads(), dn.rows / kMinBandRows), 1, 64);
  scratch_.assign(static_cast<size_t>(bands) * kWays * span, 0u);
  cv::parallel_for_(cv::Range(0, bands), [&](const cv::Range& r) {
    for (int b = r.start; b < r.end; ++b) {
      uint32_t* h = scratch_.data() + static_cast<size_t>(b) * kWays * span;
      uint32_t *h0 = h, *h1 = h + span, *h2 = h + 2 * span, *h3 = h + 3 * span;
      const int y0 = static_cast<int>(static_cast<int64_t>(dn.rows) * b / bands);
      const int y1 = static_cast<int>(static_cast<int64_t>(dn.rows) * (b + 1) / bands);
      for (int y = y0; y < y1; ++y) {
        const uint16_t* p = dn.ptr<uint16_t>(y);
        int x = 0;
        for (; x + kWays <= dn.cols; x += kWays) {
          ++h0[p[x]];
          ++h1[p[x + 1]];
          ++h2[p[x + 2]];
          ++h3[p[x + 3]];
        }
        for (; x < dn.cols; ++x) ++h0[p[x]];
      }
    }
  });
  std::copy_n(scratch_.begin(), span, histogram_.begin());
  for (size_t k = 1; k < static_cast<size_t>(bands) * kWays; ++k) {
    const uint32_t* h = scratch_.data() + k * span;
    for (size_t i = 0; i < span; ++i) histogram_[i] += h[i];
  }
}

FrameStatistics FrameStatisticsCalculator::compute(const cv::Mat& dn, double exposure_us) {
  if (dn.empty() || dn.type() != CV_16UC1) throw PreprocessError("frame statistics need a CV_16UC1 raw frame");
  if (!(exposure_us > 0 && std::isfinite(exposure_us)))
    throw PreprocessError("frame statistics: exposure " + std::to_string(exposure_us) + " us must be > 0");
  count_histogram(dn);
  FrameStatistics st;
  st.exposure_us = exposure_us;
  st.pixels = static_cast<int64_t>(dn.total());
  const double offset = sensor_.offset_dn(exposure_us);
  const double sat = sensor_.saturation_dn();
  const double floor_dn = offset + noise_floor_dn(exposure_us);
  const auto hi_rank = static_cast<int64_t>(std::floor((1.0 - options_.highlight_clip_fraction) * (st.pixels - 1)));
  const auto lo_rank = static_cast<int64_t>(std::floor(options_.shadow_fraction * (st.pixels - 1)));
  int64_t cum = 0;
  double sum = 0;
  bool have_lo = false, have_hi = false, have_min = false;
  for (int v = 0; v < static_cast<int>(histogram_.size()); ++v) {
    const uint32_t c = histogram_[v];
    if (c == 0) continue;
    if (!have_min) {
      st.min_dn = v;
      have_min = true;
    }
    st.max_dn = v;
    if (v >= sat) st.saturated += c;
    if (v < floor_dn) st.in_noise_floor += c;
    sum += static_cast<double>(c) * v;
    cum += c;
    if (!have_lo && cum > lo_rank) {
      st.shadow_signal_dn = v - offset;
      have_lo = true;
    }
    if (!have_hi && cum > hi_rank) {
      st.highlight_signal_dn = v - offset;
      have_hi = true;
    }
  }
  st.mean_signal_dn = sum / static_cast<double>(st.pixels) - offset;
  return st;
}

}  // namespace sta::preprocess
