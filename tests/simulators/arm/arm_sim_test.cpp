// The arm simulator as the controller side of the protocol, driven frame by frame on its
// own clock (deterministic), plus its configuration and a listen-only second client.
#include "algorithms/geometry/pose.hpp"
#include "drivers/arm/can_arm.hpp"
#include "simulators/arm/arm_sim.hpp"
#include "tests/support/wait.hpp"
#include "tests/test_support.hpp"

#include <gtest/gtest.h>

#include <thread>

namespace sta {
namespace {

using namespace std::chrono_literals;

// A client written with the codec only, feeding the core on simulated time.
struct Bench {
  explicit Bench(ArmSimConfig c = {}) : core(std::move(c)) {}
  ArmSimCore core;
  std::vector<can_frame> out;
  double t = 0;

  void heartbeat() { core.on_frame(can::encode(can::Heartbeat{}, can::kIdClientHeartbeat), t, out); }
  // Advances time in 10 ms steps, with the client heartbeat every 100 ms if alive.
  void run_until(double t_end, bool client_heartbeat) {
    while (t < t_end - 1e-12) {
      t = std::min(t_end, t + 0.01);
      if (client_heartbeat && std::fmod(t + 1e-9, 0.1) < 0.01) heartbeat();
      core.step(t, out);
    }
  }
  void send(const can::Transfer& tr) {
    for (const auto& f : tr) core.on_frame(f, t, out);
  }
  std::vector<can::Ack> acks() const {
    std::vector<can::Ack> a;
    for (const auto& f : out)
      if (auto x = can::decode_ack(f)) a.push_back(*x);
    return a;
  }
  size_t count(canid_t id) const {
    return static_cast<size_t>(std::count_if(out.begin(), out.end(), [&](const can_frame& f) { return f.can_id == id; }));
  }
};

Pose ahead(double dx) {
  Pose T = ArmSimConfig::default_home();
  T.translation().x() += dx;
  return T;
}

TEST(ArmSimCore, AcceptsAMoveAndSettlesIdleAtTheTarget) {
  Bench b;
  b.heartbeat();
  b.send(can::encode(can::MoveCommand{3, ahead(0.1), 0.2}));
  ASSERT_EQ(b.acks().size(), 1u);
  EXPECT_EQ(b.acks()[0].result, can::AckResult::accepted);
  EXPECT_EQ(b.acks()[0].state, can::WireState::moving);
  b.run_until(0.3, true);
  EXPECT_EQ(b.core.status().state, can::WireState::moving);
  b.run_until(2.0, true);
  EXPECT_EQ(b.core.status().state, can::WireState::idle);
  EXPECT_LT((b.core.true_pose(b.t).translation() - ahead(0.1).translation()).norm(), 1e-6);
}

TEST(ArmSimCore, SettlesExponentiallyAfterTheProfile) {
  ArmSimConfig c;
  c.settle_overshoot_m = 1e-3;
  Bench b(c);
  b.heartbeat();
  b.send(can::encode(can::MoveCommand{1, ahead(0.05), 0.25}));
  const CartesianMove m(c.initial_T_base_flange, ahead(0.05), 0.25, c.motion);
  const double T = m.duration();
  auto residual = [&](double t) { return (b.core.true_pose(t).translation() - ahead(0.05).translation()).norm(); };
  EXPECT_NEAR(residual(T + 1e-9), 1e-3, 1e-6);  // overshoot at the end of the profile
  EXPECT_NEAR(residual(T + c.settle_time_constant_s), 1e-3 * std::exp(-1.0), 1e-6);
  b.run_until(T + 0.5 * c.settle_time_constant_s, true);
  EXPECT_EQ(b.core.status().state, can::WireState::moving);  // still settling
  b.run_until(T + 10 * c.settle_time_constant_s, true);
  EXPECT_EQ(b.core.status().state, can::WireState::idle);
}

TEST(ArmSimCore, TelemetryAndHeartbeatAtTheirRates) {
  ArmSimConfig c;
  c.telemetry_rate_hz = 50;
  Bench b(c);
  b.run_until(2.0, true);
  const size_t samples = b.count(can::kIdTelemetry) / can::kTransferFrames;
  EXPECT_NEAR(static_cast<double>(samples), 100.0, 1.0);
  EXPECT_NEAR(static_cast<double>(b.count(can::kIdControllerHeartbeat)), 20.0, 1.0);
  const auto hb = can::decode_heartbeat(*std::find_if(b.out.begin(), b.out.end(),
                                                      [](const can_frame& f) { return f.can_id == can::kIdControllerHeartbeat; }),
                                        can::kIdControllerHeartbeat);
  EXPECT_EQ(hb->telemetry_rate_hz, 50);
}

TEST(ArmSimCore, LostClientHeartbeatStopsTheArmInFault) {
  Bench b;
  b.heartbeat();
  b.send(can::encode(can::MoveCommand{1, ahead(0.5), 0.1}));
  b.run_until(0.3, true);   // moving, heartbeat alive
  b.out.clear();
  b.run_until(1.5, false);  // heartbeat stops at 0.3 s: timeout 0.5 s, then a controlled stop
  EXPECT_EQ(b.core.status().state, can::WireState::fault);
  EXPECT_EQ(b.core.status().fault, can::fault_code::heartbeat_lost);
  EXPECT_FALSE(b.core.status().client_alive);
  EXPECT_EQ(b.count(can::kIdFault), 1u);
  const Pose p1 = b.core.true_pose(1.5), p2 = b.core.true_pose(3.0);
  EXPECT_LT((p1.translation() - p2.translation()).norm(), 1e-12);  // at rest
  EXPECT_LT(p1.translation().x(), ahead(0.15).translation().x());  // far short of the target
  // Heartbeat back: still latched until reset_fault; then moves are accepted again.
  b.heartbeat();
  b.out.clear();
  b.send(can::encode(can::MoveCommand{2, ahead(0), 0.1}));
  EXPECT_EQ(b.acks().at(0).result, can::AckResult::faulted);
  b.core.on_frame(can::encode(can::SimpleCommand{can::Opcode::reset_fault, 3}), b.t, b.out);
  b.send(can::encode(can::MoveCommand{4, ahead(0), 0.1}));
  EXPECT_EQ(b.acks().back().result, can::AckResult::accepted);
}

TEST(ArmSimCore, MoveWithoutAClientHeartbeatIsRefused) {
  Bench b;
  b.send(can::encode(can::MoveCommand{9, ahead(0.1), 0.1}));
  ASSERT_EQ(b.acks().size(), 1u);
  EXPECT_EQ(b.acks()[0].result, can::AckResult::no_heartbeat);
  EXPECT_EQ(b.acks()[0].txn, 9);
}

TEST(ArmSimCore, TornMoveTransferIsRejectedAndNothingMoves) {
  Bench b;
  b.heartbeat();
  const auto tr = can::encode(can::MoveCommand{21, ahead(0.1), 0.1});
  b.core.on_frame(tr[0], 0, b.out);
  b.core.on_frame(tr[1], 0, b.out);
  b.core.on_frame(tr[3], 0, b.out);  // frame 2 lost
  b.core.on_frame(tr[4], 0, b.out);
  ASSERT_GE(b.acks().size(), 1u);
  EXPECT_EQ(b.acks()[0].opcode, can::Opcode::move);
  EXPECT_EQ(b.acks()[0].txn, 21);
  EXPECT_EQ(b.acks()[0].result, can::AckResult::malformed);
  EXPECT_EQ(b.core.status().state, can::WireState::idle);
  EXPECT_EQ(b.core.status().moves_accepted, 0u);
  // A corrupted byte (good headers, bad CRC) likewise.
  auto bad = can::encode(can::MoveCommand{22, ahead(0.1), 0.1});
  bad[1].data[4] ^= 0x01;
  b.out.clear();
  b.send(bad);
  ASSERT_EQ(b.acks().size(), 1u);
  EXPECT_EQ(b.acks()[0].result, can::AckResult::malformed);
  EXPECT_EQ(b.core.status().moves_accepted, 0u);
  EXPECT_EQ(b.core.status().torn_transfers, 3u);
}

TEST(ArmSimCore, MalformedSingleFramesAreDroppedAndCounted) {
  Bench b;
  can_frame f = can::encode(can::SimpleCommand{can::Opcode::ping, 1});
  f.data[0] = 77;
  b.core.on_frame(f, 0, b.out);
  can_frame e = can::encode(can::EstopCommand{1});
  e.data[0] = 0;
  b.core.on_frame(e, 0, b.out);
  EXPECT_TRUE(b.acks().empty());
  EXPECT_EQ(b.core.status().malformed_frames, 2u);
  EXPECT_NE(b.core.status().state, can::WireState::estopped);
}

TEST(ArmSimCore, HeartbeatLossFaultSilencesTheController) {
  Bench b;
  ArmSimFaults f;
  f.heartbeat_loss = true;
  b.core.set_faults(f);
  b.heartbeat();
  b.send(can::encode(can::MoveCommand{1, ahead(0.1), 0.1}));
  EXPECT_EQ(b.acks().size(), 1u);  // the ack still goes out
  b.out.clear();
  b.run_until(1.0, true);
  EXPECT_TRUE(b.out.empty());
}

TEST(ArmSimCore, TelemetryNoiseIsSeeded) {
  auto telemetry_bytes = [](uint64_t seed) {
    ArmSimConfig c;
    c.seed = seed;
    Bench b(c);
    b.run_until(0.2, true);
    std::vector<uint8_t> bytes;
    for (const auto& f : b.out)
      if (f.can_id == can::kIdTelemetry) bytes.insert(bytes.end(), f.data, f.data + 8);
    return bytes;
  };
  EXPECT_EQ(telemetry_bytes(5), telemetry_bytes(5));
  EXPECT_NE(telemetry_bytes(5), telemetry_bytes(6));
}

TEST(ArmSimConfig, ShippedFileLoadsAndBadKeysAreNamed) {
  const std::string file = std::string(STA_SOURCE_DIR) + "/config/arm/arm_sim.yaml";
  const ArmSimConfig c = parse_arm_sim_config(YamlNode::load_file(file, "arm_sim.yaml"));
  EXPECT_DOUBLE_EQ(c.telemetry_rate_hz, 50.0);
  EXPECT_NEAR(rad2deg(c.motion.max_angular_speed_rad_s), 30.0, 1e-9);
  EXPECT_LT(pose_error(c.initial_T_base_flange, ArmSimConfig::default_home()).rotation_rad.norm(), 1e-12);
  auto error = [](const std::string& yaml) {
    try {
      (void)parse_arm_sim_config(YamlNode::load_string(yaml, "sim.yaml"));
    } catch (const ConfigError& e) {
      return std::string(e.what());
    }
    return std::string();
  };
  EXPECT_NE(error("max_accel_m_s2: -1\n").find("sim.yaml: max_accel_m_s2: expected a positive number"), std::string::npos);
  EXPECT_NE(error("telemetry_rate: 50\n").find("telemetry_rate: unknown key"), std::string::npos);
  EXPECT_NE(error("heartbeat_timeout_s: 0.1\n").find("heartbeat_timeout_s: heartbeat_timeout_s must exceed"), std::string::npos);
  EXPECT_NE(error("initial_pose: {translation_m: [0, 0, 0]}\n").find("initial_pose.rotation: missing required key"),
            std::string::npos);
}

TEST(ArmSimConfig, FaultSpecsParseAndBadOnesAreNamed) {
  ArmSimFaults f;
  apply_fault_spec(f, "fault:0x42");
  EXPECT_EQ(f.fault_code, 0x42);
  apply_fault_spec(f, "wrong-pose:2.5");
  EXPECT_NEAR(f.final_offset_m.x(), 0.0025, 1e-12);
  apply_fault_spec(f, "no-reply");
  apply_fault_spec(f, "heartbeat-loss");
  EXPECT_TRUE(f.no_reply && f.heartbeat_loss);
  for (const char* bad : {"fault:0", "fault:300", "fault:x", "wrong-pose:-1", "explode"}) {
    try {
      apply_fault_spec(f, bad);
      ADD_FAILURE() << bad;
    } catch (const std::invalid_argument& e) {
      EXPECT_NE(std::string(e.what()).find(bad), std::string::npos) << e.what();
    }
  }
}

TEST(ArmSimulator, ListenOnlySecondClientReceivesTheTelemetry) {
  const auto dir = test::scratch_dir("arm_sim_listen_only");
  const std::string path = (dir / "arm.sock").string();
  ArmSimulator sim;
  sim.listen(path);
  sim.start();
  CanArm arm(can::SeqPacketTransport::connect(path), CanArmOptions{});
  arm.connect();
  auto listener = can::SeqPacketTransport::connect(path);  // never sends a frame
  Pose target = ArmSimConfig::default_home();
  target.translation().y() += 0.02;
  arm.move_to(target, 0.2);
  arm.wait_until_settled(test::kGenerous);
  // The listener reassembles telemetry on its own and sees the arm at the target.
  can::Reassembler rx(can::kIdTelemetry);
  std::optional<can::Telemetry> last;
  test::wait_until(
      [&] {
        if (const auto f = listener->receive(50ms); f && f->can_id == can::kIdTelemetry)
          if (const auto r = rx.feed(*f); r.complete) last = can::decode_telemetry(*r.complete);
        return last && last->state == can::WireState::idle && std::abs(last->T_base_flange.translation().y() - 0.02) < 1e-4;
      },
      test::kGenerous, 0ms);
  ASSERT_TRUE(last);
  EXPECT_NEAR(last->T_base_flange.translation().y(), 0.02, 1e-4);
  // And the in-process getter agrees (for the simulated camera).
  EXPECT_NEAR(sim.T_base_flange().translation().y(), 0.02, 3e-6);
}

}  // namespace
}  // namespace sta
