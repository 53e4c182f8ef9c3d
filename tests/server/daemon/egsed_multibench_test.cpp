// Several benches on one DDS domain, across hosts: two sta-egsed (bench-1, bench-2) and the
// consoles each in its own network namespace, every namespace joined to a bridge (the bench
// switch) by a veth pair, 10.99.0.0/24 private addressing, Cyclone bound to the veth with
// unicast peers. The test makes the namespaces and removes them; it needs root (namespaces,
// veth) and skips otherwise. docs/reliability.md, fault matrix; docs/protocol.md, server_id.
#include "tests/server/daemon/egsed_server.hpp"
#include "tests/support/wait.hpp"

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <unistd.h>

#include <cstdlib>
#include <future>
#include <regex>

namespace sta::test {
namespace {

namespace fs = std::filesystem;
using json = nlohmann::json;

int sh(const std::string& cmd) { return std::system((cmd + " >/dev/null 2>&1").c_str()); }

// The switch namespace with its bridge, and one namespace per host with a veth into it.
class Lan {
 public:
  explicit Lan(const std::vector<std::string>& hosts) : prefix_("sta15-" + std::to_string(::getpid()) + "-") {
    ok_ = sh("ip netns add " + ns("sw")) == 0 && sh("ip -n " + ns("sw") + " link add name br0 type bridge") == 0 &&
          sh("ip -n " + ns("sw") + " link set br0 up") == 0;
    for (size_t i = 0; ok_ && i < hosts.size(); ++i) {
      const std::string h = ns(hosts[i]), port = "p-" + hosts[i], addr = address(i);
      ok_ = sh("ip netns add " + h) == 0 &&
            sh("ip -n " + ns("sw") + " link add name " + port + " type veth peer name sta0 netns " + h) == 0 &&
            sh("ip -n " + ns("sw") + " link set " + port + " master br0 up") == 0 &&
            sh("ip -n " + h + " addr add " + addr + "/24 dev sta0") == 0 && sh("ip -n " + h + " link set sta0 up") == 0 &&
            sh("ip -n " + h + " link set lo up") == 0;
      hosts_.push_back(hosts[i]);
    }
  }
  ~Lan() {
    sh("ip netns del " + ns("sw"));  // takes the bridge and every switch-side veth with it
    for (const auto& h : hosts_) sh("ip netns del " + ns(h));
  }
  Lan(const Lan&) = delete;
  Lan& operator=(const Lan&) = delete;

  [[nodiscard]] bool ok() const { return ok_; }
  [[nodiscard]] std::string ns(const std::string& host) const { return prefix_ + host; }
  static std::string address(size_t i) { return "10.99.0." + std::to_string(i + 1); }
  [[nodiscard]] std::vector<std::string> on(const std::string& host) const { return {"ip", "netns", "exec", ns(host)}; }
  // The cable of `host` unplugged at the switch (its carrier goes down) and plugged again.
  bool cut(const std::string& host) const { return sh("ip -n " + ns("sw") + " link set p-" + host + " down") == 0; }
  bool restore(const std::string& host) const { return sh("ip -n " + ns("sw") + " link set p-" + host + " up") == 0; }

  // A Cyclone configuration for these hosts: the veth, no multicast, every host a peer;
  // SPDP every second so that a host back on the wire is rediscovered within about a second.
  [[nodiscard]] std::string cyclone_xml() const {
    std::string peers;
    for (size_t i = 0; i < hosts_.size(); ++i) peers += "        <Peer address=\"" + address(i) + "\"/>\n";
    return "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n<CycloneDDS xmlns=\"https://cdds.io/config\">\n  <Domain id=\"any\">\n"
           "    <General>\n      <Interfaces><NetworkInterface name=\"sta0\"/></Interfaces>\n"
           "      <AllowMulticast>false</AllowMulticast>\n      <MaxMessageSize>65500B</MaxMessageSize>\n"
           "      <FragmentSize>62000B</FragmentSize>\n    </General>\n    <Discovery>\n      <Peers>\n" +
           peers +
           "      </Peers>\n      <ParticipantIndex>auto</ParticipantIndex>\n"
           "      <MaxAutoParticipantIndex>20</MaxAutoParticipantIndex>\n      <SPDPInterval>1s</SPDPInterval>\n"
           "    </Discovery>\n    <Internal>\n      <SocketReceiveBufferSize min=\"4MB\"/>\n"
           "      <SocketSendBufferSize min=\"4MB\"/>\n      <Watermarks><WhcHigh>16MB</WhcHigh></Watermarks>\n"
           "    </Internal>\n    <Tracing><Verbosity>warning</Verbosity><OutputFile>stderr</OutputFile></Tracing>\n"
           "  </Domain>\n</CycloneDDS>\n";
  }

 private:
  std::string prefix_;
  std::vector<std::string> hosts_;
  bool ok_ = false;
};

struct Bench : Server {
  Bench(const std::string& name, int dom, const fs::path& xml, const Lan& lan) : Server(name, dom) {
    std::string y = Process::slurp(config.string());
    y = std::regex_replace(y, std::regex("  config: [^\\n]*loopback.xml"), "  config: " + xml.string());
    std::ofstream(config) << y;
    proc = std::make_unique<Process>(std::vector<std::string>{"egsed", "--config", config.string()},
                                     (dir / "egsed.out").string(), (dir / "egsed.err").string(), lan.on(name));
  }
};

TEST(EgsedMultiBench, ServersOnOneDomainAcrossHostsSurviveALinkCutWithNothingLost) {
  if (::geteuid() != 0) GTEST_SKIP() << "needs root for network namespaces and veth pairs";
  Lan lan({"bench-1", "bench-2", "console-1", "console-2"});
  if (!lan.ok()) GTEST_SKIP() << "network namespaces or veth pairs cannot be made here";
  const fs::path dir = scratch_dir("multibench");
  const fs::path xml = dir / "veth.xml";
  std::ofstream(xml) << lan.cyclone_xml();
  constexpr int kDomain = 231;
  Bench b1("bench-1", kDomain, xml, lan), b2("bench-2", kDomain, xml, lan);
  // sta-console from a console host, addressed to one bench (empty: none named).
  auto from = [&](const std::string& host, const std::string& bench, std::vector<std::string> args, int wait_s = 30,
                  std::chrono::seconds timeout = 90s) {
    std::vector<std::string> a = {"--dds-config", xml.string()};
    if (!bench.empty()) a.insert(a.end(), {"--server", "egsed-" + bench});
    a.insert(a.end(), args.begin(), args.end());
    return run_console(dir.string(), kDomain, a, timeout, wait_s, lan.on(host));
  };

  // One console host sees both benches and commands each by its id.
  for (const std::string bench : {"bench-1", "bench-2"}) {
    ConsoleRun st;
    EXPECT_TRUE(wait_until([&] { return (st = from("console-1", bench, {"status"})).code == 0; }, 120s, 0ms))
        << st.out << st.err << b1.log() << b2.log();
    EXPECT_EQ(st.j.value("server_id", ""), "egsed-" + bench) << st.j.dump();
  }
  const auto p2 = from("console-1", "bench-2", {"send", "ping", "--id", "mb:ping2"});
  ASSERT_EQ(p2.code, 0) << p2.out << p2.err << b2.log();
  EXPECT_EQ(p2.j["result"]["server_id"], "egsed-bench-2");
  EXPECT_EQ(b1.log().find("mb:ping2"), std::string::npos) << b1.log();
  ASSERT_EQ(from("console-1", "bench-1", {"send", "move", "--target", "bit_carousel", "--viewpoint", "far"}).code, 0) << b1.log();
  const auto before = from("console-1", "bench-1", {"status"}).j;

  // A short cut (2-2.5 s: within the participants' 10 s lease and the console's 5 missed
  // heartbeats, with room for a loaded machine's late ones) while a console waits on a move of
  // bench-1 (0.4 m at 0.2 m/s), the result written while the cable is out: reliable delivery
  // repairs it, the console gets it.
  Process waiting({"console", "--json", "--domain", std::to_string(kDomain), "--dds-config", xml.string(), "--server",
                   "egsed-bench-1", "send", "move", "--target", "bit_carousel", "--viewpoint", "intermediate", "--timeout",
                   "120", "--id", "mb:short"},
                  (dir / "short.out").string(), (dir / "short.err").string(), lan.on("console-1"));
  ASSERT_TRUE(wait_until([&] { return b1.log().find("command mb:short from") != std::string::npos; }, 60s)) << b1.log();
  ASSERT_TRUE(lan.cut("bench-1"));
  const auto short_at = std::chrono::steady_clock::now();
  const bool short_done_before = b1.log().find("command mb:short (move) succeeded") != std::string::npos;
  wait_until([&] { return b1.log().find("command mb:short (move) succeeded") != std::string::npos; }, 2500ms, 50ms);
  while (std::chrono::steady_clock::now() - short_at < 2s) observe_for(50ms);  // the cable stays out at least this long
  const bool short_done_during = !short_done_before && b1.log().find("command mb:short (move) succeeded") != std::string::npos;
  ASSERT_TRUE(lan.restore("bench-1"));
  const double short_cut_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - short_at).count();
  ASSERT_EQ(waiting.wait(120s), 0) << waiting.out() << waiting.err() << b1.log();
  EXPECT_EQ(json::parse(waiting.out(), nullptr, false).value("outcome", ""), "succeeded") << waiting.out();
  EXPECT_FALSE(short_done_before) << "the move ended before the cable was cut: nothing crossed the cut";

  // A long cut (15 s: past the lease, the participants drop each other) while bench-1 runs a
  // command to the end: the waiting console says the server is lost instead of waiting in
  // silence; bench-2 is served meanwhile; after the cable is back the result is collected
  // from the history and a late joiner has bench-1's newest Status at once.
  Process lost({"console", "--json", "--domain", std::to_string(kDomain), "--dds-config", xml.string(), "--server",
                "egsed-bench-1", "send", "move", "--target", "bit_carousel", "--viewpoint", "far", "--speed_m_s", "0.08",
                "--timeout", "120", "--id", "mb:long"},
               (dir / "long.out").string(), (dir / "long.err").string(), lan.on("console-1"));
  ASSERT_TRUE(wait_until([&] { return b1.log().find("command mb:long from") != std::string::npos; }, 60s)) << b1.log();
  // A console that stays on the wire and writes a command while the cable is out, past the
  // participants' 10 s lease (the server's reader has left its writer's matches): the Command
  // writer's history (transient-local, lifespan dds::kCommandLifespan) delivers it when the
  // server matches again, and the server runs it once. A sequence: a ping before the cut, then
  // an acquire written 12 s after the ping (the cut follows the ping at once).
  constexpr int kWriteAfterS = 12;
  const fs::path seq = dir / "during-cut.yaml";
  std::ofstream(seq) << "name: during_cut\nstop_on_failure: true\nsetup:\n  - {name: before, command: ping, timeout_s: 60}\n"
                        "steps:\n  - {name: during, command: acquire, params: {exposure_us: 500}, delay_s: "
                     << kWriteAfterS << ", timeout_s: 120}\n";
  Process during_cut({"console", "--domain", std::to_string(kDomain), "--dds-config", xml.string(), "--server",
                      "egsed-bench-1", "--wait-server", "60", "run", seq.string(), "--report", (dir / "during-cut").string()},
                     (dir / "during-cut.out").string(), (dir / "during-cut.err").string(), lan.on("console-1"));
  ASSERT_TRUE(wait_until([&] { return during_cut.err().find("[setup] PASS before") != std::string::npos; }, 60s, 1ms))
      << during_cut.out() << during_cut.err();
  ASSERT_TRUE(lan.cut("bench-1"));
  const auto cut_at = std::chrono::steady_clock::now();
  EXPECT_EQ(b1.log().find("command mb:long (move) succeeded"), std::string::npos) << "the 5 s move ended before the cut";
  const auto during = from("console-2", "bench-2", {"send", "ping", "--id", "mb:during"});
  EXPECT_EQ(during.code, 0) << during.out << during.err << b2.log();
  EXPECT_EQ(lost.wait(120s), 7) << lost.out() << lost.err();
  const double lost_after_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - cut_at).count();
  // The move ends while the cable is out (its result has nowhere to go yet).
  EXPECT_TRUE(wait_until([&] { return b1.log().find("command mb:long (move) succeeded") != std::string::npos; }, 14s))
      << b1.log();
  while (std::chrono::steady_clock::now() - cut_at < 15s) observe_for(100ms);
  const std::regex acquire_taken("command (\\S+) from [^:]*: acquire ");
  auto acquires_taken = [&] {
    const std::string log = b1.log();
    return std::distance(std::sregex_iterator(log.begin(), log.end(), acquire_taken), std::sregex_iterator());
  };
  // Written during the cut (12 s in), so nothing of it can have reached the bench yet.
  EXPECT_EQ(acquires_taken(), 0) << b1.log();
  EXPECT_TRUE(during_cut.running()) << during_cut.out() << during_cut.err();
  ASSERT_TRUE(lan.restore("bench-1"));
  const auto restored_at = std::chrono::steady_clock::now();
  // Delivered once the cable is back (timed beside the result collection below), and run once.
  auto delivered = std::async(std::launch::async, [&] {
    const int code = during_cut.wait(120s);
    return std::pair{code, std::chrono::duration<double>(std::chrono::steady_clock::now() - restored_at).count()};
  });

  ConsoleRun result;
  EXPECT_TRUE(wait_until([&] { return (result = from("console-1", "bench-1", {"result", "mb:long"})).code == 0; }, 120s, 0ms))
      << result.out << result.err << b1.log();
  const double resync_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - restored_at).count();
  EXPECT_EQ(result.j.value("outcome", ""), "succeeded") << result.j.dump();
  EXPECT_EQ(result.j.value("kind", ""), "move") << result.j.dump();

  const auto [during_code, delivered_s] = delivered.get();
  EXPECT_EQ(during_code, 0) << during_cut.out() << during_cut.err() << b1.log();
  EXPECT_EQ(acquires_taken(), 1) << b1.log();
  EXPECT_EQ(count_captures(b1.archive), 1);

  const auto t0 = std::chrono::steady_clock::now();
  const auto late = from("console-2", "bench-1", {"status"});
  const double late_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  ASSERT_EQ(late.code, 0) << late.out << late.err;
  EXPECT_EQ(late.j.value("state", ""), "idle") << late.j.dump();
  EXPECT_EQ(late.j.value("commands_executed", 0), before.value("commands_executed", 0) + 3) << late.j.dump() << before.dump();
  // Each command ran once, on the bench it named.
  for (const std::string id : {"mb:short", "mb:long"}) {
    const std::string log = b1.log();
    const auto first = log.find("command " + id + " from");
    EXPECT_NE(first, std::string::npos) << id;
    EXPECT_EQ(log.find("command " + id + " from", first + 1), std::string::npos) << id << " taken twice";
    EXPECT_EQ(b2.log().find(id), std::string::npos) << id;
  }
  EXPECT_TRUE(b1.proc->running());
  EXPECT_TRUE(b2.proc->running());
  std::printf("multi-bench over veth (/proc/loadavg %s): short cut %.1f s (result written during it: %s), answer "
              "delivered after it; long cut 15 s: lost reported %.1f s after the cut (heartbeat 1 s), result collected "
              "%.1f s after the cable was back; a command written %d s into the cut delivered, run once and answered "
              "%.1f s after the cable was back; late joiner's Status in %.2f s (console process start included)\n",
              Process::slurp("/proc/loadavg").substr(0, 14).c_str(), short_cut_s, short_done_during ? "yes" : "no",
              lost_after_s, resync_s, kWriteAfterS, delivered_s, late_s);
  RecordProperty("written_during_cut_answered_s", std::to_string(delivered_s));
  RecordProperty("lost_reported_s", std::to_string(lost_after_s));
  RecordProperty("resync_result_s", std::to_string(resync_s));
  RecordProperty("late_joiner_status_s", std::to_string(late_s));
}

}  // namespace
}  // namespace sta::test
