// End to end over DDS on the loopback configuration: sta-egsed and the consoles run as
// separate processes of the sta executable, on the simulated camera (downscaled 4x where
// accuracy is not the point) and the in-process arm simulator. Each test uses its own DDS
// domain and archive, bounded timeouts, and kills what it started.
#include "algorithms/geometry/pose.hpp"
#include "algorithms/geometry/viewpoint.hpp"
#include "algorithms/os_container/arm_roll.hpp"
#include "protocol/capture/capture_format.hpp"
#include "server/localize/localize_capture.hpp"
#include "tests/server/daemon/egsed_server.hpp"
#include "tests/server/daemon/process.hpp"
#include "tests/server/daemon/stage_truth.hpp"
#include "tests/support/wait.hpp"
#include "tests/test_support.hpp"

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <yaml-cpp/yaml.h>

#include <atomic>
#include <fstream>
#include <map>
#include <regex>
#include <set>

namespace sta::test {
namespace {

namespace fs = std::filesystem;
using json = nlohmann::json;
using namespace std::chrono_literals;

// A pose block of the server configuration (rotation rows, translation_m).
Pose pose_from_yaml(const YAML::Node& n) {
  Pose T = Pose::Identity();
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) T.linear()(r, c) = n["rotation"][r][c].as<double>();
    T.translation()(r) = n["translation_m"][r].as<double>();
  }
  return T;
}

TEST(Egsed, LateJoiningConsoleGetsStatusAndPingWorks) {
  Server s("status", 171);
  s.start();
  const auto ping = console(s, {"send", "ping"});
  ASSERT_EQ(ping.code, 0) << ping.err << s.log();
  EXPECT_EQ(ping.j["outcome"], "succeeded");
  EXPECT_TRUE(ping.j["result"]["pong"].get<bool>());
  // A console that starts after every status change still gets the current status (idle
  // once the ping's result is out: polled, as the state may change just after it).
  const json st = wait_for_status(s, "idle", "idle");
  EXPECT_EQ(st.value("state", ""), "idle") << st.dump();
  EXPECT_EQ(st.value("server_id", ""), "egsed-status");
  EXPECT_EQ(st.value("arm_state", ""), "idle");
}

TEST(Egsed, BadInputIsRejectedWithTheReasonAndTheServerKeepsRunning) {
  Server s("badinput", 172);
  s.start();
  struct Case {
    std::vector<std::string> args;
    std::string reason;
  };
  const std::vector<Case> cases = {
      {{"send", "dance"}, "unknown command kind 'dance'"},
      {{"send", "move", "--target", "os_lid", "--viewpoint", "far"}, "target: 'os_lid' is not configured"},
      {{"send", "move", "--target", "bit_carousel", "--viewpoint", "near"}, "viewpoint"},
      {{"send", "move", "--target", "bit_carousel", "--viewpoint", "far", "--slot", "3"},
       "slot: only os_container takes a slot, not target 'bit_carousel'"},
      {{"send", "localize", "--slot", "3"}, "slot: only os_container takes a slot"},
      {{"send", "move", "--T_base_flange", "[[0,0,1,2.5],[-1,0,0,0],[0,-1,0,0.3],[0,0,0,1]]"}, "outside the arm workspace"},
      {{"send", "set_exposure"}, "exposure_us: missing required parameter"},
      {{"send", "set_exposure", "--exposure_us", "5"}, "exposure_us: 5 is out of range"},
      {{"send", "acquire", "--exposure-us", "100", "--colour", "red"}, "colour: unknown parameter"},
      {{"send", "move", "--params", "[1,2]"}, ""},  // not an object: a usage error on the console side
  };
  for (const auto& c : cases) {
    const auto r = console(s, c.args);
    if (c.reason.empty()) {
      EXPECT_EQ(r.code, 2) << r.out << r.err;
      continue;
    }
    EXPECT_EQ(r.code, 3) << c.args[1] << ": " << r.out << r.err;
    EXPECT_EQ(r.j["outcome"], "rejected");
    EXPECT_NE(r.j.value("error", "").find(c.reason), std::string::npos) << r.j.dump();
  }
  EXPECT_EQ(console(s, {"send", "ping"}).code, 0);
  EXPECT_TRUE(s.proc->running());
}

TEST(Egsed, DuplicateCommandIdIsAnsweredFromTheRecordNotExecutedTwice) {
  Server s("duplicate", 173);
  s.start();
  const auto first = console(s, {"send", "acquire", "--exposure_us", "500", "--id", "dup:1"});
  ASSERT_EQ(first.code, 0) << first.out << first.err << s.log();
  EXPECT_FALSE(first.j["duplicate"].get<bool>());
  const auto again = console(s, {"send", "acquire", "--exposure_us", "500", "--id", "dup:1"});
  ASSERT_EQ(again.code, 0) << again.out << again.err;
  EXPECT_TRUE(again.j["duplicate"].get<bool>());
  EXPECT_EQ(again.j["archive_path"], first.j["archive_path"]);
  EXPECT_EQ(count_captures(s.archive), 1);
}

TEST(Egsed, BusyPolicyAbortDuringMoveAndTwoConsoles) {
  Server s("busy", 174);
  s.start();
  ASSERT_EQ(console(s, {"send", "move", "--target", "bit_carousel", "--viewpoint", "far"}).code, 0) << s.log();
  // A slow move from far to close takes about 20 s.
  const auto slow = console(s, {"send", "move", "--target", "bit_carousel", "--viewpoint", "close", "--speed_m_s", "0.02",
                                "--no-wait"});
  ASSERT_EQ(slow.code, 0) << slow.out << slow.err;
  const std::string slow_id = slow.j["command_id"];
  // Motion is rejected while busy; an acquisition queues behind the move.
  const auto move2 = console(s, {"send", "move", "--target", "bit_carousel", "--viewpoint", "far"});
  EXPECT_EQ(move2.code, 3);
  EXPECT_NE(move2.j.value("error", "").find("busy"), std::string::npos) << move2.j.dump();
  const auto queued = console(s, {"send", "acquire", "--exposure_us", "300", "--no-wait"});
  ASSERT_EQ(queued.code, 0);
  EXPECT_EQ(queued.j["ack"]["queue_position"], 1);
  // Two consoles at once while the server is busy: both get their own answers.
  std::vector<std::unique_ptr<Process>> pair;
  for (int i = 0; i < 2; ++i)
    pair.push_back(std::make_unique<Process>(
        std::vector<std::string>{"console", "--json", "--domain", std::to_string(s.domain), "send", "ping"},
        (s.dir / ("pair" + std::to_string(i) + ".out")).string(), (s.dir / ("pair" + std::to_string(i) + ".err")).string()));
  for (auto& p : pair) EXPECT_EQ(p->wait(30s), 0) << p->err();
  // Abort preempts the move and the queued acquisition; the arm stops.
  const auto abort = console(s, {"send", "abort"});
  ASSERT_EQ(abort.code, 0) << abort.out;
  const auto aborted = console(s, {"result", slow_id});
  EXPECT_EQ(aborted.code, 4) << aborted.out;
  EXPECT_EQ(aborted.j["outcome"], "aborted");
  const auto q = console(s, {"result", queued.j["command_id"].get<std::string>()});
  EXPECT_EQ(q.j["outcome"], "aborted");
  // The arm comes to rest after the abort: polled, not slept on.
  const json st = wait_for_status(s, "idle", "idle");
  EXPECT_EQ(st.value("state", ""), "idle") << st.dump();
  EXPECT_EQ(st.value("arm_state", ""), "idle");
  EXPECT_EQ(count_captures(s.archive), 0);
  EXPECT_EQ(console(s, {"send", "ping"}).code, 0);
}

// Runs a shipped approach sequence with `sta console run` against the server and grades every
// stage here, from the configured world and the flange pose the stage reports, never from the
// daemon's result; each error must be within the sequence's own bounds. Returns the viewpoints
// graded, in order.
// The run's result is returned in `run` when given (the tag-board tests grade more of it).
std::vector<std::string> run_graded_approach(const Server& s, const std::string& sequence_name, const std::string& target,
                                             const fs::path& report, json* run = nullptr) {
  const std::string sequence = std::string(STA_SOURCE_DIR) + "/sequences/" + sequence_name;
  const auto r = console(s, {"run", sequence, "--report", report.string()}, 180s, 60);
  EXPECT_EQ(r.code, 0) << r.out << r.err << s.log();
  if (!r.j.is_object()) {
    ADD_FAILURE() << r.out;
    return {};
  }
  EXPECT_TRUE(r.j["passed"].get<bool>());
  EXPECT_EQ(r.j["failures"], 0);
  if (run) *run = r.j;

  // Bounds from the sequence file itself, so the test checks what the sequence promises.
  const auto seq = YAML::LoadFile(sequence);
  std::map<std::string, std::pair<double, double>> bounds;
  for (const auto& step : seq["steps"])
    if (step["expect"] && step["expect"]["stages"])
      for (const auto& st : step["expect"]["stages"])
        bounds[st.first.as<std::string>()] = {st.second["translation_norm_mm"].as<double>(),
                                              st.second["rotation_norm_deg"].as<double>()};
  EXPECT_EQ(bounds.size(), icd().viewpoints.targets.at(target).named.size());  // every ICD viewpoint bounded
  // The truth: where the configured world puts the target.
  const auto config = YAML::LoadFile(s.config.string());
  const Pose T_base_target = pose_from_yaml(config["simulation"]["world"][target]["T_base_target"]);
  const Pose& T_flange_cam = icd().hand_eye.T_flange_cam;
  std::vector<std::string> seen;
  for (const auto& step : r.j["steps"]) {
    if (step.value("name", "") != "approach") continue;
    for (const auto& stage : step["outcome"]["result"]["stages"]) {
      const std::string vp = stage.value("viewpoint", "");
      SCOPED_TRACE(vp);
      EXPECT_TRUE(bounds.count(vp));
      EXPECT_EQ(stage["result"].value("status", ""), "ok") << stage.dump();
      if (!bounds.count(vp) || !stage["result"].contains("T_cam_target")) continue;
      const StageTruth g = grade_stage(stage, T_flange_cam, T_base_target);
      EXPECT_LE(g.translation_mm, bounds[vp].first);
      EXPECT_LE(g.rotation_deg, bounds[vp].second);
      std::printf("%s approach %-12s error vs truth %.5f mm %.5f deg\n", target.c_str(), vp.c_str(), g.translation_mm,
                  g.rotation_deg);
      seen.push_back(vp);
    }
  }
  return seen;
}

// The README's main job as a test: the shipped approach sequence run by `sta console run`
// against a full-size simulated camera and the simulated arm; the JUnit and HTML reports
// say it passed, and every stage's error against truth is within the sequence's bounds. The
// errors are computed here, from the configured world and the flange pose each stage
// reports, not taken from the daemon's result.
TEST(Egsed, FullProgressiveApproachSequencePassesWithinTheTruthBounds) {
  Server s("approach", 177, 1.0, true);
  s.start();
  const fs::path report = s.dir / "report";
  const auto seen = run_graded_approach(s, "bit_carousel_approach.yaml", "bit_carousel", report);
  EXPECT_EQ(seen, (std::vector<std::string>{"far", "intermediate", "close"}));

  // JUnit: one testcase per step (2 setup, 2 steps, 1 teardown), none failed or skipped.
  const std::string junit = Process::slurp((report / "junit.xml").string());
  EXPECT_NE(junit.find("tests=\"5\" failures=\"0\" skipped=\"0\""), std::string::npos) << junit;
  EXPECT_EQ(junit.find("<failure"), std::string::npos) << junit;
  const std::string html = Process::slurp((report / "index.html").string());
  EXPECT_NE(html.find("PASSED"), std::string::npos);
  for (const char* vp : {">far<", ">intermediate<", ">close<"}) EXPECT_NE(html.find(vp), std::string::npos) << vp;
  int overlays = 0;
  for (const auto& e : fs::directory_iterator(report / "overlays")) overlays += e.path().extension() == ".png";
  EXPECT_EQ(overlays, 3);
  EXPECT_EQ(count_captures(s.archive), 3);
  expect_consistent_archive(s.archive);
}

// The OS container (issue 13): the commands that aim at or archive an OS view name the slot
// served; what is missing, not an integer or out of range is rejected naming `slot`.
TEST(Egsed, OsContainerCommandsNeedTheSlotServedInRange) {
  Server s("os-params", 221, 0.25, false, "sim-os.yaml");
  s.start();
  const std::vector<std::pair<std::vector<std::string>, std::string>> cases = {
      {{"send", "approach", "--target", "os_container"}, "slot: missing required parameter for target os_container"},
      {{"send", "move", "--viewpoint", "far"}, "slot: missing required parameter"},
      {{"send", "acquire_hdr"}, "slot: missing required parameter"},
      {{"send", "approach", "--slot", "30"}, "slot: 30 is out of range"},
      {{"send", "localize", "--slot", "-2"}, "slot: -2 is out of range"},
      {{"send", "localize", "--slot", "2.5"}, "slot: expected an integer"},
      {{"send", "move", "--slot", "3", "--T_base_flange", "[[0,0,1,0.1],[-1,0,0,0],[0,-1,0,0.3],[0,0,0,1]]"},
       "T_base_flange: give T_base_flange or slot, not both"},
  };
  for (const auto& [args, reason] : cases) {
    const auto r = console(s, args);
    EXPECT_EQ(r.code, 3) << args[1] << ": " << r.out << r.err << s.log();
    ASSERT_TRUE(r.j.is_object()) << r.out;
    EXPECT_EQ(r.j["outcome"], "rejected");
    EXPECT_NE(r.j.value("error", "").find(reason), std::string::npos) << r.j.dump();
  }
  EXPECT_EQ(console(s, {"send", "ping"}).code, 0);
  EXPECT_EQ(count_captures(s.archive), 0);
}

// The approach to an OS slot: every viewpoint rolled about the tool axis by the arm roll chosen
// for the slot (choose_arm_roll, computed here from the ICD) and the slot in every archived
// manifest, where the localizer reads it. Needs no successful localization: the far stage is
// checked whatever its status, the later ones when the estimates let them run.
TEST(Egsed, OsContainerApproachRollsTheViewpointsAndArchivesTheSlot) {
  Server s("os-approach", 222, 0.25, true, "sim-os.yaml");
  s.start();
  const int slot = 15;  // top of the face: served upside down
  const auto r = console(s, {"send", "approach", "--target", "os_container", "--slot", std::to_string(slot)}, 300s, 60);
  ASSERT_TRUE(r.j.is_object()) << r.out << r.err << s.log();
  ASSERT_TRUE(r.j["outcome"] == "succeeded" || r.j["outcome"] == "failed") << r.j.dump();
  const json& res = r.j["result"];
  const double roll = os_container::choose_arm_roll(icd(), slot).roll_deg;
  EXPECT_GT(std::abs(roll), 150.0);
  EXPECT_EQ(res.value("slot", -1), slot) << res.dump();
  EXPECT_DOUBLE_EQ(res.value("roll_deg", 0.0), roll);
  ASSERT_GE(res["stages"].size(), 1u) << res.dump();
  const auto config = YAML::LoadFile(s.config.string());
  Pose placed_by = pose_from_yaml(config["targets"]["os_container"]["T_base_target"]);  // the teach point
  for (const auto& stage : res["stages"]) {
    const std::string vp = stage.value("viewpoint", "");
    SCOPED_TRACE(vp);
    const Pose expected = placed_by * viewpoint_T_target_flange(icd(), "os_container", vp, slot, roll);
    const Pose reached = pose_from_json(stage["T_base_flange"], "T_base_flange");
    // Noise-free telemetry: the arm reports the pose it settled on, the one commanded.
    EXPECT_LT((reached.translation() - expected.translation()).norm(), 1e-4);
    EXPECT_LT(rad2deg(Eigen::AngleAxisd(reached.linear().transpose() * expected.linear()).angle()), 0.01);
    // The flange x axis is turned by the roll about the tool axis from the published viewpoint.
    const Pose published = placed_by * viewpoint_T_target_flange(icd(), "os_container", vp, slot);
    const Eigen::Vector3d x0 = published.linear().col(0), x1 = reached.linear().col(0), z = published.linear().col(2);
    EXPECT_NEAR(std::remainder(rad2deg(std::atan2(x0.cross(x1).dot(z), x0.dot(x1))) - roll, 360.0), 0.0, 0.05);
    const Capture cap = read_capture(stage["capture"].get<std::string>());
    EXPECT_EQ(cap.manifest.target, "os_container");
    EXPECT_EQ(cap.manifest.slot, slot);
    std::printf("os approach %-12s status %s\n", vp.c_str(), stage["result"].value("status", "?").c_str());
    if (!stage.contains("T_base_target_est")) break;
    placed_by = pose_from_json(stage["T_base_target_est"], "T_base_target_est");
  }
  expect_consistent_archive(s.archive);
}

// The shipped OS insertion approach (issue 13) on the full-size simulated camera with the held
// tube in view: every stage ok and within the sequence's truth bounds, graded here against the
// configured world.
TEST(Egsed, OsInsertionApproachSequencePassesWithinTheTruthBounds) {
  Server s("os-sequence", 223, 1.0, true, "sim-os.yaml");
  s.start();
  const auto seen = run_graded_approach(s, "os_insertion_approach.yaml", "os_container", s.dir / "report");
  EXPECT_EQ(seen, (std::vector<std::string>{"far", "intermediate", "close"}));
  EXPECT_EQ(count_captures(s.archive), 3);
  expect_consistent_archive(s.archive);
}

// A step of a sequence file and of its run, by name.
YAML::Node sequence_step(const YAML::Node& seq, const std::string& name) {
  for (const auto& st : seq["steps"])
    if (st["name"].as<std::string>() == name) return st;
  ADD_FAILURE() << "no step " << name;
  return YAML::Node();
}
json run_step(const json& run, const std::string& name) {
  for (const auto& st : run["steps"])
    if (st.value("name", "") == name) return st;
  ADD_FAILURE() << "no step " << name << " in the run";
  return json::object();
}

// A shipped tag-board sequence run on the full-size simulated camera with exact telemetry, its
// approach (far, close) graded by run_graded_approach; the run, the sequence file and the
// server's configuration are kept for the test's own grading.
struct TagBoardSequence {
  Server server;
  json run;
  YAML::Node seq, config;
  TagBoardSequence(const std::string& name, int domain, const std::string& config_file, const std::string& sequence,
                   const std::string& target)
      : server(name, domain, 1.0, true, config_file) {
    server.start();
    const auto seen = run_graded_approach(server, sequence, target, server.dir / "report", &run);
    EXPECT_EQ(seen, (std::vector<std::string>{"far", "close"}));
    seq = YAML::LoadFile(std::string(STA_SOURCE_DIR) + "/sequences/" + sequence);
    config = YAML::LoadFile(server.config.string());
  }
};

// The shipped OS lid pick-and-place (issue 14) on the full-size simulated camera: the lid's far
// localization, its approach far -> close, the grasp pose, and where the lid truly lands on the
// OS, all graded here from the configured world and the flange poses the server reports
// (noise-free telemetry: the poses the arm really reached), against the sequence's bounds.
TEST(Egsed, OsLidPlacementSequencePassesWithinTheTruthBounds) {
  // Until the tag-board localizer is in the build (algorithms/tag_board), there is nothing to grade.
  if (!has_localizer("os_lid")) GTEST_SKIP() << "no os_lid localizer in this build";
  TagBoardSequence t("lid-sequence", 224, "sim-lid.yaml", "os_lid_placement.yaml", "os_lid");
  const Server& s = t.server;
  const json& run = t.run;
  const YAML::Node &seq = t.seq, &config = t.config;
  ASSERT_TRUE(run.is_object());
  const Pose T_base_lid = pose_from_yaml(config["simulation"]["world"]["os_lid"]["T_base_target"]);
  const Pose T_base_os = pose_from_yaml(config["simulation"]["world"]["os_container"]["T_base_target"]);
  const Pose T_os_seat = pose_from_yaml(config["placement"]["os_lid"]["T_onto_target"]);
  const Pose& T_flange_cam = icd().hand_eye.T_flange_cam;

  // The lid localized at the far viewpoint placed by the teach point.
  const json loc = run_step(run, "localize_lid")["outcome"]["result"];
  const auto loc_bound = sequence_step(seq, "localize_lid")["expect"]["truth_error"];
  ASSERT_TRUE(loc.contains("result")) << loc.dump();
  const StageTruth g = grade_stage(loc, T_flange_cam, T_base_lid);
  std::printf("os_lid localize     error vs truth %.5f mm %.5f deg\n", g.translation_mm, g.rotation_deg);
  EXPECT_LE(g.translation_mm, loc_bound["translation_norm_mm"].as<double>());
  EXPECT_LE(g.rotation_deg, loc_bound["rotation_norm_deg"].as<double>());

  // The grasp pose reported: the end effector on the lid origin, from the close estimate.
  const json approach = run_step(run, "approach")["outcome"]["result"];
  ASSERT_TRUE(approach.contains("grasp")) << approach.dump();
  const Pose grasp = pose_from_json(approach["grasp"]["T_base_flange"], "grasp.T_base_flange");
  const Pose true_grasp = T_base_lid * viewpoint_T_target_flange(icd().hand_eye, "end_effector", Eigen::Vector3d::Zero(), {});
  const PoseError ge = pose_error(grasp, true_grasp);
  const auto close_bound = sequence_step(seq, "approach")["expect"]["stages"]["close"];
  std::printf("os_lid grasp        error vs truth %.5f mm %.5f deg\n", ge.translation_m.norm() * 1e3,
              rad2deg(ge.rotation_rad.norm()));
  EXPECT_LE(ge.translation_m.norm() * 1e3, close_bound["translation_norm_mm"].as<double>());
  EXPECT_LE(rad2deg(ge.rotation_rad.norm()), close_bound["rotation_norm_deg"].as<double>());

  // The lid, held as it truly lay at the grasp reached, carried to the place pose reached.
  const json pick = run_step(run, "pick_place")["outcome"]["result"];
  std::map<std::string, Pose> reached;
  for (const auto& m : pick["moves"]) reached[m.value("name", "")] = pose_from_json(m["T_base_flange"], "T_base_flange");
  ASSERT_EQ(reached.size(), 5u) << pick.dump();
  const Pose landed = reached["place"] * reached["grasp"].inverse() * T_base_lid;
  const PoseError pe = pose_error(landed, T_base_os * T_os_seat);
  const auto place_bound = sequence_step(seq, "pick_place")["expect"]["placement_error"];
  std::printf("os_lid placement    error vs truth %.5f mm %.5f deg\n", pe.translation_m.norm() * 1e3,
              rad2deg(pe.rotation_rad.norm()));
  EXPECT_LE(pe.translation_m.norm() * 1e3, place_bound["translation_norm_mm"].as<double>());
  EXPECT_LE(rad2deg(pe.rotation_rad.norm()), place_bound["rotation_norm_deg"].as<double>());
  // Over the seat first, then down onto it along the seat's z.
  const Eigen::Vector3d down = reached["place"].translation() - reached["over"].translation();
  EXPECT_NEAR(down.norm(), config["placement"]["os_lid"]["hover_m"].as<double>(), 1e-4);
  EXPECT_GT(down.dot(-(T_base_os * T_os_seat).linear().col(2)), 0.99 * down.norm());
  EXPECT_EQ(count_captures(s.archive), 3);
  expect_consistent_archive(s.archive);
}

// The shipped workbench hand-over (issue 14): the approach far -> close and the tube rest point
// in the base frame, graded here from the configured world (targets/workbench.yaml tube_rest
// placed by the true pose), with a covariance that is the close estimate's, propagated.
TEST(Egsed, WorkbenchHandoverSequencePassesWithinTheTruthBounds) {
  // Until the tag-board localizer is in the build (algorithms/tag_board), there is nothing to grade.
  if (!has_localizer("workbench")) GTEST_SKIP() << "no workbench localizer in this build";
  TagBoardSequence t("workbench-sequence", 226, "sim-workbench.yaml", "workbench_handover.yaml", "workbench");
  const Server& s = t.server;
  const json& run = t.run;
  const YAML::Node &seq = t.seq, &config = t.config;
  ASSERT_TRUE(run.is_object());
  const Pose T_base_wb = pose_from_yaml(config["simulation"]["world"]["workbench"]["T_base_target"]);
  ASSERT_TRUE(icd().workbench.tube_rest_center_m.has_value());
  const Eigen::Vector3d truth = T_base_wb * *icd().workbench.tube_rest_center_m;
  const json approach = run_step(run, "approach")["outcome"]["result"];
  for (const auto& stage : approach["stages"]) {
    const std::string vp = stage.value("viewpoint", "");
    SCOPED_TRACE(vp);
    ASSERT_TRUE(stage.contains("tube_rest")) << stage.dump();
    const auto& p = stage["tube_rest"]["point_base_m"];
    const Eigen::Vector3d est(p[0].get<double>(), p[1].get<double>(), p[2].get<double>());
    const double err_mm = (est - truth).norm() * 1e3;
    std::printf("workbench tube rest %-6s error vs truth %.5f mm, reported sigma %.5f %.5f %.5f mm\n", vp.c_str(), err_mm,
                stage["tube_rest"]["sigma_base_mm"][0].get<double>(), stage["tube_rest"]["sigma_base_mm"][1].get<double>(),
                stage["tube_rest"]["sigma_base_mm"][2].get<double>());
    EXPECT_LE(err_mm, sequence_step(seq, "approach")["expect"]["stages"][vp]["tube_rest_error_mm"].as<double>());
    for (int i = 0; i < 3; ++i) EXPECT_GT(stage["tube_rest"]["sigma_base_mm"][i].get<double>(), 0.0);
  }
  ASSERT_TRUE(approach.contains("tube_rest"));
  EXPECT_EQ(approach["tube_rest"], approach["stages"].back()["tube_rest"]);  // from the close estimate
  EXPECT_EQ(count_captures(s.archive), 2);
  expect_consistent_archive(s.archive);
}

// Bad input for the tag boards through the daemon: rejected naming what is wrong, before any
// motion; a capture that shows no tag is localized `failed` with the reason, and archived.
TEST(Egsed, TagBoardBadInputIsRejectedNamingWhatIsWrong) {
  Server s("tag-bad", 225, 0.25, false, "sim-lid.yaml");
  s.start();
  const std::vector<std::pair<std::vector<std::string>, std::string>> cases = {
      {{"send", "localize", "--target", "lid"}, "target: 'lid' is not configured (configured: os_lid)"},
      {{"send", "localize", "--target", "os_lid", "--slot", "2"}, "slot: only os_container takes a slot, not target 'os_lid'"},
      {{"send", "approach", "--target", "os_lid", "--slot", "0"}, "slot: only os_container takes a slot"},
      {{"send", "approach", "--params", R"({"target":"os_lid","viewpoints":["far","intermediate","close"]})"},
       "viewpoints: 'intermediate' is not a viewpoint of os_lid (its viewpoints: far, close)"},
      {{"send", "pick_place"}, "target: no estimate of os_lid yet: localize or approach it first"},
      {{"send", "pick_place", "--target", "workbench"}, "target: 'workbench' is not configured"},
      {{"send", "pick_place", "--target", "os_lid", "--slot", "3"}, "slot: unknown parameter"},
      {{"send", "move", "--target", "os_lid", "--viewpoint", "intermediate"}, "viewpoint"},
  };
  for (const auto& [args, reason] : cases) {
    const auto r = console(s, args);
    EXPECT_EQ(r.code, 3) << args[1] << ": " << r.out << r.err << s.log();
    ASSERT_TRUE(r.j.is_object()) << r.out;
    EXPECT_EQ(r.j["outcome"], "rejected");
    EXPECT_NE(r.j.value("error", "").find(reason), std::string::npos) << r.j.dump();
  }
  EXPECT_EQ(count_captures(s.archive), 0);
  // Turned away from the lid (0.45 m to its side of home): no tag, so `failed` with the reason, archived.
  ASSERT_EQ(console(s, {"send", "move", "--T_base_flange", "[[0,0,1,0.40],[-1,0,0,0.45],[0,-1,0,0.30],[0,0,0,1]]"}).code, 0)
      << s.log();
  const auto none = console(s, {"send", "localize", "--target", "os_lid"}, 300s, 60);
  ASSERT_TRUE(none.j.is_object()) << none.out << none.err << s.log();
  EXPECT_EQ(none.j["outcome"], "succeeded") << none.j.dump();
  const json& res = none.j["result"]["result"];
  EXPECT_EQ(res.value("status", ""), "failed") << res.dump();
  EXPECT_FALSE(res.value("error", "").empty()) << res.dump();
  EXPECT_FALSE(none.j["result"].contains("grasp"));
  EXPECT_EQ(count_captures(s.archive), 1);
  // Still no estimate: pick_place is still refused.
  const auto pick = console(s, {"send", "pick_place"});
  EXPECT_NE(pick.j.value("error", "").find("no estimate of os_lid"), std::string::npos) << pick.j.dump();
  EXPECT_EQ(console(s, {"send", "ping"}).code, 0);
}

TEST(Egsed, ConsoleKilledMidCommandCollectsTheResultOnReconnect) {
  Server s("killconsole", 175);
  s.start();
  ASSERT_EQ(console(s, {"send", "ping"}).code, 0) << s.log();
  Process c({"console", "--json", "--domain", std::to_string(s.domain), "send", "acquire_hdr", "--id", "kc:1"},
            (s.dir / "kc.out").string(), (s.dir / "kc.err").string());
  // Kill it once the server has accepted the command.
  EXPECT_TRUE(wait_until([&] { return s.log().find("command kc:1") != std::string::npos; }, 60s)) << s.log();
  c.signal(SIGKILL);
  c.wait(5s);
  // Killed mid-command: the server had not finished, and the console printed nothing.
  ASSERT_EQ(s.log().find("command kc:1 (acquire_hdr) succeeded"), std::string::npos) << "killed too late" << s.log();
  EXPECT_EQ(c.out(), "");
  const auto r = console(s, {"result", "kc:1"}, 90s, 60);
  ASSERT_EQ(r.code, 0) << r.out << r.err << s.log();
  EXPECT_EQ(r.j["outcome"], "succeeded");
  EXPECT_FALSE(r.j["duplicate"].get<bool>());  // collected from the history, not re-sent
  EXPECT_EQ(count_captures(s.archive), 1);
}

TEST(Egsed, KillNineMidAcquisitionLeavesOnlyWholeCapturesAfterRestart) {
  Server s("kill9", 176);
  s.start();
  ASSERT_EQ(console(s, {"send", "acquire", "--exposure_us", "500"}).code, 0) << s.log();
  Process c({"console", "--json", "--domain", std::to_string(s.domain), "send", "acquire_hdr"}, (s.dir / "k9.out").string(),
            (s.dir / "k9.err").string());
  // Killed while the bracket's capture is being written (its .tmp- folder exists), or, if the
  // write slipped between two looks, just after it: either way the archive must stay whole.
  const auto writing = [&] {
    for (const auto& e : fs::directory_iterator(s.archive))
      if (e.path().filename().string().rfind(".tmp-", 0) == 0) return true;
    return false;
  };
  EXPECT_TRUE(wait_until([&] { return writing() || count_captures(s.archive) >= 2; }, 60s, 1ms)) << s.log();
  std::printf("killed %s\n", writing() ? "during the capture write" : "after the capture write");
  s.proc->signal(SIGKILL);
  s.proc->wait(5s);
  c.signal(SIGKILL);
  // Leave a half-written capture as a crash during the write would.
  fs::create_directories(s.archive / ".tmp-20260101T000000Z-99999-bit_carousel-hdr");
  std::ofstream(s.archive / ".tmp-20260101T000000Z-99999-bit_carousel-hdr" / "v0_f0.png") << "half";
  s.start();
  ASSERT_EQ(console(s, {"send", "ping"}).code, 0) << s.log();
  EXPECT_NE(s.log().find("removed"), std::string::npos);
  expect_consistent_archive(s.archive);
  EXPECT_GE(count_captures(s.archive), 1);
  // SIGTERM shuts down cleanly.
  s.proc->signal(SIGTERM);
  EXPECT_EQ(s.proc->wait(20s), 0) << s.log();
}

// Two servers on one domain (issue 15): a second server with the same server_id refuses to
// start (two clients of one arm); servers with their own ids each run only the commands
// addressed to them, and a command that names no server is refused while several share the
// domain.
TEST(Egsed, ServerIdIsOneServerPerIdAndCommandsGoToTheServerTheyName) {
  Server a("sid-a", 201);
  a.start();
  ASSERT_EQ(console(a, {"send", "ping"}).code, 0) << a.log();
  Server twin("sid-twin", 201);
  twin.set_server_id("egsed-sid-a");
  twin.start();
  EXPECT_EQ(twin.proc->wait(60s), 1) << twin.log();
  EXPECT_NE(twin.log().find("another server publishes server_id 'egsed-sid-a'"), std::string::npos) << twin.log();
  EXPECT_NE(twin.log().find("refusing to start"), std::string::npos) << twin.log();

  Server b("sid-b", 201);
  b.start();
  const auto pb = console(b, {"--server", "egsed-sid-b", "send", "ping", "--id", "sid:b1"});
  ASSERT_EQ(pb.code, 0) << pb.out << pb.err << b.log();
  EXPECT_EQ(pb.j["result"]["server_id"], "egsed-sid-b");
  const auto pa = console(a, {"--server", "egsed-sid-a", "send", "ping", "--id", "sid:a1"});
  ASSERT_EQ(pa.code, 0) << pa.out << pa.err;
  EXPECT_EQ(pa.j["result"]["server_id"], "egsed-sid-a");
  // Each server saw only its own commands.
  EXPECT_EQ(a.log().find("sid:b1"), std::string::npos) << a.log();
  EXPECT_EQ(b.log().find("sid:a1"), std::string::npos) << b.log();
  // Unaddressed, once the two have heard each other's Status: refused, naming the others.
  ConsoleRun anon;
  EXPECT_TRUE(wait_until([&] { return (anon = console(a, {"send", "ping"})).code == 3; })) << anon.out;
  EXPECT_NE(anon.j.value("error", "").find("server_id: the command names no server"), std::string::npos) << anon.j.dump();
  EXPECT_TRUE(a.proc->running());
  EXPECT_TRUE(b.proc->running());
}

// The duplicate-id record persists with the archive: after kill -9 and a restart an id seen
// before is answered from the record (not run again), and the command that was running when
// the server died is answered "lost with the server", also never run again.
TEST(Egsed, CommandRecordsSurviveKillNine) {
  Server s("persist", 202);
  s.start();
  const auto first = console(s, {"send", "acquire", "--exposure_us", "500", "--id", "persist:1"});
  ASSERT_EQ(first.code, 0) << first.out << first.err << s.log();
  Watcher watch(s, "p2-watch");
  Process c({"console", "--json", "--domain", std::to_string(s.domain), "send", "acquire_hdr", "--id", "persist:2"},
            (s.dir / "p2.out").string(), (s.dir / "p2.err").string());
  // Killed once it runs: its accepted record is on disk then (persisted before the ack).
  EXPECT_TRUE(watch.wait_progress("persist:2")) << watch.proc.out() << s.log();
  s.proc->signal(SIGKILL);
  s.proc->wait(5s);
  c.signal(SIGKILL);
  c.wait(5s);
  ASSERT_EQ(s.log().find("command persist:2 (acquire_hdr) succeeded"), std::string::npos) << "killed too late" << s.log();
  s.start();
  const auto again = console(s, {"send", "acquire", "--exposure_us", "500", "--id", "persist:1"});
  ASSERT_EQ(again.code, 0) << again.out << again.err << s.log();
  EXPECT_TRUE(again.j["duplicate"].get<bool>());
  EXPECT_EQ(again.j["archive_path"], first.j["archive_path"]);
  const auto lost = console(s, {"result", "persist:2"});
  EXPECT_EQ(lost.code, 1) << lost.out << lost.err;
  EXPECT_NE(lost.j.value("error", "").find("lost with the server"), std::string::npos) << lost.j.dump();
  const auto resent = console(s, {"send", "acquire_hdr", "--id", "persist:2"});
  EXPECT_EQ(resent.code, 1) << resent.out;
  EXPECT_TRUE(resent.j["duplicate"].get<bool>());
  EXPECT_EQ(count_captures(s.archive), 1);
  expect_consistent_archive(s.archive);
}

// A console waiting on a server that dies notices the lost heartbeat (5 of the periods the
// Status states) and says so, instead of waiting out its whole timeout (600 s here).
TEST(Egsed, AConsoleWaitingOnADeadServerReportsItLost) {
  Server s("lost", 203);
  s.start();
  ASSERT_EQ(console(s, {"send", "move", "--target", "bit_carousel", "--viewpoint", "far"}).code, 0) << s.log();
  // A slow move (about 20 s) to wait on, killed once it runs.
  Watcher watch(s, "lost-watch");
  Process c({"console", "--json", "--domain", std::to_string(s.domain), "send", "move", "--target", "bit_carousel", "--viewpoint",
             "close", "--speed_m_s", "0.02", "--timeout", "600", "--id", "lost:1"},
            (s.dir / "lost.out").string(), (s.dir / "lost.err").string());
  EXPECT_TRUE(watch.wait_progress("lost:1")) << watch.proc.out() << s.log();
  s.proc->signal(SIGKILL);
  s.proc->wait(5s);
  const auto t0 = std::chrono::steady_clock::now();
  EXPECT_EQ(c.wait(120s), 7) << c.out() << c.err();
  std::printf("lost reported %.1f s after kill -9 (heartbeat 1 s)\n",
              std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
  const auto j = json::parse(c.out(), nullptr, false);
  ASSERT_TRUE(j.is_object()) << c.out();
  EXPECT_EQ(j.value("outcome", ""), "lost");
  EXPECT_NE(j.value("error", "").find("lost with the server: no heartbeat"), std::string::npos) << j.dump();
}

// The archive folder deleted under the running server is recreated for the next capture, and
// said so: Status archive_health and a warning in the log (Event).
TEST(Egsed, AnArchiveFolderDeletedWhileRunningIsRecreatedAndSaidSo) {
  Server s("archive-gone", 205);
  s.start();
  ASSERT_EQ(console(s, {"send", "acquire", "--exposure_us", "500"}).code, 0) << s.log();
  fs::remove_all(s.archive);
  const auto again = console(s, {"send", "acquire", "--exposure_us", "500"});
  ASSERT_EQ(again.code, 0) << again.out << again.err << s.log();
  EXPECT_EQ(count_captures(s.archive), 1);
  expect_consistent_archive(s.archive);
  json st;
  EXPECT_TRUE(wait_until([&] {
    st = console(s, {"status"}).j;
    return st.is_object() && st.value("archive_health", "").find("was deleted while the server ran") != std::string::npos;
  })) << st.dump();
  EXPECT_NE(s.log().find("was deleted while the server ran: recreated with an empty index"), std::string::npos) << s.log();
}

}  // namespace
}  // namespace sta::test
