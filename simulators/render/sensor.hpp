// The ICD sensor model: irradiance (electrons per second) to raw 12-bit DN, with PRNU as a
// fixed pattern per camera, dark current, Poisson shot noise, Gaussian read noise, full-well
// clipping, black level and quantisation. Also the oracle exposure bracket of sta-sim.
#pragma once

#include "algorithms/model/icd_types.hpp"

#include <opencv2/core.hpp>

#include <cstdint>
#include <string>
#include <vector>

namespace sta::render {

struct ExposeOptions {
  bool noise = true;         // shot and read noise (the dark-current mean is always added)
  bool prnu = true;
  uint64_t camera_seed = 1;  // the camera's fixed pattern (same every frame)
  int threads = 1;
  double gain = 1.0;         // analogue gain multiplier: electrons per DN = gain_e_per_dn / gain
};

// 1 + PRNU for the sensor window `roi`, a Gaussian per pixel (prnu_rms) from a hash of the
// camera seed and the pixel's sensor position, so any window of the same camera agrees.
cv::Mat prnu_gain(const CameraModel& cam, uint64_t camera_seed, cv::Rect roi);

// Exposes `e_per_s` (CV_32F, the sensor window at `origin`) for exposure_us. The noise of
// frame `noise_seed` is drawn per sensor row, so it is independent of the thread count.
// `prnu` may be empty (computed) or a prnu_gain() of the same window.
cv::Mat expose(const cv::Mat& e_per_s, cv::Point origin, const CameraModel& cam, double exposure_us,
               uint64_t noise_seed, const ExposeOptions& options, const cv::Mat& prnu = {});

// Oracle exposure plan from the noise-free irradiance: t_highlight lets at most
// `clip_fraction` of the lit pixels saturate, t_shadow brings the `shadow_percentile` pixel to
// `shadow_electrons`; the bracket runs t_highlight * 4^k up to the first step >= t_shadow,
// inside the camera's exposure limits.
struct BracketPlan {
  std::vector<double> exposures_us;
  double t_highlight_us = 0, t_shadow_us = 0;
  bool hit_limit = false;
};
BracketPlan auto_bracket(const cv::Mat& e_per_s, const CameraModel& cam, double clip_fraction = 0.001,
                         double shadow_percentile = 0.02, double shadow_electrons = 150.0, int max_frames = 6);

// Electrons at which the 12-bit output saturates (the DN range or the full well, the lower).
double saturation_electrons(const CameraModel& cam);

uint64_t mix_seed(uint64_t a, uint64_t b);

}  // namespace sta::render
