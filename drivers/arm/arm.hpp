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

// Axis-aligned box for the flange origin in the base frame, plus a cone on the flange z
// axis (the tool must point within max_tilt_deg of `approach_axis_base`).
struct WorkspaceLimits {
  Eigen::Vector3d min_m{-1.0, -1.0, -1.0};
  Eigen::Vector3d max_m{1.0, 1.0, 1.0};
  Eigen::Vector3d approach_axis_base{0.0, 0.0, 1.0};
  double max_tilt_deg = 180.0;
  double max_speed_m_s = 0.25;
};

// Returns an empty string when T_base_flange is inside the limits, else the reason.
std::string workspace_violation(const WorkspaceLimits& limits, const Pose& T_base_flange);

class Arm {
 public:
  virtual ~Arm() = default;
  Arm() = default;
  Arm(const Arm&) = delete;
  Arm& operator=(const Arm&) = delete;

  virtual void connect() = 0;
  virtual void disconnect() = 0;
  [[nodiscard]] virtual ArmTelemetry telemetry() const = 0;
  [[nodiscard]] virtual const WorkspaceLimits& limits() const = 0;

  // Checks the workspace, sends the move, returns once the controller accepted it.
  virtual void move_to(const Pose& T_base_flange, double speed_m_s) = 0;
  // Blocks until the move completes (idle at the commanded pose) or throws ArmError.
  virtual ArmTelemetry wait_until_settled(std::chrono::milliseconds timeout) = 0;
  virtual void stop() = 0;
  virtual void emergency_stop() = 0;
  virtual void reset_fault() = 0;  // clears a fault or a released e-stop
};

}  // namespace sta
