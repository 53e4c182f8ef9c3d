// The test pattern follows the ICD sensor model: checked statistically against the model's
// own formulas (mean, shot + read noise, PRNU, black level, full-well and 12-bit clipping).
#include "drivers/camera/camera.hpp"
#include "drivers/camera/test_pattern_source.hpp"
#include "tests/test_support.hpp"

#include <gtest/gtest.h>

#include <cmath>

namespace sta {
namespace {

TestPatternSource small_source(uint64_t seed = 7) {
  TestPatternOptions o;
  o.width = 240;
  o.height = 160;  // 24 patches of 40x40 pixels
  o.seed = seed;
  return TestPatternSource(test::icd().camera, o);
}

FrameRequest request(double exposure_us, uint64_t index = 0, double gain = 1.0) {
  FrameRequest r;
  r.exposure_us = exposure_us;
  r.gain = gain;
  r.frame_index = index;
  return r;
}

// The patch whose noise-free signal is closest to `target_e` electrons at `exposure_us`.
int patch_near(const TestPatternSource& s, double target_e, double exposure_us) {
  int best = 0;
  for (int i = 1; i < s.patch_count(); ++i)
    if (std::abs(std::log(s.patch_rate(i) * exposure_us * 1e-6 / target_e)) <
        std::abs(std::log(s.patch_rate(best) * exposure_us * 1e-6 / target_e)))
      best = i;
  return best;
}

TEST(TestPatternSource, PatchesSpanMoreThanFourDecades) {
  const auto s = small_source();
  EXPECT_EQ(s.patch_count(), 24);
  EXPECT_GE(s.patch_rate(s.patch_count() - 1) / s.patch_rate(0), 1e4);
  for (int i = 1; i < s.patch_count(); ++i) EXPECT_GT(s.patch_rate(i), s.patch_rate(i - 1));
  // Patches tile the sensor and each pixel reports its patch's rate.
  const auto r = s.patch_rect(9);
  EXPECT_NEAR(s.rate_e_per_s(r.x + 3, r.y + 5), s.patch_rate(9), 1e-6 * s.patch_rate(9));
}

TEST(TestPatternSource, DeterministicFromSeedAndFrameIndex) {
  auto a = small_source(3), b = small_source(3), c = small_source(4);
  const cv::Mat a0 = a.render(request(2000, 0));
  EXPECT_EQ(cv::norm(a0, b.render(request(2000, 0)), cv::NORM_INF), 0.0);
  EXPECT_GT(cv::norm(a0, a.render(request(2000, 1)), cv::NORM_INF), 0.0);
  EXPECT_GT(cv::norm(a0, c.render(request(2000, 0)), cv::NORM_INF), 0.0);
}

TEST(TestPatternSource, MeanFollowsSensorModelAndIsLinearInExposure) {
  auto s = small_source();
  const auto& cam = test::icd().camera;
  const double t = 1000.0;
  const int p = patch_near(s, 3000.0, t);
  for (double exposure : {t, 2 * t}) {
    const cv::Mat img = s.render(request(exposure, 5));
    const double mean = cv::mean(img(s.patch_rect(p)))[0];
    const double expected = s.expected_dn(s.patch_rate(p), exposure, 1.0);
    EXPECT_NEAR(mean, expected, 0.01 * (expected - cam.black_level_dn)) << "exposure " << exposure;
  }
  // Linearity: doubling the exposure doubles the signal above black.
  const double m1 = cv::mean(s.render(request(t, 1))(s.patch_rect(p)))[0] - cam.black_level_dn;
  const double m2 = cv::mean(s.render(request(2 * t, 2))(s.patch_rect(p)))[0] - cam.black_level_dn;
  EXPECT_NEAR(m2 / m1, 2.0, 0.02);
}

TEST(TestPatternSource, GainScalesSignalAboveBlack) {
  auto s = small_source();
  const auto& cam = test::icd().camera;
  const int p = patch_near(s, 1000.0, 1000.0);
  const double m1 = cv::mean(s.render(request(1000, 1, 1.0))(s.patch_rect(p)))[0] - cam.black_level_dn;
  const double m2 = cv::mean(s.render(request(1000, 2, 2.0))(s.patch_rect(p)))[0] - cam.black_level_dn;
  EXPECT_NEAR(m2 / m1, 2.0, 0.03);
}

TEST(TestPatternSource, BlackLevelAndReadNoiseInTheDark) {
  auto s = small_source();
  const auto& cam = test::icd().camera;
  const cv::Mat img = s.render(request(cam.exposure_min_us, 1));
  cv::Scalar mean, sd;
  cv::meanStdDev(img(s.patch_rect(0)), mean, sd);
  EXPECT_NEAR(mean[0], cam.black_level_dn, 0.1);
  // Read noise 2.4 e- at 2.564 e-/DN plus quantisation: about 0.98 DN.
  const double expected_sd = std::sqrt(std::pow(cam.read_noise_e / cam.gain_e_per_dn, 2) + 1.0 / 12.0);
  EXPECT_NEAR(sd[0], expected_sd, 0.1 * expected_sd);
}

TEST(TestPatternSource, ShotNoiseIsPoissonAndPrnuIsFixedPattern) {
  auto s = small_source();
  const auto& cam = test::icd().camera;
  const double t = 1000.0;
  const int p = patch_near(s, 2000.0, t);
  const cv::Rect r = s.patch_rect(p);
  cv::Mat a, b;
  s.render(request(t, 10))(r).convertTo(a, CV_64F);
  s.render(request(t, 11))(r).convertTo(b, CV_64F);
  const double e = (s.patch_rate(p) + cam.dark_current_e_per_s) * t * 1e-6;
  const double g = cam.gain_e_per_dn;
  // Temporal noise (difference of two frames removes the fixed pattern): shot + read + quantisation.
  cv::Scalar m, sd;
  cv::meanStdDev(a - b, m, sd);
  const double temporal_var = (e + cam.read_noise_e * cam.read_noise_e) / (g * g) + 1.0 / 12.0;
  EXPECT_NEAR(sd[0] * sd[0] / 2.0, temporal_var, 0.1 * temporal_var);
  // Total spatial variance adds the PRNU fixed pattern.
  cv::meanStdDev(a, m, sd);
  const double total_var = temporal_var + std::pow(cam.prnu_rms * s.patch_rate(p) * t * 1e-6 / g, 2);
  EXPECT_NEAR(sd[0] * sd[0], total_var, 0.12 * total_var);
}

TEST(TestPatternSource, BrightPatchesClipAtFullWellAndTwelveBits) {
  auto s = small_source();
  const auto& cam = test::icd().camera;
  const cv::Mat img = s.render(request(100000, 3));
  double lo, hi;
  cv::minMaxLoc(img(s.patch_rect(s.patch_count() - 1)), &lo, &hi);
  // Full well (10500 e-) is 4111 DN above a 16 DN black: the 12-bit range clips first.
  EXPECT_EQ(lo, cam.max_dn());
  EXPECT_EQ(hi, cam.max_dn());
  cv::minMaxLoc(img, &lo, &hi);
  EXPECT_LE(hi, cam.max_dn());
  // At half gain the full-well clip shows instead: black + 10500 / (2 * 2.564).
  const cv::Mat half = s.render(request(100000, 3, 0.5));
  const double full_well_dn = std::round(cam.black_level_dn + cam.full_well_e * 0.5 / cam.gain_e_per_dn);
  cv::minMaxLoc(half(s.patch_rect(s.patch_count() - 1)), &lo, &hi);
  EXPECT_EQ(hi, full_well_dn);
  EXPECT_EQ(lo, full_well_dn);
}

TEST(TestPatternSource, RoiRendersTheSameScene) {
  auto s = small_source();
  FrameRequest r = request(1000, 1);
  r.roi_x = 40;
  r.roi_y = 40;
  r.roi_width = 80;
  r.roi_height = 40;
  const cv::Mat roi = s.render(r);
  ASSERT_EQ(roi.cols, 80);
  ASSERT_EQ(roi.rows, 40);
  ASSERT_EQ(roi.type(), CV_16UC1);
  const double expected = s.expected_dn(s.rate_e_per_s(40, 40), 1000, 1.0);
  EXPECT_NEAR(cv::mean(roi(cv::Rect(0, 0, 40, 40)))[0], expected, 0.02 * expected);
}

TEST(TestPatternSource, RejectsBadRequests) {
  auto s = small_source();
  FrameRequest r = request(1000);
  r.roi_x = 200;
  r.roi_width = 100;
  try {
    s.render(r);
    FAIL() << "ROI outside the sensor accepted";
  } catch (const CameraError& e) {
    EXPECT_EQ(e.kind(), CameraErrorKind::invalid_parameter);
    EXPECT_NE(std::string(e.what()).find("ROI"), std::string::npos);
  }
  EXPECT_THROW(s.render(request(0.0)), CameraError);
}

}  // namespace
}  // namespace sta
