// CanArm against the in-process arm simulator over a socket pair: the move round trip,
// telemetry rate, each injected fault as its typed error, workspace refusal (checked on
// the wire), e-stop and stop during motion, lost heartbeats both ways.
#include "algorithms/geometry/pose.hpp"
#include "drivers/arm/can_arm.hpp"
#include "simulators/arm/arm_sim.hpp"
#include "tests/support/wait.hpp"

#include <gtest/gtest.h>

#include <filesystem>
#include <optional>
#include <regex>
#include <thread>

#include <unistd.h>

namespace sta {
namespace {

using namespace std::chrono_literals;
using std::chrono::milliseconds;

CanArmOptions options() {
  CanArmOptions o;
  o.limits.min_m = {-0.5, -1.0, -0.6};
  o.limits.max_m = {1.4, 1.0, 1.2};
  o.limits.approach_axis_base = {1, 0, 0};
  o.limits.max_tilt_deg = 120;
  o.limits.max_speed_m_s = 0.25;
  // Replies and heartbeats late by a loaded machine's scheduling are not what these tests are
  // about: generous timeouts, except where a test sets its own to see one expire.
  o.ack_timeout = 2000ms;
  o.heartbeat_timeout = 2000ms;
  return o;
}

ArmSimConfig fast_sim() {
  ArmSimConfig c;
  c.motion = {0.25, 2.0, deg2rad(60), deg2rad(240)};
  c.heartbeat_timeout_s = 2.0;  // as the client's, above
  return c;
}

// A simulator thread and a connected client on the two ends of a socket pair.
struct Rig {
  explicit Rig(ArmSimConfig config = fast_sim(), CanArmOptions o = options()) : sim(config) {
    auto [client_end, sim_end] = can::SeqPacketTransport::make_pair();
    sim.add_port(std::move(sim_end));
    sim.start();
    arm = std::make_unique<CanArm>(std::move(client_end), o);
    arm->connect();
  }
  ArmSimulator sim;
  std::unique_ptr<CanArm> arm;
};

Pose home() { return ArmSimConfig::default_home(); }

// Waits until the simulated arm's true pose is more than `m` metres from `from`.
bool wait_moved(const ArmSimulator& sim, const Pose& from, double m) {
  return test::wait_until([&] { return (sim.T_base_flange().translation() - from.translation()).norm() > m; });
}

Pose offset(const Pose& T, const Eigen::Vector3d& dt, double rot_deg = 0) {
  Pose out = T;
  out.translation() += dt;
  out.linear() = T.linear() * rot_z(deg2rad(rot_deg));
  return out;
}

ArmError expect_arm_error(const std::function<void()>& f, ArmErrorKind kind) {
  try {
    f();
  } catch (const ArmError& e) {
    EXPECT_EQ(e.kind(), kind) << e.what();
    return e;
  }
  ADD_FAILURE() << "expected ArmError " << to_string(kind);
  return ArmError(kind, "not thrown");
}

TEST(CanArm, MoveRoundTripSettlesAtTheCommandedPose) {
  Rig rig;
  const Pose target = offset(home(), {0.05, -0.03, 0.02}, 10.0);
  rig.arm->move_to(target, 0.2);
  const ArmTelemetry t = rig.arm->wait_until_settled(test::kGenerous);
  EXPECT_EQ(t.state, ArmState::idle);
  // Telemetry: quantisation (< 1 µm) plus noise (5 µm, 5e-4 deg, 1 sigma) at 6 sigma.
  const auto e = pose_error(t.T_base_flange, target);
  EXPECT_LT(e.translation_m.norm(), 6 * 5e-6 * std::sqrt(3.0) + can::kMaxPositionQuantisationM);
  EXPECT_LT(rad2deg(e.rotation_rad.norm()), 6 * 5e-4 * std::sqrt(3.0) + rad2deg(can::kMaxRotationQuantisationRad));
  // The true pose (what the camera renders): quantisation plus the settle tolerance only.
  const auto et = pose_error(rig.sim.T_base_flange(), target);
  EXPECT_LT(et.translation_m.norm(), can::kMaxPositionQuantisationM + 2e-6 + 1e-9);
  EXPECT_LT(et.rotation_rad.norm(), 2 * can::kMaxRotationQuantisationRad);
  EXPECT_EQ(rig.arm->stats().torn_transfers, 0u);
}

TEST(CanArm, TelemetryArrivesAtTheAdvertisedRate) {
  ArmSimConfig c = fast_sim();
  c.telemetry_rate_hz = 100;
  Rig rig(c);
  EXPECT_EQ(rig.arm->advertised_telemetry_rate_hz(), 100);
  const auto n0 = rig.arm->stats().telemetry_received;
  const auto t0 = std::chrono::steady_clock::now();
  std::this_thread::sleep_for(1000ms);  // a rate: the test is about time, so it counts over a window
  const auto n1 = rig.arm->stats().telemetry_received;
  const double window_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  const double rate = static_cast<double>(n1 - n0) / window_s;
  // A tolerant band: a loaded 2-core CI machine may delay the simulator thread.
  EXPECT_GT(rate, 0.6 * 100) << rate;
  EXPECT_LT(rate, 1.15 * 100) << rate;
  EXPECT_GT(rig.arm->telemetry().sequence, 0u);
}

TEST(CanArm, WorkspaceRefusalSendsNothing) {
  // The test is the controller here, so that it sees every frame the client sends.
  auto [client_end, wire] = can::SeqPacketTransport::make_pair();
  wire->send(can::encode(can::Heartbeat{0, can::WireState::idle, 0, 50}, can::kIdControllerHeartbeat));
  CanArm arm(std::move(client_end), options());
  arm.connect();
  const auto e = expect_arm_error([&] { arm.move_to(offset(home(), {1.2, 0, 0}), 0.1); }, ArmErrorKind::workspace_violation);
  EXPECT_NE(std::string(e.what()).find("max_m.x = 1.4000"), std::string::npos) << e.what();
  expect_arm_error([&] { arm.move_to(home(), 0.3); }, ArmErrorKind::workspace_violation);  // above max_speed_m_s
  Pose backwards = home();
  backwards.linear() = rot_z(deg2rad(180)) * home().linear();  // tool pointing back at the lander
  expect_arm_error([&] { arm.move_to(backwards, 0.1); }, ArmErrorKind::workspace_violation);
  // Three heartbeats (two periods after connect): the wire was live; only heartbeats crossed it.
  int heartbeats = 0;
  EXPECT_TRUE(test::wait_until(
      [&] {
        if (const auto f = wire->receive(20ms)) {
          EXPECT_EQ(f->can_id, can::kIdClientHeartbeat) << can::describe(*f);
          ++heartbeats;
        }
        return heartbeats >= 3;
      },
      test::kGenerous, 0ms));
}

// A keep-out zone across the straight path is refused by the client itself (whatever the
// caller checked), though the end pose is clear; a waypoint around the zone goes.
TEST(CanArm, AMoveWhosePathCrossesAKeepOutZoneIsRefusedByTheClient) {
  CanArmOptions o = options();
  KeepOutZone post;
  post.name = "post";
  post.min_m = home().translation() + Eigen::Vector3d(-0.05, 0.05, -0.05);
  post.max_m = home().translation() + Eigen::Vector3d(0.05, 0.10, 0.05);
  o.limits.keep_out = {post};
  Rig rig(fast_sim(), o);
  ASSERT_TRUE(test::wait_until([&] { return rig.arm->stats().telemetry_received > 0; }));
  const Pose across = offset(home(), {0, 0.2, 0});
  const auto e = expect_arm_error([&] { rig.arm->move_to(across, 0.2); }, ArmErrorKind::workspace_violation);
  EXPECT_NE(std::string(e.what()).find("enters keep-out zone 'post'"), std::string::npos) << e.what();
  EXPECT_EQ(rig.sim.status().moves_accepted, 0u);
  for (const Pose& leg : {offset(home(), {0, 0, 0.1}), offset(home(), {0, 0.2, 0.1}), across}) {
    rig.arm->move_to(leg, 0.25);
    rig.arm->wait_until_settled(30s);
  }
  EXPECT_EQ(rig.sim.status().moves_accepted, 3u);
}

TEST(CanArm, NoReplyIsATimeout) {
  CanArmOptions o = options();
  o.ack_timeout = 300ms;  // it expires here whatever the load: nothing replies
  Rig rig(fast_sim(), o);
  ArmSimFaults f;
  f.no_reply = true;
  rig.sim.set_faults(f);
  const auto e = expect_arm_error([&] { rig.arm->move_to(offset(home(), {0.01, 0, 0}), 0.1); }, ArmErrorKind::timeout);
  EXPECT_NE(std::string(e.what()).find("no reply"), std::string::npos) << e.what();
  expect_arm_error([&] { (void)rig.arm->ping(); }, ArmErrorKind::timeout);
}

TEST(CanArm, InjectedFaultCodeSurfacesWithTheCode) {
  Rig rig;
  ArmSimFaults f;
  f.fault_code = 0x42;
  f.fault_after_s = 0.05;
  rig.sim.set_faults(f);
  rig.arm->move_to(offset(home(), {0.1, 0, 0}), 0.2);
  const auto e = expect_arm_error([&] { rig.arm->wait_until_settled(test::kGenerous); }, ArmErrorKind::fault);
  EXPECT_EQ(e.fault_code(), 0x42);
  EXPECT_EQ(rig.arm->telemetry().state, ArmState::fault);
  // A faulted controller refuses moves until reset.
  expect_arm_error([&] { rig.arm->move_to(home(), 0.1); }, ArmErrorKind::fault);
  rig.sim.set_faults({});
  rig.arm->reset_fault();
  rig.arm->move_to(home(), 0.2);
  EXPECT_EQ(rig.arm->wait_until_settled(test::kGenerous).state, ArmState::idle);
}

TEST(CanArm, ControllerSilenceIsHeartbeatLost) {
  Rig rig;
  ArmSimFaults f;
  f.heartbeat_loss = true;
  rig.sim.set_faults(f);
  rig.arm->move_to(offset(home(), {0.05, 0, 0}), 0.2);  // acked, then the controller goes silent
  expect_arm_error([&] { rig.arm->wait_until_settled(test::kGenerous); }, ArmErrorKind::heartbeat_lost);
  EXPECT_EQ(rig.arm->telemetry().state, ArmState::disconnected);
  expect_arm_error([&] { rig.arm->move_to(home(), 0.1); }, ArmErrorKind::heartbeat_lost);
}

TEST(CanArm, WrongFinalPoseIsAMismatch) {
  Rig rig;
  ArmSimFaults f;
  f.final_offset_m = {0.002, 0, 0};
  rig.sim.set_faults(f);
  rig.arm->move_to(offset(home(), {0.03, 0, 0}), 0.2);
  const auto e = expect_arm_error([&] { rig.arm->wait_until_settled(test::kGenerous); }, ArmErrorKind::final_pose_mismatch);
  std::smatch m;
  const std::string what = e.what();
  ASSERT_TRUE(std::regex_search(what, m, std::regex("settled ([0-9.]+) mm"))) << what;
  EXPECT_NEAR(std::stod(m[1].str()), 2.0, 0.05) << what;  // 2 mm off, give or take the telemetry noise

  // The daemon waits in short slices (to notice an abort): the settled pose must still be
  // checked against the move's target, not only on the first slice (it was accepted before).
  rig.arm->move_to(offset(home(), {0.03, 0.05, 0}), 0.1);
  std::optional<ArmError> error;
  const bool ended = test::wait_until([&] {
    try {
      rig.arm->wait_until_settled(20ms);
      return true;
    } catch (const ArmError& slice) {
      if (slice.kind() != ArmErrorKind::timeout) error = slice;
      return slice.kind() != ArmErrorKind::timeout;
    }
  });
  ASSERT_TRUE(ended);
  ASSERT_TRUE(error.has_value()) << "the move settled 2 mm off and was taken as done";
  EXPECT_EQ(error->kind(), ArmErrorKind::final_pose_mismatch) << error->what();
}

TEST(CanArm, EmergencyStopDuringMotionHaltsTheArm) {
  Rig rig;
  const Pose start = rig.sim.T_base_flange();
  rig.arm->move_to(offset(home(), {0.3, 0, 0}), 0.1);
  ASSERT_TRUE(wait_moved(rig.sim, start, 0.01));
  rig.arm->emergency_stop();  // acknowledged: the simulator has halted
  const Pose halted = rig.sim.T_base_flange();
  test::observe_for(200ms);  // no motion afterwards: an absence, so a window
  const Pose later = rig.sim.T_base_flange();
  EXPECT_GT((halted.translation() - start.translation()).norm(), 0.005);  // it had been moving
  EXPECT_LT((later.translation() - halted.translation()).norm(), 1e-12);  // and now it does not
  EXPECT_EQ(rig.arm->telemetry().state, ArmState::estopped);
  expect_arm_error([&] { rig.arm->wait_until_settled(1000ms); }, ArmErrorKind::estop);
  expect_arm_error([&] { rig.arm->move_to(home(), 0.1); }, ArmErrorKind::estop);  // latched
  rig.arm->reset_fault();
  rig.arm->move_to(home(), 0.25);
  EXPECT_EQ(rig.arm->wait_until_settled(test::kGenerous).state, ArmState::idle);
}

TEST(CanArm, StopDuringMotionComesToRestShortOfTheTarget) {
  Rig rig;
  const Pose target = offset(home(), {0.3, 0, 0});
  const Pose start = rig.sim.T_base_flange();
  rig.arm->move_to(target, 0.1);
  ASSERT_TRUE(wait_moved(rig.sim, start, 0.005));
  rig.arm->stop();
  const ArmTelemetry t = rig.arm->wait_until_settled(test::kGenerous);
  EXPECT_EQ(t.state, ArmState::idle);
  EXPECT_GT((t.T_base_flange.translation() - target.translation()).norm(), 0.1);
}

TEST(CanArm, MoveWhileMovingIsRejectedAsBusy) {
  Rig rig;
  rig.arm->move_to(offset(home(), {0.2, 0, 0}), 0.1);
  expect_arm_error([&] { rig.arm->move_to(home(), 0.1); }, ArmErrorKind::rejected);
  rig.arm->stop();
  rig.arm->wait_until_settled(test::kGenerous);
}

TEST(CanArm, ControllerReachLimitRejectsWithTheReason) {
  CanArmOptions o = options();
  o.limits.min_m = {-5, -5, -5};
  o.limits.max_m = {5, 5, 5};
  Rig rig(fast_sim(), o);
  const auto e = expect_arm_error([&] { rig.arm->move_to(offset(home(), {2.5, 0, 0}), 0.1); }, ArmErrorKind::workspace_violation);
  EXPECT_NE(std::string(e.what()).find("out_of_reach"), std::string::npos) << e.what();
}

TEST(CanArm, LostClientHeartbeatStopsTheArmAndLatchesAFault) {
  ArmSimConfig c = fast_sim();
  c.heartbeat_timeout_s = 0.5;  // expires 5 cm into the 30 cm move
  Rig rig(c);
  const Pose start = rig.sim.T_base_flange();
  rig.arm->move_to(offset(home(), {0.3, 0, 0}), 0.1);
  ASSERT_TRUE(wait_moved(rig.sim, start, 0.005));
  rig.arm->disconnect();  // our heartbeat stops
  // Timeout 0.5 s, then the controlled stop.
  EXPECT_TRUE(test::wait_until([&] { return rig.sim.status().state == can::WireState::fault; }));
  const auto st = rig.sim.status();
  EXPECT_EQ(st.state, can::WireState::fault);
  EXPECT_EQ(st.fault, can::fault_code::heartbeat_lost);
  // At rest: two looks 100 ms apart agree (the controlled stop may still be ending at the first).
  Pose a = rig.sim.T_base_flange();
  ASSERT_TRUE(test::wait_until(
      [&] {
        test::observe_for(100ms);
        const Pose b = rig.sim.T_base_flange();
        const bool still = (b.translation() - a.translation()).norm() < 1e-12;
        a = b;
        return still;
      },
      test::kGenerous, 0ms));
  EXPECT_LT(a.translation().x() - home().translation().x(), 0.2);  // stopped well short of the target
  // Reconnected, the client sees the latched fault; reset_fault clears it.
  rig.arm->connect();
  EXPECT_TRUE(test::wait_until([&] { return rig.arm->telemetry().state == ArmState::fault; }));
  EXPECT_EQ(rig.arm->telemetry().fault_code, can::fault_code::heartbeat_lost);
  rig.arm->reset_fault();
  rig.arm->move_to(home(), 0.25);
  EXPECT_EQ(rig.arm->wait_until_settled(test::kGenerous).state, ArmState::idle);
}

TEST(CanArm, ConnectWithoutAControllerIsHeartbeatLost) {
  auto [client_end, silent] = can::SeqPacketTransport::make_pair();
  CanArmOptions o = options();
  o.connect_timeout = 200ms;
  CanArm arm(std::move(client_end), o);
  const auto e = expect_arm_error([&] { arm.connect(); }, ArmErrorKind::heartbeat_lost);
  EXPECT_NE(std::string(e.what()).find("no heartbeat"), std::string::npos);
}

TEST(CanArm, ControllerGoneIsATransportError) {
  Rig rig;
  rig.sim.stop();  // closes the simulator's end of the socket pair
  EXPECT_TRUE(test::wait_until([&] { return rig.arm->telemetry().state == ArmState::disconnected; }));
  const auto e = expect_arm_error([&] { rig.arm->move_to(home(), 0.1); }, ArmErrorKind::transport);
  EXPECT_NE(std::string(e.what()).find("peer closed"), std::string::npos) << e.what();
  EXPECT_NE(rig.arm->transport_error().find("peer closed"), std::string::npos) << rig.arm->transport_error();
  // A socket pair has no address to open again.
  const auto r = expect_arm_error([&] { rig.arm->reopen(); }, ArmErrorKind::transport);
  EXPECT_NE(std::string(r.what()).find("cannot be re-opened"), std::string::npos) << r.what();
}

// The controller process gone (its connection and listening socket closed): the client says
// why its link is down; reopen() fails typed while nothing listens, and once a controller
// listens on the path again it connects anew: telemetry of the new connection, the next move.
TEST(CanArm, AFailedTransportIsReopenedOnANewConnection) {
  const std::string path =
      (std::filesystem::temp_directory_path() / ("sta-canarm-reopen-" + std::to_string(::getpid()) + ".sock")).string();
  auto listening_sim = [&] {
    auto sim = std::make_unique<ArmSimulator>(fast_sim());
    sim->listen(path);
    sim->start();
    return sim;
  };
  auto sim = listening_sim();
  CanArm arm(can::SeqPacketTransport::connect(path), options(), [&] { return can::SeqPacketTransport::connect(path); });
  arm.connect();
  EXPECT_EQ(arm.transport_error(), "");
  sim.reset();
  ASSERT_TRUE(test::wait_until([&] { return !arm.transport_error().empty(); }));
  EXPECT_NE(arm.transport_error().find("peer closed"), std::string::npos) << arm.transport_error();
  EXPECT_EQ(arm.telemetry().state, ArmState::disconnected);

  const auto e = expect_arm_error([&] { arm.reopen(); }, ArmErrorKind::transport);
  EXPECT_NE(std::string(e.what()).find("cannot connect to the arm controller socket"), std::string::npos) << e.what();
  EXPECT_EQ(arm.transport_error(), std::string(e.what()).substr(std::string("transport: ").size()));

  sim = listening_sim();
  arm.reopen();
  EXPECT_EQ(arm.transport_error(), "");
  const auto t0 = std::chrono::steady_clock::now();
  const ArmTelemetry tel = arm.telemetry_since(t0, test::kGenerous);
  EXPECT_GE(tel.received, t0);
  EXPECT_EQ(tel.state, ArmState::idle);
  const Pose target = offset(home(), {0.03, 0.0, 0.0});
  arm.move_to(target, 0.2);
  EXPECT_EQ(arm.wait_until_settled(test::kGenerous).state, ArmState::idle);
  EXPECT_EQ(sim->status().moves_accepted, 1u);
}

}  // namespace
}  // namespace sta
