// A `sta egsed` process for the end-to-end and fault tests: a shipped configuration rewritten
// for the test (its own DDS domain, archive and server id, paths to the source tree), the
// consoles run against it, and the archive checks every test shares.
#pragma once

#include "protocol/capture/capture_format.hpp"
#include "tests/server/daemon/process.hpp"
#include "tests/support/wait.hpp"
#include "tests/test_support.hpp"

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <memory>
#include <regex>
#include <set>
#include <stdexcept>
#include <string>
#include <vector>

namespace sta::test {

// The preamble every daemon and fault test shares.
namespace fs = std::filesystem;
using json = nlohmann::json;
using Clock = std::chrono::steady_clock;
using namespace std::chrono_literals;

inline std::string shipped_config(const std::string& file) {
  return Process::slurp(std::string(STA_SOURCE_DIR) + "/config/server/" + file);
}

struct Server {
  std::filesystem::path dir, config, archive;
  int domain;
  std::unique_ptr<Process> proc;

  // exact: noise-free arm telemetry, so that the flange pose a result reports is the pose the
  // camera rendered from, and a whole approach is bit-identical run to run.
  // config_file: a shipped configuration in config/server/ (sim-os.yaml serves the OS container).
  Server(const std::string& name, int dom, double scale = 0.25, bool exact = false,
         const std::string& config_file = "sim.yaml")
      : domain(dom) {
    dir = scratch_dir("egsed-" + name);
    archive = dir / "archive";
    std::string y = shipped_config(config_file);
    const std::string src = std::string(STA_SOURCE_DIR) + "/config/";
    y = std::regex_replace(y, std::regex("icd_dir: \\.\\./icd"), "icd_dir: " + src + "icd");
    y = std::regex_replace(y, std::regex("config: \\.\\./dds/loopback.xml"), "config: " + src + "dds/loopback.xml");
    y = std::regex_replace(y, std::regex("model: \\.\\./icd/"), "model: " + src + "icd/");
    y = std::regex_replace(y, std::regex("archive_dir: [^\\n]*"), "archive_dir: " + archive.string());
    y = std::regex_replace(y, std::regex("domain: 0"), "domain: " + std::to_string(domain));
    y = std::regex_replace(y, std::regex("sim_scale: 1.0"), "sim_scale: " + std::to_string(scale));
    y = std::regex_replace(y, std::regex("server_id: egsed-sim[a-z-]*"), "server_id: egsed-" + name);
    if (exact) {
      const std::string before = y;
      y = std::regex_replace(y, std::regex("arm_telemetry_noise: \\{[^}]*\\}"),
                             "arm_telemetry_noise: {position_m: 0, rotation_deg: 0}");
      if (y == before) throw std::runtime_error("config/server/" + config_file + ": no arm_telemetry_noise to zero");
    }
    config = dir / "egsed.yaml";
    std::ofstream(config) << y;
  }
  // `args`: more `sta egsed` options (the fault injection: --fault SPEC).
  void start(const std::vector<std::string>& args = {}) {
    std::vector<std::string> argv = {"egsed", "--config", config.string()};
    argv.insert(argv.end(), args.begin(), args.end());
    proc = std::make_unique<Process>(argv, (dir / "egsed.out").string(), (dir / "egsed.err").string());
  }
  [[nodiscard]] std::string log() const { return Process::slurp((dir / "egsed.err").string()); }
  // Rewrites the configuration: every match of `pattern` becomes `replacement` (one at least).
  void edit_config(const std::string& pattern, const std::string& replacement) const {
    const std::string y = Process::slurp(config.string());
    const std::string edited = std::regex_replace(y, std::regex(pattern), replacement);
    if (edited == y) throw std::runtime_error("egsed.yaml: nothing matches '" + pattern + "'");
    std::ofstream(config) << edited;
  }
  void set_server_id(const std::string& id) const { edit_config("server_id: [^\\n]*", "server_id: " + id); }
  // Rewrites the configuration's top-level `key: ...` line; throws when it has none.
  void set_key(const std::string& key, const std::string& value) const {
    edit_config("(^|\\n)" + key + ": [^\\n]*", "$1" + key + ": " + value);
  }
  ~Server() {
    if (proc && proc->running()) {
      proc->signal(SIGTERM);
      proc->wait(std::chrono::seconds(10));
    }
  }
};

inline ConsoleRun console(const Server& s, const std::vector<std::string>& args,
                          std::chrono::seconds timeout = std::chrono::seconds(60), int wait_server_s = 20) {
  return run_console(s.dir.string(), s.domain, args, timeout, wait_server_s);
}

// A `sta console watch --json` on the server's domain, started and matched (it has printed
// the server's Status): a test waits on it to know that a command runs (its Progress), which
// also means its ack has gone out (the ack precedes the job). A command is killed "while it
// runs" from there: before its ack a waiting console would not call it lost with the server
// (docs/reliability.md, "A command written while the link is cut").
struct Watcher {
  Process proc;
  Watcher(const Server& s, const std::string& name)
      : proc({"console", "--json", "--domain", std::to_string(s.domain), "watch", "--duration", "600"},
             (s.dir / (name + ".out")).string(), (s.dir / (name + ".err")).string()) {
    if (!wait_until([&] { return proc.out().find("\"topic\":\"status\"") != std::string::npos; }, kGenerous))
      ADD_FAILURE() << "the watching console saw no Status: " << proc.err();
  }
  // Progress of command `id` arrived (polled every millisecond, the deadline generous).
  bool wait_progress(const std::string& id) {
    return wait_until([&] { return proc.out().find("\"command_id\":\"" + id + "\"") != std::string::npos; }, kGenerous,
                      std::chrono::milliseconds(1));
  }
};

// The state a console reads from the Status: polled until `state` and `arm_state` are as
// wanted (each poll is a console started afterwards: a late joiner), or the deadline.
inline nlohmann::json wait_for_status(const Server& s, const std::string& state, const std::string& arm_state) {
  nlohmann::json st;
  wait_until(
      [&] {
        st = console(s, {"status"}).j;
        return st.is_object() && st.value("state", "") == state && st.value("arm_state", "") == arm_state;
      },
      kGenerous, std::chrono::milliseconds(0));
  return st;
}

// Whole captures only, and the index lists exactly the capture folders.
inline void expect_consistent_archive(const std::filesystem::path& archive) {
  std::set<std::string> folders, indexed;
  for (const auto& e : std::filesystem::directory_iterator(archive)) {
    if (!e.is_directory()) continue;
    const auto name = e.path().filename().string();
    EXPECT_NE(name[0], '.') << "partial capture left: " << name;
    folders.insert(name);
    EXPECT_NO_THROW(read_capture(e.path())) << name;
  }
  std::ifstream in(archive / "index.jsonl");
  std::string line;
  while (std::getline(in, line)) {
    const auto j = nlohmann::json::parse(line);
    indexed.insert(j["capture"].get<std::string>());
  }
  EXPECT_EQ(folders, indexed);
}

inline int count_captures(const std::filesystem::path& archive) {
  int n = 0;
  for (const auto& e : std::filesystem::directory_iterator(archive)) n += e.is_directory() && e.path().filename().string()[0] != '.';
  return n;
}

// `sta archive verify DIR --json`: its exit code and report.
struct VerifyRun {
  int code = -1;
  nlohmann::json report;
  std::string out, err;
};
inline VerifyRun archive_verify(const std::filesystem::path& archive, const std::filesystem::path& scratch) {
  static int n = 0;
  const std::string k = std::to_string(n++);
  Process p({"archive", "verify", archive.string(), "--json"}, (scratch / ("verify" + k + ".out")).string(),
            (scratch / ("verify" + k + ".err")).string());
  VerifyRun r;
  r.code = p.wait(std::chrono::seconds(120));
  r.out = p.out();
  r.err = p.err();
  r.report = nlohmann::json::parse(r.out, nullptr, false);
  return r;
}

}  // namespace sta::test
