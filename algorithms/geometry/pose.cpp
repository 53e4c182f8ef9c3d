#include "algorithms/geometry/pose.hpp"

#include <algorithm>
#include <cmath>
#include <numbers>

namespace sta {

Pose make_pose(const Eigen::Matrix3d& R, const Eigen::Vector3d& t) {
  Pose T = Pose::Identity();
  T.linear() = R;
  T.translation() = t;
  return T;
}

Pose pose_from_rotvec(const Eigen::Vector3d& rotvec_rad, const Eigen::Vector3d& t) {
  const double angle = rotvec_rad.norm();
  const Eigen::Matrix3d R = angle < 1e-15
                                ? Eigen::Matrix3d::Identity()
                                : Eigen::AngleAxisd(angle, rotvec_rad / angle).toRotationMatrix();
  return make_pose(R, t);
}

Eigen::Vector3d rotvec(const Eigen::Matrix3d& R) {
  const Eigen::AngleAxisd aa(R);
  return aa.axis() * aa.angle();
}

Eigen::Matrix3d rot_x(double rad) { return Eigen::AngleAxisd(rad, Eigen::Vector3d::UnitX()).toRotationMatrix(); }
Eigen::Matrix3d rot_y(double rad) { return Eigen::AngleAxisd(rad, Eigen::Vector3d::UnitY()).toRotationMatrix(); }
Eigen::Matrix3d rot_z(double rad) { return Eigen::AngleAxisd(rad, Eigen::Vector3d::UnitZ()).toRotationMatrix(); }
double deg2rad(double deg) { return deg * std::numbers::pi / 180.0; }
double rad2deg(double rad) { return rad * 180.0 / std::numbers::pi; }

double orthonormality_error(const Eigen::Matrix3d& R) {
  const double ortho = (R.transpose() * R - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff();
  return std::max(ortho, std::abs(R.determinant() - 1.0));
}

PoseError pose_error(const Pose& T_est, const Pose& T_true) {
  return {rotvec(T_est.linear() * T_true.linear().transpose()),
          T_est.translation() - T_true.translation()};
}

}  // namespace sta
