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

std::string describe(const KeepOutZone& z) {
  if (z.shape == KeepOutZone::Shape::box)
    return fmt::format("keep-out zone '{}' (box min_m [{:.3f}, {:.3f}, {:.3f}] max_m [{:.3f}, {:.3f}, {:.3f}])", z.name,
                       z.min_m.x(), z.min_m.y(), z.min_m.z(), z.max_m.x(), z.max_m.y(), z.max_m.z());
  return fmt::format("keep-out zone '{}' (cylinder about z through [{:.3f}, {:.3f}], radius_m {:.3f}, z {:.3f} to {:.3f} m)",
                     z.name, z.center_xy_m.x(), z.center_xy_m.y(), z.radius_m, z.z_min_m, z.z_max_m);
}

namespace {

// Narrows [lo, hi] to the parameters t where lo_bound <= p + t d <= hi_bound on one axis;
// false when nothing is left.
bool clip_slab(double p, double d, double lo_bound, double hi_bound, double& lo, double& hi) {
  if (std::abs(d) < 1e-15) return p >= lo_bound && p <= hi_bound;
  double t0 = (lo_bound - p) / d, t1 = (hi_bound - p) / d;
  if (t0 > t1) std::swap(t0, t1);
  lo = std::max(lo, t0);
  hi = std::min(hi, t1);
  return lo <= hi;
}

}  // namespace

std::optional<double> segment_enters(const KeepOutZone& zone, const Eigen::Vector3d& a, const Eigen::Vector3d& b) {
  const Eigen::Vector3d d = b - a;
  double lo = 0.0, hi = 1.0;
  if (zone.shape == KeepOutZone::Shape::box) {
    for (int i = 0; i < 3; ++i)
      if (!clip_slab(a[i], d[i], zone.min_m[i], zone.max_m[i], lo, hi)) return std::nullopt;
    return lo;
  }
  if (!clip_slab(a.z(), d.z(), zone.z_min_m, zone.z_max_m, lo, hi)) return std::nullopt;
  // |a_xy + t d_xy - c|^2 <= r^2, a quadratic in t.
  const Eigen::Vector2d p = a.head<2>() - zone.center_xy_m, v = d.head<2>();
  const double qa = v.squaredNorm(), qb = 2.0 * p.dot(v), qc = p.squaredNorm() - zone.radius_m * zone.radius_m;
  if (qa < 1e-30) return qc <= 0.0 ? std::optional<double>(lo) : std::nullopt;
  const double disc = qb * qb - 4.0 * qa * qc;
  if (disc < 0.0) return std::nullopt;
  const double s = std::sqrt(disc);
  lo = std::max(lo, (-qb - s) / (2.0 * qa));
  hi = std::min(hi, (-qb + s) / (2.0 * qa));
  if (lo > hi) return std::nullopt;
  return lo;
}

std::string path_violation(const WorkspaceLimits& limits, const Eigen::Vector3d& from_m, const Pose& T_base_flange) {
  if (auto why = workspace_violation(limits, T_base_flange); !why.empty()) return why;
  const Eigen::Vector3d to = T_base_flange.translation();
  if (!from_m.allFinite()) return "the arm's current position is not known (non-finite)";
  for (const auto& zone : limits.keep_out)
    if (const auto t = segment_enters(zone, from_m, to)) {
      const Eigen::Vector3d at = from_m + *t * (to - from_m);
      return fmt::format("the straight path from [{:.3f}, {:.3f}, {:.3f}] to [{:.3f}, {:.3f}, {:.3f}] m enters {} at "
                         "[{:.3f}, {:.3f}, {:.3f}] m ({:.0f} % of the way)",
                         from_m.x(), from_m.y(), from_m.z(), to.x(), to.y(), to.z(), describe(zone), at.x(), at.y(), at.z(),
                         *t * 100.0);
    }
  return {};
}

}  // namespace sta
