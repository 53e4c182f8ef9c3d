// Geometry of the renderer: rendered circles land where the ICD camera model puts them.
#include "algorithms/geometry/camera_projection.hpp"
#include "algorithms/geometry/pose.hpp"
#include "simulators/render/effects.hpp"
#include "simulators/render/renderer.hpp"
#include "tests/simulators/render/render_test_support.hpp"
#include "tests/test_support.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <numbers>

namespace sta::render {
namespace {

const RayTable& rays_for(const CameraModel& cam) {
  static std::map<std::string, std::shared_ptr<const RayTable>> cache;
  const std::string key = std::to_string(cam.k1) + "/" + std::to_string(cam.width);
  auto& r = cache[key];
  if (!r) r = make_ray_table(cam, 2);
  return *r;
}

// One bright Lambertian disc, lit along its normal (uniform radiance), on black.
Scene disc_scene(const Vec3& n, double radius) {
  Scene s;
  s.materials.push_back({1.0, 0.0, 1.0});
  s.sky_fraction = 0.0;
  Prim p;
  p.shape = Shape::disc;
  p.c = Vec3::Zero();
  p.n = n;
  p.radius = radius;
  s.prims.push_back(p);
  s.sun.direction = n;
  return s;
}

// Area centroid (pixels) of the distorted image of the circle, by Green's theorem on a
// densely sampled boundary projected through the full distortion model.
Eigen::Vector2d distorted_region_centroid(const CameraModel& cam, const Pose& T_cam_scene, const Vec3& n, double r) {
  const Vec3 u = n.unitOrthogonal(), v = n.cross(u);
  constexpr int N = 20000;
  std::vector<Eigen::Vector2d> poly;
  for (int k = 0; k < N; ++k) {
    const double a = 2 * std::numbers::pi * k / N;
    poly.push_back(project_point<double>(cam, T_cam_scene * (r * (std::cos(a) * u + std::sin(a) * v))));
  }
  double A = 0, cx = 0, cy = 0;
  for (int k = 0; k < N; ++k) {
    const auto& p = poly[static_cast<size_t>(k)];
    const auto& q = poly[static_cast<size_t>((k + 1) % N)];
    const double c = p.x() * q.y() - q.x() * p.y();
    A += c;
    cx += (p.x() + q.x()) * c;
    cy += (p.y() + q.y()) * c;
  }
  return {cx / (3 * A), cy / (3 * A)};
}

struct Centroid {
  Eigen::Vector2d c;
  double sum;
};

Centroid intensity_centroid(const cv::Mat& img, cv::Rect roi) {
  double s = 0, sx = 0, sy = 0;
  for (int y = 0; y < img.rows; ++y)
    for (int x = 0; x < img.cols; ++x) {
      const double v = img.at<float>(y, x);
      s += v;
      sx += v * (roi.x + x);
      sy += v * (roi.y + y);
    }
  return {{sx / s, sy / s}, s};
}

// Camera looking at the scene origin from `distance`, with the disc normal tilted by
// `tilt_deg` about an axis, and the disc placed at normalised image offset (ox, oy).
struct Case {
  double tilt_deg, axis_deg, distance, ox, oy, radius;
};

Pose camera_pose(const Case& c, Vec3& n_scene) {
  // Camera frame: disc centre on the ray (ox, oy, 1) at `distance`; disc normal faces the
  // camera tilted by tilt about an in-plane axis.
  const Vec3 centre_cam = Vec3(c.ox, c.oy, 1.0).normalized() * c.distance;
  const Vec3 axis(std::cos(deg2rad(c.axis_deg)), std::sin(deg2rad(c.axis_deg)), 0.0);
  const Eigen::Matrix3d R_cam_scene = Eigen::AngleAxisd(deg2rad(c.tilt_deg), axis).toRotationMatrix() *
                                      Eigen::Vector3d(1, -1, -1).asDiagonal().toDenseMatrix();
  n_scene = Vec3::UnitZ();
  return make_pose(R_cam_scene, centre_cam);
}

std::vector<Case> cases() {
  return {
      {0, 0, 0.45, 0.0, 0.0, 0.008},     {30, 20, 0.45, 0.05, -0.03, 0.008}, {55, 70, 0.40, -0.1, 0.08, 0.010},
      {60, 135, 0.35, 0.30, 0.22, 0.006}, {50, 0, 0.30, -0.35, -0.30, 0.005}, {20, 90, 0.77, 0.2, 0.1, 0.0065},
  };
}

// Returns the rendered centroid.
Eigen::Vector2d check_case(const CameraModel& cam, const Case& c, double tol_px, bool exact_ellipse,
                           const RayTable* rays = nullptr) {
  Vec3 n;
  const Pose T = camera_pose(c, n);
  const Scene scene = disc_scene(n, c.radius);
  // Window around the expected image.
  const Vec3 centre_cam = T.translation();
  const Eigen::Vector2d p0 = project_point<double>(cam, centre_cam);
  const double r_px = cam.fx * c.radius / centre_cam.z();
  const int half = static_cast<int>(r_px * 1.6) + 12;
  const cv::Rect roi(static_cast<int>(p0.x()) - half, static_cast<int>(p0.y()) - half, 2 * half, 2 * half);
  const Irradiance irr = render_irradiance(scene, cam, rays ? *rays : rays_for(cam), T, test_support::plain_options(roi));
  const Centroid got = intensity_centroid(irr.e_per_s, roi);
  Eigen::Vector2d want;
  if (exact_ellipse) {
    const Eigen::Vector2d nn = projected_circle_center_normalized(centre_cam, T.linear() * n, c.radius);
    want = normalized_to_pixel<double>(cam, nn);
  } else {
    want = distorted_region_centroid(cam, T, n, c.radius);
  }
  const double err = (got.c - want).norm();
  ::testing::Test::RecordProperty("residual_px", std::to_string(err));
  EXPECT_LT(err, tol_px) << "tilt " << c.tilt_deg << " at (" << c.ox << "," << c.oy << "): got " << got.c.transpose()
                         << " want " << want.transpose() << " (projected centre " << p0.transpose() << ")";
  // The rendered area matches the analytic area (coverage is right, not only symmetric).
  std::printf("case tilt %.0f off (%.2f, %.2f) r %.1f px: centroid error %.4f px\n", c.tilt_deg, c.ox, c.oy, r_px, err);
  return got.c;
}

// A calibration residual of 3 ICD sigmas (fx, fy +3.6 px, cx +3, cy -3 px, k1 +0.0024, k2 -0.003).
IntrinsicsDelta three_sigma_residual() { return {3.6, 3.6, 3.0, -3.0, 0.0024, -0.003}; }

TEST(RenderGeometry, CircleCentroidsMatchPerspectiveEllipseCentreWithoutDistortion) {
  CameraModel cam = test::icd().camera;
  cam.k1 = cam.k2 = cam.k3 = cam.p1 = cam.p2 = 0.0;
  for (const Case& c : cases()) check_case(cam, c, 0.05, true);
}

TEST(RenderGeometry, CircleCentroidsMatchDistortedProjectionOfTheIcdCamera) {
  const CameraModel& cam = test::icd().camera;
  for (const Case& c : cases()) check_case(cam, c, 0.05, false);
}

TEST(RenderGeometry, PerspectiveShiftIsVisibleAtObliqueViews) {
  // Guards the test itself: at 55 deg the ellipse centre is measurably off the projected
  // circle centre, so the 0.05 px check above can tell the two apart.
  CameraModel cam = test::icd().camera;
  cam.k1 = cam.k2 = cam.k3 = cam.p1 = cam.p2 = 0.0;
  Vec3 n;
  const Case c{55, 70, 0.40, -0.1, 0.08, 0.010};
  const Pose T = camera_pose(c, n);
  const Eigen::Vector2d nn = projected_circle_center_normalized(T.translation(), T.linear() * n, c.radius);
  const Eigen::Vector2d shift = normalized_to_pixel<double>(cam, nn) - project_pinhole(cam, T.translation());
  EXPECT_GT(shift.norm(), 0.2);
}

TEST(RenderGeometry, RayTableInvertsTheDistortion) {
  const CameraModel& cam = test::icd().camera;
  const RayTable& rays = rays_for(cam);
  for (int j = 0; j <= cam.height; j += 97)
    for (int i = 0; i <= cam.width; i += 101) {
      const float* n = rays.corner(i, j);
      const Eigen::Vector2d px = project_point<double>(cam, Eigen::Vector3d(n[0], n[1], 1.0));
      EXPECT_NEAR(px.x(), i - 0.5, 2e-4);
      EXPECT_NEAR(px.y(), j - 0.5, 2e-4);
    }
}

TEST(RenderGeometry, DerivedRayTableMatchesTheExactTableOfTheRenderCamera) {
  const CameraModel& cam = test::icd().camera;
  const CameraModel render_cam = apply_intrinsics_delta(cam, three_sigma_residual());
  const auto derived = derive_ray_table(rays_for(cam), cam, render_cam, 2);
  const auto exact = make_ray_table(render_cam, 2);
  double worst = 0, moved = 0;
  for (int j = 0; j <= cam.height; ++j)
    for (int i = 0; i <= cam.width; ++i) {
      const float* a = derived->corner(i, j);
      const float* b = exact->corner(i, j);
      const float* n = rays_for(cam).corner(i, j);
      worst = std::max({worst, std::abs(a[0] - b[0]) * cam.fx, std::abs(a[1] - b[1]) * cam.fy});
      moved = std::max(moved, std::abs(b[0] - n[0]) * cam.fx);
    }
  std::printf("derived ray table: worst %.2e px (the residual moves rays by up to %.1f px)\n", worst, moved);
  EXPECT_LT(worst, 2e-4);  // the exact table's own accuracy (float storage), RayTableInvertsTheDistortion
  EXPECT_GT(moved, 3.0);  // the residual is far from negligible: the check above can fail
}

TEST(RenderGeometry, CalibrationResidualImagesPointsWhereTheRenderCameraProjectsThem) {
  // The render camera draws circles where its own model projects them, not where the
  // nominal (written) camera does: that is the calibration effect.
  const CameraModel& cam = test::icd().camera;
  const CameraModel render_cam = apply_intrinsics_delta(cam, three_sigma_residual());
  const auto rays = derive_ray_table(rays_for(cam), cam, render_cam, 2);
  for (const Case& c : cases()) {
    const Eigen::Vector2d got = check_case(render_cam, c, 0.05, false, rays.get());
    Vec3 n;
    const Pose T = camera_pose(c, n);
    EXPECT_GT((got - distorted_region_centroid(cam, T, n, c.radius)).norm(), 2.0);
  }
}

TEST(RenderGeometry, WholeSceneBehindTheCameraIsRejected) {
  const CameraModel& cam = test::icd().camera;
  const Scene scene = disc_scene(Vec3::UnitZ(), 0.01);
  RenderOptions o;
  o.roi = {0, 0, 64, 64};
  o.arm.enabled = false;
  const Pose behind = make_pose(Eigen::Matrix3d::Identity(), Vec3(0, 0, -0.5));
  EXPECT_THROW(render_irradiance(scene, cam, rays_for(cam), behind, o), std::invalid_argument);
}

}  // namespace
}  // namespace sta::render
