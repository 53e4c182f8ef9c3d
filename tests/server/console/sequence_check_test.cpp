// Judging one command's outcome against a step's expectation (check_outcome): outcome and
// error text, localization status, error bounds against the simulator's truth, archived
// capture count, and the error-table rows the reports are made of.
#include "server/console/sequence.hpp"
#include "tests/test_support.hpp"

#include <gtest/gtest.h>

#include <fstream>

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
  r.outcome = outcome;
  r.error = error;
  r.result_json = result.dump();
  r.archive_path = archive_path;
  o.result = r;
  return o;
}

json error(double t_mm, double r_deg) {
  return {{"translation_mm", {t_mm, 0.0, 0.0}},
          {"translation_norm_mm", t_mm},
          {"rotation_deg", {0.0, r_deg, 0.0}},
          {"rotation_norm_deg", r_deg}};
}

// One localization as the daemon reports it; truth_error null: no truth (not simulated).
json localization(const std::string& viewpoint, const std::string& status, const json& truth_error) {
  json l = {{"viewpoint", viewpoint},
            {"capture", "/archive/" + viewpoint},
            {"result", {{"format", "sta-result/1"}, {"status", status}, {"error", status == "ok" ? "" : "no bolts found"}}},
            {"timing_ms", {{"acquisition", 900.0}, {"localization", 55.0}}}};
  if (!truth_error.is_null()) l["truth"] = {{"T_cam_target", json::array()}, {"error", truth_error}};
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
  e.stage_error["far"] = {4.0, 1.5};
  e.stage_error["intermediate"] = {1.5, 1.0};
  e.stage_error["close"] = {1.5, 1.0};
  const json within = {{"target", "bit_carousel"},
                       {"stages",
                        {localization("far", "ok", error(0.06, 0.06)), localization("intermediate", "ok", error(0.01, 0.003)),
                         localization("close", "ok", error(1.499, 0.999))}}};
  StepReport rep;
  EXPECT_EQ(check_outcome(step_expecting(e, "approach"), finished("succeeded", within), rep), "");
  ASSERT_EQ(rep.errors.size(), 3u);
  EXPECT_EQ(rep.errors[0]["step"], "approach");
  EXPECT_EQ(rep.errors[0]["viewpoint"], "far");
  EXPECT_EQ(rep.errors[0]["status"], "ok");
  EXPECT_EQ(rep.errors[0]["error"]["translation_norm_mm"], 0.06);
  EXPECT_EQ(rep.errors[0]["timing_ms"]["acquisition"], 900.0);
  for (const auto& row : rep.errors) EXPECT_TRUE(row["passed"].get<bool>()) << row.dump();

  // Close is out of bounds in both, intermediate is missing.
  const json outside = {{"stages", {localization("far", "ok", error(0.5, 0.1)), localization("close", "ok", error(2.25, 1.25))}}};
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
  EXPECT_EQ(check_outcome(step_expecting(e), finished("succeeded", localization("here", "ok", error(0.2, 3.0))), rep), "")
      << "only the translation is bounded";
  ASSERT_EQ(rep.errors.size(), 1u);
  EXPECT_EQ(rep.errors[0]["viewpoint"], "here");

  StepReport failed;
  EXPECT_EQ(check_outcome(step_expecting(e), finished("succeeded", localization("here", "failed", error(5.0, 0.1))), failed),
            "here: localization status failed (expected ok): no bolts found; here: translation error 5.000 mm > 1.000 mm; ");
  EXPECT_EQ(failed.errors[0]["status"], "failed");

  // A bound needs a truth error: without the simulator the step cannot pass.
  StepReport no_truth;
  EXPECT_EQ(check_outcome(step_expecting(e), finished("succeeded", localization("here", "ok", nullptr)), no_truth),
            "here: no truth error in the result (needs the simulator and an estimate); ");
  ASSERT_EQ(no_truth.errors.size(), 1u);
  EXPECT_FALSE(no_truth.errors[0]["passed"].get<bool>());
  EXPECT_FALSE(no_truth.errors[0].contains("error"));

  // Without bounds, no truth is fine and the row still goes to the table.
  StepReport unbounded;
  EXPECT_EQ(check_outcome(step_expecting({}), finished("succeeded", localization("here", "ok", nullptr)), unbounded), "");
  EXPECT_EQ(unbounded.errors.size(), 1u);
  // A result that is not a localization makes no row.
  StepReport ping;
  EXPECT_EQ(check_outcome(step_expecting({}), finished("succeeded", {{"pong", true}}), ping), "");
  EXPECT_TRUE(ping.errors.empty());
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

}  // namespace
}  // namespace sta::console
