// Pose from images of 3D circles (bolt heads, marks): a global start (SQPnP / IPPE) and a
// Ceres refinement of the reprojection error with the lens distortion inside the
// projection model and, optionally, the perspective shift of circle centres modelled
// (the image of a circle centre is not the centre of the circle's image ellipse).
// Also the pose covariance and its Cramer-Rao bound. Pure.
#pragma once

#include "algorithms/model/icd_types.hpp"

#include <Eigen/Core>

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
};

struct CirclePnpOptions {
  CenterModel center_model = CenterModel::kEllipseCenter;
  // Undistorted points by default: the distorted image of a circle is not an ellipse, so an
  // ellipse fitted in distorted pixels is off the distorted conic centre by a few thousandths
  // of a pixel at 24 px radius, which the evaluation shows as a 6 um depth bias at the close
  // viewpoint (docs/figures.md). Edge points undistorted first lie on an exact conic.
  DistortionHandling distortion = DistortionHandling::kUndistortedPoints;
  int max_iterations = 50;
};

struct CirclePnpSolution {
  Pose T_cam_target = Pose::Identity();
  // Order: rotation vector of the left perturbation (rad, camera frame), then translation
  // (m, camera frame) - the order and frame of sta-result/1.
  Eigen::Matrix<double, 6, 6> crb = Eigen::Matrix<double, 6, 6>::Zero();         // from the per-feature sigmas
  Eigen::Matrix<double, 6, 6> covariance = Eigen::Matrix<double, 6, 6>::Zero();  // crb * max(1, chi2/dof)
  std::vector<Eigen::Vector2d> residuals_px;  // prediction - measurement, per feature
  double rms_px = 0.0;
  double chi2 = 0.0;  // sum of whitened squared residuals
  int dof = 0;
  bool converged = false;
};

// Global start: SQPnP on the undistorted normalised centres (IPPE when SQPnP fails).
// Needs 4 features or more; nullopt when the solvers give nothing in front of the camera.
std::optional<Pose> circle_pnp_initial(const CameraModel& cam, std::span<const CircleFeature> features);

// Least-squares refinement from T0. Needs 3 features or more.
std::optional<CirclePnpSolution> circle_pnp_refine(const CameraModel& cam, std::span<const CircleFeature> features,
                                                   const Pose& T0, const CirclePnpOptions& opt);

// Predicted measurement of one feature for a pose, in the units `distortion` implies.
Eigen::Vector2d circle_feature_prediction(const CameraModel& cam, const CircleFeature& f, const Pose& T_cam_target,
                                          const CirclePnpOptions& opt);

}  // namespace sta
