// The daemon's command records (server/daemon/command_records.hpp): a bounded window that
// still answers every duplicate id it must, and never forgets a command in flight.
#include "server/daemon/command_records.hpp"
#include "tests/test_support.hpp"

#include <gtest/gtest.h>

#include <fstream>
#include <string>

namespace sta::daemon {
namespace {

dds::CommandAck ack(const std::string& id, bool accepted) {
  dds::CommandAck a;
  a.command_id = id;
  a.kind = "localize";
  a.accepted = accepted;
  return a;
}

dds::CommandResult result(const std::string& id) {
  dds::CommandResult r;
  r.command_id = id;
  r.kind = "localize";
  r.outcome = dds::Outcome::succeeded;
  return r;
}

// A command accepted and answered, as the daemon records it.
void answered(CommandRecords& r, const std::string& id) {
  r.add(ack(id, true));
  r.set_result(result(id));
}

TEST(CommandRecords, KeepsTheNewestWindowOfFinishedCommands) {
  CommandRecords r(3);
  for (int i = 0; i < 10; ++i) answered(r, "c" + std::to_string(i));
  EXPECT_EQ(r.size(), 3u);
  for (int i = 0; i < 7; ++i) EXPECT_EQ(r.find("c" + std::to_string(i)), nullptr) << i;
  for (int i = 7; i < 10; ++i) {
    const auto* rec = r.find("c" + std::to_string(i));
    ASSERT_NE(rec, nullptr) << i;
    ASSERT_TRUE(rec->result.has_value());
    EXPECT_EQ(rec->result->command_id, "c" + std::to_string(i));
  }
}

TEST(CommandRecords, RejectionsCountAsFinished) {
  CommandRecords r(2);
  r.add(ack("bad1", false));
  r.add(ack("bad2", false));
  r.add(ack("bad3", false));
  EXPECT_EQ(r.size(), 2u);
  EXPECT_EQ(r.find("bad1"), nullptr);
  ASSERT_NE(r.find("bad3"), nullptr);
  EXPECT_FALSE(r.find("bad3")->ack.accepted);
}

TEST(CommandRecords, ACommandInFlightIsNeverForgotten) {
  // A long approach, then far more pings than the window holds while it runs: its record
  // must survive, or a console retrying its id would run it a second time.
  CommandRecords r(4);
  r.add(ack("approach", true));
  for (int i = 0; i < 100; ++i) answered(r, "ping" + std::to_string(i));
  const auto* rec = r.find("approach");
  ASSERT_NE(rec, nullptr);
  EXPECT_FALSE(rec->finished());
  EXPECT_EQ(r.size(), 4u);  // the approach and the 3 newest pings
  EXPECT_NE(r.find("ping99"), nullptr);
  EXPECT_EQ(r.find("ping96"), nullptr);
  // Once answered it ages like any other.
  r.set_result(result("approach"));
  ASSERT_TRUE(r.find("approach")->result.has_value());
  for (int i = 0; i < 4; ++i) answered(r, "later" + std::to_string(i));
  EXPECT_EQ(r.find("approach"), nullptr);
  EXPECT_EQ(r.size(), 4u);
}

TEST(CommandRecords, AWindowFullOfCommandsInFlightGrowsRatherThanForget) {
  CommandRecords r(2);
  for (int i = 0; i < 5; ++i) r.add(ack("q" + std::to_string(i), true));
  EXPECT_EQ(r.size(), 5u);
  for (int i = 0; i < 5; ++i) EXPECT_NE(r.find("q" + std::to_string(i)), nullptr) << i;
  for (int i = 0; i < 5; ++i) r.set_result(result("q" + std::to_string(i)));
  EXPECT_EQ(r.size(), 2u);
  EXPECT_NE(r.find("q4"), nullptr);
  EXPECT_NE(r.find("q3"), nullptr);
}

TEST(CommandRecords, AnEmptyWindowIsRefused) { EXPECT_THROW(CommandRecords(0), std::invalid_argument); }

// Persisted with the archive: a restart (kill -9 included: every line is fsynced before the
// answer goes out) knows every id of the window again, and a command that was in flight is
// answered "lost with the server", never run again.
TEST(CommandRecords, PersistedRecordsSurviveARestartAndInFlightOnesAreLost) {
  const auto file = sta::test::scratch_dir("command-records-persist") / "commands.jsonl";
  {
    CommandRecords r(8, file);
    answered(r, "done");
    r.add(ack("refused", false));
    r.add(ack("running", true));  // the server dies here
  }
  std::ofstream(file, std::ios::app) << "{\"ack\": {\"command_id\": 5}}\n{\"resu";  // a bad line and a torn one
  CommandRecords again(8, file);
  ASSERT_NE(again.find("done"), nullptr);
  EXPECT_TRUE(again.find("done")->result.has_value());
  EXPECT_EQ(again.find("done")->result->outcome, dds::Outcome::succeeded);
  ASSERT_NE(again.find("refused"), nullptr);
  EXPECT_FALSE(again.find("refused")->ack.accepted);
  ASSERT_NE(again.find("running"), nullptr);
  ASSERT_TRUE(again.find("running")->result.has_value());
  EXPECT_EQ(again.find("running")->result->outcome, dds::Outcome::failed);
  EXPECT_NE(again.find("running")->result->error.find("lost with the server"), std::string::npos);
  EXPECT_EQ(again.loaded().lost, std::vector<std::string>{"running"});
  ASSERT_EQ(again.loaded().skipped.size(), 2u);
  EXPECT_NE(again.loaded().skipped[0].find("commands.jsonl line 5"), std::string::npos) << again.loaded().skipped[0];
  // The skipped lines are kept beside the file; the lost answer is persisted (a second restart
  // does not lose it again).
  EXPECT_TRUE(std::filesystem::exists(file.parent_path() / "commands.quarantine.jsonl"));
  CommandRecords third(8, file);
  EXPECT_TRUE(third.loaded().lost.empty());
  // Quarantined once: the file no longer holds the bad lines, so the restart skips none.
  EXPECT_TRUE(third.loaded().skipped.empty());
  std::ifstream q(file.parent_path() / "commands.quarantine.jsonl");
  size_t quarantined = 0;
  for (std::string line; std::getline(q, line);) ++quarantined;
  EXPECT_EQ(quarantined, 2u);
  EXPECT_NE(third.find("running")->result->error.find("lost with the server"), std::string::npos);
  const auto newest = third.newest(2);
  ASSERT_EQ(newest.size(), 2u);
  EXPECT_EQ(newest.back().ack.command_id, "running");
}

// The echoed Command.sent_ns (what a console tells its send's answers by) survives a restart:
// in the ack, in the result, in the "lost" answer made at the restart, and in a result line of
// a file written before results carried it (taken from its ack line).
TEST(CommandRecords, TheEchoedSentStampSurvivesARestart) {
  const auto file = sta::test::scratch_dir("command-records-sent-ns") / "commands.jsonl";
  {
    CommandRecords r(8, file);
    auto a = ack("done", true);
    a.command_sent_ns = 111;
    r.add(a);
    auto res = result("done");
    res.command_sent_ns = 111;
    r.set_result(res);
    a = ack("running", true);
    a.command_sent_ns = 222;
    r.add(a);  // the server dies here
  }
  std::ofstream(file, std::ios::app)
      << R"({"ack": {"command_id": "old", "console_id": "c", "kind": "ping", "accepted": true, "reason": "", "queue_position": 0, "stamp_ns": 5}, "command_sent_ns": 333})"
      << "\n"
      << R"({"result": {"command_id": "old", "console_id": "c", "kind": "ping", "outcome": "succeeded", "error": "", "result_json": "{}", "archive_path": "", "started_ns": 5, "finished_ns": 6}})"
      << "\n";
  const CommandRecords again(8, file);
  ASSERT_TRUE(again.loaded().skipped.empty()) << again.loaded().skipped.front();
  for (const auto& [id, sent] : {std::pair<std::string, int64_t>{"done", 111}, {"running", 222}, {"old", 333}}) {
    const CommandRecord* rec = again.find(id);
    ASSERT_NE(rec, nullptr) << id;
    EXPECT_EQ(rec->ack.command_sent_ns, sent) << id;
    ASSERT_TRUE(rec->result.has_value()) << id;
    EXPECT_EQ(rec->result->command_sent_ns, sent) << id;
  }
}

// The file stays bounded: it is rewritten with the window's records as it grows.
TEST(CommandRecords, ThePersistedFileIsBounded) {
  const auto file = sta::test::scratch_dir("command-records-bounded") / "commands.jsonl";
  {
    CommandRecords r(4, file);
    for (int i = 0; i < 200; ++i) answered(r, "c" + std::to_string(i));
  }
  std::ifstream in(file);
  size_t lines = 0;
  for (std::string line; std::getline(in, line);) ++lines;
  EXPECT_LE(lines, 4u * 4 + 64 + 1);  // 2 lines a record; rewritten past 4 x window + 64
  CommandRecords again(4, file);
  EXPECT_NE(again.find("c199"), nullptr);
  EXPECT_EQ(again.find("c0"), nullptr);
  EXPECT_EQ(again.size(), 4u);
}

}  // namespace
}  // namespace sta::daemon
