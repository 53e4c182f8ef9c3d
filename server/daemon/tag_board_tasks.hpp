// What the daemon derives from a tag-board estimate (issue 14), as pure geometry: the OS lid's
// grasp pose and its pick-and-place motion plan, and the workbench's tube rest point in the base
// frame with its covariance. Frames and conventions: docs/protocol.md, "Tag boards".
#pragma once

#include "algorithms/model/icd_types.hpp"

#include <Eigen/Core>

namespace sta::daemon {

// The tool that grasps a tag board (the ICD's viewpoints use it for os_lid and workbench).
inline constexpr const char* kGraspTool = "end_effector";

// The grasp: `kGraspTool` at the target origin, facing it as a viewpoint at distance 0 does
// (tool z = -target z, tool x = target x, tool y = -target y). Flange pose in the target frame.
Pose grasp_T_target_flange(const HandEye& hand_eye);

// Flange poses of a pick-and-place, in the base frame: above the picked target (hover_m along
// its z), at its grasp, lifted back, above the seat, at the seat. The seat is where the target
// frame goes: T_base_onto * T_onto_target. The held target keeps the grasp's relation to the
// flange, so every flange pose is (target pose) * grasp_T_target_flange.
struct PickPlacePlan {
  Pose pre_grasp, grasp, lift, over, place;
  Pose T_base_target_seat;
};
PickPlacePlan plan_pick_place(const HandEye& hand_eye, const Pose& T_base_target, const Pose& T_base_onto,
                              const Pose& T_onto_target, double hover_m);

// A point of the target (target frame) in the base frame, with its 3x3 covariance [m^2] from
// the pose covariance (sta-result/1: rotation vector then translation, camera frame, the error
// applied on the left: R = exp(dr) R_true, t = t_true + dt). The camera pose is taken as exact:
// the arm's own pose error is not in the 6x6.
struct PointInBase {
  Eigen::Vector3d p_base = Eigen::Vector3d::Zero();
  Eigen::Matrix3d covariance_base = Eigen::Matrix3d::Zero();
};
PointInBase target_point_in_base(const Pose& T_base_cam, const Pose& T_cam_target,
                                 const Eigen::Matrix<double, 6, 6>& covariance_cam, const Eigen::Vector3d& p_target);

}  // namespace sta::daemon
