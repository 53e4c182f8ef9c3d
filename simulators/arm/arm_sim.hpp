// The arm simulator: the controller side of the CAN protocol (docs/can-protocol.md).
//
// ArmSimCore is the controller itself, with no threads and no I/O: frames and time in,
// frames out. ArmSimulator runs a core on its own thread and serves it over any number of
// CanTransport ports (one end of a socket pair in-process, or connections accepted on a
// Unix SOCK_SEQPACKET path). Every frame the controller sends goes to every port, as on a
// bus, so a second, listen-only client (the simulated camera) receives the telemetry too.
#pragma once

#include "drivers/arm/can_protocol.hpp"
#include "drivers/arm/can_transport.hpp"
#include "protocol/icd/yaml_reader.hpp"
#include "simulators/arm/motion_model.hpp"

#include <atomic>
#include <functional>
#include <memory>
#include <mutex>
#include <optional>
#include <random>
#include <thread>
#include <vector>

namespace sta {

struct ArmSimConfig {
  MotionLimits motion{0.25, 1.0, 0.5236, 2.0};  // 0.25 m/s, 1 m/s², 30 deg/s, ~115 deg/s²
  double settle_time_constant_s = 0.02;  // exponential settle after the profile ends
  double settle_overshoot_m = 0.2e-3;    // servo overshoot at the end of the profile, along the motion
  double settle_overshoot_deg = 0.01;
  double settle_tolerance_m = 2e-6;      // moving -> idle once the residual is below this
  double telemetry_rate_hz = 50.0;       // advertised in the heartbeat
  double heartbeat_period_s = 0.1;
  double heartbeat_timeout_s = 0.5;      // client heartbeat silent this long: stop, fault heartbeat_lost
  double noise_position_m = 5e-6;        // telemetry noise, 1 sigma per axis
  double noise_rotation_deg = 5e-4;      // telemetry noise, 1 sigma per rotation-vector component
  uint64_t seed = 1;
  double reach_m = 2.0;                  // the controller's own limit: farther moves are rejected
  Pose initial_T_base_flange = default_home();

  // Flange 0.4 m ahead of the base and 0.3 m up, tool axis along base +x (toward the targets).
  static Pose default_home();
};

// Keys (all optional, defaults above; unknown keys rejected): max_speed_m_s, max_accel_m_s2,
// max_angular_speed_deg_s, max_angular_accel_deg_s2, settle_time_constant_s,
// settle_overshoot_m, settle_overshoot_deg, settle_tolerance_m, telemetry_rate_hz,
// heartbeat_period_s, heartbeat_timeout_s, noise_position_m, noise_rotation_deg, seed,
// reach_m, initial_pose {translation_m, rotation}.
ArmSimConfig parse_arm_sim_config(const YamlNode& node);

// Injectable faults; they stay in force until cleared.
struct ArmSimFaults {
  bool no_reply = false;        // drop every command: no ack, no motion (heartbeat and telemetry go on)
  uint8_t fault_code = 0;       // non-zero: each move halts in fault with this code after fault_after_s
  double fault_after_s = 0.05;
  bool heartbeat_loss = false;  // after accepting a move, send nothing more (no heartbeat, telemetry, acks) until restore_link()
  Eigen::Vector3d final_offset_m = Eigen::Vector3d::Zero();  // each move settles this far from its target
  double final_offset_deg = 0.0;                             // and rotated this much about flange z
};
// "no-reply", "fault:CODE" (decimal or 0x hex), "heartbeat-loss", "wrong-pose[:MM]".
// Throws std::invalid_argument naming the bad spec.
void apply_fault_spec(ArmSimFaults& faults, const std::string& spec);

struct ArmSimStatus {
  can::WireState state = can::WireState::idle;
  uint8_t fault = 0;
  bool client_alive = false;
  bool silent = false;
  uint64_t telemetry_sent = 0;
  uint64_t moves_accepted = 0;
  uint64_t moves_rejected = 0;
  uint64_t torn_transfers = 0;
  uint64_t malformed_frames = 0;
};

class ArmSimCore {
 public:
  explicit ArmSimCore(ArmSimConfig config);

  // t: seconds on the simulator's clock (monotonic). Replies are appended to out.
  void on_frame(const can_frame& f, double t, std::vector<can_frame>& out);
  // Periodic work up to t: supervision, fault timers, motion state, telemetry, heartbeat.
  void step(double t, std::vector<can_frame>& out);
  // The earliest time at which step() has work to do.
  [[nodiscard]] double next_deadline() const;

  // The arm's true pose (what the camera sees), without telemetry noise.
  [[nodiscard]] Pose true_pose(double t) const;
  [[nodiscard]] ArmSimStatus status() const { return status_; }
  [[nodiscard]] const ArmSimConfig& config() const { return config_; }
  void set_faults(const ArmSimFaults& f) { faults_ = f; }
  [[nodiscard]] const ArmSimFaults& faults() const { return faults_; }
  // The link repaired after a heartbeat-loss fault: the controller talks again (heartbeat,
  // telemetry, acks, in the state the silence left it in) and the next move stays audible.
  void restore_link();

 private:
  void handle_move(const can::MoveCommand& m, double t, std::vector<can_frame>& out);
  void ack(can::Opcode op, uint8_t txn, can::AckResult r, std::vector<can_frame>& out);
  void halt(double t);  // freeze where the arm is now
  void enter_fault(uint8_t code, double t, std::vector<can_frame>& out);
  void emit(std::vector<can_frame>& out, const can_frame& f);
  [[nodiscard]] Pose noisy(const Pose& T);

  ArmSimConfig config_;
  ArmSimFaults faults_;
  ArmSimStatus status_;
  std::mt19937_64 rng_;
  can::Reassembler move_rx_{can::kIdMove};

  Pose rest_pose_;
  std::optional<CartesianMove> move_;
  double move_start_ = 0;
  Eigen::Vector3d overshoot_m_ = Eigen::Vector3d::Zero();
  Eigen::Vector3d overshoot_rotvec_ = Eigen::Vector3d::Zero();
  double settle_duration_ = 0;
  bool move_faults_ = false;

  std::optional<double> last_client_heartbeat_;
  double next_telemetry_ = 0;
  double next_heartbeat_ = 0;
  uint8_t telemetry_seq_ = 0;
  uint8_t heartbeat_counter_ = 0;
};

class ArmSimulator {
 public:
  explicit ArmSimulator(ArmSimConfig config = {});
  ~ArmSimulator();
  ArmSimulator(const ArmSimulator&) = delete;
  ArmSimulator& operator=(const ArmSimulator&) = delete;

  // Serve one more port (thread-safe, also while running).
  void add_port(std::unique_ptr<can::CanTransport> port);
  // Accept connections on a Unix SOCK_SEQPACKET path (before start()).
  void listen(const std::string& socket_path);
  void start();
  void stop();

  void set_faults(const ArmSimFaults& f);
  void restore_link();  // ArmSimCore::restore_link, thread-safe
  // The arm's true T_base_flange now (thread-safe), for the simulated camera.
  [[nodiscard]] Pose T_base_flange() const;
  [[nodiscard]] ArmSimStatus status() const;
  [[nodiscard]] size_t port_count() const;
  [[nodiscard]] uint64_t frames_dropped() const { return dropped_.load(); }

 private:
  void run();
  [[nodiscard]] double now() const;

  mutable std::mutex mutex_;
  ArmSimCore core_;
  std::vector<std::unique_ptr<can::CanTransport>> pending_ports_;
  size_t active_ports_ = 0;
  std::unique_ptr<can::SeqPacketListener> listener_;
  std::chrono::steady_clock::time_point epoch_;
  std::atomic<bool> running_{false};
  std::atomic<uint64_t> dropped_{0};
  std::thread thread_;
};

}  // namespace sta
