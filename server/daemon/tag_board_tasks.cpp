#include "server/daemon/tag_board_tasks.hpp"

#include "algorithms/geometry/viewpoint.hpp"

#include <stdexcept>

namespace sta::daemon {

Pose grasp_T_target_flange(const HandEye& hand_eye) {
  return viewpoint_T_target_flange(hand_eye, kGraspTool, Eigen::Vector3d::Zero(), Viewpoint{0.0, 0.0});
}

PickPlacePlan plan_pick_place(const HandEye& hand_eye, const Pose& T_base_target, const Pose& T_base_onto,
                              const Pose& T_onto_target, double hover_m) {
  if (!(hover_m > 0.0)) throw std::invalid_argument("hover_m must be positive");
  const Pose grasp = grasp_T_target_flange(hand_eye);
  Pose above = Pose::Identity();
  above.translation() = Eigen::Vector3d(0.0, 0.0, hover_m);  // along the target's own z, out of its face
  PickPlacePlan p;
  p.T_base_target_seat = T_base_onto * T_onto_target;
  p.pre_grasp = T_base_target * above * grasp;
  p.grasp = T_base_target * grasp;
  p.lift = p.pre_grasp;
  p.over = p.T_base_target_seat * above * grasp;
  p.place = p.T_base_target_seat * grasp;
  return p;
}

PointInBase target_point_in_base(const Pose& T_base_cam, const Pose& T_cam_target,
                                 const Eigen::Matrix<double, 6, 6>& covariance_cam, const Eigen::Vector3d& p_target) {
  // p_cam = exp(dr) R p + t + dt: d p_cam = -[R p]x dr + dt.
  const Eigen::Vector3d Rp = T_cam_target.linear() * p_target;
  Eigen::Matrix<double, 3, 6> J;
  J.leftCols<3>() << 0.0, Rp.z(), -Rp.y(), -Rp.z(), 0.0, Rp.x(), Rp.y(), -Rp.x(), 0.0;
  J.rightCols<3>().setIdentity();
  const Eigen::Matrix3d& R_base_cam = T_base_cam.linear();
  PointInBase out;
  out.p_base = T_base_cam * (T_cam_target * p_target);
  out.covariance_base = R_base_cam * (J * covariance_cam * J.transpose()) * R_base_cam.transpose();
  return out;
}

}  // namespace sta::daemon
