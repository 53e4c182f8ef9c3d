// run_sequence against an in-process stand-in for sta-egsed on DDS (loopback configuration,
// a domain of its own): it answers each command as the command's `stand_in` parameter says
// (succeed, fail, reject, silent, later), so the runner's own logic is what is tested:
// stop_on_failure and skipped steps, teardown that always runs, background steps collected
// by their await step, timeouts, the server state after a step, and the error rows.
#include "server/console/sequence.hpp"
#include "tests/server/console/stand_in_server.hpp"

#include <gtest/gtest.h>

#include <cmath>

namespace sta::console {
namespace {

using json = nlohmann::json;
using namespace std::chrono_literals;
using test::StandInServer;
using test::kStandInDdsConfig;

Step step(const std::string& name, const std::string& kind, json params = json::object(), Expectation e = {}) {
  Step s;
  s.name = name;
  s.command = kind;
  s.params = std::move(params);
  s.timeout_s = 10;
  s.expect = std::move(e);
  return s;
}

Expectation expect_outcome(const std::string& outcome, const std::string& error_contains = "") {
  Expectation e;
  e.outcome = outcome;
  e.error_contains = error_contains;
  return e;
}

// Each case on a DDS domain of its own: CTest may run cases side by side, and two stand-ins
// on one domain would both answer.
class SequenceRun : public ::testing::Test {
 protected:
  void start(uint32_t domain) {
    server_ = std::make_unique<StandInServer>(domain);
    client_ = std::make_unique<Client>(domain, kStandInDdsConfig);
    if (!client_->wait_for_server(30s)) throw std::runtime_error("the stand-in server did not match on domain " + std::to_string(domain));
  }
  void TearDown() override {
    client_.reset();
    server_.reset();
  }
  std::unique_ptr<StandInServer> server_;
  std::unique_ptr<Client> client_;
};

TEST_F(SequenceRun, StopOnFailureSkipsTheRemainingStepsAndTeardownStillRuns) {
  start(182);
  Sequence seq;
  seq.name = "stop";
  seq.stop_on_failure = true;
  seq.setup = {step("alive", "ping")};
  seq.steps = {step("broken", "acquire", {{"stand_in", "fail"}}), step("after", "ping")};
  seq.teardown = {step("retreat", "move")};
  const auto r = run_sequence(*client_, seq, false);
  ASSERT_EQ(r.steps.size(), 4u);
  EXPECT_TRUE(r.steps[0].passed);
  EXPECT_EQ(r.steps[0].phase, "setup");
  EXPECT_FALSE(r.steps[1].passed);
  EXPECT_EQ(r.steps[1].message, "outcome failed (expected succeeded): stand-in failed; ");
  EXPECT_EQ(r.steps[1].outcome["outcome"], "failed");
  EXPECT_FALSE(r.steps[1].command_id.empty());
  EXPECT_TRUE(r.steps[2].skipped);
  EXPECT_EQ(r.steps[2].message, "skipped: an earlier step failed (stop_on_failure)");
  EXPECT_TRUE(r.steps[3].passed);
  EXPECT_EQ(r.steps[3].phase, "teardown");
  EXPECT_EQ(r.failures(), 2);
  EXPECT_FALSE(r.passed());
  EXPECT_EQ(server_->received(), (std::vector<std::string>{"ping", "acquire", "move"})) << "the skipped step was sent";
}

TEST_F(SequenceRun, WithoutStopOnFailureEveryStepRuns) {
  start(185);
  Sequence seq;
  seq.name = "go-on";
  seq.stop_on_failure = false;
  seq.steps = {step("broken", "acquire", {{"stand_in", "fail"}}), step("after", "ping"),
               step("expected_failure", "localize", {{"stand_in", "fail"}}, expect_outcome("failed", "stand-in"))};
  const auto r = run_sequence(*client_, seq, false);
  ASSERT_EQ(r.steps.size(), 3u);
  EXPECT_FALSE(r.steps[0].passed);
  EXPECT_TRUE(r.steps[1].passed);
  EXPECT_TRUE(r.steps[2].passed) << r.steps[2].message;
  EXPECT_EQ(r.failures(), 1);
  EXPECT_EQ(server_->received().size(), 3u);
}

TEST_F(SequenceRun, RejectionsAndSilenceAreJudged) {
  start(186);
  Sequence seq;
  seq.name = "reject";
  seq.stop_on_failure = false;
  Step silent = step("silent", "ping", {{"stand_in", "silent"}});
  silent.timeout_s = 0.5;
  seq.steps = {step("refused_as_expected", "set_exposure", {{"stand_in", "reject"}},
                    expect_outcome("rejected", "rejects set_exposure")),
               step("refused", "move", {{"stand_in", "reject"}}), silent};
  const auto r = run_sequence(*client_, seq, false);
  ASSERT_EQ(r.steps.size(), 3u);
  EXPECT_TRUE(r.steps[0].passed) << r.steps[0].message;
  EXPECT_EQ(r.steps[1].message, "outcome rejected (expected succeeded): stand-in rejects move; ");
  EXPECT_EQ(r.steps[2].message, "no ack within 0.5 s");
  EXPECT_GE(r.steps[2].elapsed_s, 0.5);
  EXPECT_LT(r.steps[2].elapsed_s, 5.0);
  EXPECT_EQ(r.failures(), 2);
}

TEST_F(SequenceRun, BackgroundStepIsJudgedOnItsAckAndItsAwaitStepOnTheResult) {
  start(187);
  Sequence seq;
  seq.name = "background";
  Step slow = step("slow_move", "move", {{"stand_in", "later"}, {"delay_ms", 600}, {"outcome", "aborted"}});
  slow.background = true;
  Step await;
  await.name = "move_was_aborted";
  await.await = "slow_move";
  await.timeout_s = 10;
  await.expect = expect_outcome("aborted");
  seq.steps = {slow, step("abort", "abort"), await};
  const auto r = run_sequence(*client_, seq, false);
  ASSERT_EQ(r.steps.size(), 3u);
  EXPECT_TRUE(r.steps[0].passed) << r.steps[0].message;
  EXPECT_LT(r.steps[0].elapsed_s, 0.6) << "a background step returns at its ack";
  EXPECT_FALSE(r.steps[0].outcome.contains("outcome")) << "no result yet: " << r.steps[0].outcome.dump();
  EXPECT_TRUE(r.steps[1].passed);
  EXPECT_TRUE(r.steps[2].passed) << r.steps[2].message;
  EXPECT_EQ(r.steps[2].command, "await slow_move");
  EXPECT_EQ(r.steps[2].command_id, r.steps[0].command_id);
  EXPECT_EQ(r.steps[2].outcome["outcome"], "aborted");
  EXPECT_TRUE(r.passed());
  EXPECT_EQ(server_->received(), (std::vector<std::string>{"move", "abort"})) << "an await step sends nothing";

  // Awaiting a result that never comes fails on the await step's timeout.
  Sequence lost;
  lost.name = "lost";
  slow.params = {{"stand_in", "later"}, {"delay_ms", 60000}};
  await.timeout_s = 0.3;
  lost.steps = {slow, await};
  const auto l = run_sequence(*client_, lost, false);
  ASSERT_EQ(l.steps.size(), 2u);
  EXPECT_TRUE(l.steps[0].passed);
  EXPECT_EQ(l.steps[1].message, "no result within 0.3 s");
}

TEST_F(SequenceRun, ServerStateAfterAStepIsChecked) {
  start(188);
  Expectation idle, busy;
  idle.status_state = "idle";
  busy.status_state = "busy";
  Sequence seq;
  seq.name = "state";
  seq.stop_on_failure = false;
  seq.steps = {step("idle", "get_status", json::object(), idle), step("busy", "get_status", json::object(), busy)};
  const auto r = run_sequence(*client_, seq, false);
  ASSERT_EQ(r.steps.size(), 2u);
  EXPECT_TRUE(r.steps[0].passed) << r.steps[0].message;
  EXPECT_EQ(r.steps[1].message, "server state idle (expected busy); ");
}

TEST_F(SequenceRun, LocalizationsOfAResultBecomeErrorRows) {
  start(189);
  // The server passes the simulator's true pose through; the sequence checker grades the
  // estimate against it (0.1 mm along x, 0.02 deg about z).
  const double a = 0.02 * M_PI / 180.0;
  const json truth_pose = {{1.0, 0.0, 0.0, 0.0}, {0.0, 1.0, 0.0, 0.0}, {0.0, 0.0, 1.0, 0.6}, {0.0, 0.0, 0.0, 1.0}};
  const json estimate = {{std::cos(a), -std::sin(a), 0.0, 0.0001}, {std::sin(a), std::cos(a), 0.0, 0.0}, {0.0, 0.0, 1.0, 0.6},
                         {0.0, 0.0, 0.0, 1.0}};
  const json stage = {{"viewpoint", "far"},
                      {"capture", "/nowhere/far"},
                      {"result", {{"format", "sta-result/1"}, {"status", "ok"}, {"T_cam_target", estimate}}},
                      {"truth", {{"T_cam_target", truth_pose}}}};
  Expectation e;
  e.result_status = "ok";
  e.stage_error["far"].translation_norm_mm = 0.05;
  Sequence seq;
  seq.name = "errors";
  seq.steps = {step("approach", "approach", {{"result", {{"stages", {stage}}}}}, e)};
  const auto r = run_sequence(*client_, seq, false);
  ASSERT_EQ(r.steps.size(), 1u);
  EXPECT_EQ(r.steps[0].message, "far: translation error 0.100 mm > 0.050 mm; ");
  ASSERT_EQ(r.steps[0].errors.size(), 1u);
  EXPECT_EQ(r.steps[0].errors[0]["viewpoint"], "far");
  EXPECT_FALSE(r.steps[0].errors[0]["passed"].get<bool>());
  EXPECT_NEAR(r.steps[0].errors[0]["error"]["rotation_deg"][2].get<double>(), 0.02, 1e-9);
  EXPECT_NE(error_table_text(r).find("approach       far           ok"), std::string::npos) << error_table_text(r);
}

}  // namespace
}  // namespace sta::console
