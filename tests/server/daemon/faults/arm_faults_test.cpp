// Arm faults against the real server: `sta egsed` driving a separate `sta arm-sim --fault ...`
// process over its CAN socket (the simulated camera renders from the arm's telemetry), and
// the motion checks of the in-process arm. Each fault: the command fails with its typed
// error, the server does what the fault needs (stops the arm when the controller did not
// halt it itself), stays up, and says so; each test prints its figure.
#include "tests/server/daemon/egsed_server.hpp"

#include <fmt/core.h>

#include <chrono>
#include <regex>
#include <sstream>

namespace sta::test {
namespace {

// The home pose's rotation (tool along base +x) at `t`, as a console's --T_base_flange.
std::string flange_at(double x, double y, double z) {
  return fmt::format("[[0,0,1,{}],[-1,0,0,{}],[0,-1,0,{}],[0,0,0,1]]", x, y, z);
}

// `sta arm-sim --socket DIR/arm.sock --fault SPEC` (no fault when empty), and a server whose
// arm is that process.
struct FaultyArm {
  Server server;
  std::string socket;
  std::unique_ptr<Process> sim;
  int sims_started = 0;

  FaultyArm(const std::string& name, int domain, const std::string& fault) : server(name, domain) {
    socket = (server.dir / "arm.sock").string();
    start_sim(fault);
    server.edit_config("backend: sim( +# sim \\| sim:<socket path>)", "backend: sim:" + socket + "$1");
    server.start();
    const auto ping = console(server, {"send", "ping"});
    EXPECT_EQ(ping.code, 0) << ping.out << ping.err << server.log();
  }
  // A simulator process on the socket (again, after one was killed); returns once it listens.
  void start_sim(const std::string& fault = "") {
    std::vector<std::string> argv{"arm-sim", "--socket", socket};
    if (!fault.empty()) argv.insert(argv.end(), {"--fault", fault});
    const std::string k = sims_started++ ? std::to_string(sims_started) : "";  // arm-sim.out, arm-sim2.out, ...
    sim = std::make_unique<Process>(argv, (server.dir / ("arm-sim" + k + ".out")).string(),
                                    (server.dir / ("arm-sim" + k + ".err")).string());
    EXPECT_TRUE(wait_until([&] { return sim->out().find("listening") != std::string::npos; })) << sim->err();
  }
  // Stops the simulator and returns its last line: the state and pose it ended in.
  std::string stop_sim() {
    sim->signal(SIGTERM);
    EXPECT_EQ(sim->wait(20s), 0) << sim->err();
    return sim->out();
  }
};

double number_in(const std::string& text, const std::string& pattern) {
  std::smatch m;
  if (!std::regex_search(text, m, std::regex(pattern))) {
    ADD_FAILURE() << "no '" << pattern << "' in: " << text;
    return -1;
  }
  return std::stod(m[1].str());
}

// The server's own timing of a failed move: "(N ms after the move began, stop handling M ms)".
std::pair<double, double> failure_timing(const std::string& error) {
  return {number_in(error, "\\(([0-9.]+) ms after the move began"), number_in(error, "stop handling ([0-9.]+) ms\\)")};
}

// After a fault the server stays up, answers, and abort always passes.
void expect_server_up_and_abort_passes(const Server& s) {
  EXPECT_TRUE(s.proc->running()) << s.log();
  EXPECT_EQ(console(s, {"send", "ping"}).code, 0) << s.log();
  const auto abort = console(s, {"send", "abort"});
  EXPECT_EQ(abort.code, 0) << abort.out << abort.err;
}

// No reply: the controller takes nothing (no ack, no motion) while its heartbeat goes on.
TEST(ArmFaults, NoReplyFailsTheMoveAsATimeoutAndTheServerStopsTheArm) {
  FaultyArm rig("arm-noreply", 178, "no-reply");
  const auto r = console(rig.server, {"send", "move", "--T_base_flange", flange_at(0.4, 0.1, 0.3), "--id", "nr:1"});
  ASSERT_EQ(r.code, 1) << r.out << r.err << rig.server.log();
  const std::string error = r.j.value("error", "");
  EXPECT_NE(error.find("timeout: no reply from the arm controller to move"), std::string::npos) << error;
  EXPECT_NE(error.find("stop and emergency stop sent, neither acknowledged"), std::string::npos) << error;
  EXPECT_NE(rig.server.log().find("arm: the move failed: timeout"), std::string::npos) << rig.server.log();
  const auto [detect_ms, stop_ms] = failure_timing(error);
  std::printf("FIGURE arm no-reply: detected %.0f ms after the move was sent (ack timeout 300 ms), stop + e-stop attempts %.0f ms\n",
              detect_ms, stop_ms);
  RecordProperty("detect_ms", static_cast<int>(detect_ms));
  expect_server_up_and_abort_passes(rig.server);
  EXPECT_NE(rig.stop_sim().find("0 moves accepted"), std::string::npos);
}

// A fault code during motion: the controller halts the arm itself and reports the code.
TEST(ArmFaults, AFaultCodeDuringMotionFailsTheMoveWithTheCode) {
  FaultyArm rig("arm-faultcode", 179, "fault:0x05");
  const auto r = console(rig.server, {"send", "move", "--T_base_flange", flange_at(0.4, 0.15, 0.3), "--speed_m_s", "0.05"});
  ASSERT_EQ(r.code, 1) << r.out << r.err << rig.server.log();
  const std::string error = r.j.value("error", "");
  EXPECT_NE(error.find("fault: the arm controller reported fault 0x05 (collision)"), std::string::npos) << error;
  EXPECT_NE(error.find("the controller halted the arm itself"), std::string::npos) << error;
  const auto [detect_ms, stop_ms] = failure_timing(error);
  std::printf("FIGURE arm fault code 0x05 (injected 50 ms into the move): failed %.0f ms after the move began\n", detect_ms);
  RecordProperty("detect_ms", static_cast<int>(detect_ms));
  const json st = wait_for_status(rig.server, "idle", "fault");
  EXPECT_EQ(st.value("arm_state", ""), "fault") << st.dump();
  // The next move is refused by the faulted controller, typed as such.
  const auto again = console(rig.server, {"send", "move", "--T_base_flange", flange_at(0.4, 0.0, 0.35)});
  EXPECT_NE(again.code, 0) << again.out;
  EXPECT_NE(again.j.value("error", "").find("fault"), std::string::npos) << again.j.dump();
  expect_server_up_and_abort_passes(rig.server);
  EXPECT_NE(rig.stop_sim().find("final state fault"), std::string::npos);
}

// Heartbeat loss during motion: the controller goes silent after taking the move (it keeps
// moving). The server notices the lost heartbeat, stops the arm (stop, then emergency stop,
// neither acknowledged by a silent controller, both acted on) and reports it.
TEST(ArmFaults, HeartbeatLossDuringMotionStopsTheArmAndIsReported) {
  FaultyArm rig("arm-heartbeat", 180, "heartbeat-loss");
  const double y_target = 0.15;
  const auto r = console(rig.server, {"send", "move", "--T_base_flange", flange_at(0.4, y_target, 0.3), "--speed_m_s", "0.05"});
  ASSERT_EQ(r.code, 1) << r.out << r.err << rig.server.log();
  const std::string error = r.j.value("error", "");
  EXPECT_NE(error.find("heartbeat_lost: no heartbeat from the arm controller"), std::string::npos) << error;
  EXPECT_NE(error.find("emergency stop"), std::string::npos) << error;
  EXPECT_NE(rig.server.log().find("arm: the move failed: heartbeat_lost"), std::string::npos) << rig.server.log();
  const double silent_ms = number_in(error, "for ([0-9]+) ms \\(limit 500 ms\\)");
  const auto [detect_ms, stop_ms] = failure_timing(error);
  expect_server_up_and_abort_passes(rig.server);
  // The simulator acted on the emergency stop: latched, and short of the target (3 s away).
  const std::string sim_out = rig.stop_sim();
  EXPECT_NE(sim_out.find("final state estopped"), std::string::npos) << sim_out;
  const double y_final = number_in(sim_out, "flange at \\[[-0-9.]+, ([-0-9.]+),");
  EXPECT_LT(y_final, y_target - 0.01) << sim_out;
  std::printf("FIGURE arm heartbeat loss: detected after %.0f ms of silence (limit 500 ms), %.0f ms after the move began; "
              "stop + e-stop sent in %.0f ms; the arm halted %.0f mm short of the target\n",
              silent_ms, detect_ms, stop_ms, (y_target - y_final) * 1e3);
  RecordProperty("silence_ms", static_cast<int>(silent_ms));
  RecordProperty("stop_ms", static_cast<int>(stop_ms));
}

// A final pose off by more than the tolerance (0.5 mm): caught from the telemetry.
TEST(ArmFaults, AFinalPoseOffByMoreThanTheToleranceIsCaughtFromTelemetry) {
  FaultyArm rig("arm-wrongpose", 230, "wrong-pose:2");
  const auto r = console(rig.server, {"send", "move", "--T_base_flange", flange_at(0.4, 0.05, 0.3)});
  ASSERT_EQ(r.code, 1) << r.out << r.err << rig.server.log();
  const std::string error = r.j.value("error", "");
  EXPECT_NE(error.find("final_pose_mismatch: the arm settled"), std::string::npos) << error;
  EXPECT_NE(error.find("(tolerance 0.500 mm"), std::string::npos) << error;
  EXPECT_NE(error.find("the arm is at rest"), std::string::npos) << error;
  const double off_mm = number_in(error, "settled ([0-9.]+) mm");
  EXPECT_NEAR(off_mm, 2.0, 0.1);  // the injected 2 mm, through 5 um telemetry noise
  std::printf("FIGURE arm wrong final pose: settled %.3f mm from the commanded pose (2 mm injected, tolerance 0.5 mm), "
              "caught %.0f ms after the move began\n",
              off_mm, failure_timing(error).first);
  RecordProperty("off_um", static_cast<int>(off_mm * 1e3));
  expect_server_up_and_abort_passes(rig.server);
  rig.stop_sim();
}

// Keep-out zones from the configuration: a move whose straight path crosses one is refused at
// acceptance though its end pose is clear, naming the zone; the same end pose by a waypoint
// goes; abort passes whatever the arm's state.
TEST(ArmFaults, AMoveWhosePathCrossesAKeepOutZoneIsRefusedNamingTheZone) {
  Server s("arm-keepout", 210);
  s.edit_config("(    keep_out:[^\\n]*\\n)",
                "$1      - name: test_post\n        box: {min_m: [0.35, 0.05, 0.25], max_m: [0.45, 0.10, 0.35]}\n");
  s.start();
  ASSERT_EQ(console(s, {"send", "ping"}).code, 0) << s.log();
  const auto t0 = std::chrono::steady_clock::now();
  const auto refused = console(s, {"send", "move", "--T_base_flange", flange_at(0.4, 0.2, 0.3)});
  const double refused_ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
  ASSERT_EQ(refused.code, 3) << refused.out << refused.err << s.log();
  const std::string why = refused.j.value("error", "");
  EXPECT_NE(why.find("enters keep-out zone 'test_post'"), std::string::npos) << why;
  EXPECT_NE(why.find("at [0.400, 0.050, 0.300] m"), std::string::npos) << why;
  EXPECT_EQ(console(s, {"send", "abort"}).code, 0);
  for (const auto& leg : {flange_at(0.4, 0.0, 0.45), flange_at(0.4, 0.2, 0.45), flange_at(0.4, 0.2, 0.3)}) {
    const auto r = console(s, {"send", "move", "--T_base_flange", leg});
    EXPECT_EQ(r.code, 0) << leg << ": " << r.out << r.err;
  }
  // Back across the post in one move: refused from where the arm is now.
  const auto back = console(s, {"send", "move", "--T_base_flange", flange_at(0.4, 0.0, 0.3)});
  EXPECT_EQ(back.code, 3) << back.out;
  EXPECT_NE(back.j.value("error", "").find("test_post"), std::string::npos) << back.j.dump();
  std::printf("FIGURE keep-out: a path through the zone refused at acceptance (console round trip %.0f ms, "
              "nothing sent to the arm); the same end pose by 3 clear legs reached\n",
              refused_ms);
}

// The link back after a heartbeat loss during motion: the controller went silent after taking
// the move (the server stopped the arm, as above), then its link is restored (SIGUSR1 to
// arm-sim). The server hears the heartbeat again, resynchronises - it resets the emergency
// stop it sent itself because of the loss, and nothing else - and says so; Telemetry shows the
// arm again, Status says it is back, and the next move runs.
TEST(ArmFaults, TheArmLinkBackAfterAHeartbeatLossIsResynchronisedAndTheNextMoveRuns) {
  FaultyArm rig("arm-relink", 198, "heartbeat-loss");
  Process watch({"console", "--json", "--domain", std::to_string(rig.server.domain), "watch", "--telemetry", "--duration", "300"},
                (rig.server.dir / "watch.out").string(), (rig.server.dir / "watch.err").string());
  const auto r = console(rig.server, {"send", "move", "--T_base_flange", flange_at(0.4, 0.15, 0.3), "--speed_m_s", "0.05"});
  ASSERT_EQ(r.code, 1) << r.out << r.err << rig.server.log();
  EXPECT_NE(r.j.value("error", "").find("heartbeat_lost: "), std::string::npos) << r.j.dump();
  const json lost = wait_for_status(rig.server, "idle", "disconnected");
  EXPECT_EQ(lost.value("arm_health", "").rfind("disconnected: no heartbeat from the arm controller for ", 0), 0u) << lost.dump();
  // The watching console sees Telemetry saying the arm is disconnected.
  auto telemetry_states = [&] {
    std::vector<std::string> states;
    std::istringstream lines(watch.out());
    for (std::string line; std::getline(lines, line);) {
      const json j = json::parse(line, nullptr, false);
      if (j.is_object() && j.value("topic", "") == "telemetry") states.push_back(j.value("arm_state", ""));
    }
    return states;
  };
  ASSERT_TRUE(wait_until([&] {
    const auto st = telemetry_states();
    return !st.empty() && st.back() == "disconnected";
  })) << watch.out() << watch.err();
  const size_t before = telemetry_states().size();

  rig.sim->signal(SIGUSR1);
  const auto restored = Clock::now();
  ASSERT_TRUE(wait_until([&] { return rig.sim->out().find("link restored") != std::string::npos; })) << rig.sim->err();
  ASSERT_TRUE(wait_until([&] { return rig.server.log().find("arm: the controller is back after") != std::string::npos; }, kGenerous,
                         1ms))
      << rig.server.log();
  const double resync_s = seconds_since(restored);
  ASSERT_TRUE(wait_until([&] {
    const auto st = telemetry_states();
    return st.size() > before && st.back() == "idle";
  })) << watch.out();
  const double telemetry_s = seconds_since(restored);
  const std::string log = rig.server.log();
  EXPECT_NE(log.find("found estopped, the emergency stop this server sent when it lost the link reset: idle"), std::string::npos) << log;
  const double server_ms = number_in(log, "resynchronised in ([0-9]+) ms");
  const double silent_s = number_in(log, "back after ([0-9.]+) s without its heartbeat");
  const json back = wait_for_status(rig.server, "idle", "idle");
  EXPECT_EQ(back.value("arm_health", ""), "ok") << back.dump();
  const double status_s = seconds_since(restored);

  // The next move runs to its target (the link stays: the fault was repaired).
  const auto t_move = Clock::now();
  const auto next = console(rig.server, {"send", "move", "--T_base_flange", flange_at(0.4, 0.05, 0.32)});
  EXPECT_EQ(next.code, 0) << next.out << next.err << rig.server.log();
  const double move_s = seconds_since(t_move);
  watch.signal(SIGTERM);
  watch.wait(20s);
  const std::string sim_out = rig.stop_sim();
  EXPECT_NE(sim_out.find("final state idle"), std::string::npos) << sim_out;
  EXPECT_NE(sim_out.find("2 moves accepted"), std::string::npos) << sim_out;
  std::printf("FIGURE arm link back after a heartbeat loss (/proc/loadavg %s): silent %.1f s; the server resynchronised "
              "%.0f ms after the link was restored (its own reset of the e-stop it sent: %.0f ms); Telemetry showed the arm "
              "idle after %.0f ms, a console's Status after %.1f s; the next move ran (%.1f s)\n",
              Process::slurp("/proc/loadavg").substr(0, 14).c_str(), silent_s, resync_s * 1e3, server_ms, telemetry_s * 1e3,
              status_s, move_s);
  RecordProperty("resync_ms", static_cast<int>(resync_s * 1e3));
}

// The arm's transport itself dies: the controller process is killed, so the server's socket
// reads "peer closed" (a SocketCAN interface going down reads and writes errors the same way).
// Unlike a silent controller on a working link, nothing will be heard on it again: the server
// reports it (Event, Status arm_health), serves on (ping; a move fails typed `transport`
// at once instead of timing out), re-opens the link with back-off, and once a controller
// listens again is back on its own: Status ok, the next move runs.
TEST(ArmFaults, ADeadArmTransportIsReportedServedAroundAndReopenedWithBackOff) {
  FaultyArm rig("arm-deadlink", 199, "");
  rig.sim->signal(SIGKILL);
  EXPECT_EQ(rig.sim->wait(20s), -SIGKILL);
  const auto killed = Clock::now();
  ASSERT_TRUE(wait_until([&] { return rig.server.log().find("arm: the link to the controller failed: ") != std::string::npos; },
                         kGenerous, 1ms))
      << rig.server.log();
  const double detect_ms = seconds_since(killed) * 1e3;
  // A killed peer reads as end of stream, or as a reset when it died with data unread (seen
  // once under load): both are the dead transport.
  EXPECT_TRUE(rig.server.log().find("peer closed the connection") != std::string::npos ||
              rig.server.log().find("Connection reset by peer") != std::string::npos)
      << rig.server.log();

  // It serves on: answers, and a move is refused as what it is, without a timeout.
  EXPECT_EQ(console(rig.server, {"send", "ping"}).code, 0) << rig.server.log();
  const auto t_move = Clock::now();
  const auto refused = console(rig.server, {"send", "move", "--T_base_flange", flange_at(0.4, 0.05, 0.3)});
  const double refused_s = seconds_since(t_move);
  ASSERT_EQ(refused.code, 1) << refused.out << refused.err << rig.server.log();
  const std::string error = refused.j.value("error", "");
  EXPECT_EQ(error.rfind("transport: the link to the arm controller is down since ", 0), 0u) << error;
  EXPECT_NE(error.find("cannot connect to the arm controller socket"), std::string::npos) << error;

  // Status says so, and the tries go on with back-off (100 ms doubling to 2 s): at least 5
  // tries, the later ones spaced further apart.
  json down;
  ASSERT_TRUE(wait_until([&] {
    down = console(rig.server, {"status"}).j;
    std::smatch m;
    const std::string health = down.is_object() ? down.value("arm_health", "") : "";
    return std::regex_search(health, m, std::regex("([0-9]+) tries so far")) && std::stoi(m[1].str()) >= 5;
  })) << down.dump();
  EXPECT_EQ(down.value("arm_state", ""), "disconnected") << down.dump();
  EXPECT_EQ(down.value("arm_health", "").rfind("disconnected: the link to the arm controller failed ", 0), 0u) << down.dump();
  const double tries_s = seconds_since(killed);

  rig.start_sim();
  const auto listening = Clock::now();
  ASSERT_TRUE(wait_until([&] { return rig.server.log().find("arm: the link to the controller re-opened ") != std::string::npos; },
                         kGenerous, 1ms))
      << rig.server.log();
  const double reopen_s = seconds_since(listening);
  const double tries = number_in(rig.server.log(), "re-opened [0-9.]+ s after it failed \\(.*\\), on try ([0-9]+)");
  const json back = wait_for_status(rig.server, "idle", "idle");
  EXPECT_EQ(back.value("arm_health", ""), "ok") << back.dump();
  const auto next = console(rig.server, {"send", "move", "--T_base_flange", flange_at(0.4, 0.05, 0.32)});
  EXPECT_EQ(next.code, 0) << next.out << next.err << rig.server.log();
  expect_server_up_and_abort_passes(rig.server);
  EXPECT_NE(rig.stop_sim().find("1 moves accepted"), std::string::npos);
  std::printf("FIGURE arm transport dead (/proc/loadavg %s): the controller killed, the server reported the failed link "
              "%.0f ms after; a move while it was down failed typed in %.2f s (console round trip); >= 5 re-open tries in "
              "%.1f s; a controller listening again was re-opened %.0f ms later (on try %.0f, back-off 100 ms doubling to 2 s); "
              "the next move ran\n",
              Process::slurp("/proc/loadavg").substr(0, 14).c_str(), detect_ms, refused_s, tries_s, reopen_s * 1e3, tries);
  RecordProperty("reopen_ms", static_cast<int>(reopen_s * 1e3));
}

}  // namespace
}  // namespace sta::test
