// Pose helpers. Naming follows the ICD: T_a_b maps frame-b coordinates into frame a.
#pragma once

#include "algorithms/model/icd_types.hpp"

#include <Eigen/Geometry>
#include <array>

namespace sta {

using Matrix4Rows = std::array<std::array<double, 4>, 4>;

Pose make_pose(const Eigen::Matrix3d& R, const Eigen::Vector3d& t);
Pose pose_from_rotvec(const Eigen::Vector3d& rotvec_rad, const Eigen::Vector3d& t);
Eigen::Vector3d rotvec(const Eigen::Matrix3d& R);  // axis * angle (rad)
Eigen::Matrix3d rot_x(double rad);
Eigen::Matrix3d rot_y(double rad);
Eigen::Matrix3d rot_z(double rad);
double deg2rad(double deg);
double rad2deg(double rad);

// Largest |R^T R - I| entry and |det R - 1|: 0 for a perfect rotation.
double orthonormality_error(const Eigen::Matrix3d& R);

// Pose error as the ICD defines it: rotation vector of R_est * R_true^T and t_est - t_true,
// both in the frame the poses map into (the camera frame for T_cam_target).
struct PoseError {
  Eigen::Vector3d rotation_rad;
  Eigen::Vector3d translation_m;
};
PoseError pose_error(const Pose& T_est, const Pose& T_true);

}  // namespace sta
