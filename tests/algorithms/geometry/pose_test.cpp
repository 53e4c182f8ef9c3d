#include "algorithms/geometry/pose.hpp"

#include <gtest/gtest.h>

namespace sta {
namespace {

TEST(Pose, RotvecRoundTrip) {
  const Eigen::Vector3d w(0.1, -0.2, 0.3);
  EXPECT_LT((rotvec(pose_from_rotvec(w, Eigen::Vector3d::Zero()).linear()) - w).norm(), 1e-12);
}

TEST(Pose, ErrorIsRotationOfEstimateTimesTrueTransposeInCameraFrame) {
  const Pose T_true = make_pose(rot_z(0.5), Eigen::Vector3d(0.1, 0.2, 0.8));
  const Pose T_est = make_pose(rot_x(deg2rad(1.0)) * rot_z(0.5), Eigen::Vector3d(0.101, 0.2, 0.797));
  const PoseError e = pose_error(T_est, T_true);
  EXPECT_NEAR(rad2deg(e.rotation_rad.x()), 1.0, 1e-9);
  EXPECT_NEAR(e.rotation_rad.y(), 0.0, 1e-12);
  EXPECT_NEAR(e.translation_m.x(), 0.001, 1e-12);
  EXPECT_NEAR(e.translation_m.z(), -0.003, 1e-12);
}

TEST(Pose, OrthonormalityErrorDetectsScaledRotation) {
  EXPECT_LT(orthonormality_error(rot_y(0.3)), 1e-12);
  EXPECT_GT(orthonormality_error(1.001 * rot_y(0.3)), 1e-3);
}

}  // namespace
}  // namespace sta
