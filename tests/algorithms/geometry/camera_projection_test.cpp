#include "algorithms/geometry/camera_projection.hpp"
#include "algorithms/geometry/pose.hpp"
#include "tests/test_support.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <numbers>

namespace sta {
namespace {

TEST(CameraProjection, DistortionMatchesHandComputedValue) {
  // (x, y) = (0.1, 0.05) through k1, k2, p1, p2 of the reference camera, by hand:
  // r2 = 0.0125, radial = 0.9989925, xd = 0.099897125, yd = 0.049952.
  const auto& cam = test::icd().camera;
  const Eigen::Vector2d px = project_point<double>(cam, Eigen::Vector3d(0.1, 0.05, 1.0));
  EXPECT_NEAR(px.x(), 1469.623339867, 1e-6);
  EXPECT_NEAR(px.y(), 1146.570139136, 1e-6);
}

TEST(CameraProjection, PrincipalPointProjectsToItself) {
  const auto& cam = test::icd().camera;
  const Eigen::Vector2d px = project_point<double>(cam, Eigen::Vector3d(0, 0, 2.0));
  EXPECT_DOUBLE_EQ(px.x(), cam.cx);
  EXPECT_DOUBLE_EQ(px.y(), cam.cy);
}

TEST(CameraProjection, UndistortInvertsDistortOverTheWholeSensor) {
  const auto& cam = test::icd().camera;
  double worst = 0.0;
  for (double v = 0; v < cam.height; v += 97.3)
    for (double u = 0; u < cam.width; u += 101.7) {
      const Eigen::Vector2d n = undistort_to_normalized(cam, {u, v});
      const Eigen::Vector2d back = normalized_to_pixel<double>(cam, distort_normalized<double>(cam, n));
      worst = std::max(worst, (back - Eigen::Vector2d(u, v)).norm());
    }
  EXPECT_LT(worst, 1e-8);
}

TEST(CameraProjection, PixelRayIsUnitAndReprojects) {
  const auto& cam = test::icd().camera;
  const Eigen::Vector2d px(2400.0, 30.0);
  const Eigen::Vector3d ray = pixel_ray(cam, px);
  EXPECT_NEAR(ray.norm(), 1.0, 1e-12);
  EXPECT_LT((project_point<double>(cam, Eigen::Vector3d(0.7 * ray)) - px).norm(), 1e-8);
}

// Ellipse centre by brute force: the points of extreme x (and y) of an ellipse are
// symmetric about its centre, so the centre is the midpoint of the extremes.
Eigen::Vector2d sampled_ellipse_center(const Eigen::Vector3d& c, const Eigen::Vector3d& n, double r) {
  const Eigen::Vector3d u = n.normalized().unitOrthogonal();
  const Eigen::Vector3d v = n.normalized().cross(u);
  double xmin = std::numeric_limits<double>::max(), xmax = -xmin, ymin = xmin, ymax = -xmin;
  constexpr int kSamples = 400000;
  for (int i = 0; i < kSamples; ++i) {
    const double t = 2.0 * std::numbers::pi * i / kSamples;
    const Eigen::Vector3d p = c + r * (std::cos(t) * u + std::sin(t) * v);
    const double x = p.x() / p.z(), y = p.y() / p.z();
    xmin = std::min(xmin, x);
    xmax = std::max(xmax, x);
    ymin = std::min(ymin, y);
    ymax = std::max(ymax, y);
  }
  return {0.5 * (xmin + xmax), 0.5 * (ymin + ymax)};
}

TEST(CameraProjection, ProjectedCircleCentreIsTheEllipseCentre) {
  const Eigen::Vector3d c(0.12, -0.08, 0.6);
  const Eigen::Vector3d n = rot_x(deg2rad(30)) * rot_y(deg2rad(-20)) * Eigen::Vector3d(0, 0, -1);
  const double r = 0.02;
  const Eigen::Vector2d analytic = projected_circle_center_normalized(c, n, r);
  const Eigen::Vector2d sampled = sampled_ellipse_center(c, n, r);
  EXPECT_LT((analytic - sampled).norm() * 2463.768, 1e-3);  // pixels
  // ...and it differs from the projection of the circle centre by a measurable amount.
  const Eigen::Vector2d naive(c.x() / c.z(), c.y() / c.z());
  EXPECT_GT((analytic - naive).norm() * 2463.768, 0.3);
}

TEST(CameraProjection, FrontoParallelCircleCentreIsUnshifted) {
  const Eigen::Vector3d c(0.05, 0.02, 0.5);
  const Eigen::Vector2d centre = projected_circle_center_normalized(c, Eigen::Vector3d(0, 0, -1), 0.01);
  EXPECT_NEAR(centre.x(), 0.1, 1e-12);
  EXPECT_NEAR(centre.y(), 0.04, 1e-12);
}

TEST(CameraModel, VignettingAndDefocusFollowTheIcdFormulas) {
  const auto& cam = test::icd().camera;
  EXPECT_DOUBLE_EQ(cam.vignetting_at(cam.cx, cam.cy), 1.0);
  EXPECT_NEAR(cam.vignetting_at(cam.cx + cam.width / 2.0, cam.cy + cam.height / 2.0), 0.74, 1e-9);
  EXPECT_NEAR(cam.defocus_blur_px(0.45), 0.0, 1e-12);
  // The ICD comments: about 3 px at 0.30 m and 2.6 px at 0.80 m.
  EXPECT_NEAR(cam.defocus_blur_px(0.30), 3.0, 0.15);
  EXPECT_NEAR(cam.defocus_blur_px(0.80), 2.6, 0.15);
}

}  // namespace
}  // namespace sta
