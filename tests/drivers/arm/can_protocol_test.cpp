// The CAN protocol's pure encode/decode functions: round trips, quantisation bounds and the
// rejection of malformed and torn frames.
#include "algorithms/geometry/pose.hpp"
#include "drivers/arm/can_protocol.hpp"

#include <gtest/gtest.h>

#include <random>

namespace sta::can {
namespace {

Pose random_pose(std::mt19937_64& rng) {
  std::uniform_real_distribution<double> pos(-1.5, 1.5);
  std::uniform_real_distribution<double> ang(-3.1, 3.1);
  Eigen::Vector3d r(ang(rng), ang(rng), ang(rng));
  if (r.norm() > 3.1) r *= 3.1 / r.norm();
  return pose_from_rotvec(r, Eigen::Vector3d(pos(rng), pos(rng), pos(rng)));
}

TransferPayload reassemble(const Transfer& t) {
  Reassembler r(t[0].can_id);
  for (size_t i = 0; i + 1 < t.size(); ++i) EXPECT_FALSE(r.feed(t[i]).complete);
  auto res = r.feed(t.back());
  EXPECT_TRUE(res.complete) << res.error;
  return *res.complete;
}

TEST(CanProtocol, Crc16MatchesTheCcittFalseCheckValue) {
  const std::string s = "123456789";
  EXPECT_EQ(crc16(reinterpret_cast<const uint8_t*>(s.data()), s.size()), 0x29B1);
}

TEST(CanProtocol, PoseRoundTripStaysWithinTheQuantisationBound) {
  std::mt19937_64 rng(7);
  double worst_t = 0, worst_r = 0;
  for (int i = 0; i < 2000; ++i) {
    const Pose T = random_pose(rng);
    const auto bytes = encode_pose(T);
    const Pose back = decode_pose(bytes.data());
    const auto e = pose_error(back, T);
    worst_t = std::max(worst_t, e.translation_m.norm());
    worst_r = std::max(worst_r, e.rotation_rad.norm());
  }
  EXPECT_LE(worst_t, kMaxPositionQuantisationM);
  EXPECT_LE(worst_r, kMaxRotationQuantisationRad);
  EXPECT_GT(worst_t, 0.0);  // the values really were quantised
}

TEST(CanProtocol, PositionOutsideInt32RangeIsRefusedWithTheAxisNamed) {
  Pose T = Pose::Identity();
  T.translation() = Eigen::Vector3d(0, 3000.0, 0);  // 3 km: beyond ±2147 m
  try {
    (void)encode_pose(T);
    FAIL() << "expected out_of_range";
  } catch (const std::out_of_range& e) {
    EXPECT_NE(std::string(e.what()).find("position y"), std::string::npos) << e.what();
  }
}

TEST(CanProtocol, MoveTransferRoundTrip) {
  std::mt19937_64 rng(3);
  const MoveCommand m{42, random_pose(rng), 0.1234};
  const Transfer t = encode(m);
  for (const auto& f : t) {
    EXPECT_EQ(f.can_id, kIdMove);
    EXPECT_EQ(f.len, 8);
    EXPECT_EQ(f.data[0], 42);
  }
  const MoveCommand back = decode_move(reassemble(t));
  EXPECT_EQ(back.txn, 42);
  EXPECT_NEAR(back.speed_m_s, 0.1234, kSpeedUnitMS / 2);
  EXPECT_LE(pose_error(back.T_base_flange, m.T_base_flange).translation_m.norm(), kMaxPositionQuantisationM);
}

TEST(CanProtocol, MoveSpeedOutsideTheEncodableRangeIsRefused) {
  EXPECT_THROW((void)encode(MoveCommand{1, Pose::Identity(), 0.0}), std::out_of_range);
  EXPECT_THROW((void)encode(MoveCommand{1, Pose::Identity(), 7.0}), std::out_of_range);
}

TEST(CanProtocol, TelemetryAndJointsRoundTrip) {
  std::mt19937_64 rng(5);
  const Telemetry t{200, random_pose(rng), WireState::fault, fault_code::collision};
  const Telemetry back = decode_telemetry(reassemble(encode(t)));
  EXPECT_EQ(back.seq, 200);
  EXPECT_EQ(back.state, WireState::fault);
  EXPECT_EQ(back.fault, fault_code::collision);
  EXPECT_LE(pose_error(back.T_base_flange, t.T_base_flange).rotation_rad.norm(), kMaxRotationQuantisationRad);

  const JointTelemetry j{9, {0.1, -0.2, 1.5, -3.0, 2.5, 0.000001}};
  const JointTelemetry jb = decode_joints(reassemble(encode(j)));
  for (size_t i = 0; i < 6; ++i) EXPECT_NEAR(jb.joints_rad[i], j.joints_rad[i], 0.5e-6);
}

TEST(CanProtocol, SingleFrameMessagesRoundTrip) {
  const auto c = decode_command(encode(SimpleCommand{Opcode::reset_fault, 17}));
  ASSERT_TRUE(c);
  EXPECT_EQ(c->opcode, Opcode::reset_fault);
  EXPECT_EQ(c->txn, 17);
  const auto e = decode_estop(encode(EstopCommand{3}));
  ASSERT_TRUE(e);
  EXPECT_EQ(e->txn, 3);
  const auto a = decode_ack(encode(Ack{Opcode::move, 9, AckResult::out_of_reach, WireState::idle, 0}));
  ASSERT_TRUE(a);
  EXPECT_EQ(a->result, AckResult::out_of_reach);
  const auto h = decode_heartbeat(encode(Heartbeat{250, WireState::moving, 0, 50}, kIdControllerHeartbeat),
                                  kIdControllerHeartbeat);
  ASSERT_TRUE(h);
  EXPECT_EQ(h->counter, 250);
  EXPECT_EQ(h->telemetry_rate_hz, 50);
  const auto fe = decode_fault(encode(FaultEvent{0x42, WireState::fault, 7}));
  ASSERT_TRUE(fe);
  EXPECT_EQ(fe->fault, 0x42);
  // A frame of another id is not this message.
  EXPECT_FALSE(decode_ack(encode(EstopCommand{3})));
}

TEST(CanProtocol, MalformedSingleFramesAreRejectedWithTheReason) {
  can_frame f = encode(EstopCommand{1});
  f.data[0] = 0x00;
  EXPECT_THROW((void)decode_estop(f), ProtocolError);
  can_frame g = encode(SimpleCommand{Opcode::ping, 1});
  g.len = 3;
  try {
    (void)decode_command(g);
    FAIL();
  } catch (const ProtocolError& e) {
    EXPECT_NE(std::string(e.what()).find("DLC 2"), std::string::npos) << e.what();
  }
  can_frame h = encode(SimpleCommand{Opcode::ping, 1});
  h.data[0] = 99;
  EXPECT_THROW((void)decode_command(h), ProtocolError);
  can_frame a = encode(Ack{Opcode::ping, 1, AckResult::accepted, WireState::idle, 0});
  a.data[3] = 9;  // unknown state
  EXPECT_THROW((void)decode_ack(a), ProtocolError);
  EXPECT_THROW((void)encode(SimpleCommand{Opcode::move, 1}), std::invalid_argument);
}

TEST(CanProtocol, TransferWithALostFrameIsTorn) {
  const Transfer t = encode(MoveCommand{5, Pose::Identity(), 0.1});
  Reassembler r(kIdMove);
  r.feed(t[0]);
  r.feed(t[1]);
  const auto res = r.feed(t[3]);  // frame 2 lost
  ASSERT_TRUE(res.torn_txn);
  EXPECT_EQ(*res.torn_txn, 5);
  EXPECT_FALSE(res.complete);
  EXPECT_FALSE(r.feed(t[4]).complete);  // the rest of the transfer is orphaned
  EXPECT_EQ(r.torn_count(), 2u);
}

TEST(CanProtocol, InterleavedTransfersAreTorn) {
  const Transfer a = encode(MoveCommand{1, Pose::Identity(), 0.1});
  const Transfer b = encode(MoveCommand{2, Pose::Identity(), 0.2});
  Reassembler r(kIdMove);
  r.feed(a[0]);
  r.feed(a[1]);
  r.feed(a[2]);
  const auto res = r.feed(b[3]);  // same index sequence, other transaction
  ASSERT_TRUE(res.torn_txn);
  EXPECT_EQ(*res.torn_txn, 1);
  // A new start abandons a partial transfer and itself completes.
  Reassembler r2(kIdMove);
  r2.feed(a[0]);
  r2.feed(a[1]);
  const auto restart = r2.feed(b[0]);
  ASSERT_TRUE(restart.torn_txn);
  EXPECT_EQ(*restart.torn_txn, 1);
  for (int i = 1; i < 4; ++i) r2.feed(b[static_cast<size_t>(i)]);
  const auto done = r2.feed(b[4]);
  ASSERT_TRUE(done.complete);
  EXPECT_NEAR(decode_move(*done.complete).speed_m_s, 0.2, 1e-4);
}

TEST(CanProtocol, TornFramesWithMatchingHeadersFailTheCrc) {
  // Two transfers of the same txn (e.g. a txn counter reused after a wrap) mixed frame by
  // frame: headers are consistent, only the CRC can tell.
  std::mt19937_64 rng(11);
  const Transfer a = encode(MoveCommand{7, random_pose(rng), 0.1});
  const Transfer b = encode(MoveCommand{7, random_pose(rng), 0.1});
  Reassembler r(kIdMove);
  r.feed(a[0]);
  r.feed(a[1]);
  r.feed(b[2]);
  r.feed(a[3]);
  const auto res = r.feed(a[4]);
  EXPECT_FALSE(res.complete);
  ASSERT_TRUE(res.torn_txn);
  EXPECT_NE(res.error.find("CRC"), std::string::npos) << res.error;
}

TEST(CanProtocol, CorruptedPayloadBitFailsTheCrc) {
  Transfer t = encode(Telemetry{1, Pose::Identity(), WireState::idle, 0});
  t[2].data[5] ^= 0x10;
  Reassembler r(kIdTelemetry);
  for (size_t i = 0; i + 1 < t.size(); ++i) r.feed(t[i]);
  EXPECT_TRUE(r.feed(t[4]).torn_txn);
}

TEST(CanProtocol, TransferFrameWithBadHeaderOrLengthIsTorn) {
  Transfer t = encode(Telemetry{1, Pose::Identity(), WireState::idle, 0});
  can_frame short_frame = t[0];
  short_frame.len = 7;
  Reassembler r(kIdTelemetry);
  EXPECT_TRUE(r.feed(short_frame).torn_txn);
  can_frame bad_count = t[0];
  bad_count.data[1] = 0x04;  // claims a 4-frame transfer
  EXPECT_TRUE(r.feed(bad_count).torn_txn);
  // A transfer from the same id whose CRC was computed for another id does not pass.
  Transfer moved = t;
  for (auto& f : moved) f.can_id = kIdJoints;
  Reassembler j(kIdJoints);
  for (size_t i = 0; i + 1 < moved.size(); ++i) j.feed(moved[i]);
  EXPECT_TRUE(j.feed(moved[4]).torn_txn);
}

TEST(CanProtocol, TelemetryWithAnUnknownStateIsRejected) {
  // The CRC catches transport damage; the value checks catch a peer that encodes garbage
  // with a good CRC, so they are exercised on a payload directly.
  TransferPayload p;
  p.id = kIdTelemetry;
  p.bytes[24] = 7;
  EXPECT_THROW((void)decode_telemetry(p), ProtocolError);
  EXPECT_THROW((void)decode_move(p), ProtocolError);  // wrong id
}

}  // namespace
}  // namespace sta::can
