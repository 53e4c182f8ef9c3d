// What every target's localizer reports about its pose (the sta-result/1 fields), in one
// place so that the Bit Carousel, the OS container and the tag boards fill and publish it alike.
#pragma once

#include "algorithms/model/icd_types.hpp"

#include <Eigen/Core>

#include <optional>
#include <string>

namespace sta {

struct PoseEstimate {
  std::string status = "failed";  // ok | alarm | failed (sta-result/1)
  std::string error;              // one sentence when not ok
  std::optional<Pose> T_cam_target;
  // Rotvec then t, camera frame: measurement + calibration (what sta-result/1 reports).
  Eigen::Matrix<double, 6, 6> covariance = Eigen::Matrix<double, 6, 6>::Zero();
  // The two parts: the features' measurement noise (CRB scaled by the residual scatter), and
  // the camera's stated calibration uncertainty propagated through the pose (a pose error no
  // localizer can remove: a principal point off by 1 px moves the pose sideways by z/f).
  Eigen::Matrix<double, 6, 6> covariance_measurement = Eigen::Matrix<double, 6, 6>::Zero();
  Eigen::Matrix<double, 6, 6> covariance_calibration = Eigen::Matrix<double, 6, 6>::Zero();
  Eigen::Matrix<double, 6, 6> crb = Eigen::Matrix<double, 6, 6>::Zero();  // measurement-only bound (exact camera)
  double reprojection_rms_px = 0.0;
  double chi2_per_dof = 0.0;
};

}  // namespace sta
