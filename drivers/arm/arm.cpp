#include "drivers/arm/arm.hpp"

#include "algorithms/geometry/pose.hpp"

#include <algorithm>
#include <cmath>
#include <fmt/core.h>

namespace sta {

const char* to_string(ArmState s) {
  switch (s) {
    case ArmState::idle: return "idle";
    case ArmState::moving: return "moving";
    case ArmState::fault: return "fault";
    case ArmState::estopped: return "estopped";
    case ArmState::disconnected: return "disconnected";
  }
  return "unknown";
}

const char* to_string(ArmErrorKind k) {
  switch (k) {
    case ArmErrorKind::workspace_violation: return "workspace_violation";
    case ArmErrorKind::timeout: return "timeout";
    case ArmErrorKind::fault: return "fault";
    case ArmErrorKind::heartbeat_lost: return "heartbeat_lost";
    case ArmErrorKind::final_pose_mismatch: return "final_pose_mismatch";
    case ArmErrorKind::transport: return "transport";
    case ArmErrorKind::estop: return "estop";
    case ArmErrorKind::rejected: return "rejected";
  }
  return "unknown";
}

std::string workspace_violation(const WorkspaceLimits& limits, const Pose& T_base_flange) {
  const Eigen::Vector3d t = T_base_flange.translation();
  if (!t.allFinite() || !T_base_flange.linear().allFinite()) return "pose has non-finite values";
  if (orthonormality_error(T_base_flange.linear()) > 1e-6) return "rotation is not orthonormal to 1e-6";
  static const char kAxes[] = "xyz";
  for (int i = 0; i < 3; ++i) {
    if (t[i] < limits.min_m[i])
      return fmt::format("flange {} = {:.4f} m is below the workspace limit min_m.{} = {:.4f} m", kAxes[i], t[i], kAxes[i],
                         limits.min_m[i]);
    if (t[i] > limits.max_m[i])
      return fmt::format("flange {} = {:.4f} m is above the workspace limit max_m.{} = {:.4f} m", kAxes[i], t[i], kAxes[i],
                         limits.max_m[i]);
  }
  const Eigen::Vector3d axis = limits.approach_axis_base.normalized();
  const double cos_tilt = std::clamp(T_base_flange.linear().col(2).dot(axis), -1.0, 1.0);
  const double tilt_deg = rad2deg(std::acos(cos_tilt));
  if (tilt_deg > limits.max_tilt_deg + 1e-9)
    return fmt::format("flange z axis is tilted {:.2f} deg from approach_axis_base [{:.3f}, {:.3f}, {:.3f}], above the "
                       "workspace limit max_tilt_deg = {:.2f} deg",
                       tilt_deg, axis.x(), axis.y(), axis.z(), limits.max_tilt_deg);
  return {};
}

}  // namespace sta
