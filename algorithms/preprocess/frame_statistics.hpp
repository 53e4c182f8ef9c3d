// Statistics of one raw frame that the exposure control runs on: a DN histogram reduced to
// the figures it needs. Thresholds come from the ICD sensor model.
#pragma once

#include "algorithms/preprocess/sensor_model.hpp"

#include <opencv2/core.hpp>

#include <cstdint>
#include <vector>

namespace sta::preprocess {

struct FrameStatistics {
  double exposure_us = 0.0;      // the exposure the frame was taken at (as the camera applied it)
  int64_t pixels = 0;
  int64_t saturated = 0;         // DN at or above the saturation level
  int64_t in_noise_floor = 0;    // signal below the noise floor (SNR < shadow_snr)
  double highlight_signal_dn = 0.0;  // signal (DN above black + dark) at the 1 - clip_fraction quantile
  double shadow_signal_dn = 0.0;     // signal at the shadow_fraction quantile
  double mean_signal_dn = 0.0;
  double min_dn = 0.0, max_dn = 0.0;

  [[nodiscard]] double saturated_fraction() const { return pixels ? static_cast<double>(saturated) / pixels : 0.0; }
  [[nodiscard]] double noise_floor_fraction() const {
    return pixels ? static_cast<double>(in_noise_floor) / pixels : 0.0;
  }
};

struct StatisticsOptions {
  double highlight_clip_fraction = 0.001;  // at most this fraction may clip (0.1 %)
  double shadow_snr = 10.0;                // a pixel whose signal SNR is below this is "in the noise floor"
  double shadow_fraction = 0.01;           // at most this fraction may sit in the noise floor
};

class FrameStatisticsCalculator {
 public:
  FrameStatisticsCalculator(const SensorModel& sensor, StatisticsOptions options = {});

  // dn: CV_16UC1 raw frame (any size, e.g. an ROI). Reuses its histogram buffer.
  FrameStatistics compute(const cv::Mat& dn, double exposure_us);

  [[nodiscard]] const SensorModel& sensor() const { return sensor_; }
  [[nodiscard]] const StatisticsOptions& options() const { return options_; }
  // Signal (DN) of the noise floor for a frame of this exposure.
  [[nodiscard]] double noise_floor_dn(double exposure_us) const {
    return sensor_.signal_for_snr_dn(options_.shadow_snr, exposure_us);
  }

 private:
  void count_histogram(const cv::Mat& dn);

  SensorModel sensor_;
  StatisticsOptions options_;
  std::vector<uint32_t> histogram_;
  std::vector<uint32_t> scratch_;  // per band and way sub-histograms
};

}  // namespace sta::preprocess
