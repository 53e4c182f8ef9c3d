// Frames off the CAN bus (or its socket-pair stand-in), as the arm client and the arm
// simulator decode them: every single-frame decoder and a reassembler per transfer id see
// every frame. The input is a stream of records:
//   [selector][len][8 data bytes]   one frame; selector picks the identifier
//   [selector|0x80][txn][30 bytes]  one reassembled transfer payload (the CRC is the
//                                   reassembler's to check; this reaches the payload decoders)
#include "drivers/arm/can_protocol.hpp"
#include "tests/fuzz/targets.hpp"

#include <cstring>

namespace sta::fuzz {

namespace {

constexpr canid_t kIds[] = {can::kIdEstop,     can::kIdCommand, can::kIdMove,
                            can::kIdAck,       can::kIdFault,   can::kIdTelemetry,
                            can::kIdJoints,    can::kIdClientHeartbeat, can::kIdControllerHeartbeat};
constexpr canid_t kTransferIds[] = {can::kIdMove, can::kIdTelemetry, can::kIdJoints};

template <class F>
void expect_protocol_error_or_ok(F&& decode) {
  try {
    decode();
  } catch (const can::ProtocolError& e) {
    expect_clear_message(e.what());
  }
}

void decode_payload(const can::TransferPayload& p) {
  expect_protocol_error_or_ok([&] {
    // A move's speed is not re-encoded: the wire carries speed 0, which the controller answers
    // bad_speed (docs/can-protocol.md), while encode refuses to send it.
    if (p.id == can::kIdMove) (void)can::decode_move(p);
    if (p.id == can::kIdTelemetry) (void)can::encode(can::decode_telemetry(p));
    if (p.id == can::kIdJoints) (void)can::decode_joints(p);
  });
}

}  // namespace

void can_frames(const uint8_t* data, size_t size) {
  can::Reassembler reassemblers[] = {can::Reassembler(can::kIdMove), can::Reassembler(can::kIdTelemetry),
                                     can::Reassembler(can::kIdJoints)};
  size_t i = 0;
  while (i < size) {
    const uint8_t selector = data[i];
    if (selector & 0x80) {
      if (size - i < 32) return;
      can::TransferPayload p;
      p.id = kTransferIds[(selector & 0x7F) % 3];
      p.txn = data[i + 1];
      std::memcpy(p.bytes.data(), data + i + 2, p.bytes.size());
      decode_payload(p);
      i += 32;
      continue;
    }
    if (size - i < 10) return;
    can_frame f{};
    f.can_id = kIds[selector % std::size(kIds)];
    f.len = data[i + 1];  // any DLC, as a hostile or broken sender might put on the wire
    std::memcpy(f.data, data + i + 2, 8);
    i += 10;
    (void)can::describe(f);
    expect_protocol_error_or_ok([&] {
      if (auto c = can::decode_command(f)) (void)can::encode(*c);
    });
    expect_protocol_error_or_ok([&] {
      if (auto e = can::decode_estop(f)) (void)can::encode(*e);
    });
    expect_protocol_error_or_ok([&] {
      if (auto a = can::decode_ack(f)) (void)can::encode(*a);
    });
    expect_protocol_error_or_ok([&] {
      if (auto fe = can::decode_fault(f)) (void)can::encode(*fe);
    });
    for (const canid_t hb : {can::kIdClientHeartbeat, can::kIdControllerHeartbeat})
      expect_protocol_error_or_ok([&] {
        if (auto h = can::decode_heartbeat(f, hb)) (void)can::encode(*h, hb);
      });
    for (auto& r : reassemblers) {
      if (f.can_id != kTransferIds[&r - reassemblers]) continue;
      const auto res = r.feed(f);
      if (res.torn_txn) expect_clear_message(res.error.c_str());
      if (res.complete) decode_payload(*res.complete);
    }
  }
}

}  // namespace sta::fuzz
