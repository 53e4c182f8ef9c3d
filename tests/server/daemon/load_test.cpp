// Load: 20 consoles x 100 commands at once against one sta-egsed on the simulated camera and
// arm, cheap kinds (ping, get_status: answered by the intake thread) mixed with queued ones
// (set_exposure, acquire, localize: one at a time on the worker). Every command must be
// answered exactly once (one ack, one result, by id, counted by an independent participant
// that keeps every answer), none lost, none rejected (the queue is deeper than the consoles);
// the latency percentiles per kind are the figure (docs/reliability.md, "Load and soak").
#include "tests/server/daemon/egsed_server.hpp"
#include "tests/server/daemon/load_support.hpp"
#include "tests/support/wait.hpp"

#include <gtest/gtest.h>

#include <cstdio>

namespace sta::test {
namespace {

using namespace std::chrono_literals;

std::string loadavg() { return Process::slurp("/proc/loadavg"); }

size_t index_lines(const std::filesystem::path& archive) {
  std::ifstream in(archive / "index.jsonl");
  std::string line;
  size_t n = 0;
  while (std::getline(in, line)) n += !line.empty();
  return n;
}

// The k-th command of console c: per 20, 12 ping, 3 get_status, 3 set_exposure, 2 acquire;
// one localize per console (the 50th). Shifted by the console's index so that the kinds of
// different consoles interleave instead of arriving in lockstep.
Step mixed_step(int c, int k) {
  if (k == 49) return {"localize", {{"target", "bit_carousel"}}};
  switch ((k + c) % 20) {
    case 3: case 10: case 16: return {"get_status"};
    case 5: case 12: case 18: return {"set_exposure", {{"exposure_us", 1000 + 100 * ((k + c) % 17)}}};
    case 7: case 14: return {"acquire", {{"exposure_us", 1500}}};
    default: return {"ping"};
  }
}

TEST(EgsedLoad, TwentyConsolesTimesAHundredCommandsAreEachAnsweredExactlyOnce) {
  constexpr int kConsoles = 20, kSteps = 100;
  Server s("load", 227);
  s.set_key("queue_depth", "32");  // more than the consoles: a queued kind is never refused as busy
  s.start();
  AnswerTally tally(static_cast<uint32_t>(s.domain));
  const std::string load_before = loadavg();
  const auto t0 = std::chrono::steady_clock::now();
  const std::vector<Sent> sent = run_consoles(static_cast<uint32_t>(s.domain), kConsoles, kSteps, mixed_step, 300s);
  const double wall_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  ASSERT_EQ(sent.size(), static_cast<size_t>(kConsoles * kSteps)) << s.log();

  std::set<std::string> ids;
  std::map<std::string, int> kinds;
  for (const auto& x : sent) {
    ids.insert(x.id);
    ++kinds[x.kind];
    EXPECT_TRUE(x.accepted && x.outcome == "succeeded" && !x.timed_out && !x.lost)
        << x.id << " (" << x.kind << "): " << x.outcome << " " << x.error << (x.timed_out ? " timed out" : "");
  }
  ASSERT_EQ(ids.size(), sent.size()) << "command ids must be unique";

  // Every answer the server published reached the tally: two per command...
  ASSERT_TRUE(wait_until([&] { return tally.answers_for(ids) >= 2 * ids.size(); }, 60s))
      << tally.answers_for(ids) << " answers of " << 2 * ids.size();
  // ...and no more arrive (an absence: a second answer would come within milliseconds).
  observe_for(2s);
  const auto counts = tally.counts();
  EXPECT_EQ(counts.size(), ids.size()) << "answers under ids no console sent";
  int wrong = 0;
  for (const auto& id : ids) {
    const auto it = counts.find(id);
    const bool once = it != counts.end() && it->second.acks == 1 && it->second.results == 1 && it->second.duplicates == 0;
    if (!once && ++wrong <= 10)
      ADD_FAILURE() << id << ": " << (it == counts.end() ? "no answer" : fmt::format("{} ack(s), {} result(s), {} duplicate(s)",
                                                                                    it->second.acks, it->second.results,
                                                                                    it->second.duplicates));
  }
  EXPECT_EQ(wrong, 0);

  // The queued kinds ran once each: the server's own count and the archive agree.
  const size_t queued = static_cast<size_t>(kinds["set_exposure"] + kinds["acquire"] + kinds["localize"]);
  console::Client probe(static_cast<uint32_t>(s.domain), loopback_dds_config());
  uint64_t executed = 0;
  EXPECT_TRUE(wait_until([&] {
    const auto st = probe.latest_status(5s);
    executed = st ? st->commands_executed : 0;
    return executed == queued;
  })) << executed << " executed, " << queued << " queued commands sent";
  EXPECT_EQ(index_lines(s.archive), static_cast<size_t>(kinds["acquire"] + kinds["localize"]));
  EXPECT_TRUE(s.proc->running());

  const std::string table = latency_table(sent);
  std::printf("load: %d consoles x %d commands (%d ping, %d get_status, %d set_exposure, %d acquire, %d localize) in %.1f s, "
              "every one answered exactly once; loadavg before %s",
              kConsoles, kSteps, kinds["ping"], kinds["get_status"], kinds["set_exposure"], kinds["acquire"], kinds["localize"],
              wall_s, load_before.c_str());
  std::printf("latency from send to receipt at the console, per kind:\n%sloadavg after %s", table.c_str(), loadavg().c_str());
  RecordProperty("latency_ms", table);
  RecordProperty("wall_s", fmt::format("{:.1f}", wall_s));
}

}  // namespace
}  // namespace sta::test
