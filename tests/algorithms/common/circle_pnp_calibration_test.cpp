// The camera's stated calibration uncertainty in the pose covariance (issue 11). Pure
// geometry: circle features projected through cameras whose intrinsics are drawn from the
// ICD's stated sigmas, solved with the written (nominal) camera, as a bench would.
#include "algorithms/common/circle_pnp.hpp"
#include "algorithms/geometry/camera_projection.hpp"
#include "algorithms/geometry/pose.hpp"
#include "tests/test_support.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <numbers>
#include <random>

namespace sta {
namespace {

using Vector6d = Eigen::Matrix<double, 6, 1>;

// The Bit Carousel's static ring (12 bolts, 0.125 m) at the far viewpoint's depth (0.8 m).
struct Scene {
  CameraModel nominal = test::icd().camera;  // what the capture's camera file says
  Pose truth = pose_from_rotvec(Eigen::Vector3d(0.35, -0.2, 0.1), Eigen::Vector3d(0.02, -0.05, 0.8)) *
               make_pose(Eigen::Vector3d(1, -1, -1).asDiagonal(), Eigen::Vector3d::Zero());
  double noise_px = 0.03;

  // Features seen through `real` (the camera as it is), undistorted with the nominal model.
  std::vector<CircleFeature> features(const CameraModel& real, std::mt19937* rng) const {
    std::normal_distribution<double> n(0, noise_px);
    std::vector<CircleFeature> out;
    for (int i = 0; i < 12; ++i) {
      const double a = 2 * std::numbers::pi * (i + 0.1 * (i % 3)) / 12.0;
      CircleFeature c;
      c.center_target = Eigen::Vector3d(0.125 * std::cos(a), 0.125 * std::sin(a), 0.0);
      c.radius_m = 0.003;
      c.sigma_px = noise_px;
      CirclePnpOptions exact;
      exact.distortion = DistortionHandling::kInModel;
      c.measured_px = circle_feature_prediction(real, c, truth, exact) + (rng ? Eigen::Vector2d(n(*rng), n(*rng)) : Eigen::Vector2d::Zero());
      c.measured_undist_px = undistort_pixel(nominal, c.measured_px);
      out.push_back(c);
    }
    return out;
  }

  // A real camera: the nominal one off by a draw from the stated sigmas (fx and fy together).
  CameraModel draw_real(std::mt19937& rng, double scale = 1.0) const {
    std::normal_distribution<double> g(0, 1);
    const auto& u = nominal.calibration_sigma;
    CameraModel c = nominal;
    const double f = g(rng);
    c.fx += scale * u.fx * f;
    c.fy += scale * u.fy * f;
    c.cx += scale * u.cx * g(rng);
    c.cy += scale * u.cy * g(rng);
    c.k1 += scale * u.k1 * g(rng);
    c.k2 += scale * u.k2 * g(rng);
    return c;
  }

  CirclePnpSolution solve(const std::vector<CircleFeature>& f, const CirclePnpOptions& opt) const {
    const auto sol = circle_pnp_refine(nominal, f, *circle_pnp_initial(nominal, f), opt);
    EXPECT_TRUE(sol);
    return *sol;
  }
};

Vector6d error_of(const Pose& est, const Pose& truth) {
  const PoseError e = pose_error(est, truth);
  Vector6d v;
  v << e.rotation_rad, e.translation_m;
  return v;
}

double mahalanobis2(const Vector6d& e, const Eigen::Matrix<double, 6, 6>& C) { return e.dot(C.ldlt().solve(e)); }
double mahalanobis2_t(const Vector6d& e, const Eigen::Matrix<double, 6, 6>& C) {
  const Eigen::Vector3d t = e.tail<3>();
  return t.dot(C.bottomRightCorner<3, 3>().ldlt().solve(t));
}

double percentile(std::vector<double> v, double p) {
  std::sort(v.begin(), v.end());
  return v[std::min(v.size() - 1, static_cast<size_t>(p * static_cast<double>(v.size())))];
}

TEST(CirclePnpCalibration, TheIcdStatesItsCalibrationUncertainty) {
  // The test below is only meaningful with a stated uncertainty.
  ASSERT_TRUE(test::icd().camera.calibration_sigma.any());
}

TEST(CirclePnpCalibration, JacobianMatchesAResolveWithShiftedIntrinsics) {
  // d(pose)/d(intrinsics) by implicit differentiation against the pose re-solved with each
  // intrinsic moved by its sigma (data from the nominal camera, noise-free).
  Scene s;
  for (const auto dh : {DistortionHandling::kUndistortedPoints, DistortionHandling::kInModel}) {
    CirclePnpOptions o;
    o.distortion = dh;
    const auto f = s.features(s.nominal, nullptr);
    const auto sol = s.solve(f, o);
    const std::array<double, 6> step = {1.2, 1.2, 1.0, 1.0, 0.0008, 0.001};
    for (int k = 0; k < 6; ++k) {
      const CameraModel moved = perturb_intrinsic(s.nominal, k, step[static_cast<size_t>(k)]);
      std::vector<CircleFeature> g = f;  // the same distorted pixels, read with the moved camera
      for (auto& c : g) c.measured_undist_px = undistort_pixel(moved, c.measured_px);
      const auto resolved = circle_pnp_refine(moved, g, sol.T_cam_target, o);
      ASSERT_TRUE(resolved);
      const Vector6d dx = error_of(resolved->T_cam_target, sol.T_cam_target);
      const Vector6d lin = sol.d_pose_d_intrinsics.col(k) * step[static_cast<size_t>(k)];
      EXPECT_LT((dx - lin).norm(), 0.02 * dx.norm() + 1e-9) << to_string(dh) << " intrinsic " << k << "\nresolved " << dx.transpose()
                                                            << "\nlinear   " << lin.transpose();
    }
    // A principal point off by 1 px moves the pose sideways by about z/f.
    const double z = s.truth.translation().z();
    EXPECT_NEAR(std::abs(sol.d_pose_d_intrinsics(3, 2)), z / s.nominal.fx, 0.2 * z / s.nominal.fx);
  }
}

TEST(CirclePnpCalibration, NoStatedUncertaintyAddsNothing) {
  Scene s;
  s.nominal.calibration_sigma = {};
  std::mt19937 rng(3);
  const auto sol = s.solve(s.features(s.nominal, &rng), CirclePnpOptions{});
  EXPECT_TRUE(sol.calibration_covariance.isZero());
  EXPECT_EQ(sol.covariance, sol.measurement_covariance);
}

// The acceptance test of issue 11: with the camera really off by draws from its stated
// uncertainty, the reported covariance describes the pose error (Mahalanobis distance
// chi-square with 6 dof), where the measurement-only covariance is off by orders of magnitude.
TEST(CirclePnpCalibration, MahalanobisDistanceIsChiSquareWhenTheCameraIsOffByItsStatedSigma) {
  Scene s;
  std::mt19937 rng(11);
  const int trials = 400;
  for (const auto dh : {DistortionHandling::kUndistortedPoints, DistortionHandling::kInModel}) {
    CirclePnpOptions o;
    o.distortion = dh;
    std::vector<double> d2, d2_meas, dt;
    for (int t = 0; t < trials; ++t) {
      const auto sol = s.solve(s.features(s.draw_real(rng), &rng), o);
      const Vector6d e = error_of(sol.T_cam_target, s.truth);
      d2.push_back(mahalanobis2(e, sol.covariance));
      d2_meas.push_back(mahalanobis2(e, sol.measurement_covariance));
      dt.push_back(std::sqrt(mahalanobis2_t(e, sol.covariance)));
    }
    double mean = 0, mean_meas = 0;
    for (size_t i = 0; i < d2.size(); ++i) {
      mean += d2[i] / trials;
      mean_meas += d2_meas[i] / trials;
    }
    const double p95 = percentile(d2, 0.95), p95_meas = percentile(d2_meas, 0.95);
    const double dt_max = *std::max_element(dt.begin(), dt.end());
    std::printf("[%s] mean d^2 %.2f (measurement only %.0f), p95 d^2 %.2f (measurement only %.0f), "
                "translation Mahalanobis p99 %.2f max %.2f\n",
                to_string(dh).c_str(), mean, mean_meas, p95, p95_meas, percentile(dt, 0.99), dt_max);
    // Chi-square, 6 dof: mean 6 (sampling sd of the mean of 400: 0.17), p95 12.6.
    EXPECT_GT(mean, 4.8) << to_string(dh);
    EXPECT_LT(mean, 7.2) << to_string(dh);
    EXPECT_LT(p95, 16.8) << to_string(dh);  // chi2(6) at 0.99
    // Translation: under 4 reported sigmas (chi2(3) above 16: 0.1 % of draws).
    EXPECT_LT(percentile(dt, 0.99), 4.0) << to_string(dh);
    // Without the calibration term the same errors read as tens to hundreds of sigmas.
    EXPECT_GT(mean_meas, 100.0) << to_string(dh);
  }
}

}  // namespace
}  // namespace sta
