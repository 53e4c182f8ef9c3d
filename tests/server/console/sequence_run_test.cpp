// run_sequence against an in-process stand-in for sta-egsed on DDS (loopback configuration,
// a domain of its own): it answers each command as the command's `stand_in` parameter says
// (succeed, fail, reject, silent, later), so the runner's own logic is what is tested:
// stop_on_failure and skipped steps, teardown that always runs, background steps collected
// by their await step, timeouts, the server state after a step, and the error rows.
#include "server/console/sequence.hpp"

#include <gtest/gtest.h>

#include <atomic>
#include <mutex>
#include <thread>

namespace sta::console {
namespace {

using json = nlohmann::json;
using namespace std::chrono_literals;

constexpr uint32_t kDomain = 182;
const std::string kDdsConfig = std::string(STA_SOURCE_DIR) + "/config/dds/loopback.xml";

class StandInServer {
 public:
  StandInServer()
      : participant_(kDomain, kDdsConfig), commands_(participant_), acks_(participant_), results_(participant_),
        status_(participant_) {
    publish_status();
    thread_ = std::thread([this] { loop(); });
  }
  ~StandInServer() {
    stop_ = true;
    thread_.join();
  }
  StandInServer(const StandInServer&) = delete;
  StandInServer& operator=(const StandInServer&) = delete;

  // Kind of every command received, in order.
  std::vector<std::string> received() {
    std::lock_guard lock(mutex_);
    return received_;
  }

 private:
  struct Pending {
    std::chrono::steady_clock::time_point due;
    dds::CommandResult result;
  };

  void publish_status() {
    dds::Status s;
    s.server_id = "stand-in";
    s.state = "idle";
    s.stamp_ns = dds::now_ns();
    status_.write(s);
  }

  void loop() {
    while (!stop_) {
      for (const auto& c : commands_.wait_take(20ms)) handle(c);
      const auto now = std::chrono::steady_clock::now();
      for (auto it = pending_.begin(); it != pending_.end();) {
        if (it->due > now) {
          ++it;
          continue;
        }
        it->result.finished_ns = dds::now_ns();
        results_.write(it->result);
        it = pending_.erase(it);
      }
    }
  }

  void handle(const dds::Command& c) {
    {
      std::lock_guard lock(mutex_);
      received_.push_back(c.kind);
    }
    const json p = json::parse(c.params_json);
    const std::string how = p.value("stand_in", "succeed");
    if (how == "silent") return;
    dds::CommandAck a;
    a.command_id = c.command_id;
    a.console_id = c.console_id;
    a.kind = c.kind;
    a.accepted = how != "reject";
    a.reason = a.accepted ? "" : "stand-in rejects " + c.kind;
    a.queue_position = 0;
    a.stamp_ns = dds::now_ns();
    acks_.write(a);
    if (!a.accepted) return;
    dds::CommandResult r;
    r.command_id = c.command_id;
    r.console_id = c.console_id;
    r.kind = c.kind;
    r.outcome = p.value("outcome", how == "fail" ? "failed" : "succeeded");
    r.error = r.outcome == "succeeded" ? "" : "stand-in " + r.outcome;
    r.result_json = p.value("result", json::object()).dump();
    r.started_ns = dds::now_ns();
    const auto delay = std::chrono::milliseconds(p.value("delay_ms", 0));
    pending_.push_back({std::chrono::steady_clock::now() + delay, r});
  }

  dds::Participant participant_;
  dds::Reader<dds::Command> commands_;
  dds::Writer<dds::CommandAck> acks_;
  dds::Writer<dds::CommandResult> results_;
  dds::Writer<dds::Status> status_;
  std::vector<Pending> pending_;  // loop thread only
  std::mutex mutex_;
  std::vector<std::string> received_;
  std::atomic<bool> stop_{false};
  std::thread thread_;
};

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

class SequenceRun : public ::testing::Test {
 protected:
  void SetUp() override {
    server_ = std::make_unique<StandInServer>();
    client_ = std::make_unique<Client>(kDomain, kDdsConfig);
    ASSERT_TRUE(client_->wait_for_server(10s));
  }
  void TearDown() override {
    client_.reset();
    server_.reset();
  }
  std::unique_ptr<StandInServer> server_;
  std::unique_ptr<Client> client_;
};

TEST_F(SequenceRun, StopOnFailureSkipsTheRemainingStepsAndTeardownStillRuns) {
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
  const json stage = {{"viewpoint", "far"},
                      {"capture", "/nowhere/far"},
                      {"result", {{"format", "sta-result/1"}, {"status", "ok"}}},
                      {"truth",
                       {{"error",
                         {{"translation_mm", {0.1, 0.0, 0.0}}, {"translation_norm_mm", 0.1},
                          {"rotation_deg", {0.0, 0.0, 0.02}}, {"rotation_norm_deg", 0.02}}}}}};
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
  EXPECT_NE(error_table_text(r).find("approach       far           ok"), std::string::npos) << error_table_text(r);
}

}  // namespace
}  // namespace sta::console
