// Radiometry of the sensor model: linear response, shot + read noise, vignetting in flats.
#include "simulators/render/renderer.hpp"
#include "simulators/render/sensor.hpp"
#include "tests/test_support.hpp"

#include <gtest/gtest.h>

#include <cmath>

namespace sta::render {
namespace {

double mean_of(const cv::Mat& m) { return cv::mean(m)[0]; }

TEST(RenderRadiometry, MeanDnIsLinearInExposureBelowSaturation) {
  const CameraModel& cam = test::icd().camera;
  const cv::Rect roi(1000, 800, 256, 256);
  const Irradiance flat = render_flat_irradiance(cam, 0.3, roi);
  const double e_per_s = mean_of(flat.e_per_s) + cam.dark_current_e_per_s;
  const double sat_t_us = saturation_electrons(cam) / e_per_s * 1e6;
  ExposeOptions eo;
  double ref = 0;
  for (double f : {0.02, 0.05, 0.1, 0.2, 0.4, 0.6, 0.8, 0.9}) {
    const double t = f * sat_t_us;
    cv::Mat dn;
    expose(flat.e_per_s, roi.tl(), cam, t, 11, eo).convertTo(dn, CV_64F);
    const double slope = (mean_of(dn) - cam.black_level_dn) / t;
    if (ref == 0) ref = slope;
    EXPECT_NEAR(slope / ref, 1.0, 0.01) << "at " << f << " of saturation";
  }
  // Saturation clips at the 12-bit maximum.
  cv::Mat over;
  expose(flat.e_per_s, roi.tl(), cam, 2.0 * sat_t_us, 11, eo).convertTo(over, CV_64F);
  EXPECT_NEAR(mean_of(over), cam.max_dn(), 0.5);
}

TEST(RenderRadiometry, TemporalNoiseIsShotPlusReadNoise) {
  const CameraModel& cam = test::icd().camera;
  const cv::Rect roi(600, 500, 256, 256);
  ExposeOptions eo;
  for (double level_e : {20.0, 300.0, 3000.0, 8000.0}) {
    const Irradiance flat = render_flat_irradiance(cam, 0.5, roi);
    const double t_us = level_e / mean_of(flat.e_per_s) * 1e6;
    cv::Mat a, b;
    expose(flat.e_per_s, roi.tl(), cam, t_us, 1, eo).convertTo(a, CV_64F);
    expose(flat.e_per_s, roi.tl(), cam, t_us, 2, eo).convertTo(b, CV_64F);
    cv::Scalar m, sd;
    cv::meanStdDev(a - b, m, sd);
    const double measured = sd[0] * sd[0] / 2.0;  // DN^2 per frame
    const double signal_e = (mean_of(a) - cam.black_level_dn) * cam.gain_e_per_dn;
    const double expected = (signal_e + cam.read_noise_e * cam.read_noise_e) / (cam.gain_e_per_dn * cam.gain_e_per_dn) + 1.0 / 12.0;
    EXPECT_NEAR(measured / expected, 1.0, 0.10) << "at " << level_e << " e";
    std::printf("%.0f e: temporal variance %.3f DN^2, model %.3f DN^2 (ratio %.3f)\n", level_e, measured, expected,
                measured / expected);
  }
}

TEST(RenderRadiometry, FlatFieldReproducesTheVignettingProfile) {
  const CameraModel& cam = test::icd().camera;
  const Irradiance flat = render_flat_irradiance(cam, 1.0);
  const double t_us = 0.5 * saturation_electrons(cam) / cam.sun_albedo1_e_per_s * 1e6;
  ExposeOptions eo;
  eo.noise = false;
  cv::Mat dn;
  expose(flat.e_per_s, {0, 0}, cam, t_us, 0, eo).convertTo(dn, CV_64F);
  dn -= cam.black_level_dn;
  // 32x32 blocks average the PRNU (0.8 % per pixel) down to 0.03 %.
  const int b = 32;
  auto block = [&](int x, int y) { return mean_of(dn(cv::Rect(x, y, b, b))); };
  const double centre = block(static_cast<int>(cam.cx) - b / 2 + 1, static_cast<int>(cam.cy) - b / 2 + 1);
  double worst = 0;
  for (int y = 0; y + b <= cam.height; y += 192)
    for (int x = 0; x + b <= cam.width; x += 192) {
      const double want = cam.vignetting_at(x + (b - 1) / 2.0, y + (b - 1) / 2.0) / cam.vignetting_at(cam.cx, cam.cy);
      const double got = block(x, y) / centre;
      worst = std::max(worst, std::abs(got / want - 1.0));
    }
  EXPECT_LT(worst, 0.005);
  // Corners get about 74 % of the centre's light (ICD).
  EXPECT_NEAR(block(0, 0) / centre, 0.74, 0.02);
  // PRNU is there, at the ICD's RMS, and fixed (same camera seed, same pattern).
  const cv::Mat g = prnu_gain(cam, eo.camera_seed, {0, 0, 512, 512});
  cv::Scalar m, sd;
  cv::meanStdDev(g, m, sd);
  EXPECT_NEAR(sd[0], cam.prnu_rms, 0.0005);
  EXPECT_EQ(cv::norm(g, prnu_gain(cam, eo.camera_seed, {0, 0, 512, 512}), cv::NORM_INF), 0.0);
  EXPECT_GT(cv::norm(g, prnu_gain(cam, eo.camera_seed + 1, {0, 0, 512, 512}), cv::NORM_INF), 0.0);
}

TEST(RenderRadiometry, AutoBracketSpansHighlightsToShadows) {
  const CameraModel& cam = test::icd().camera;
  cv::Mat irr(100, 100, CV_32F, cv::Scalar(2e4));  // shadow at sky level
  irr(cv::Rect(0, 0, 100, 10)).setTo(3e7);         // 10 % glints
  const BracketPlan plan = auto_bracket(irr, cam);
  ASSERT_GE(plan.exposures_us.size(), 3u);
  EXPECT_NEAR(plan.exposures_us.front() * 1e-6 * 3e7, 0.9 * saturation_electrons(cam), 10.0);
  EXPECT_GE(plan.exposures_us.back() * 1e-6 * 2e4, 150.0);
  for (size_t k = 1; k < plan.exposures_us.size(); ++k)
    EXPECT_DOUBLE_EQ(plan.exposures_us[k] / plan.exposures_us[k - 1], 4.0);
}

}  // namespace
}  // namespace sta::render
