// measure_rim_contrast: step and noise of a rendered rim, sectors lost to a shadow, polarity,
// and a rim that is not wholly in the frame.
#include "algorithms/preprocess/rim_contrast.hpp"

#include "disc_targets.hpp"

#include <gtest/gtest.h>

#include <random>

namespace sta::preprocess {
namespace {

// A pinhole camera without distortion: the rim's image is a circle of radius f r / z.
CameraModel pinhole() {
  CameraModel c;
  c.width = 400;
  c.height = 300;
  c.fx = c.fy = 1000;
  c.cx = 199.5;
  c.cy = 149.5;
  return c;
}

constexpr double kZ = 0.5, kR = 0.02, kOuter = 0.03;  // rim 40 px, ring out to 60 px

// A dark hole (0.1) inside a bright ring (0.8) on a grey face (0.4), centred at `c_px`,
// the left half (x < 200) darkened by `shadow`, then Gaussian pixel noise.
cv::Mat render(cv::Point2d c_px, double noise, double shadow = 1.0, unsigned seed = 1) {
  cv::Mat img(300, 400, CV_32F, cv::Scalar(0.4));
  test::add_disc(img, c_px, 1000 * kOuter / kZ, 0.4);
  test::add_disc(img, c_px, 1000 * kR / kZ, -0.7);
  img(cv::Rect(0, 0, 200, 300)) *= shadow;
  std::mt19937 rng(seed);
  std::normal_distribution<float> n(0.0F, static_cast<float>(noise));
  for (auto it = img.begin<float>(); it != img.end<float>(); ++it) *it += n(rng);
  return img;
}

RimSpec rim_at(Eigen::Vector2d c_px, int polarity = +1) {
  const CameraModel cam = pinhole();
  RimSpec r;
  r.center_cam = Eigen::Vector3d((c_px.x() - cam.cx) / cam.fx * kZ, (c_px.y() - cam.cy) / cam.fy * kZ, kZ);
  r.normal_cam = -Eigen::Vector3d::UnitZ();  // facing the camera
  r.radius_m = kR;
  r.inner_from_m = 0.4 * kR;
  r.outer_to_m = kOuter;
  r.polarity = polarity;
  return r;
}

RimContrastOptions options() {
  RimContrastOptions o;
  o.margin_px = 2.0;
  o.min_cnr = 5.0;
  return o;
}

TEST(RimContrast, StepAndNoiseOfACleanRim) {
  const cv::Mat img = render({199.5, 149.5}, 0.01);
  const auto rc = measure_rim_contrast(img, cv::Mat(), pinhole(), rim_at({199.5, 149.5}), options());
  ASSERT_TRUE(rc);
  EXPECT_NEAR(rc->radius_px, 40.0, 0.01);
  EXPECT_NEAR(rc->median_step, 0.7, 0.005);
  EXPECT_NEAR(rc->noise_sigma, 0.01, 0.001);
  EXPECT_NEAR(rc->median_cnr, 70.0, 8.0);
  EXPECT_EQ(rc->sectors_measured, 16);
  EXPECT_EQ(rc->sectors_clear, 16);
  EXPECT_DOUBLE_EQ(rc->saturated_fraction, 0.0);
}

TEST(RimContrast, AShadowedHalfLosesItsSectors) {
  const cv::Mat img = render({199.5, 149.5}, 0.01, 0.04);  // step 0.028 there: under 5 sigmas
  const auto rc = measure_rim_contrast(img, cv::Mat(), pinhole(), rim_at({199.5, 149.5}), options());
  ASSERT_TRUE(rc);
  EXPECT_EQ(rc->sectors_measured, 16);
  EXPECT_GE(rc->sectors_clear, 7);
  EXPECT_LE(rc->sectors_clear, 9);
  EXPECT_LT(rc->min_cnr, 5.0);
}

TEST(RimContrast, WrongPolarityIsNeverClear) {
  const cv::Mat img = render({199.5, 149.5}, 0.01);
  const auto rc = measure_rim_contrast(img, cv::Mat(), pinhole(), rim_at({199.5, 149.5}, -1), options());
  ASSERT_TRUE(rc);
  EXPECT_EQ(rc->sectors_clear, 0);
  EXPECT_NEAR(rc->median_step, -0.7, 0.005);
}

TEST(RimContrast, SaturatedPixelsAreLeftOutAndCounted) {
  const cv::Mat img = render({199.5, 149.5}, 0.01);
  cv::Mat invalid(img.size(), CV_8U, cv::Scalar(0));
  invalid(cv::Rect(200, 0, 200, 300)) = 255;
  const auto rc = measure_rim_contrast(img, invalid, pinhole(), rim_at({199.5, 149.5}), options());
  ASSERT_TRUE(rc);
  EXPECT_NEAR(rc->saturated_fraction, 0.5, 0.02);
  EXPECT_LE(rc->sectors_measured, 10);  // the sectors wholly on the flagged side are unmeasured
  EXPECT_NEAR(rc->median_step, 0.7, 0.005);
}

TEST(RimContrast, ARimNotWhollyInTheFrameIsNotMeasured) {
  const cv::Mat img = render({30.0, 149.5}, 0.01);
  EXPECT_FALSE(measure_rim_contrast(img, cv::Mat(), pinhole(), rim_at({30.0, 149.5}), options()));
  RimSpec away = rim_at({199.5, 149.5});
  away.normal_cam = Eigen::Vector3d::UnitZ();  // seen from behind
  EXPECT_FALSE(measure_rim_contrast(img, cv::Mat(), pinhole(), away, options()));
  RimContrastOptions wide = options();
  wide.margin_px = 25.0;  // wider than the 20 px ring: no outer band left
  EXPECT_FALSE(measure_rim_contrast(render({199.5, 149.5}, 0.01), cv::Mat(), pinhole(), rim_at({199.5, 149.5}), wide));
}

}  // namespace
}  // namespace sta::preprocess
