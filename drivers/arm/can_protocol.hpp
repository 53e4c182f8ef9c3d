// The CAN protocol between the EGSE server (client) and the arm controller, as pure
// encode/decode functions. docs/can-protocol.md is the specification; this file follows it.
//
// Classic CAN, 11-bit identifiers, 8-byte frames. Poses travel as fixed-point integers
// (position in µm, rotation vector in µrad, int32 little-endian) in a 5-frame transfer
// guarded by a transaction id in every frame and a CRC-16 over the whole payload, so that a
// torn transfer (a lost, repeated or interleaved frame) is detected.
#pragma once

#include "algorithms/model/icd_types.hpp"

#include <linux/can.h>

#include <array>
#include <cstdint>
#include <optional>
#include <string>
#include <variant>
#include <vector>

namespace sta::can {

// Identifiers: lower is higher priority on the bus (the e-stop wins arbitration).
inline constexpr canid_t kIdEstop = 0x080;           // client -> controller, single frame
inline constexpr canid_t kIdCommand = 0x100;         // client -> controller, single frame
inline constexpr canid_t kIdMove = 0x110;            // client -> controller, 5-frame transfer
inline constexpr canid_t kIdAck = 0x180;             // controller -> client, single frame
inline constexpr canid_t kIdFault = 0x190;           // controller -> client, single frame (event)
inline constexpr canid_t kIdTelemetry = 0x200;       // controller -> client, 5-frame transfer
inline constexpr canid_t kIdJoints = 0x210;          // controller -> client, 5-frame transfer (optional)
inline constexpr canid_t kIdClientHeartbeat = 0x701;      // client -> controller
inline constexpr canid_t kIdControllerHeartbeat = 0x702;  // controller -> client

// Fixed-point scales.
inline constexpr double kPositionUnitM = 1e-6;  // 1 µm
inline constexpr double kRotationUnitRad = 1e-6;  // 1 µrad per rotation-vector component
inline constexpr double kSpeedUnitMS = 1e-4;  // 0.1 mm/s (uint16: up to 6.5535 m/s)
inline constexpr uint8_t kEstopMagic = 0xE5;

// Multi-frame transfer: every frame is [txn, index<<4 | count, 6 data bytes].
inline constexpr int kTransferFrames = 5;
inline constexpr int kTransferDataPerFrame = 6;
inline constexpr int kTransferBytes = kTransferFrames * kTransferDataPerFrame;  // 30, CRC included

enum class Opcode : uint8_t { stop = 1, reset_fault = 2, ping = 3, move = 4, estop = 5 };
const char* to_string(Opcode op);

enum class WireState : uint8_t { idle = 0, moving = 1, fault = 2, estopped = 3 };
const char* to_string(WireState s);

// Result byte of an acknowledgement: 0 accepted, otherwise the reason for the rejection.
enum class AckResult : uint8_t {
  accepted = 0,
  malformed = 1,       // torn transfer, bad CRC, bad length, unknown opcode
  estopped = 2,        // e-stop latched: reset_fault first
  faulted = 3,         // fault latched: reset_fault first
  out_of_reach = 4,    // the controller's own reach limit
  bad_speed = 5,       // speed zero or above the controller's maximum
  no_heartbeat = 6,    // the client's heartbeat is not alive: moves are refused
  not_faulted = 7,     // reset_fault with nothing to reset (harmless)
  busy = 8,            // a move while the arm is still moving: stop or wait first
};
const char* to_string(AckResult r);

// Fault codes reported in telemetry, heartbeat, fault events and acks.
namespace fault_code {
inline constexpr uint8_t none = 0;
inline constexpr uint8_t heartbeat_lost = 0x01;  // the client's heartbeat stopped: arm stopped
inline constexpr uint8_t following_error = 0x02;
inline constexpr uint8_t joint_limit = 0x03;
inline constexpr uint8_t drive_fault = 0x04;
inline constexpr uint8_t collision = 0x05;
}  // namespace fault_code
std::string fault_code_name(uint8_t code);

// ---- messages -------------------------------------------------------------------------

struct MoveCommand {
  uint8_t txn = 0;
  Pose T_base_flange = Pose::Identity();
  double speed_m_s = 0.0;
};

struct SimpleCommand {  // stop / reset_fault / ping on kIdCommand
  Opcode opcode = Opcode::ping;
  uint8_t txn = 0;
};

struct EstopCommand {
  uint8_t txn = 0;
};

struct Ack {
  Opcode opcode = Opcode::ping;
  uint8_t txn = 0;
  AckResult result = AckResult::accepted;
  WireState state = WireState::idle;
  uint8_t fault = 0;
};

struct Telemetry {
  uint8_t seq = 0;  // wraps at 256
  Pose T_base_flange = Pose::Identity();
  WireState state = WireState::idle;
  uint8_t fault = 0;
};

struct JointTelemetry {
  uint8_t seq = 0;  // the telemetry seq it belongs to
  std::array<double, 6> joints_rad{};
};

struct FaultEvent {
  uint8_t fault = 0;
  WireState state = WireState::fault;
  uint8_t telemetry_seq = 0;  // last telemetry seq before the fault
};

struct Heartbeat {  // both directions share the layout; the client sends state idle, rate 0
  uint8_t counter = 0;
  WireState state = WireState::idle;
  uint8_t fault = 0;
  uint16_t telemetry_rate_hz = 0;  // controller: the advertised telemetry rate
};

// ---- fixed point ----------------------------------------------------------------------

// Throws std::out_of_range naming the quantity when a value does not fit int32.
int32_t to_fixed(double value, double unit, const char* what);
double from_fixed(int32_t value, double unit);

// Pose <-> 24 bytes: x y z (µm), rotation vector (µrad), int32 little-endian.
std::array<uint8_t, 24> encode_pose(const Pose& T);
Pose decode_pose(const uint8_t* bytes);
// Worst-case quantisation error of a pose round trip.
inline constexpr double kMaxPositionQuantisationM = 0.5 * kPositionUnitM * 1.7320508075688772;  // per-axis half unit, 3D
inline constexpr double kMaxRotationQuantisationRad = 0.5 * kRotationUnitRad * 1.7320508075688772 * 1.01;

// CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF).
uint16_t crc16(const uint8_t* data, size_t size, uint16_t crc = 0xFFFF);

// ---- single frames --------------------------------------------------------------------

can_frame encode(const SimpleCommand& c);
can_frame encode(const EstopCommand& c);
can_frame encode(const Ack& a);
can_frame encode(const FaultEvent& f);
can_frame encode(const Heartbeat& h, canid_t id);

// Decoders return std::nullopt for a frame of another id; they throw ProtocolError for a
// frame of their id that is malformed (wrong DLC, unknown enum value, bad magic).
class ProtocolError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};
std::optional<SimpleCommand> decode_command(const can_frame& f);
std::optional<EstopCommand> decode_estop(const can_frame& f);
std::optional<Ack> decode_ack(const can_frame& f);
std::optional<FaultEvent> decode_fault(const can_frame& f);
std::optional<Heartbeat> decode_heartbeat(const can_frame& f, canid_t id);

// ---- multi-frame transfers ------------------------------------------------------------

using Transfer = std::array<can_frame, kTransferFrames>;
Transfer encode(const MoveCommand& m);
Transfer encode(const Telemetry& t);
Transfer encode(const JointTelemetry& j);

// The 30 reassembled bytes of one transfer (CRC checked) and its id and txn.
struct TransferPayload {
  canid_t id = 0;
  uint8_t txn = 0;
  std::array<uint8_t, kTransferBytes> bytes{};
};
// Throw ProtocolError on a payload that passed the CRC but holds invalid values.
MoveCommand decode_move(const TransferPayload& p);
Telemetry decode_telemetry(const TransferPayload& p);
JointTelemetry decode_joints(const TransferPayload& p);

// Reassembles the transfers of one identifier. Frames must arrive in order 0..4 with the
// same txn; anything else discards the partial transfer and reports it as torn.
class Reassembler {
 public:
  explicit Reassembler(canid_t id) : id_(id) {}

  struct Result {
    std::optional<TransferPayload> complete;  // a whole transfer with a good CRC
    std::optional<uint8_t> torn_txn;          // a transfer was abandoned or failed its CRC
    std::string error;                        // why, when torn_txn is set
  };
  // Feed one frame of this reassembler's id.
  Result feed(const can_frame& f);

  [[nodiscard]] uint64_t torn_count() const { return torn_; }

 private:
  canid_t id_;
  std::array<uint8_t, kTransferBytes> buf_{};
  int next_index_ = 0;  // 0 = idle
  uint8_t txn_ = 0;
  uint64_t torn_ = 0;
};

std::string describe(const can_frame& f);  // "0x110 [8] 01 05 ..." for logs and errors

}  // namespace sta::can
