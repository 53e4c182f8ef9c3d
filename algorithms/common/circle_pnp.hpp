// Pose from images of 3D circles (bolt heads, marks): a global start (SQPnP / IPPE) and a
// Ceres refinement of the reprojection error with the lens distortion inside the
// projection model and, optionally, the perspective shift of circle centres modelled
// (the image of a circle centre is not the centre of the circle's image ellipse).
// Also the pose covariance: the measurement part (its Cramer-Rao bound from the feature
// sigmas, scaled by the residual scatter) plus the part the camera's stated calibration
// uncertainty adds, which no amount of image data removes. Pure.
#pragma once

#include "algorithms/common/pose_estimate.hpp"
#include "algorithms/model/icd_types.hpp"

#include <Eigen/Core>

#include <array>
#include <optional>
#include <span>
#include <string>
#include <vector>

namespace sta {

// How a circle's measured image centre is predicted from a pose.
enum class CenterModel {
  kPointProjection,  // project the 3D circle centre (the published method)
  kEllipseCenter,    // centre of the projected ellipse (exact under the pinhole model)
};

// Where the distortion sits.
enum class DistortionHandling {
  kInModel,            // residuals in distorted pixels, distortion inside the prediction
  kUndistortedPoints,  // measurements undistorted first, residuals in undistorted pixels
};

std::string to_string(CenterModel m);
std::string to_string(DistortionHandling d);

struct CircleFeature {
  Eigen::Vector3d center_target = Eigen::Vector3d::Zero();  // circle centre, target frame
  Eigen::Vector3d normal_target = Eigen::Vector3d::UnitZ();
  double radius_m = 0.0;
  Eigen::Vector2d measured_px = Eigen::Vector2d::Zero();         // image (distorted) pixels
  Eigen::Vector2d measured_undist_px = Eigen::Vector2d::Zero();  // undistorted pixels (same K)
  double sigma_px = 0.1;  // 1-sigma per axis of the measured centre
  // The measurement's full 2x2 covariance (px^2, in the units `distortion` implies: undistorted
  // px by default) when it is not isotropic, e.g. a corner from two fitted edge lines, whose
  // error lies mostly across the edges; zero: isotropic sigma_px. sigma_px should still hold
  // sqrt(trace / 2) (what a reader of one number sees).
  Eigen::Matrix2d covariance_px = Eigen::Matrix2d::Zero();
};

// W with W^T W = covariance^-1 (W (prediction - measurement) is the whitened residual); the
// isotropic I / sigma_px when the feature has no full covariance.
Eigen::Matrix2d feature_whitening(const CircleFeature& f);

// The feature's squared Mahalanobis length of a residual r (px).
double whitened_norm2(const CircleFeature& f, const Eigen::Vector2d& r_px);

struct CirclePnpOptions {
  CenterModel center_model = CenterModel::kEllipseCenter;
  // Undistorted points by default: the distorted image of a circle is not an ellipse, so an
  // ellipse fitted in distorted pixels is off the distorted conic centre by a few thousandths
  // of a pixel at 24 px radius, which the evaluation shows as a 6 um depth bias at the close
  // viewpoint (docs/figures.md). Edge points undistorted first lie on an exact conic.
  DistortionHandling distortion = DistortionHandling::kUndistortedPoints;
  int max_iterations = 50;
};

using Matrix6d = Eigen::Matrix<double, 6, 6>;

struct CirclePnpSolution {
  Pose T_cam_target = Pose::Identity();
  // Order: rotation vector of the left perturbation (rad, camera frame), then translation
  // (m, camera frame) - the order and frame of sta-result/1.
  // The Cramer-Rao bound from the per-feature sigmas alone: measurement noise with an exact
  // camera. It does not include the calibration uncertainty (a bound on what the image data
  // can tell, not on how far the pose can be off).
  Matrix6d crb = Matrix6d::Zero();
  Matrix6d measurement_covariance = Matrix6d::Zero();  // crb * max(1, chi2/dof)
  // J_theta Sigma_theta J_theta^T: the pose error that intrinsics off by the camera's stated
  // calibration_uncertainty cause (zero when the camera states none).
  Matrix6d calibration_covariance = Matrix6d::Zero();
  Matrix6d covariance = Matrix6d::Zero();  // measurement + calibration: what sta-result/1 reports
  // J_theta = d(pose)/d(fx, fy, cx, cy, k1, k2) at the solution (rows: pose order above).
  Matrix6d d_pose_d_intrinsics = Matrix6d::Zero();
  std::vector<Eigen::Vector2d> residuals_px;  // prediction - measurement, per feature
  double rms_px = 0.0;
  double chi2 = 0.0;  // sum of whitened squared residuals
  int dof = 0;
  bool converged = false;
};

// An estimate's pose fields (T_cam_target, covariance and its measurement / calibration
// parts, crb, reprojection_rms_px, chi2_per_dof) from a solution.
void adopt_pose_solution(PoseEstimate& L, const CirclePnpSolution& s);

// Global start: SQPnP on the undistorted normalised centres (IPPE when SQPnP fails).
// Needs 4 features or more; nullopt when the solvers give nothing in front of the camera.
std::optional<Pose> circle_pnp_initial(const CameraModel& cam, std::span<const CircleFeature> features);

// Least-squares refinement from T0. Needs 3 features or more.
std::optional<CirclePnpSolution> circle_pnp_refine(const CameraModel& cam, std::span<const CircleFeature> features,
                                                   const Pose& T0, const CirclePnpOptions& opt);

// Predicted measurement of one feature for a pose, in the units `distortion` implies.
Eigen::Vector2d circle_feature_prediction(const CameraModel& cam, const CircleFeature& f, const Pose& T_cam_target,
                                          const CirclePnpOptions& opt);

// Finite-difference steps for the intrinsics (fx, fy, cx, cy in px; k1, k2): small against
// their calibration sigmas, large against the 1e-12 convergence of the undistortion.
inline constexpr std::array<double, 6> kIntrinsicDiffStep = {1e-2, 1e-2, 1e-2, 1e-2, 1e-5, 1e-5};

// The camera with intrinsic `index` (0..5: fx, fy, cx, cy, k1, k2, the order of
// CalibrationUncertainty::covariance) moved by `delta`.
CameraModel perturb_intrinsic(CameraModel cam, int index, double delta);

// The pose moved by a left perturbation dx (rotation vector, translation; the covariance order).
Pose perturb_pose(const Pose& T, const Eigen::Matrix<double, 6, 1>& dx);

}  // namespace sta
