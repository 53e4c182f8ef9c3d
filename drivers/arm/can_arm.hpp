// The arm controller client: sta::Arm over the CAN protocol of docs/can-protocol.md, on any
// CanTransport (SocketCAN to the real controller, a SOCK_SEQPACKET socket to the simulator).
#pragma once

#include "drivers/arm/arm.hpp"
#include "drivers/arm/can_protocol.hpp"
#include "drivers/arm/can_transport.hpp"

#include <atomic>
#include <condition_variable>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <thread>

namespace sta {

struct CanArmOptions {
  WorkspaceLimits limits;
  std::chrono::milliseconds ack_timeout{300};        // a command unanswered this long: timeout "no reply"
  std::chrono::milliseconds heartbeat_period{100};   // our heartbeat; the controller's is the same
  std::chrono::milliseconds heartbeat_timeout{500};  // controller silent this long: heartbeat_lost
  std::chrono::milliseconds connect_timeout{1000};   // first controller heartbeat after connect()
  // A settled pose farther than this from the commanded one is a final_pose_mismatch.
  double position_tolerance_m = 0.5e-3;
  double rotation_tolerance_deg = 0.05;
};

struct CanArmStats {
  uint64_t frames_received = 0;
  uint64_t telemetry_received = 0;
  uint64_t heartbeats_received = 0;
  uint64_t torn_transfers = 0;    // multi-frame transfers dropped as torn or with a bad CRC
  uint64_t malformed_frames = 0;  // single frames of a known id with invalid content
  std::string last_protocol_error;
};

class CanArm final : public Arm {
 public:
  using Clock = std::chrono::steady_clock;
  // Opens a new transport to the same controller (reopen()); may throw can::TransportError.
  using TransportOpener = std::function<std::unique_ptr<can::CanTransport>()>;

  // `open_again` (may be empty: a socket pair cannot be re-opened) serves reopen().
  CanArm(std::unique_ptr<can::CanTransport> transport, CanArmOptions options, TransportOpener open_again = {});
  ~CanArm() override;

  // Starts the receive and heartbeat threads and waits for the controller's first heartbeat
  // (ArmError heartbeat_lost when none comes within connect_timeout).
  void connect() override;
  void disconnect() override;
  [[nodiscard]] ArmTelemetry telemetry() const override;
  [[nodiscard]] ArmTelemetry telemetry_since(Clock::time_point since, std::chrono::milliseconds timeout) override;
  [[nodiscard]] const WorkspaceLimits& limits() const override { return options_.limits; }
  [[nodiscard]] std::string transport_error() const override;
  void reopen() override;

  void move_to(const Pose& T_base_flange, double speed_m_s) override;
  ArmTelemetry wait_until_settled(std::chrono::milliseconds timeout) override;
  void stop() override;
  void emergency_stop() override;
  void reset_fault() override;
  [[nodiscard]] bool link_loss_fault(int code) const override { return code == can::fault_code::heartbeat_lost; }

  // One ping round trip (send to ack), for the latency benchmark.
  std::chrono::nanoseconds ping();
  // The telemetry rate the controller advertises in its heartbeat (0 before the first one).
  [[nodiscard]] int advertised_telemetry_rate_hz() const;
  [[nodiscard]] CanArmStats stats() const;

 private:
  [[nodiscard]] ArmTelemetry telemetry_locked(Clock::time_point now) const;
  void receive_loop();
  void heartbeat_loop();
  void handle(const can_frame& f);
  void send_frames(const can_frame* frames, size_t count);
  // Sends (again every resend period, if non-zero) until the ack for (opcode, txn) arrives.
  can::Ack await_ack(can::Opcode op, uint8_t txn, const std::function<void()>& send, std::chrono::milliseconds resend);
  void throw_if_rejected(const can::Ack& ack, const std::string& what) const;
  [[nodiscard]] bool heartbeat_lost_locked(Clock::time_point now) const;
  // Not running, the transport failed, or the controller silent: telemetry says disconnected.
  [[nodiscard]] bool link_down_locked(Clock::time_point now) const;
  [[nodiscard]] std::string heartbeat_lost_message_locked(Clock::time_point now) const;
  uint8_t next_txn() { return txn_.fetch_add(1); }

  std::unique_ptr<can::CanTransport> transport_;  // replaced by reopen() under both mutexes
  CanArmOptions options_;
  TransportOpener open_again_;

  std::mutex send_mutex_;  // keeps the five frames of a transfer together
  mutable std::mutex mutex_;
  std::condition_variable cv_;
  bool running_ = false;
  std::thread rx_thread_;
  std::thread hb_thread_;
  std::atomic<uint8_t> txn_{0};

  // Guarded by mutex_.
  ArmTelemetry latest_;
  uint64_t telemetry_count_ = 0;
  std::optional<uint8_t> last_seq8_;
  std::optional<Clock::time_point> last_heartbeat_;
  Clock::time_point connected_at_{};
  int advertised_rate_hz_ = 0;
  std::map<std::pair<can::Opcode, uint8_t>, can::Ack> acks_;
  std::optional<Pose> move_target_;
  uint64_t move_baseline_ = 0;  // telemetry_count_ when the move was accepted
  std::string transport_error_;
  CanArmStats stats_;
  can::Reassembler telemetry_rx_{can::kIdTelemetry};
  can::Reassembler joints_rx_{can::kIdJoints};
};

}  // namespace sta
