// kill -9 of the real server during an acquisition, during the archive write and in the
// middle of a sequence: after the restart the state is recovered, `sta archive verify` proves
// every capture whole and indexed, and the console that was waiting gets a clear "lost with
// the server" (never silence); the lost command is answered so, and never run again.
#include "protocol/dds/messages.hpp"
#include "tests/server/daemon/egsed_server.hpp"

#include <chrono>
#include <regex>

namespace sta::test {
namespace {

std::vector<fs::path> temporary_folders(const fs::path& archive) {
  std::vector<fs::path> out;
  for (const auto& e : fs::directory_iterator(archive))
    if (e.is_directory() && e.path().filename().string().rfind(".tmp-", 0) == 0) out.push_back(e.path());
  return out;
}

// The state letter of /proc/PID/stat ('T': stopped by a signal).
char process_state(pid_t pid) {
  const std::string stat = Process::slurp("/proc/" + std::to_string(pid) + "/stat");
  const auto close = stat.rfind(')');
  return close == std::string::npos || close + 2 >= stat.size() ? '?' : stat[close + 2];
}

// After the restart: the archive proves whole, the lost command is answered "lost with the
// server" and sending its id again runs nothing.
void expect_recovered(const Server& s, const std::string& lost_id, int captures) {
  const auto verify = archive_verify(s.archive, s.dir);
  EXPECT_EQ(verify.code, 0) << verify.out << verify.err;
  EXPECT_EQ(verify.report.value("captures", -1), captures) << verify.out;
  const auto lost = console(s, {"result", lost_id});
  EXPECT_EQ(lost.code, 1) << lost.out << lost.err;
  EXPECT_NE(lost.j.value("error", "").find("lost with the server"), std::string::npos) << lost.j.dump();
  const auto again = console(s, {"send", "acquire_hdr", "--id", lost_id});
  EXPECT_EQ(again.code, 1) << again.out;
  EXPECT_TRUE(again.j.value("duplicate", false)) << again.j.dump();
  EXPECT_EQ(count_captures(s.archive), captures);
}

// The console that waited on the killed server: "lost", exit 7, within a few heartbeats.
double expect_console_told_lost(Process& c, Clock::time_point killed) {
  EXPECT_EQ(c.wait(120s), 7) << c.out() << c.err();
  const double after = seconds_since(killed);
  const auto j = json::parse(c.out(), nullptr, false);
  EXPECT_TRUE(j.is_object()) << c.out();
  EXPECT_EQ(j.is_object() ? j.value("outcome", "") : "", "lost") << c.out();
  return after;
}

TEST(ServerFaults, KillNineDuringAnAcquisitionIsRecoveredAndTheWaitingConsoleToldLost) {
  Server s("kill-acquire", 211);
  s.start();
  ASSERT_EQ(console(s, {"send", "acquire", "--exposure_us", "500"}).code, 0) << s.log();
  Watcher watch(s, "ka-watch");
  Process c({"console", "--json", "--domain", std::to_string(s.domain), "send", "acquire_hdr", "--id", "ka:1", "--timeout", "600"},
            (s.dir / "ka.out").string(), (s.dir / "ka.err").string());
  // Killed as soon as the acquisition shows progress: the auto-exposure search and the
  // bracket take it far longer than the look.
  ASSERT_TRUE(watch.wait_progress("ka:1")) << watch.proc.out() << s.log();
  const bool writing = !temporary_folders(s.archive).empty();
  s.proc->signal(SIGKILL);
  const auto killed = Clock::now();
  s.proc->wait(5s);
  ASSERT_EQ(s.log().find("command ka:1 (acquire_hdr) succeeded"), std::string::npos) << "killed too late" << s.log();
  const double lost_s = expect_console_told_lost(c, killed);
  s.start();
  ASSERT_EQ(console(s, {"send", "ping"}).code, 0) << s.log();
  expect_recovered(s, "ka:1", 1);
  std::printf("FIGURE kill -9 during acquisition (%s): waiting console told \"lost\" %.1f s after the kill (heartbeat 1 s); "
              "after restart verify exit 0, the command answered lost and not run again\n",
              writing ? "its capture being written" : "frames being taken", lost_s);
  RecordProperty("lost_after_ms", static_cast<int>(lost_s * 1e3));
}

// Deterministic: the archive writer stops the server (SIGSTOP, the fault hook) with the
// bracket's frames on disk and its manifest not yet, and the kill lands there.
TEST(ServerFaults, KillNineDuringTheArchiveWriteLeavesNoHalfCaptureAfterRestart) {
  Server s("kill-write", 212);
  s.start({"--fault", "stop-in-archive-write:1"});
  Process c({"console", "--json", "--domain", std::to_string(s.domain), "send", "acquire_hdr", "--id", "kw:1", "--timeout", "600"},
            (s.dir / "kw.out").string(), (s.dir / "kw.err").string());
  ASSERT_TRUE(wait_until([&] { return process_state(s.proc->pid()) == 'T'; }, 120s, 10ms)) << s.log();
  const auto tmp = temporary_folders(s.archive);
  ASSERT_EQ(tmp.size(), 1u);
  int frames = 0;
  uintmax_t bytes = 0;
  for (const auto& e : fs::directory_iterator(tmp[0])) {
    frames += e.path().filename().string().rfind("v0_f", 0) == 0;
    bytes += fs::file_size(e.path());
  }
  EXPECT_GE(frames, 1);
  EXPECT_FALSE(fs::exists(tmp[0] / "capture.json"));
  s.proc->signal(SIGKILL);
  const auto killed = Clock::now();
  s.proc->wait(5s);
  // The checker sees the interrupted capture for what it is.
  const auto before = archive_verify(s.archive, s.dir);
  EXPECT_EQ(before.code, 1) << before.out;
  EXPECT_NE(before.out.find("temporary folder of an interrupted capture"), std::string::npos) << before.out;
  const double lost_s = expect_console_told_lost(c, killed);
  s.start();
  ASSERT_EQ(console(s, {"send", "ping"}).code, 0) << s.log();
  EXPECT_NE(s.log().find("removed"), std::string::npos) << s.log();
  EXPECT_TRUE(temporary_folders(s.archive).empty());
  expect_recovered(s, "kw:1", 0);
  // Archiving works again after the restart.
  ASSERT_EQ(console(s, {"send", "acquire", "--exposure_us", "500"}).code, 0);
  EXPECT_EQ(archive_verify(s.archive, s.dir).code, 0);
  std::printf("FIGURE kill -9 during the archive write: %d frame file(s), %ju bytes, no manifest on disk: verify exit 1 "
              "before the restart, 0 after (removed); console told \"lost\" %.1f s after the kill (it had heard no "
              "heartbeat since the writer stopped)\n",
              frames, bytes, lost_s);
  RecordProperty("interrupted_bytes", static_cast<int>(bytes));
}

// A sequence killed under the console running it: the steps done are archived whole, the step
// in flight is reported lost, and nothing runs twice after the restart. The fault hook stops
// the server in its third capture write (the bracket), so the kill lands mid-step every time:
// at scale 0.25 a bracket takes about 50 ms, too short to hit by watching the log.
TEST(ServerFaults, KillNineInTheMiddleOfASequence) {
  Server s("kill-sequence", 213);
  s.start({"--fault", "stop-in-archive-write:3"});
  const fs::path sequence = s.dir / "sequence.yaml";
  std::ofstream(sequence) << "name: kill_mid_sequence\nstop_on_failure: true\nsetup:\n  - {name: alive, command: ping, timeout_s: 30}\n"
                             "steps:\n"
                             "  - {name: a1, command: acquire, params: {exposure_us: 300}, timeout_s: 300}\n"
                             "  - {name: a2, command: acquire, params: {exposure_us: 600}, timeout_s: 300}\n"
                             "  - {name: bracket, command: acquire_hdr, timeout_s: 600}\n"
                             "  - {name: a3, command: acquire, params: {exposure_us: 1200}, timeout_s: 300}\n";
  Process run({"console", "--json", "--domain", std::to_string(s.domain), "--wait-server", "60", "run", sequence.string(),
               "--report", (s.dir / "report").string()},
              (s.dir / "run.out").string(), (s.dir / "run.err").string());
  ASSERT_TRUE(wait_until([&] { return process_state(s.proc->pid()) == 'T'; }, 120s, 10ms)) << s.log();
  // The log line names the sender's role after its id ("from X (development): ...").
  const std::regex bracket("command (\\S+) from [^:]*: acquire_hdr");
  std::smatch m;
  const std::string log = s.log();
  ASSERT_TRUE(std::regex_search(log, m, bracket)) << log;
  const std::string in_flight = m[1].str();
  s.proc->signal(SIGKILL);
  const auto killed = Clock::now();
  s.proc->wait(5s);
  ASSERT_EQ(s.log().find("command " + in_flight + " (acquire_hdr) succeeded"), std::string::npos) << "killed too late";
  EXPECT_NE(run.wait(120s), 0) << run.out();
  const double lost_s = seconds_since(killed);
  EXPECT_NE(run.out().find("lost with the server"), std::string::npos) << run.out() << run.err();
  s.start();
  ASSERT_EQ(console(s, {"send", "ping"}).code, 0) << s.log();
  expect_recovered(s, in_flight, 2);  // a1 and a2, whole; the bracket lost
  std::printf("FIGURE kill -9 mid-sequence: 2 steps archived whole, the third (%s) reported lost %.1f s after the kill, "
              "the run stopped there (stop_on_failure); after restart verify exit 0, the lost id not run again\n",
              in_flight.c_str(), lost_s);
}

// A server that joins late gets the commands still in a console's Command history
// (transient-local, lifespan dds::kCommandLifespan): one written just before it started runs,
// one older than the lifespan (here a console whose clock says it was written 45 s ago: the
// writer's own lifespan does not drop it) is refused as expired and never runs; the same writes
// delivered again (the server restarted while the console still holds them) run nothing again.
TEST(ServerFaults, ALateJoiningServerRunsTheFreshCommandsOfTheHistoryAndRefusesTheExpired) {
  Server s("late-joiner", 217);
  dds::Participant console_side(static_cast<uint32_t>(s.domain), std::string(STA_SOURCE_DIR) + "/config/dds/loopback.xml");
  dds::Writer<dds::Command> commands(console_side);
  const int64_t now = dds::now_ns();
  auto command = [&](const std::string& id, const std::string& kind, const std::string& params, int64_t sent_ns) {
    dds::Command c;
    c.command_id = id;
    c.console_id = "test-console";
    c.kind = kind;
    c.params_json = params;
    c.sent_ns = sent_ns;
    c.server_id = "egsed-late-joiner";
    return c;
  };
  commands.write(command("late:stale", "acquire", R"({"exposure_us": 500})", now - 45'000'000'000LL));
  commands.write(command("late:fresh", "acquire", R"({"exposure_us": 600})", now));
  s.start();  // after the writes: a late joiner
  const auto stale = console(s, {"result", "late:stale"});
  EXPECT_EQ(stale.code, 3) << stale.out << stale.err << s.log();
  EXPECT_EQ(stale.j.value("error", "").rfind("expired: written 4", 0), 0u) << stale.j.dump();
  EXPECT_NE(stale.j.value("error", "").find("past the 30 s a command may wait"), std::string::npos) << stale.j.dump();
  const auto fresh = console(s, {"result", "late:fresh"});
  EXPECT_EQ(fresh.code, 0) << fresh.out << fresh.err << s.log();
  EXPECT_EQ(count_captures(s.archive), 1);
  // Restarted while the writer still holds both: the history comes again, nothing runs again.
  s.proc->signal(SIGTERM);
  ASSERT_EQ(s.proc->wait(30s), 0) << s.log();
  s.start();
  ASSERT_TRUE(wait_until([&] {
    const std::string log = s.log();
    return log.find("command late:fresh from test-console: the same write delivered again") != std::string::npos &&
           log.find("command late:stale from test-console: the same write delivered again") != std::string::npos;
  })) << s.log();
  EXPECT_EQ(console(s, {"result", "late:fresh"}).code, 0);
  EXPECT_EQ(count_captures(s.archive), 1);
  const json st = console(s, {"status"}).j;
  EXPECT_EQ(st.value("commands_executed", -1), 0) << st.dump();  // this run executed nothing
  std::printf("FIGURE late-joining server: the Command history delivered 2 writes; the one written 45 s before (lifespan "
              "%lld s) refused `%s`, the fresh one run; after a restart both delivered again and ignored (0 run)\n",
              static_cast<long long>(dds::kCommandLifespan.count()), stale.j.value("error", "").substr(0, 40).c_str());
}

}  // namespace
}  // namespace sta::test
