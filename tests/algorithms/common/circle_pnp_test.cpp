#include "algorithms/common/circle_pnp.hpp"
#include "algorithms/geometry/camera_projection.hpp"
#include "algorithms/geometry/pose.hpp"
#include "tests/test_support.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <numbers>
#include <random>

namespace sta {
namespace {

// 12 coplanar circles on a 0.125 m ring seen from 0.8 m with a tilt: the Bit Carousel case.
struct PnpCase {
  CameraModel cam = test::icd().camera;
  Pose truth = pose_from_rotvec(Eigen::Vector3d(0.35, -0.2, 0.1), Eigen::Vector3d(0.02, -0.05, 0.8)) *
               make_pose(Eigen::Vector3d(1, -1, -1).asDiagonal(), Eigen::Vector3d::Zero());
  std::vector<CircleFeature> features(double radius, double sigma, std::mt19937* rng) const {
    std::vector<CircleFeature> f;
    std::normal_distribution<double> n(0, sigma);
    for (int i = 0; i < 12; ++i) {
      const double a = 2 * std::numbers::pi * (i + 0.1 * (i % 3)) / 12.0;
      CircleFeature c;
      c.center_target = Eigen::Vector3d(0.125 * std::cos(a), 0.125 * std::sin(a), 0.0);
      c.radius_m = radius;
      c.sigma_px = sigma;
      CirclePnpOptions exact;  // predictions in distorted pixels
      exact.distortion = DistortionHandling::kInModel;
      const Eigen::Vector2d p = circle_feature_prediction(cam, c, truth, exact);
      c.measured_px = p + (rng ? Eigen::Vector2d(n(*rng), n(*rng)) : Eigen::Vector2d::Zero());
      c.measured_undist_px = undistort_pixel(cam, c.measured_px);
      f.push_back(c);
    }
    return f;
  }
};

TEST(CirclePnp, ExactDataGivesTheExactPoseWithEveryVariantThatModelsIt) {
  PnpCase s;
  const auto f = s.features(0.02, 0.05, nullptr);
  const auto T0 = circle_pnp_initial(s.cam, f);
  ASSERT_TRUE(T0);
  for (const auto dh : {DistortionHandling::kInModel, DistortionHandling::kUndistortedPoints}) {
    CirclePnpOptions o;
    o.distortion = dh;
    const auto sol = circle_pnp_refine(s.cam, f, *T0, o);
    ASSERT_TRUE(sol);
    const auto e = pose_error(sol->T_cam_target, s.truth);
    EXPECT_LT(e.rotation_rad.norm(), 1e-7) << to_string(dh);
    EXPECT_LT(e.translation_m.norm(), 1e-7) << to_string(dh);
  }
}

TEST(CirclePnp, NaiveCentreModelIsBiasedForLargeCircles) {
  // 20 mm circles: the ellipse centre is about 1 px from the projected centre (field notes).
  PnpCase s;
  const auto f = s.features(0.02, 0.05, nullptr);
  CirclePnpOptions naive;
  naive.center_model = CenterModel::kPointProjection;
  const auto a = circle_pnp_refine(s.cam, f, *circle_pnp_initial(s.cam, f), naive);
  ASSERT_TRUE(a);
  // The pose absorbs the centre bias almost entirely (residual RMS stays below 0.01 px), so
  // the bias shows as a pose error, not as a residual.
  EXPECT_GT(pose_error(a->T_cam_target, s.truth).translation_m.norm(), 1e-4);
}

TEST(CirclePnp, CovarianceMatchesMonteCarloScatter) {
  PnpCase s;
  std::mt19937 rng(2024);
  const double sigma = 0.1;
  std::vector<Eigen::Matrix<double, 6, 1>> errs;
  Eigen::Matrix<double, 6, 6> crb = Eigen::Matrix<double, 6, 6>::Zero();
  const int trials = 150;
  for (int t = 0; t < trials; ++t) {
    const auto f = s.features(0.003, sigma, &rng);
    const auto sol = circle_pnp_refine(s.cam, f, *circle_pnp_initial(s.cam, f), CirclePnpOptions{});
    ASSERT_TRUE(sol);
    const auto e = pose_error(sol->T_cam_target, s.truth);
    Eigen::Matrix<double, 6, 1> v;
    v << e.rotation_rad, e.translation_m;
    errs.push_back(v);
    crb = sol->crb;  // depends on the geometry only
    // Reported covariance is never below the bound (it is scaled by max(1, chi2/dof)).
    EXPECT_GE(sol->covariance(5, 5), sol->crb(5, 5) * (1 - 1e-9));
  }
  for (int i = 0; i < 6; ++i) {
    double var = 0;
    for (const auto& e : errs) var += e[i] * e[i];
    var /= trials;
    // The estimator reaches the Cramer-Rao bound: empirical variance within sampling error.
    EXPECT_NEAR(var / crb(i, i), 1.0, 0.3) << "axis " << i;
  }
}

}  // namespace
}  // namespace sta
