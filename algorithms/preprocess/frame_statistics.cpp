#include "algorithms/preprocess/frame_statistics.hpp"

#include <algorithm>
#include <cmath>

namespace sta::preprocess {

FrameStatisticsCalculator::FrameStatisticsCalculator(const SensorModel& sensor, StatisticsOptions options)
    : sensor_(sensor), options_(options), histogram_(65536, 0) {
  if (!(options_.highlight_clip_fraction >= 0 && options_.highlight_clip_fraction < 1))
    throw PreprocessError("exposure option highlight_clip_fraction must lie in [0, 1)");
  if (!(options_.shadow_fraction >= 0 && options_.shadow_fraction < 1))
    throw PreprocessError("exposure option shadow_fraction must lie in [0, 1)");
  if (!(options_.shadow_snr > 0)) throw PreprocessError("exposure option shadow_snr must be > 0");
}

FrameStatistics FrameStatisticsCalculator::compute(const cv::Mat& dn, double exposure_us) {
  if (dn.empty() || dn.type() != CV_16UC1) throw PreprocessError("frame statistics need a CV_16UC1 raw frame");
  if (!(exposure_us > 0 && std::isfinite(exposure_us)))
    throw PreprocessError("frame statistics: exposure " + std::to_string(exposure_us) + " us must be > 0");
  std::fill(histogram_.begin(), histogram_.end(), 0u);
  for (int y = 0; y < dn.rows; ++y) {
    const uint16_t* p = dn.ptr<uint16_t>(y);
    for (int x = 0; x < dn.cols; ++x) ++histogram_[p[x]];
  }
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
