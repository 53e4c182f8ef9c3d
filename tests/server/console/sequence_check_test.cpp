// Judging one command's outcome against a step's expectation (check_outcome): outcome and
// error text, localization status, error bounds against the simulator's truth, archived
// capture count, and the error-table rows the reports are made of.
#include "server/console/sequence.hpp"

#include "protocol/capture/capture_format.hpp"
#include "server/console/grading.hpp"
#include "tests/test_support.hpp"

#include <fmt/core.h>
#include <gtest/gtest.h>

#include <cmath>
#include <fstream>
#include <optional>

namespace sta::console {
namespace {

namespace fs = std::filesystem;
using json = nlohmann::json;

dds::CommandAck ack(bool accepted, const std::string& reason = "") {
  dds::CommandAck a;
  a.command_id = "c:1";
  a.kind = "localize";
  a.accepted = accepted;
  a.reason = reason;
  a.queue_position = 0;
  return a;
}

Outcome finished(const std::string& outcome, const json& result = json::object(), const std::string& error = "",
                 const std::string& archive_path = "") {
  Outcome o;
  o.command_id = "c:1";
  o.ack = ack(true);
  dds::CommandResult r;
  r.command_id = "c:1";
  r.kind = "localize";
  r.outcome = dds::from_string<dds::Outcome>(outcome).value();
  r.error = error;
  r.result_json = result.dump();
  r.archive_path = archive_path;
  o.result = r;
  return o;
}

// How far an estimate is off its truth: t_mm along camera x, r_deg about camera y.
struct Off {
  double t_mm, r_deg;
};

json pose(const Eigen::Matrix3d& R, const Eigen::Vector3d& t) {
  Pose T = Pose::Identity();
  T.linear() = R;
  T.translation() = t;
  return pose_to_json(T);
}

// One localization as the daemon reports it: the simulator's true pose passed through and
// the estimate `off` it (no off: no truth, as without the simulator). The grader computes
// the error; the daemon sends none.
json localization(const std::string& viewpoint, const std::string& status, std::optional<Off> off) {
  json l = {{"viewpoint", viewpoint},
            {"capture", "/archive/" + viewpoint},
            {"result", {{"format", "sta-result/1"}, {"status", status}, {"error", status == "ok" ? "" : "no bolts found"}}},
            {"timing_ms", {{"acquisition", 900.0}, {"localization", 55.0}}}};
  if (off) {
    const Eigen::Matrix3d R_true = Eigen::AngleAxisd(0.3, Eigen::Vector3d(1, 2, 3).normalized()).toRotationMatrix();
    const Eigen::Vector3d t_true(0.01, -0.02, 0.5);
    const Eigen::Matrix3d R_est = Eigen::AngleAxisd(off->r_deg * M_PI / 180.0, Eigen::Vector3d::UnitY()).toRotationMatrix() * R_true;
    l["truth"] = {{"note", "simulation ground truth, never given to the localizer"}, {"T_cam_target", pose(R_true, t_true)}};
    l["result"]["T_cam_target"] = pose(R_est, t_true + Eigen::Vector3d(off->t_mm / 1000.0, 0, 0));
  }
  return l;
}

Step step_expecting(const Expectation& e, const std::string& name = "s") {
  Step s;
  s.name = name;
  s.command = "localize";
  s.timeout_s = 7;
  s.expect = e;
  return s;
}

TEST(SequenceCheck, TimeoutsSayWhatDidNotArrive) {
  StepReport rep;
  Outcome none;
  none.timed_out = true;
  EXPECT_EQ(check_outcome(step_expecting({}), none, rep), "no ack within 7 s");
  Outcome acked;
  acked.ack = ack(true);
  acked.timed_out = true;
  EXPECT_EQ(check_outcome(step_expecting({}), acked, rep), "no result within 7 s");
  EXPECT_TRUE(rep.errors.empty());
}

TEST(SequenceCheck, OutcomeAndErrorText) {
  StepReport rep;
  EXPECT_EQ(check_outcome(step_expecting({}), finished("succeeded"), rep), "");
  EXPECT_EQ(check_outcome(step_expecting({}), finished("failed", json::object(), "camera: no frame"), rep),
            "outcome failed (expected succeeded): camera: no frame; ");
  Expectation aborted;
  aborted.outcome = "aborted";
  EXPECT_EQ(check_outcome(step_expecting(aborted), finished("aborted"), rep), "");
  EXPECT_EQ(check_outcome(step_expecting(aborted), finished("succeeded"), rep), "outcome succeeded (expected aborted); ");

  // A rejection is the ack's reason; error_contains looks there too.
  Outcome rejected;
  rejected.ack = ack(false, "exposure_us: 5000000 is out of range [10, 1e+07]");
  Expectation e;
  e.outcome = "rejected";
  e.error_contains = "exposure_us";
  EXPECT_EQ(check_outcome(step_expecting(e), rejected, rep), "");
  e.error_contains = "target";
  EXPECT_EQ(check_outcome(step_expecting(e), rejected, rep),
            "error 'exposure_us: 5000000 is out of range [10, 1e+07]' does not contain 'target'; ");
  EXPECT_EQ(check_outcome(step_expecting({}), rejected, rep),
            "outcome rejected (expected succeeded): exposure_us: 5000000 is out of range [10, 1e+07]; ");
}

TEST(SequenceCheck, ApproachStagesAgainstTheirBounds) {
  Expectation e;
  e.result_status = "ok";
  e.stage_error["far"] = {4.0, 1.5, {}};
  e.stage_error["intermediate"] = {1.5, 1.0, {}};
  e.stage_error["close"] = {1.5, 1.0, {}};
  const json within = {{"target", "bit_carousel"},
                       {"stages",
                        {localization("far", "ok", Off{0.06, 0.06}), localization("intermediate", "ok", Off{0.01, 0.003}),
                         localization("close", "ok", Off{1.499, 0.999})}}};
  StepReport rep;
  EXPECT_EQ(check_outcome(step_expecting(e, "approach"), finished("succeeded", within), rep), "");
  ASSERT_EQ(rep.errors.size(), 3u);
  EXPECT_EQ(rep.errors[0]["step"], "approach");
  EXPECT_EQ(rep.errors[0]["viewpoint"], "far");
  EXPECT_EQ(rep.errors[0]["status"], "ok");
  EXPECT_NEAR(rep.errors[0]["error"]["translation_norm_mm"].get<double>(), 0.06, 1e-9);
  EXPECT_NEAR(rep.errors[0]["error"]["rotation_norm_deg"].get<double>(), 0.06, 1e-9);
  // The ICD definition: rotation vector of R_est * R_true^T and t_est - t_true, camera frame.
  EXPECT_NEAR(rep.errors[0]["error"]["rotation_deg"][1].get<double>(), 0.06, 1e-9);
  EXPECT_NEAR(rep.errors[0]["error"]["translation_mm"][0].get<double>(), 0.06, 1e-9);
  EXPECT_NEAR(rep.errors[0]["error"]["translation_mm"][1].get<double>(), 0.0, 1e-9);
  EXPECT_EQ(rep.errors[0]["timing_ms"]["acquisition"], 900.0);
  for (const auto& row : rep.errors) EXPECT_TRUE(row["passed"].get<bool>()) << row.dump();

  // Close is out of bounds in both, intermediate is missing.
  const json outside = {{"stages", {localization("far", "ok", Off{0.5, 0.1}), localization("close", "ok", Off{2.25, 1.25})}}};
  StepReport bad;
  const std::string msg = check_outcome(step_expecting(e, "approach"), finished("succeeded", outside), bad);
  EXPECT_EQ(msg,
            "close: translation error 2.250 mm > 1.500 mm; close: rotation error 1.250 deg > 1.000 deg; "
            "intermediate: expected a localization at this viewpoint, none in the result; ");
  ASSERT_EQ(bad.errors.size(), 2u);
  EXPECT_TRUE(bad.errors[0]["passed"].get<bool>());
  EXPECT_FALSE(bad.errors[1]["passed"].get<bool>());
}

TEST(SequenceCheck, LocalizationStatusAndTruthBoundsOfASingleLocalization) {
  Expectation e;
  e.result_status = "ok";
  e.truth_error.translation_norm_mm = 1.0;
  StepReport rep;
  EXPECT_EQ(check_outcome(step_expecting(e), finished("succeeded", localization("here", "ok", Off{0.2, 3.0})), rep), "")
      << "only the translation is bounded";
  ASSERT_EQ(rep.errors.size(), 1u);
  EXPECT_EQ(rep.errors[0]["viewpoint"], "here");

  StepReport failed;
  EXPECT_EQ(check_outcome(step_expecting(e), finished("succeeded", localization("here", "failed", Off{5.0, 0.1})), failed),
            "here: localization status failed (expected ok): no bolts found; here: translation error 5.000 mm > 1.000 mm; ");
  EXPECT_EQ(failed.errors[0]["status"], "failed");

  // A bound needs a truth error: without the simulator the step cannot pass.
  StepReport no_truth;
  EXPECT_EQ(check_outcome(step_expecting(e), finished("succeeded", localization("here", "ok", std::nullopt)), no_truth),
            "here: no error against truth (needs the simulator's truth and an estimate); ");
  ASSERT_EQ(no_truth.errors.size(), 1u);
  EXPECT_FALSE(no_truth.errors[0]["passed"].get<bool>());
  EXPECT_FALSE(no_truth.errors[0].contains("error"));

  // Without bounds, no truth is fine and the row still goes to the table.
  StepReport unbounded;
  EXPECT_EQ(check_outcome(step_expecting({}), finished("succeeded", localization("here", "ok", std::nullopt)), unbounded), "");
  EXPECT_EQ(unbounded.errors.size(), 1u);
  // A result that is not a localization makes no row.
  StepReport ping;
  EXPECT_EQ(check_outcome(step_expecting({}), finished("succeeded", {{"pong", true}}), ping), "");
  EXPECT_TRUE(ping.errors.empty());
}

TEST(SequenceCheck, GradesFromThePosesNotFromAnErrorTheServerClaims) {
  // An error field in the server's truth is not the grader's business: it grades the poses.
  json loc = localization("here", "ok", Off{5.0, 0.0});
  loc["truth"]["error"] = {{"translation_norm_mm", 0.0}, {"rotation_norm_deg", 0.0}};
  Expectation e;
  e.truth_error.translation_norm_mm = 1.0;
  StepReport rep;
  EXPECT_EQ(check_outcome(step_expecting(e), finished("succeeded", loc), rep), "here: translation error 5.000 mm > 1.000 mm; ");
}

TEST(SequenceCheck, AMalformedTruthPoseIsNamedAndFails) {
  json loc = localization("here", "ok", Off{0.1, 0.0});
  loc["truth"]["T_cam_target"] = {{1, 0, 0}};
  StepReport rep;
  const std::string msg = check_outcome(step_expecting({}), finished("succeeded", loc), rep);
  EXPECT_NE(msg.find("here: cannot grade against truth: "), std::string::npos) << msg;
  EXPECT_NE(msg.find("truth.T_cam_target"), std::string::npos) << msg;
  ASSERT_EQ(rep.errors.size(), 1u);
  EXPECT_FALSE(rep.errors[0]["passed"].get<bool>());
}

TEST(Grading, GloveErrorIsTheEstimateLessTheTruth) {
  json loc = localization("close", "ok", Off{0.0, 0.0});
  EXPECT_FALSE(truth_error(loc)->contains("glove_error_mm"));
  loc["truth"]["glove_offset_mm"] = {1.5, -2.0};
  loc["result"]["glove_offset_mm"] = {1.75, -2.5};
  const auto e = truth_error(loc);
  ASSERT_TRUE(e);
  EXPECT_NEAR((*e)["glove_error_mm"][0].get<double>(), 0.25, 1e-12);
  EXPECT_NEAR((*e)["glove_error_mm"][1].get<double>(), -0.5, 1e-12);
  EXPECT_NEAR((*e)["translation_norm_mm"].get<double>(), 0.0, 1e-12);
  loc["result"]["glove_offset_mm"] = "lost";
  EXPECT_THROW((void)truth_error(loc), CaptureError);
}

TEST(Grading, NothingToGradeWithoutTruthOrEstimate) {
  EXPECT_FALSE(truth_error(localization("here", "ok", std::nullopt)));
  json no_estimate = localization("here", "failed", Off{0.0, 0.0});
  no_estimate["result"].erase("T_cam_target");
  EXPECT_FALSE(truth_error(no_estimate));
  EXPECT_FALSE(truth_error(json::array()));
}

TEST(SequenceCheck, ArchivedCapturesAreCountedAndTheirOverlaysCollected) {
  const fs::path dir = test::scratch_dir("console-check-archive");
  fs::create_directories(dir / "a");
  fs::create_directories(dir / "b");
  std::ofstream(dir / "a" / "overlay.png") << "png";
  const std::string paths = (dir / "a").string() + ";" + (dir / "b").string();
  Expectation e;
  e.archive_captures = 2;
  StepReport rep;
  EXPECT_EQ(check_outcome(step_expecting(e), finished("succeeded", json::object(), "", paths), rep), "");
  EXPECT_EQ(rep.overlays, std::vector<std::string>{(dir / "a" / "overlay.png").string()});
  e.archive_captures = 3;
  StepReport three;
  EXPECT_EQ(check_outcome(step_expecting(e), finished("succeeded", json::object(), "", paths), three),
            "2 capture(s) archived (expected 3); ");
  e.archive_captures = 0;
  StepReport zero;
  EXPECT_EQ(check_outcome(step_expecting(e), finished("succeeded"), zero), "");
}

// The tag boards (issue 14): a workbench stage's tube rest point graded from its truth pose
// (the point 10 mm out of the face: a rotation error moves it), and a pick_place graded from
// where the truth says the lid landed against its true seat.
TEST(SequenceCheck, TubeRestAndPlacementAgainstTheirBounds) {
  json stage = localization("close", "ok", Off{0.0, 0.5});
  stage["tube_rest"] = {{"point_target_m", {0.0, 0.0, 0.010}}};
  Expectation e;
  e.stage_error["close"].tube_rest_error_mm = 0.1;
  StepReport rep;
  // The estimate is the truth turned 0.5 deg about camera y: the point moves by the chord.
  const Eigen::Vector3d v = pose_from_json(stage["truth"]["T_cam_target"], "truth").linear() * Eigen::Vector3d(0, 0, 10.0);
  const double moved_mm = 2.0 * std::hypot(v.x(), v.z()) * std::sin(0.25 * M_PI / 180.0);
  EXPECT_EQ(check_outcome(step_expecting(e, "approach"), finished("succeeded", {{"stages", {stage}}}), rep), "");
  ASSERT_EQ(rep.errors.size(), 1u);
  EXPECT_NEAR(rep.errors[0]["error"]["tube_rest_error_mm"].get<double>(), moved_mm, 1e-9);
  e.stage_error["close"].tube_rest_error_mm = 0.05;
  EXPECT_EQ(check_outcome(step_expecting(e, "approach"), finished("succeeded", {{"stages", {stage}}}), rep),
            fmt::format("close: tube rest error {:.3f} mm > 0.050 mm; ", moved_mm));
  stage.erase("tube_rest");
  EXPECT_EQ(check_outcome(step_expecting(e, "approach"), finished("succeeded", {{"stages", {stage}}}), rep),
            "close: no tube rest point to grade; ");

  Expectation place;
  place.placement_error = {0.5, 0.1, {}};
  const json seat = pose(Eigen::Matrix3d::Identity(), {0.8, 0.3, 0.3});
  json result = {{"truth", {{"T_base_target_landed", pose(Eigen::Matrix3d::Identity(), {0.8, 0.3, 0.3004})},
                            {"T_base_target_seat", seat}}}};
  StepReport prep;
  EXPECT_EQ(check_outcome(step_expecting(place, "pick_place"), finished("succeeded", result), prep), "");
  ASSERT_EQ(prep.errors.size(), 1u);
  EXPECT_EQ(prep.errors[0]["viewpoint"], "placement");
  EXPECT_NEAR(prep.errors[0]["error"]["translation_norm_mm"].get<double>(), 0.4, 1e-9);
  result["truth"]["T_base_target_landed"] = pose(Eigen::Matrix3d::Identity(), {0.8, 0.3006, 0.3});
  EXPECT_EQ(check_outcome(step_expecting(place, "pick_place"), finished("succeeded", result), prep),
            "placement: translation error 0.600 mm > 0.500 mm; ");
  EXPECT_EQ(check_outcome(step_expecting(place, "pick_place"), finished("succeeded", json::object()), prep),
            "placement: no truth to grade against (needs the simulator's truth); ");
}

}  // namespace
}  // namespace sta::console
