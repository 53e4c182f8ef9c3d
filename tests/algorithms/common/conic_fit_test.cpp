#include "algorithms/common/conic_fit.hpp"
#include "algorithms/common/edge_circle.hpp"
#include "tests/algorithms/common/bolt_image.hpp"

#include <gtest/gtest.h>
#include <opencv2/imgproc.hpp>

#include <cmath>
#include <numbers>
#include <random>

namespace sta {
namespace {

TEST(CircleFit, ExactAndNoisyShortArc) {
  std::mt19937 rng(3);
  std::normal_distribution<double> n(0, 0.05);
  std::vector<Eigen::Vector2d> pts;
  for (int i = 0; i < 40; ++i) {
    const double a = 0.3 + 1.2 * i / 39.0;  // a 70 degree arc: Kasa alone is biased here
    pts.emplace_back(100 + 50 * std::cos(a) + n(rng), -20 + 50 * std::sin(a) + n(rng));
  }
  const auto c = fit_circle(pts);
  ASSERT_TRUE(c);
  EXPECT_NEAR(c->center.x(), 100, 0.3);
  EXPECT_NEAR(c->center.y(), -20, 0.3);
  EXPECT_NEAR(c->radius, 50, 0.3);
  EXPECT_FALSE(circle_from_3_points({0, 0}, {1, 1}, {2, 2}));
}

TEST(CircleFit, RansacIgnoresOutliersAndIsDeterministic) {
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> u(-200, 200);
  std::vector<Eigen::Vector2d> pts;
  for (int i = 0; i < 12; ++i) {
    const double a = 2 * std::numbers::pi * i / 12.0;
    pts.emplace_back(10 + 80 * std::cos(a), 5 + 80 * std::sin(a));
  }
  for (int i = 0; i < 15; ++i) pts.emplace_back(u(rng), u(rng));
  RansacCircleOptions o;
  o.inlier_threshold = 0.5;
  o.seed = 42;
  const auto a = ransac_circle(pts, o);
  const auto b = ransac_circle(pts, o);
  ASSERT_TRUE(a && b);
  EXPECT_NEAR(a->circle.radius, 80, 1e-6);
  EXPECT_NEAR(a->circle.center.x(), 10, 1e-6);
  EXPECT_GE(a->inliers.size(), 12u);
  EXPECT_EQ(a->inliers, b->inliers);
  EXPECT_EQ(a->circle.center, b->circle.center);
}

TEST(EllipseFit, RecoversParametersAndScalesItsSigma) {
  std::mt19937 rng(5);
  const double s = 0.1;
  std::normal_distribution<double> n(0, s);
  std::vector<Eigen::Vector2d> pts;
  const double th = 0.4;
  for (int i = 0; i < 200; ++i) {
    const double a = 2 * std::numbers::pi * i / 200.0;
    const Eigen::Vector2d p(30 * std::cos(a), 18 * std::sin(a));
    pts.emplace_back(500 + std::cos(th) * p.x() - std::sin(th) * p.y() + n(rng), 300 + std::sin(th) * p.x() + std::cos(th) * p.y() + n(rng));
  }
  const auto e = fit_ellipse(pts);
  ASSERT_TRUE(e);
  EXPECT_NEAR(e->center.x(), 500, 0.05);
  EXPECT_NEAR(e->center.y(), 300, 0.05);
  EXPECT_NEAR(e->semi_major, 30, 0.05);
  EXPECT_NEAR(e->semi_minor, 18, 0.05);
  EXPECT_NEAR(std::remainder(e->angle_rad - th, std::numbers::pi), 0.0, 0.01);
  EXPECT_NEAR(e->rms_residual, s, 0.3 * s);
}

// The ray method alone leaves this centre 0.10 px off (pixel locking of the interpolated
// profiles); the blurred-step model fit brings it under 0.02 px.
TEST(EdgeCircle, SubPixelCentreOfABlurredDarkDiscInABrightRing) {
  // Supersampled socket (dark, r = 7.3) inside a head (bright, r = 16) on a dark face.
  const Eigen::Vector2d c(60.37, 54.81);
  test::BoltImageSpec spec;
  spec.size = 120;
  spec.blur = 1.3;
  const cv::Mat img = test::bolt_image(c, spec);
  EdgeCircleOptions o;
  o.r_min_px = 3.5;
  o.r_max_px = 11.5;
  const auto e = refine_edge_circle(img, cv::Mat(), c + Eigen::Vector2d(1.6, -1.2), o, nullptr);
  ASSERT_TRUE(e);
  EXPECT_LT((e->ellipse.center - c).norm(), 0.02);
  EXPECT_NEAR(e->ellipse.semi_major, 7.3, 0.15);
  // The same disc with half its rays masked (a glint) still gives the centre.
  cv::Mat invalid = cv::Mat::zeros(img.size(), CV_8U);
  invalid(cv::Rect(0, 0, 120, 52)).setTo(1);
  const auto h = refine_edge_circle(img, invalid, c, o, nullptr);
  ASSERT_TRUE(h);
  EXPECT_LT((h->ellipse.center - c).norm(), 0.05);
}

}  // namespace
}  // namespace sta
