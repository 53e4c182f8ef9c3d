// Soak: hours of bench work compressed: thousands of commands from four consoles (pings,
// status, exposure changes, refused bad input, a few hundred archived captures, localizations)
// against one sta-egsed, with the server's resident memory, open file descriptors and threads
// read from /proc at every tenth of the run. After a warm-up tenth (allocator pools, DDS
// buffers, the flat-field PNG cache) they must stay flat: within a tolerance far below what a
// leak per command or per capture would add over the run. STA_SOAK_COMMANDS sets the length
// (default 2000; the benchmark variant: 20000 or more), STA_SOAK_LOCALIZE_EVERY the period of
// a console's localizations (default 100; 10 fills the Localization writer's keep-last 256
// history within 2600 commands, so that the live heap's plateau is reached early).
#include "tests/server/daemon/egsed_server.hpp"
#include "tests/server/daemon/load_support.hpp"
#include "tests/support/wait.hpp"

#include <gtest/gtest.h>

#include <cstdio>
#include <algorithm>
#include <cstdlib>

namespace sta::test {
namespace {

using namespace std::chrono_literals;

int soak_commands() {
  const char* e = std::getenv("STA_SOAK_COMMANDS");
  const int n = e ? std::atoi(e) : 2000;
  return n >= 100 ? n : 2000;
}

int localize_every() {
  const char* e = std::getenv("STA_SOAK_LOCALIZE_EVERY");
  const int n = e ? std::atoi(e) : 100;
  return n >= 2 ? n : 100;
}

// Per 20 commands of a console: 10 ping, 2 get_status, 2 set_exposure, 3 acquire (archived),
// 1 refused set_exposure (out of range), 2 ping; every 100th a localization (archived).
Step soak_step(int c, int k) {
  static const int every = localize_every();
  if (k % every == every / 2) return {"localize", {{"target", "bit_carousel"}}};
  switch ((k + c) % 20) {
    case 9: case 10: return {"get_status"};
    case 11: case 12: return {"set_exposure", {{"exposure_us", 1000 + 100 * ((k + c) % 13)}}};
    case 13: case 14: case 15: return {"acquire", {{"exposure_us", 1500}}};
    case 16: return {"set_exposure", {{"exposure_us", 5}}};  // below the camera's range: refused
    default: return {"ping"};
  }
}

TEST(EgsedSoak, ThousandsOfCommandsAndHundredsOfCapturesLeaveMemoryFdsAndThreadsFlat) {
  constexpr int kConsoles = 4;
  const int total = soak_commands(), steps = total / kConsoles;
  Server s("soak", 228);
  s.set_key("queue_depth", "32");
  s.start();
  const int pid = s.proc->pid();

  // Samples at every tenth of the commands answered (the first after the warm-up tenth).
  std::atomic<int> done{0};
  std::atomic<bool> finished{false};
  std::vector<std::pair<int, ProcUsage>> samples;
  std::thread sampler([&] {
    for (int next = 1; next <= 10; ++next) {
      const int at = next * kConsoles * steps / 10;
      wait_until([&] { return done.load() >= at || finished.load(); }, 600s, 5ms);
      if (done.load() < at) break;  // the consoles stopped short (a failure the test reports)
      samples.emplace_back(done.load(), proc_usage(pid));
    }
  });
  const std::string load_before = Process::slurp("/proc/loadavg");
  const auto t0 = std::chrono::steady_clock::now();
  std::vector<Sent> sent;
  try {
    sent = run_consoles(static_cast<uint32_t>(s.domain), kConsoles, steps, soak_step, 300s, &done);
  } catch (...) {
    finished = true;
    sampler.join();
    throw;
  }
  finished = true;
  sampler.join();
  const double wall_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  ASSERT_TRUE(s.proc->running()) << s.log();
  const ProcUsage after = proc_usage(pid);

  int captures = 0, refused = 0;
  for (const auto& x : sent) {
    const bool bad = x.kind == "set_exposure" && x.error.find("exposure_us: 5 is out of range") != std::string::npos;
    refused += bad;
    if (bad) continue;
    captures += x.kind == "acquire" || x.kind == "localize";
    EXPECT_TRUE(x.accepted && x.outcome == "succeeded" && !x.timed_out && !x.lost)
        << x.id << " (" << x.kind << "): " << x.outcome << " " << x.error;
  }
  ASSERT_EQ(sent.size(), static_cast<size_t>(kConsoles * steps));
  int planned_refusals = 0;
  for (int c = 0; c < kConsoles; ++c)
    for (int k = 0; k < steps; ++k) planned_refusals += soak_step(c, k).params.value("exposure_us", 0) == 5;
  EXPECT_EQ(refused, planned_refusals);
  ASSERT_EQ(samples.size(), 10u);

  std::string table = "| commands answered | RSS [MiB] | open fds | threads |\n|---|---|---|---|\n";
  for (const auto& [n, u] : samples)
    table += fmt::format("| {} | {:.1f} | {} | {} |\n", n, static_cast<double>(u.rss_kb) / 1024, u.fds, u.threads);
  table += fmt::format("| after (consoles gone) | {:.1f} | {} | {} |\n", static_cast<double>(after.rss_kb) / 1024, after.fds,
                       after.threads);
  std::printf("soak: %d commands (%d archived captures, %d refused) from %d consoles in %.1f s; loadavg before %s"
              "sta-egsed's resident memory, file descriptors and threads (/proc/%d):\n%sloadavg after %s",
              kConsoles * steps, captures, refused, kConsoles, wall_s, load_before.c_str(), pid, table.c_str(),
              Process::slurp("/proc/loadavg").c_str());
  RecordProperty("usage", table);

  // Flat: from the warm-up tenth to the end. A capture's frame alone is 0.6 MiB at this
  // scale, so a leak per capture would add about 180 MiB over 300 captures, and a leaked
  // descriptor or thread per capture hundreds; the tolerances are far below that and above
  // the sampling jitter (a capture's PNG files and encoder threads open at the moment of a
  // sample).
  const ProcUsage& start = samples.front().second;
  const ProcUsage& end = samples.back().second;
  ASSERT_GT(start.rss_kb, 0);
  EXPECT_LE(end.rss_kb - start.rss_kb, 32 * 1024 + start.rss_kb / 10) << table;
  // Once the command records' window (1024, Daemon::kCommandRecordWindow) is full, nothing
  // per command is kept any more: from there on the memory must stay flat within 8 MiB
  // (measured: +0.3 MiB over the last 600 of 2000 commands).
  const auto steady = std::find_if(samples.begin(), samples.end(), [](const auto& x) { return x.first >= 1280; });
  if (steady != samples.end() && steady != samples.end() - 1) {
    const double per_1000 = static_cast<double>(end.rss_kb - steady->second.rss_kb) / 1024 * 1000 /
                            static_cast<double>(samples.back().first - steady->first);
    std::printf("RSS after the records window filled (from %d commands): %+.2f MiB per 1000 commands\n", steady->first, per_1000);
    EXPECT_LE(end.rss_kb - steady->second.rss_kb, 8 * 1024) << table;
  }
  EXPECT_LE(end.fds - start.fds, 8) << table;
  EXPECT_LE(after.fds - start.fds, 8) << table;
  EXPECT_LE(end.threads - start.threads, 8) << table;
  EXPECT_LE(after.threads - start.threads, 8) << table;
  if (!HasFailure()) std::filesystem::remove_all(s.archive);  // hundreds of captures: free the disk
}

}  // namespace
}  // namespace sta::test
