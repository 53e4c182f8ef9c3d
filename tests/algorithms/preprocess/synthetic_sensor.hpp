// Test-only sensor model: a known radiance map (e-/s at the optical centre) pushed through
// the ICD sensor model -- vignetting, PRNU, dark current, Poisson shot noise, read noise,
// full-well and ADC clipping, rounding. Independent of the code under test.
#pragma once

#include "algorithms/model/icd_types.hpp"

#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <random>

namespace sta::test {

// The ICD camera scaled to a small sensor (same field of view, same distortion).
inline CameraModel small_camera(const CameraModel& icd, int width, int height) {
  CameraModel c = icd;
  const double s = static_cast<double>(width) / icd.width;
  c.width = width;
  c.height = height;
  c.fx = icd.fx * s;
  c.fy = icd.fy * s;
  c.cx = (width - 1) / 2.0;
  c.cy = (height - 1) / 2.0;
  return c;
}

class SyntheticSensor {
 public:
  SyntheticSensor(const CameraModel& camera, uint64_t seed = 7) : camera_(camera) {
    prnu_.create(camera.height, camera.width, CV_32F);
    vignette_.create(camera.height, camera.width, CV_32F);
    std::mt19937_64 rng(seed);
    std::normal_distribution<float> n(0.0f, 1.0f);
    for (int y = 0; y < camera.height; ++y)
      for (int x = 0; x < camera.width; ++x) {
        prnu_.at<float>(y, x) = 1.0f + static_cast<float>(camera.prnu_rms) * n(rng);
        vignette_.at<float>(y, x) = static_cast<float>(camera.vignetting_at(x, y));
      }
  }

  // Mean electrons collected (before noise and clipping).
  [[nodiscard]] double mean_electrons(double radiance, int x, int y, double t_us) const {
    return (radiance * vignette_.at<float>(y, x) * prnu_.at<float>(y, x) + camera_.dark_current_e_per_s) * t_us * 1e-6;
  }

  // One raw frame (CV_16U) of `radiance` (CV_32F, e-/s at the optical centre).
  // noise = false gives the rounded noise-free expectation.
  [[nodiscard]] cv::Mat expose(const cv::Mat& radiance, double t_us, uint64_t seed, bool noise = true) const {
    CV_Assert(radiance.type() == CV_32F && radiance.size() == prnu_.size());
    cv::Mat out(radiance.size(), CV_16U);
    std::mt19937_64 rng(seed * 0x9E3779B97F4A7C15ull + 1);
    std::normal_distribution<double> gauss(0.0, 1.0);
    const double max_dn = camera_.max_dn();
    for (int y = 0; y < radiance.rows; ++y)
      for (int x = 0; x < radiance.cols; ++x) {
        const double mu = mean_electrons(radiance.at<float>(y, x), x, y, t_us);
        double e = mu;
        if (noise) {
          if (mu < 50.0) {
            std::poisson_distribution<int64_t> p(std::max(mu, 0.0));
            e = static_cast<double>(p(rng));
          } else {
            e = mu + std::sqrt(mu) * gauss(rng);
          }
        }
        e = std::min(e, camera_.full_well_e);
        if (noise) e += camera_.read_noise_e * gauss(rng);
        const double dn = std::round(camera_.black_level_dn + e / camera_.gain_e_per_dn);
        out.at<uint16_t>(y, x) = static_cast<uint16_t>(std::clamp(dn, 0.0, max_dn));
      }
    return out;
  }

  // A flat-field frame: the average of `frames` exposures of a uniform radiance (averaging
  // is what a calibration does to beat the flat's own shot noise).
  [[nodiscard]] cv::Mat flat_frame(double radiance, double t_us, int frames, uint64_t seed) const {
    cv::Mat sum = cv::Mat::zeros(prnu_.size(), CV_64F);
    const cv::Mat uniform(prnu_.size(), CV_32F, cv::Scalar(radiance));
    for (int i = 0; i < frames; ++i) {
      cv::Mat f;
      expose(uniform, t_us, seed + static_cast<uint64_t>(i)).convertTo(f, CV_64F);
      sum += f;
    }
    cv::Mat out;
    sum.convertTo(out, CV_16U, 1.0 / frames);
    return out;
  }

  [[nodiscard]] const cv::Mat& prnu() const { return prnu_; }
  [[nodiscard]] const cv::Mat& vignette() const { return vignette_; }
  [[nodiscard]] const CameraModel& camera() const { return camera_; }

 private:
  CameraModel camera_;
  cv::Mat prnu_, vignette_;
};

}  // namespace sta::test
