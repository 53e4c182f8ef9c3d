#include "drivers/arm/can_protocol.hpp"

#include "algorithms/geometry/pose.hpp"

#include <cmath>
#include <cstdio>
#include <cstring>
#include <stdexcept>

namespace sta::can {

const char* to_string(Opcode op) {
  switch (op) {
    case Opcode::stop: return "stop";
    case Opcode::reset_fault: return "reset_fault";
    case Opcode::ping: return "ping";
    case Opcode::move: return "move";
    case Opcode::estop: return "estop";
  }
  return "unknown";
}

const char* to_string(WireState s) {
  switch (s) {
    case WireState::idle: return "idle";
    case WireState::moving: return "moving";
    case WireState::fault: return "fault";
    case WireState::estopped: return "estopped";
  }
  return "unknown";
}

const char* to_string(AckResult r) {
  switch (r) {
    case AckResult::accepted: return "accepted";
    case AckResult::malformed: return "malformed";
    case AckResult::estopped: return "estopped";
    case AckResult::faulted: return "faulted";
    case AckResult::out_of_reach: return "out_of_reach";
    case AckResult::bad_speed: return "bad_speed";
    case AckResult::no_heartbeat: return "no_heartbeat";
    case AckResult::not_faulted: return "not_faulted";
    case AckResult::busy: return "busy";
  }
  return "unknown";
}

std::string fault_code_name(uint8_t code) {
  switch (code) {
    case fault_code::none: return "none";
    case fault_code::heartbeat_lost: return "heartbeat_lost";
    case fault_code::following_error: return "following_error";
    case fault_code::joint_limit: return "joint_limit";
    case fault_code::drive_fault: return "drive_fault";
    case fault_code::collision: return "collision";
    default: {
      char buf[16];
      std::snprintf(buf, sizeof buf, "code_0x%02x", code);
      return buf;
    }
  }
}

namespace {

void put_u16(uint8_t* p, uint16_t v) {
  p[0] = static_cast<uint8_t>(v & 0xFF);
  p[1] = static_cast<uint8_t>(v >> 8);
}
uint16_t get_u16(const uint8_t* p) { return static_cast<uint16_t>(p[0] | (p[1] << 8)); }

void put_i32(uint8_t* p, int32_t v) {
  const auto u = static_cast<uint32_t>(v);
  for (int i = 0; i < 4; ++i) p[i] = static_cast<uint8_t>((u >> (8 * i)) & 0xFF);
}
int32_t get_i32(const uint8_t* p) {
  uint32_t u = 0;
  for (int i = 0; i < 4; ++i) u |= static_cast<uint32_t>(p[i]) << (8 * i);
  return static_cast<int32_t>(u);
}

can_frame make_frame(canid_t id, std::initializer_list<uint8_t> bytes) {
  can_frame f{};
  f.can_id = id;
  f.len = static_cast<uint8_t>(bytes.size());
  std::copy(bytes.begin(), bytes.end(), f.data);
  return f;
}

void expect_dlc(const can_frame& f, int dlc, const char* what) {
  if (f.len != dlc)
    throw ProtocolError(std::string(what) + " frame must have DLC " + std::to_string(dlc) + ", got " +
                        std::to_string(f.len) + ": " + describe(f));
}

WireState wire_state(uint8_t v, const can_frame& f) {
  if (v > static_cast<uint8_t>(WireState::estopped))
    throw ProtocolError("unknown arm state " + std::to_string(v) + " in " + describe(f));
  return static_cast<WireState>(v);
}

uint16_t transfer_crc(canid_t id, uint8_t txn, const uint8_t* bytes) {
  const uint8_t head[3] = {static_cast<uint8_t>(id & 0xFF), static_cast<uint8_t>((id >> 8) & 0xFF), txn};
  return crc16(bytes, kTransferBytes - 2, crc16(head, 3));
}

Transfer split(canid_t id, uint8_t txn, std::array<uint8_t, kTransferBytes> bytes) {
  put_u16(bytes.data() + kTransferBytes - 2, transfer_crc(id, txn, bytes.data()));
  Transfer out{};
  for (int i = 0; i < kTransferFrames; ++i) {
    can_frame& f = out[static_cast<size_t>(i)];
    f.can_id = id;
    f.len = 8;
    f.data[0] = txn;
    f.data[1] = static_cast<uint8_t>((i << 4) | kTransferFrames);
    std::memcpy(f.data + 2, bytes.data() + i * kTransferDataPerFrame, kTransferDataPerFrame);
  }
  return out;
}

void expect_id(const TransferPayload& p, canid_t id, const char* what) {
  if (p.id != id) throw ProtocolError(std::string("not a ") + what + " transfer");
}

}  // namespace

int32_t to_fixed(double value, double unit, const char* what) {
  const double scaled = std::round(value / unit);
  if (!std::isfinite(scaled) || scaled > 2147483647.0 || scaled < -2147483648.0)
    throw std::out_of_range(std::string(what) + " = " + std::to_string(value) + " does not fit the protocol's int32 range");
  return static_cast<int32_t>(scaled);
}

double from_fixed(int32_t value, double unit) { return static_cast<double>(value) * unit; }

std::array<uint8_t, 24> encode_pose(const Pose& T) {
  std::array<uint8_t, 24> out{};
  const Eigen::Vector3d t = T.translation();
  const Eigen::Vector3d r = rotvec(T.linear());
  static const char* const kNames[6] = {"position x", "position y", "position z", "rotation x", "rotation y", "rotation z"};
  for (int i = 0; i < 3; ++i) {
    put_i32(out.data() + 4 * i, to_fixed(t[i], kPositionUnitM, kNames[i]));
    put_i32(out.data() + 12 + 4 * i, to_fixed(r[i], kRotationUnitRad, kNames[3 + i]));
  }
  return out;
}

Pose decode_pose(const uint8_t* bytes) {
  Eigen::Vector3d t;
  Eigen::Vector3d r;
  for (int i = 0; i < 3; ++i) {
    t[i] = from_fixed(get_i32(bytes + 4 * i), kPositionUnitM);
    r[i] = from_fixed(get_i32(bytes + 12 + 4 * i), kRotationUnitRad);
  }
  return pose_from_rotvec(r, t);
}

uint16_t crc16(const uint8_t* data, size_t size, uint16_t crc) {
  for (size_t i = 0; i < size; ++i) {
    crc = static_cast<uint16_t>(crc ^ (data[i] << 8));
    for (int b = 0; b < 8; ++b)
      crc = (crc & 0x8000) ? static_cast<uint16_t>((crc << 1) ^ 0x1021) : static_cast<uint16_t>(crc << 1);
  }
  return crc;
}

// ---- single frames --------------------------------------------------------------------

can_frame encode(const SimpleCommand& c) {
  if (c.opcode != Opcode::stop && c.opcode != Opcode::reset_fault && c.opcode != Opcode::ping)
    throw std::invalid_argument(std::string("opcode ") + to_string(c.opcode) + " is not a single-frame command");
  return make_frame(kIdCommand, {static_cast<uint8_t>(c.opcode), c.txn});
}

can_frame encode(const EstopCommand& c) { return make_frame(kIdEstop, {kEstopMagic, c.txn}); }

can_frame encode(const Ack& a) {
  return make_frame(kIdAck, {static_cast<uint8_t>(a.opcode), a.txn, static_cast<uint8_t>(a.result),
                             static_cast<uint8_t>(a.state), a.fault});
}

can_frame encode(const FaultEvent& e) {
  return make_frame(kIdFault, {e.fault, static_cast<uint8_t>(e.state), e.telemetry_seq});
}

can_frame encode(const Heartbeat& h, canid_t id) {
  return make_frame(id, {h.counter, static_cast<uint8_t>(h.state), h.fault,
                         static_cast<uint8_t>(h.telemetry_rate_hz & 0xFF), static_cast<uint8_t>(h.telemetry_rate_hz >> 8)});
}

std::optional<SimpleCommand> decode_command(const can_frame& f) {
  if (f.can_id != kIdCommand) return std::nullopt;
  expect_dlc(f, 2, "command");
  const uint8_t op = f.data[0];
  if (op != static_cast<uint8_t>(Opcode::stop) && op != static_cast<uint8_t>(Opcode::reset_fault) &&
      op != static_cast<uint8_t>(Opcode::ping))
    throw ProtocolError("unknown single-frame opcode " + std::to_string(op) + " in " + describe(f));
  return SimpleCommand{static_cast<Opcode>(op), f.data[1]};
}

std::optional<EstopCommand> decode_estop(const can_frame& f) {
  if (f.can_id != kIdEstop) return std::nullopt;
  expect_dlc(f, 2, "e-stop");
  if (f.data[0] != kEstopMagic) throw ProtocolError("e-stop frame without the 0xE5 magic byte: " + describe(f));
  return EstopCommand{f.data[1]};
}

std::optional<Ack> decode_ack(const can_frame& f) {
  if (f.can_id != kIdAck) return std::nullopt;
  expect_dlc(f, 5, "ack");
  if (f.data[0] < static_cast<uint8_t>(Opcode::stop) || f.data[0] > static_cast<uint8_t>(Opcode::estop))
    throw ProtocolError("ack for unknown opcode " + std::to_string(f.data[0]) + ": " + describe(f));
  if (f.data[2] > static_cast<uint8_t>(AckResult::busy))
    throw ProtocolError("ack with unknown result " + std::to_string(f.data[2]) + ": " + describe(f));
  return Ack{static_cast<Opcode>(f.data[0]), f.data[1], static_cast<AckResult>(f.data[2]), wire_state(f.data[3], f),
             f.data[4]};
}

std::optional<FaultEvent> decode_fault(const can_frame& f) {
  if (f.can_id != kIdFault) return std::nullopt;
  expect_dlc(f, 3, "fault");
  return FaultEvent{f.data[0], wire_state(f.data[1], f), f.data[2]};
}

std::optional<Heartbeat> decode_heartbeat(const can_frame& f, canid_t id) {
  if (f.can_id != id) return std::nullopt;
  expect_dlc(f, 5, "heartbeat");
  return Heartbeat{f.data[0], wire_state(f.data[1], f), f.data[2], get_u16(f.data + 3)};
}

// ---- transfers ------------------------------------------------------------------------

Transfer encode(const MoveCommand& m) {
  if (!(m.speed_m_s > 0.0) || m.speed_m_s > 65535 * kSpeedUnitMS)
    throw std::out_of_range("move speed " + std::to_string(m.speed_m_s) + " m/s is outside (0, 6.5535] m/s");
  std::array<uint8_t, kTransferBytes> b{};
  const auto pose = encode_pose(m.T_base_flange);
  std::memcpy(b.data(), pose.data(), pose.size());
  put_u16(b.data() + 24, static_cast<uint16_t>(std::max(1L, std::lround(m.speed_m_s / kSpeedUnitMS))));
  return split(kIdMove, m.txn, b);
}

Transfer encode(const Telemetry& t) {
  std::array<uint8_t, kTransferBytes> b{};
  const auto pose = encode_pose(t.T_base_flange);
  std::memcpy(b.data(), pose.data(), pose.size());
  b[24] = static_cast<uint8_t>(t.state);
  b[25] = t.fault;
  return split(kIdTelemetry, t.seq, b);
}

Transfer encode(const JointTelemetry& j) {
  std::array<uint8_t, kTransferBytes> b{};
  for (size_t i = 0; i < 6; ++i)
    put_i32(b.data() + 4 * i, to_fixed(j.joints_rad[i], kRotationUnitRad, "joint position"));
  return split(kIdJoints, j.seq, b);
}

MoveCommand decode_move(const TransferPayload& p) {
  expect_id(p, kIdMove, "move");
  MoveCommand m;
  m.txn = p.txn;
  m.T_base_flange = decode_pose(p.bytes.data());
  m.speed_m_s = get_u16(p.bytes.data() + 24) * kSpeedUnitMS;
  return m;
}

Telemetry decode_telemetry(const TransferPayload& p) {
  expect_id(p, kIdTelemetry, "telemetry");
  Telemetry t;
  t.seq = p.txn;
  t.T_base_flange = decode_pose(p.bytes.data());
  if (p.bytes[24] > static_cast<uint8_t>(WireState::estopped))
    throw ProtocolError("telemetry with unknown arm state " + std::to_string(p.bytes[24]));
  t.state = static_cast<WireState>(p.bytes[24]);
  t.fault = p.bytes[25];
  return t;
}

JointTelemetry decode_joints(const TransferPayload& p) {
  expect_id(p, kIdJoints, "joint telemetry");
  JointTelemetry j;
  j.seq = p.txn;
  for (size_t i = 0; i < 6; ++i) j.joints_rad[i] = from_fixed(get_i32(p.bytes.data() + 4 * i), kRotationUnitRad);
  return j;
}

Reassembler::Result Reassembler::feed(const can_frame& f) {
  Result r;
  auto tear = [&](uint8_t txn, std::string why) {
    r.torn_txn = txn;
    r.error = std::move(why);
    ++torn_;
    next_index_ = 0;
  };
  if (f.can_id != id_) throw std::logic_error("Reassembler fed a frame of another id: " + describe(f));
  if (f.len != 8 || (f.data[1] & 0x0F) != kTransferFrames || (f.data[1] >> 4) >= kTransferFrames) {
    tear(next_index_ > 0 ? txn_ : (f.len > 0 ? f.data[0] : 0), "malformed transfer frame (need DLC 8, header index<<4|5): " + describe(f));
    return r;
  }
  const uint8_t txn = f.data[0];
  const int index = f.data[1] >> 4;
  if (index == 0) {
    if (next_index_ > 0) tear(txn_, "transfer txn " + std::to_string(txn_) + " abandoned after " +
                                        std::to_string(next_index_) + " of 5 frames by a new start: " + describe(f));
    txn_ = txn;
  } else if (next_index_ == 0) {
    tear(txn, "frame " + std::to_string(index) + " of txn " + std::to_string(txn) + " without its start: " + describe(f));
    return r;
  } else if (txn != txn_ || index != next_index_) {
    tear(txn_, "transfer txn " + std::to_string(txn_) + " torn at frame " + std::to_string(next_index_) + " by " + describe(f));
    return r;
  }
  std::memcpy(buf_.data() + index * kTransferDataPerFrame, f.data + 2, kTransferDataPerFrame);
  next_index_ = index + 1;
  if (next_index_ < kTransferFrames) return r;
  next_index_ = 0;
  if (get_u16(buf_.data() + kTransferBytes - 2) != transfer_crc(id_, txn_, buf_.data())) {
    tear(txn_, "transfer txn " + std::to_string(txn_) + " on id " + describe(f).substr(0, 5) + " failed its CRC");
    return r;
  }
  r.complete = TransferPayload{id_, txn_, buf_};
  return r;
}

std::string describe(const can_frame& f) {
  char buf[64];
  int n = std::snprintf(buf, sizeof buf, "0x%03x [%u]", f.can_id & CAN_SFF_MASK, f.len);
  for (int i = 0; i < f.len && i < 8 && n < 60; ++i) n += std::snprintf(buf + n, sizeof buf - static_cast<size_t>(n), " %02x", f.data[i]);
  return buf;
}

}  // namespace sta::can
