// The console tool's own pieces: `send` parameters from the command line, the `--json run`
// summary, and `sta console run` as a process (exit codes, reports) against the in-process
// stand-in server, a bad sequence file and no server at all.
#include "protocol/dds/command_dictionary.hpp"
#include "server/console/client.hpp"
#include "server/console/sequence.hpp"
#include "tests/server/console/stand_in_server.hpp"
#include "tests/server/daemon/process.hpp"
#include "tests/test_support.hpp"

#include <gtest/gtest.h>

#include <fstream>

namespace sta::console {
namespace {

namespace fs = std::filesystem;
using json = nlohmann::json;
using namespace std::chrono_literals;

constexpr uint32_t kDomain = 183;
constexpr uint32_t kNoServerDomain = 184;
constexpr uint32_t kSignalDomain = 204;
constexpr uint32_t kResendDomain = 190;

TEST(ConsoleParams, KeyValuePairsKeepJsonTypes) {
  std::string err;
  const json p = params_from_extras({"--target", "bit_carousel", "--exposure-us", "500", "--hdr", "true", "--viewpoints",
                                     "[\"far\",\"close\"]", "--speed_m_s=0.02", "--label", "\"42\""},
                                    err);
  EXPECT_EQ(err, "");
  EXPECT_EQ(p, json({{"target", "bit_carousel"},
                     {"exposure_us", 500},
                     {"hdr", true},
                     {"viewpoints", {"far", "close"}},
                     {"speed_m_s", 0.02},
                     {"label", "42"}}));
  EXPECT_EQ(params_from_extras({}, err), json::object());
}

TEST(ConsoleParams, BadArgumentsAreNamed) {
  struct Case {
    std::vector<std::string> args;
    std::string error;
  };
  for (const auto& c : std::vector<Case>{{{"far"}, "unexpected argument 'far' (parameters are --key value)"},
                                         {{"--target", "a", "b"}, "unexpected argument 'b'"},
                                         {{"--"}, "unexpected argument '--'"},
                                         {{"--target"}, "parameter --target needs a value"},
                                         {{"--=5"}, "argument '--=5' names no parameter"}}) {
    std::string err;
    params_from_extras(c.args, err);
    EXPECT_NE(err.find(c.error), std::string::npos) << c.args[0] << ": " << err;
  }
}

TEST(ConsoleRunJson, SummaryHasTheVerdictAndEveryStep) {
  SequenceReport r;
  r.name = "seq";
  StepReport ok;
  ok.phase = "setup";
  ok.name = "alive";
  ok.passed = true;
  ok.elapsed_s = 0.5;
  ok.outcome = {{"outcome", "succeeded"}};
  StepReport bad = ok;
  bad.phase = "step";
  bad.name = "broken";
  bad.passed = false;
  bad.message = "outcome failed (expected succeeded); ";
  bad.errors = json::array({{{"viewpoint", "far"}, {"status", "ok"}}});
  r.steps = {ok, bad};
  const json j = report_json(r, "out/report", "out/report/junit.xml");
  EXPECT_EQ(j["sequence"], "seq");
  EXPECT_EQ(j["passed"], false);
  EXPECT_EQ(j["failures"], 1);
  EXPECT_EQ(j["report"], "out/report");
  EXPECT_EQ(j["junit"], "out/report/junit.xml");
  ASSERT_EQ(j["steps"].size(), 2u);
  EXPECT_EQ(j["steps"][0], json({{"phase", "setup"}, {"name", "alive"}, {"passed", true}, {"skipped", false},
                                 {"message", ""}, {"elapsed_s", 0.5}, {"outcome", {{"outcome", "succeeded"}}},
                                 {"errors", json::array()}}));
  EXPECT_EQ(j["steps"][1]["message"], "outcome failed (expected succeeded); ");
  EXPECT_EQ(j["steps"][1]["errors"][0]["viewpoint"], "far");
}

struct ConsoleRun {
  int code;
  std::string out, err;
  json j;  // stdout as JSON (the --json summary)
};

ConsoleRun console_run(const fs::path& dir, uint32_t domain, const std::string& sequence, int wait_server_s = 10) {
  test::Process p({"console", "--json", "--domain", std::to_string(domain), "--dds-config", test::kStandInDdsConfig,
                   "--wait-server", std::to_string(wait_server_s), "run", sequence, "--report", (dir / "report").string()},
                  (dir / "console.out").string(), (dir / "console.err").string());
  ConsoleRun r;
  r.code = p.wait(60s);
  r.out = p.out();
  r.err = p.err();
  r.j = json::parse(r.out, nullptr, false);
  return r;
}

fs::path write_file(const fs::path& dir, const std::string& name, const std::string& text) {
  std::ofstream(dir / name) << text;
  return dir / name;
}

TEST(ConsoleRunTool, PassingAndFailingSequencesGiveTheirExitCodesAndReports) {
  test::StandInServer server(kDomain);
  const fs::path dir = test::scratch_dir("console-run-tool");
  const auto pass = write_file(dir, "pass.yaml", R"(name: passing
description: every step as expected
setup: [{name: alive, command: ping, timeout_s: 10}]
steps:
  - {name: refused, command: move, params: {stand_in: reject}, timeout_s: 10, expect: {outcome: rejected, error_contains: "rejects move"}}
  - {name: state, command: get_status, timeout_s: 10, expect: {status_state: idle}}
)");
  const ConsoleRun ok = console_run(dir, kDomain, pass.string());
  ASSERT_EQ(ok.code, 0) << ok.out << ok.err;
  ASSERT_TRUE(ok.j.is_object()) << ok.out;
  EXPECT_EQ(ok.j["sequence"], "passing");
  EXPECT_EQ(ok.j["passed"], true);
  EXPECT_EQ(ok.j["steps"].size(), 3u);
  EXPECT_EQ(ok.j["junit"], (dir / "report" / "junit.xml").string());
  const std::string junit = test::Process::slurp((dir / "report" / "junit.xml").string());
  EXPECT_NE(junit.find("tests=\"3\" failures=\"0\" skipped=\"0\""), std::string::npos) << junit;
  EXPECT_NE(test::Process::slurp((dir / "report" / "index.html").string()).find("passing: PASSED"), std::string::npos);

  const auto fail = write_file(dir, "fail.yaml", R"(name: failing
stop_on_failure: true
steps:
  # the stand-in accepts and succeeds, against what the step expects: the step fails
  - {name: broken, command: acquire, timeout_s: 10, expect: {outcome: rejected}}
  - {name: never, command: ping}
teardown: [{name: cleanup, command: ping, timeout_s: 10}]
)");
  const ConsoleRun bad = console_run(dir, kDomain, fail.string());
  EXPECT_EQ(bad.code, 1) << bad.out << bad.err;
  ASSERT_TRUE(bad.j.is_object()) << bad.out;
  EXPECT_EQ(bad.j["passed"], false);
  EXPECT_EQ(bad.j["failures"], 2);
  ASSERT_EQ(bad.j["steps"].size(), 3u);
  EXPECT_TRUE(bad.j["steps"][1]["skipped"].get<bool>());
  EXPECT_TRUE(bad.j["steps"][2]["passed"].get<bool>()) << "teardown runs after a failure";
  const std::string junit2 = test::Process::slurp((dir / "report" / "junit.xml").string());
  EXPECT_NE(junit2.find("tests=\"3\" failures=\"1\" skipped=\"1\""), std::string::npos) << junit2;
  EXPECT_EQ(server.received(), (std::vector<std::string>{"ping", "move", "get_status", "acquire", "ping"}));
}

TEST(ConsoleRunTool, ABadSequenceIsAUsageErrorNamingFileAndKey) {
  const fs::path dir = test::scratch_dir("console-run-tool-bad");
  const auto seq = write_file(dir, "bad.yaml", "name: bad\nsteps:\n  - {name: d, command: dance}\n");
  const ConsoleRun r = console_run(dir, kNoServerDomain, seq.string(), 1);
  EXPECT_EQ(r.code, 2) << r.out << r.err;
  EXPECT_NE(r.err.find(seq.string() + ": steps[0].command: unknown command kind 'dance'"), std::string::npos) << r.err;
  EXPECT_FALSE(fs::exists(dir / "report")) << "no report for a sequence that did not load";
  const ConsoleRun missing = console_run(dir, kNoServerDomain, (dir / "absent.yaml").string(), 1);
  EXPECT_EQ(missing.code, 2) << missing.err;
  EXPECT_NE(missing.err.find("absent.yaml"), std::string::npos) << missing.err;
}

// `sta console kinds` needs no server: it prints the dictionary the daemon validates against.
TEST(ConsoleKinds, PrintsTheDictionaryAsJsonMarkdownAndText) {
  const fs::path dir = test::scratch_dir("console-kinds");
  const auto run = [&](const std::vector<std::string>& args) {
    test::Process p(args, (dir / "kinds.out").string(), (dir / "kinds.err").string());
    EXPECT_EQ(p.wait(30s), 0) << p.err();
    return p.out();
  };
  EXPECT_EQ(json::parse(run({"console", "kinds", "--json"})), dds::dictionary_json());
  EXPECT_EQ(json::parse(run({"console", "--json", "kinds"})), dds::dictionary_json());
  EXPECT_EQ(run({"console", "kinds", "--markdown"}), dds::dictionary_markdown());
  EXPECT_EQ(run({"console", "kinds"}), dds::dictionary_text());
  test::Process both({"console", "kinds", "--json", "--markdown"}, (dir / "both.out").string(), (dir / "both.err").string());
  EXPECT_EQ(both.wait(30s), ExitCode::kUsage);
  EXPECT_NE(both.err().find("give --json or --markdown, not both"), std::string::npos) << both.err();
}

TEST(ConsoleRunTool, NoServerIsATimeout) {
  const fs::path dir = test::scratch_dir("console-run-tool-noserver");
  const auto seq = write_file(dir, "ping.yaml", "name: p\nsteps: [{name: p, command: ping}]\n");
  const ConsoleRun r = console_run(dir, kNoServerDomain, seq.string(), 1);
  EXPECT_EQ(r.code, 5) << r.out << r.err;
  EXPECT_NE(r.err.find("no server on DDS domain " + std::to_string(kNoServerDomain) + " within 1 s"), std::string::npos)
      << r.err;
}

// The domain is checked as one integer 0-232, from --domain and STA_DDS_DOMAIN alike: atoi
// took "abc" as 0 and "64x" as 64, and "-1" reached Cyclone as 4294967295.
TEST(ConsoleDomain, OnlyAnIntegerFrom0To232IsADomain) {
  EXPECT_EQ(parse_domain_id("0"), 0u);
  EXPECT_EQ(parse_domain_id("232"), 232u);
  for (const char* bad : {"abc", "64x", "-1", "233", "", " 5", "1e2", "0x10", "99999999999"}) EXPECT_FALSE(parse_domain_id(bad)) << bad;
  const fs::path dir = test::scratch_dir("console-domain");
  for (const std::string bad : {"abc", "64x", "-1", "233"}) {
    SCOPED_TRACE(bad);
    test::Process flag({"console", "--domain", bad, "status"}, (dir / "flag.out").string(), (dir / "flag.err").string());
    EXPECT_EQ(flag.wait(30s), ExitCode::kUsage);
    EXPECT_NE(flag.err().find("'" + bad + "' is not a DDS domain id (an integer 0-232)"), std::string::npos) << flag.err();
    ::setenv("STA_DDS_DOMAIN", bad.c_str(), 1);
    test::Process env({"console", "status"}, (dir / "env.out").string(), (dir / "env.err").string());
    const int code = env.wait(30s);
    ::unsetenv("STA_DDS_DOMAIN");
    EXPECT_EQ(code, ExitCode::kUsage);
    EXPECT_NE(env.err().find("STA_DDS_DOMAIN"), std::string::npos) << env.err();
  }
}

// `send` stops waiting on SIGINT and SIGTERM (only `watch` did): exit 130, the id named so
// that `result ID` can collect the answer later. The stand-in never answers this command.
TEST(ConsoleSend, SigintAndSigtermEndTheWait) {
  test::StandInServer server(kSignalDomain);
  const fs::path dir = test::scratch_dir("console-send-signal");
  for (const int sig : {SIGINT, SIGTERM}) {
    SCOPED_TRACE(sig);
    const size_t before = server.received().size();
    test::Process p({"console", "--domain", std::to_string(kSignalDomain), "--dds-config", test::kStandInDdsConfig, "send",
                     "ping", "--stand_in", "silent", "--timeout", "600"},
                    (dir / "send.out").string(), (dir / "send.err").string());
    ASSERT_TRUE(test::wait_until([&] { return server.received().size() > before; })) << p.err();
    p.signal(sig);
    EXPECT_EQ(p.wait(30s), ExitCode::kInterrupted) << p.out() << p.err();
    EXPECT_NE(p.out().find("interrupted while waiting"), std::string::npos) << p.out();
  }
}

// A console that runs for weeks keeps a bounded record: the send times and answers of the
// newest kTrackedCommands commands it sent, and no more (no server needed: nothing answers).
TEST(ConsoleClient, KeepsTheRecordOfItsNewestCommandsOnly) {
  Client client(kNoServerDomain, test::kStandInDdsConfig);
  std::vector<std::string> ids;
  for (size_t i = 0; i < Client::kTrackedCommands + 10; ++i) ids.push_back(client.send("ping", json::object()));
  for (size_t i = 0; i < 10; ++i) EXPECT_EQ(client.sent_ns(ids[i]), 0) << "command " << i << " should be forgotten";
  for (size_t i = 10; i < ids.size(); ++i) ASSERT_GT(client.sent_ns(ids[i]), 0) << "command " << i << " should be kept";
}

// An id sent again is a new send: the answers to the earlier send (the transient-local history a
// new console hears) are not its answers. They are told apart by the sent_ns the server echoes,
// not by comparing the two hosts' clocks. The stand-in never answers the second send.
TEST(ConsoleClient, AnEarlierSendsAnswersToTheSameIdAreNotTheNewSends) {
  test::StandInServer server(kResendDomain);
  {
    Client first(kResendDomain, test::kStandInDdsConfig);
    ASSERT_TRUE(first.wait_for_server(30s));
    const Outcome o = first.await(first.send("ping", json::object(), "resend:1"), 60s);
    ASSERT_TRUE(o.result) << o.to_json().dump();
    EXPECT_EQ(o.result->outcome, dds::Outcome::succeeded);
  }
  Client again(kResendDomain, test::kStandInDdsConfig);
  ASSERT_TRUE(again.wait_for_server(30s));
  again.send("ping", {{"stand_in", "silent"}}, "resend:1");
  // One writer's samples arrive in its order: once this later command's answers are here, so is
  // the history with the first send's answers.
  const Outcome later = again.await(again.send("ping", json::object()), 60s);
  ASSERT_TRUE(later.result) << later.to_json().dump();
  const Outcome resent = again.poll("resend:1", std::chrono::steady_clock::now());
  EXPECT_FALSE(resent.ack) << "the first send's ack taken for the second's: " << resent.to_json().dump();
  EXPECT_FALSE(resent.result) << "the first send's result taken for the second's: " << resent.to_json().dump();
}

}  // namespace
}  // namespace sta::console
