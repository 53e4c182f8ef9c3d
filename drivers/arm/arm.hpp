// The arm controller interface. Implemented by the CAN client (drivers/arm/can_arm.*),
// which talks to the real controller over SocketCAN or to the arm simulator over a
// socket pair carrying the same struct can_frame bytes.
#pragma once

#include "algorithms/model/icd_types.hpp"

#include <array>
#include <chrono>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

namespace sta {

enum class ArmState { idle, moving, fault, estopped, disconnected };
const char* to_string(ArmState s);

enum class ArmErrorKind {
  workspace_violation,  // refused before anything was sent
  timeout,              // no completion (or no reply) in time
  fault,                // the controller reported a fault code
  heartbeat_lost,       // the controller stopped talking
  final_pose_mismatch,  // the move completed away from the commanded pose
  transport,            // socket error
  estop,                // emergency stop active
  rejected              // the controller refused the command (e.g. busy: still moving)
};
const char* to_string(ArmErrorKind k);

class ArmError : public std::runtime_error {
 public:
  ArmError(ArmErrorKind kind, const std::string& message, int fault_code = 0)
      : std::runtime_error(std::string(to_string(kind)) + ": " + message), kind_(kind), fault_code_(fault_code) {}
  [[nodiscard]] ArmErrorKind kind() const { return kind_; }
  [[nodiscard]] int fault_code() const { return fault_code_; }

 private:
  ArmErrorKind kind_;
  int fault_code_;
};

struct ArmTelemetry {
  Pose T_base_flange = Pose::Identity();
  std::optional<std::array<double, 6>> joints_rad;
  ArmState state = ArmState::disconnected;
  int fault_code = 0;
  std::chrono::steady_clock::time_point received;
  uint64_t sequence = 0;
};

// A volume the flange origin must never enter (base frame): an axis-aligned box, or a
// cylinder about a vertical (base z) axis. The flange origin is what is checked, so a zone
// includes the margin for the tool, the camera and the arm around it.
struct KeepOutZone {
  enum class Shape { box, cylinder };
  std::string name;  // from the configuration, in every refusal
  Shape shape = Shape::box;
  Eigen::Vector3d min_m = Eigen::Vector3d::Zero();  // box
  Eigen::Vector3d max_m = Eigen::Vector3d::Zero();
  Eigen::Vector2d center_xy_m = Eigen::Vector2d::Zero();  // cylinder: axis through (x, y), along base z
  double radius_m = 0.0;
  double z_min_m = 0.0, z_max_m = 0.0;
};
std::string describe(const KeepOutZone& z);

// Axis-aligned box for the flange origin in the base frame, plus a cone on the flange z
// axis (the tool must point within max_tilt_deg of `approach_axis_base`), and keep-out zones.
struct WorkspaceLimits {
  Eigen::Vector3d min_m{-1.0, -1.0, -1.0};
  Eigen::Vector3d max_m{1.0, 1.0, 1.0};
  Eigen::Vector3d approach_axis_base{0.0, 0.0, 1.0};
  double max_tilt_deg = 180.0;
  double max_speed_m_s = 0.25;
  std::vector<KeepOutZone> keep_out;
};

// Returns an empty string when T_base_flange is inside the limits, else the reason.
std::string workspace_violation(const WorkspaceLimits& limits, const Pose& T_base_flange);

// The first point (path parameter in [0, 1]) where the straight segment a -> b enters the
// zone, or nothing when it stays clear. The arm moves its flange on a straight line
// (simulators/arm/motion_model.hpp, and the controller's Cartesian mode), so the segment is
// the whole path.
std::optional<double> segment_enters(const KeepOutZone& zone, const Eigen::Vector3d& a, const Eigen::Vector3d& b);

// workspace_violation of the end pose, then every keep-out zone along the straight path from
// `from_m` (the flange origin now) to it: empty when the move may go, else the reason.
std::string path_violation(const WorkspaceLimits& limits, const Eigen::Vector3d& from_m, const Pose& T_base_flange);

class Arm {
 public:
  virtual ~Arm() = default;
  Arm() = default;
  Arm(const Arm&) = delete;
  Arm& operator=(const Arm&) = delete;

  virtual void connect() = 0;
  virtual void disconnect() = 0;
  [[nodiscard]] virtual ArmTelemetry telemetry() const = 0;
  // The first telemetry sample received at or after `since`, waiting up to `timeout` for it
  // (woken by the sample itself); when none came, what telemetry() says (older, or disconnected).
  [[nodiscard]] virtual ArmTelemetry telemetry_since(std::chrono::steady_clock::time_point since,
                                                     std::chrono::milliseconds timeout) = 0;
  [[nodiscard]] virtual const WorkspaceLimits& limits() const = 0;

  // Why the link itself is down (a read or write error, the peer closed it, a failed re-open),
  // or empty while it works. A silent controller on a working link is not a transport
  // failure: its telemetry says disconnected and it is heard again by itself.
  [[nodiscard]] virtual std::string transport_error() const = 0;
  // Opens the transport again (a new connection to the same socket or interface) and
  // connects; ArmError (transport, or heartbeat_lost when the controller does not answer)
  // when it cannot. The caller is the arm's one commander; nothing else may move it meanwhile.
  virtual void reopen() = 0;

  // Checks the workspace, sends the move, returns once the controller accepted it.
  virtual void move_to(const Pose& T_base_flange, double speed_m_s) = 0;
  // Blocks until the move completes (idle at the commanded pose) or throws ArmError.
  virtual ArmTelemetry wait_until_settled(std::chrono::milliseconds timeout) = 0;
  virtual void stop() = 0;
  virtual void emergency_stop() = 0;
  virtual void reset_fault() = 0;  // clears a fault or a released e-stop
  // Whether a fault code is the controller's own reaction to a lost link (it stopped the arm
  // because our heartbeat stopped): the server may clear it once the link is back.
  [[nodiscard]] virtual bool link_loss_fault(int code) const = 0;
};

}  // namespace sta
