// DDS Security end to end: the test PKI made by the shipped scripts/dds-security.sh in the
// test's scratch folder, sta-egsed on config/dds/loopback-secure.xml with dds.security
// required, and consoles holding the operator, sequencer and observer identities (each a
// process: one Cyclone domain per process has one identity). The test process itself is the
// unauthenticated participant. docs/protocol.md, "Security"; docs/reliability.md.
#include "protocol/dds/dds.hpp"
#include "protocol/dds/messages.hpp"
#include "server/console/sequence.hpp"
#include "server/daemon/config.hpp"
#include "tests/server/daemon/egsed_server.hpp"
#include "tests/support/wait.hpp"

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include <algorithm>
#include <cstdlib>
#include <regex>
#include <set>

namespace sta::test {
namespace {

namespace fs = std::filesystem;
using json = nlohmann::json;

std::string dds_file(const std::string& name) { return std::string(STA_SOURCE_DIR) + "/config/dds/" + name; }

// The shipped script, into `dir` (a second run must change nothing: it is idempotent).
void make_pki(const fs::path& dir) {
  const std::string cmd = "bash " + std::string(STA_SOURCE_DIR) + "/scripts/dds-security.sh " + dir.string() + " >/dev/null";
  ASSERT_EQ(std::system(cmd.c_str()), 0) << cmd;
  ASSERT_TRUE(fs::exists(dir / "operator" / "permissions.p7s"));
}

// A server on the secure loopback configuration, with a sequencer limited to the kinds given.
struct SecureServer : Server {
  fs::path pki;
  SecureServer(const std::string& name, int dom, bool secure = true) : Server(name, dom) {
    pki = dir / "pki";
    make_pki(pki);
    std::string y = Process::slurp(config.string());
    const std::string xml = dds_file(secure ? "loopback-secure.xml" : "loopback.xml");
    y = std::regex_replace(y, std::regex("  config: [^\\n]*loopback.xml"),
                           "  config: " + xml + "\n  security: " + (secure ? "required" : "off") +
                               "\n  sequencer_kinds: [ping, get_status, abort, set_exposure, acquire, move]");
    std::ofstream(config) << y;
    setenv("STA_DDS_SECURITY_DIR", pki.c_str(), 1);  // read by Cyclone in every child (the XML's ${...})
    setenv("STA_DDS_IDENTITY", "server", 1);
    start();
  }
};

// A console holding `identity` (a folder of the PKI), claiming `role` (empty: none).
ConsoleRun as(const SecureServer& s, const std::string& identity, const std::string& role, std::vector<std::string> args,
              int wait_server_s = 30, std::chrono::seconds timeout = 90s) {
  setenv("STA_DDS_IDENTITY", identity.c_str(), 1);
  std::vector<std::string> a = {"--dds-config", dds_file("loopback-secure.xml")};
  if (!role.empty()) a.insert(a.end(), {"--role", role});
  a.insert(a.end(), args.begin(), args.end());
  return console(s, a, timeout, wait_server_s);
}

double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v[v.size() / 2];
}

TEST(EgsedSecurity, ConfigurationTextTurnsSecurityOnOnlyWithASecuritySection) {
  EXPECT_TRUE(dds::config_enables_security(Process::slurp(dds_file("loopback-secure.xml"))));
  EXPECT_TRUE(dds::config_enables_security(Process::slurp(dds_file("bench-network.xml"))));
  EXPECT_FALSE(dds::config_enables_security(Process::slurp(dds_file("loopback.xml"))));
  EXPECT_FALSE(dds::config_enables_security("<Domain><!-- <Security> off for now --></Domain>"));
  EXPECT_FALSE(dds::config_enables_security("<SecurityLevel/>"));
}

// The sequencer's default kinds are those the shipped sequences send: a sequence added with a
// new kind fails here until the default follows.
TEST(EgsedSecurity, TheSequencerMaySendWhatTheShippedSequencesSendByDefault) {
  std::set<std::string> used;
  for (const auto& e : fs::directory_iterator(std::string(STA_SOURCE_DIR) + "/sequences")) {
    const auto seq = console::load_sequence(e.path());
    for (const auto* phase : {&seq.setup, &seq.steps, &seq.teardown})
      for (const auto& step : *phase)
        if (!step.command.empty()) used.insert(step.command);
  }
  const auto kinds = daemon::default_sequencer_kinds();
  EXPECT_EQ(std::set<std::string>(kinds.begin(), kinds.end()), used);
}

// dds.security and dds.sequencer_kinds are checked at load, naming the key.
TEST(EgsedSecurity, SecurityConfigurationKeysAreChecked) {
  Server s("sec-config", 214);  // writes the configuration only; nothing is started
  const std::string y = Process::slurp(s.config.string());
  auto load_with = [&](const std::string& extra) -> std::string {
    std::ofstream(s.config) << std::regex_replace(y, std::regex("(  config: [^\\n]*loopback.xml)"), "$1\n" + extra);
    try {
      daemon::load_daemon_config(s.config);
    } catch (const std::exception& e) {
      return e.what();
    }
    return "";
  };
  EXPECT_NE(load_with("  security: required").find("dds.config: dds.security is required"), std::string::npos)
      << load_with("  security: required");
  EXPECT_EQ(load_with("  security: off"), "");
  EXPECT_NE(load_with("  security: maybe").find("expected required or off"), std::string::npos);
  EXPECT_NE(load_with("  sequencer_kinds: [ping, fly]").find("unknown command kind 'fly'"), std::string::npos)
      << load_with("  sequencer_kinds: [ping, fly]");
  EXPECT_EQ(load_with("  sequencer_kinds: [ping, move]"), "");
  EXPECT_EQ(daemon::load_daemon_config(s.config).sequencer_kinds, (std::vector<std::string>{"ping", "move"}));
}

// Nobody without an identity from the bench CA reads or writes anything: not a participant
// without DDS Security (this test process), not an operator certificate from another CA.
TEST(EgsedSecurity, AnUnauthenticatedParticipantCannotReadOrWriteAnyTopic) {
  SecureServer s("sec-unauth", 206);
  const auto st = as(s, "observer", "observer", {"status"});
  ASSERT_EQ(st.code, 0) << st.out << st.err << s.log();
  EXPECT_EQ(st.j.value("dds_security", "").rfind("on:", 0), 0u) << st.j.dump();
  EXPECT_NE(s.log().find("DDS SECURITY ON"), std::string::npos) << s.log();

  dds::Participant plain(static_cast<uint32_t>(s.domain), dds_file("loopback.xml"));
  ASSERT_FALSE(plain.secure());
  dds::Reader<dds::Status> status(plain);
  dds::Reader<dds::Telemetry> telemetry(plain);
  dds::Reader<dds::Event> events(plain);
  dds::Reader<dds::CommandAck> acks(plain);
  dds::Reader<dds::CommandResult> results(plain);
  // ignore_local: the intruder's own writers below are in this participant.
  dds::Reader<dds::Command> snoop(plain, dds::TopicTraits<dds::Command>::qos().partition("sta.operator").ignore_local());
  std::vector<dds::Writer<dds::Command>> writers;
  for (const std::string part : {"", "sta.operator", "sta.sequencer"})
    writers.emplace_back(plain, dds::TopicTraits<dds::Command>::writer_qos().partition(part));
  // The operator commands meanwhile: what it writes must not reach the snooping reader either.
  const auto op = as(s, "operator", "operator", {"send", "ping", "--id", "op:during"});
  ASSERT_EQ(op.code, 0) << op.out << op.err << s.log();
  size_t got = 0;
  const auto end = std::chrono::steady_clock::now() + 4s;
  for (int k = 0; std::chrono::steady_clock::now() < end; ++k) {
    for (auto& w : writers) {
      dds::Command c;
      c.command_id = "unauth:" + std::to_string(k);
      c.console_id = "intruder";
      c.kind = "move";
      c.params_json = R"({"target": "bit_carousel", "viewpoint": "far"})";
      c.server_id = "egsed-sec-unauth";
      w.write(c);
    }
    got += status.take().size() + telemetry.take().size() + events.take().size() + acks.take().size() +
           results.take().size() + snoop.take().size();
    observe_for(100ms);  // an absence: nothing may arrive in the whole window
  }
  EXPECT_EQ(got, 0u) << "an unauthenticated participant received samples";
  for (auto& w : writers) EXPECT_EQ(w.matched().total, 0u) << "a reader matched an unauthenticated writer";
  EXPECT_EQ(s.log().find("unauth:"), std::string::npos) << s.log();
  EXPECT_EQ(s.log().find("intruder"), std::string::npos) << s.log();

  // A plain console sees no server at all; a certificate from another CA neither.
  const auto plain_console = console(s, {"--dds-config", dds_file("loopback.xml"), "status"}, 60s, 5);
  EXPECT_EQ(plain_console.code, 5) << plain_console.out << plain_console.err;
  const fs::path rogue = s.dir / "rogue-pki";
  make_pki(rogue);
  setenv("STA_DDS_SECURITY_DIR", rogue.c_str(), 1);
  const auto forged = as(s, "operator", "operator", {"send", "ping", "--id", "rogue:1"}, 5);
  setenv("STA_DDS_SECURITY_DIR", s.pki.c_str(), 1);
  EXPECT_EQ(forged.code, 5) << forged.out << forged.err;
  EXPECT_EQ(s.log().find("rogue:1"), std::string::npos) << s.log();
  EXPECT_TRUE(s.proc->running());
}

// The observer reads Status; no Command it tries reaches the server: its permissions allow
// writing none, in any partition, whatever role its console claims.
TEST(EgsedSecurity, AnObserverReadsStatusAndItsCommandsAreNeverExecuted) {
  SecureServer s("sec-observer", 207);
  const auto st = as(s, "observer", "observer", {"status"});
  ASSERT_EQ(st.code, 0) << st.out << st.err << s.log();
  EXPECT_EQ(st.j.value("state", ""), "idle") << st.j.dump();
  const auto executed = st.j.value("commands_executed", -1);

  const auto own = as(s, "observer", "observer", {"send", "ping", "--id", "obs:1"});
  EXPECT_EQ(own.code, 2) << own.out << own.err;
  EXPECT_NE(own.err.find("the observer role sends no commands"), std::string::npos) << own.err;
  const auto unnamed = as(s, "observer", "", {"send", "ping", "--id", "obs:2"});
  EXPECT_EQ(unnamed.code, 2) << unnamed.out << unnamed.err;
  EXPECT_NE(unnamed.err.find("DDS Security is on: name the role"), std::string::npos) << unnamed.err;
  // Claiming the operator's partition: the observer's own permissions refuse the writer.
  for (const std::string role : {"operator", "sequencer"}) {
    const auto claimed = as(s, "observer", role, {"send", "move", "--target", "bit_carousel", "--viewpoint", "far", "--id", "obs:" + role});
    EXPECT_EQ(claimed.code, 6) << claimed.out << claimed.err;
    EXPECT_NE(claimed.err.find("Not Allowed By Security"), std::string::npos) << claimed.err;
  }
  // It still watches: a command of the operator shows in the Status it reads.
  ASSERT_EQ(as(s, "operator", "operator", {"send", "set_exposure", "--exposure_us", "1000", "--id", "op:1"}).code, 0) << s.log();
  json after;
  EXPECT_TRUE(wait_until([&] {
    after = as(s, "observer", "observer", {"status"}).j;
    return after.is_object() && after.value("commands_executed", -1) > executed;
  }, kGenerous, 0ms)) << after.dump();
  EXPECT_EQ(s.log().find("obs:"), std::string::npos) << s.log();
}

TEST(EgsedSecurity, TheOperatorCommandsMotionAndTheSequencerOnlyItsKinds) {
  SecureServer s("sec-roles", 208);
  const auto move = as(s, "operator", "operator", {"send", "move", "--target", "bit_carousel", "--viewpoint", "far", "--id", "op:move"});
  ASSERT_EQ(move.code, 0) << move.out << move.err << s.log();
  EXPECT_NE(s.log().find("command op:move from console-"), std::string::npos);
  EXPECT_NE(s.log().find("(operator): move"), std::string::npos) << s.log();

  for (const std::string kind : {"ping", "get_status"}) {
    const auto r = as(s, "sequencer", "sequencer", {"send", kind, "--id", "seq:" + kind});
    EXPECT_EQ(r.code, 0) << kind << r.out << r.err << s.log();
  }
  const auto seq_move =
      as(s, "sequencer", "sequencer", {"send", "move", "--target", "bit_carousel", "--viewpoint", "intermediate", "--id", "seq:move"});
  EXPECT_EQ(seq_move.code, 0) << seq_move.out << seq_move.err << s.log();
  // Motion outside its kinds, and shutdown: rejected, typed "role:", never run.
  const auto approach = as(s, "sequencer", "sequencer", {"send", "approach", "--target", "bit_carousel", "--id", "seq:approach"});
  EXPECT_EQ(approach.code, 3) << approach.out << approach.err;
  EXPECT_EQ(approach.j.value("error", "").rfind("role: the sequencer role may not send approach", 0), 0u) << approach.j.dump();
  const auto shutdown = as(s, "sequencer", "sequencer", {"send", "shutdown", "--id", "seq:shutdown"});
  EXPECT_EQ(shutdown.code, 3) << shutdown.out << shutdown.err;
  EXPECT_EQ(shutdown.j.value("error", "").rfind("role: the sequencer role may not send shutdown", 0), 0u) << shutdown.j.dump();
  // A sequencer identity may not write in the operator's partition.
  const auto claimed = as(s, "sequencer", "operator", {"send", "approach", "--target", "bit_carousel", "--id", "seq:claimed"});
  EXPECT_EQ(claimed.code, 6) << claimed.out << claimed.err;
  EXPECT_EQ(s.log().find("seq:claimed"), std::string::npos) << s.log();
  EXPECT_EQ(s.log().find("command seq:approach (approach) succeeded"), std::string::npos) << s.log();
  EXPECT_TRUE(s.proc->running());
}

// The cost of DDS Security, both servers in one run: discovery (a console's start to the
// server's Status, process start included: the same in both) and a ping round trip.
TEST(EgsedSecurity, CostOfSecurityDiscoveryAndRoundTrip) {
  SecureServer plain("sec-cost-plain", 209, false);
  SecureServer secure("sec-cost-secure", 216, true);
  auto measure = [](const std::function<ConsoleRun(const std::vector<std::string>&)>& run, std::vector<double>& disc,
                    std::vector<double>& rtt) {
    for (int i = 0; i < 5; ++i) {
      const auto t0 = std::chrono::steady_clock::now();
      const auto st = run({"status"});
      ASSERT_EQ(st.code, 0) << st.out << st.err;
      disc.push_back(std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count());
      const auto p = run({"send", "ping"});
      ASSERT_EQ(p.code, 0) << p.out << p.err;
      rtt.push_back(p.j.value("elapsed_s", 0.0) * 1e3);
    }
  };
  std::vector<double> d_plain, r_plain, d_sec, r_sec;
  for (int round = 0; round < 2; ++round) {  // interleaved: the machine's load hits both alike
    measure([&](const std::vector<std::string>& a) {
      std::vector<std::string> args = {"--dds-config", dds_file("loopback.xml")};
      args.insert(args.end(), a.begin(), a.end());
      return console(plain, args);
    }, d_plain, r_plain);
    measure([&](const std::vector<std::string>& a) { return as(secure, "operator", "operator", a); }, d_sec, r_sec);
  }
  EXPECT_NE(plain.log().find("DDS SECURITY OFF"), std::string::npos) << plain.log();
  const double dp = median(d_plain), ds = median(d_sec), rp = median(r_plain), rs = median(r_sec);
  std::printf("security cost (median of %zu, /proc/loadavg %s): console start to Status %.0f ms plain, %.0f ms secure "
              "(x%.2f); ping round trip %.2f ms plain, %.2f ms secure (x%.2f)\n",
              d_plain.size(), Process::slurp("/proc/loadavg").substr(0, 14).c_str(), dp, ds, ds / dp, rp, rs, rs / rp);
  RecordProperty("discovery_plain_ms", std::to_string(dp));
  RecordProperty("discovery_secure_ms", std::to_string(ds));
  RecordProperty("ping_rtt_plain_ms", std::to_string(rp));
  RecordProperty("ping_rtt_secure_ms", std::to_string(rs));
}

}  // namespace
}  // namespace sta::test
