// A sta-egsed process on the simulated bench for the end-to-end tests (its own scratch folder,
// archive, DDS domain and server_id) and the consoles that talk to it.
#pragma once

#include "tests/server/daemon/process.hpp"
#include "tests/test_support.hpp"

#include <filesystem>
#include <fstream>
#include <memory>
#include <regex>
#include <stdexcept>
#include <string>
#include <vector>

namespace sta::test {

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
  void start() {
    proc = std::make_unique<Process>(std::vector<std::string>{"egsed", "--config", config.string()},
                                     (dir / "egsed.out").string(), (dir / "egsed.err").string());
  }
  [[nodiscard]] std::string log() const { return Process::slurp((dir / "egsed.err").string()); }
  void set_server_id(const std::string& id) const {
    const std::string y = Process::slurp(config.string());
    std::ofstream(config) << std::regex_replace(y, std::regex("server_id: [^\\n]*"), "server_id: " + id);
  }
  ~Server() {
    if (proc && proc->running()) {
      proc->signal(SIGTERM);
      proc->wait(10s);
    }
  }
};

inline ConsoleRun console(const Server& s, const std::vector<std::string>& args, std::chrono::seconds timeout = 60s,
                   int wait_server_s = 20) {
  return run_console(s.dir.string(), s.domain, args, timeout, wait_server_s);
}

}  // namespace sta::test
