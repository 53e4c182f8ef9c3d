// `sta-egsed --config FILE`: the EGSE server. Exit status: 0 after a clean shutdown (shutdown
// command, SIGTERM or SIGINT), 2 for a configuration error (the message names the key), 1
// when a device cannot be brought up or the server fails. `--fault` is for the fault tests
// (tests/server/daemon/faults/): it injects a fault, said loudly at start.
#include "protocol/icd/icd_loader.hpp"
#include "server/daemon/daemon.hpp"
#include "server/daemon/peers.hpp"
#include "server/tools.hpp"

#include <CLI/CLI.hpp>
#include <fmt/core.h>

#include <csignal>

namespace sta {

namespace {

std::atomic<bool> g_stop{false};

extern "C" void on_terminate(int) { g_stop.store(true); }

}  // namespace

int egsed_tool_main(int argc, char** argv) {
  CLI::App app{"STA EGSE server: drives the camera and the arm, serves the consoles over DDS"};
  std::string config_file;
  std::vector<std::string> fault_specs;
  app.add_option("--config", config_file, "daemon configuration (YAML)")->required();
  app.add_option("--fault", fault_specs,
                 "fault tests only: stop-in-archive-write:N (SIGSTOP in the Nth capture write, frames on disk and "
                 "the manifest not yet, so that a kill -9 lands there)");
  CLI11_PARSE(app, argc, argv);
  daemon::ArchiveFaultHooks archive_faults;
  for (const auto& spec : fault_specs) {
    const std::string prefix = "stop-in-archive-write:";
    int n = 0;
    try {
      size_t used = 0;
      n = spec.rfind(prefix, 0) == 0 ? std::stoi(spec.substr(prefix.size()), &used) : 0;
      if (used != spec.size() - prefix.size()) n = 0;
    } catch (const std::exception&) {
      n = 0;
    }
    if (n < 1) {
      fmt::print(stderr, "sta-egsed: --fault '{}': expected stop-in-archive-write:N with N >= 1\n", spec);
      return 2;
    }
    archive_faults.frames_written = [n](int write) {
      if (write == n) ::raise(SIGSTOP);
    };
  }

  daemon::DaemonConfig config;
  Icd icd;
  try {
    config = daemon::load_daemon_config(config_file);
  } catch (const std::exception& e) {
    fmt::print(stderr, "sta-egsed: configuration error: {}\n", e.what());
    return 2;
  }
  try {
    icd = load_icd(config.icd_dir);
  } catch (const std::exception& e) {
    fmt::print(stderr, "sta-egsed: configuration error: {}: icd_dir: the ICD folder '{}' does not load: {}\n", config_file,
               config.icd_dir.string(), e.what());
    return 2;
  }
  struct sigaction sa{};
  sa.sa_handler = on_terminate;
  sigemptyset(&sa.sa_mask);
  sigaction(SIGTERM, &sa, nullptr);
  sigaction(SIGINT, &sa, nullptr);
  try {
    // Before the hardware and the archive are touched: a live twin keeps both.
    if (const auto twin = daemon::find_live_twin(
            config, std::chrono::duration_cast<std::chrono::nanoseconds>(std::chrono::duration<double>(1.5 * config.heartbeat_s)))) {
      fmt::print(stderr, "sta-egsed: {}: refusing to start (nothing opened: hardware and archive untouched)\n", *twin);
      return 1;
    }
    auto hw = daemon::make_hardware(config, icd);
    if (archive_faults.frames_written) fmt::print(stderr, "sta-egsed: FAULT INJECTION ON: {}\n", fault_specs.back());
    daemon::Daemon server(config, icd, std::move(hw), std::move(archive_faults));
    server.run(g_stop);
    return 0;
  } catch (const ConfigError& e) {
    fmt::print(stderr, "sta-egsed: configuration error: {}\n", e.what());
    return 2;
  } catch (const std::exception& e) {
    fmt::print(stderr, "sta-egsed: {}\n", e.what());
    return 1;
  }
}

}  // namespace sta
