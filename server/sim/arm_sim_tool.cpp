// `sta arm-sim --socket PATH`: the arm simulator as its own process, serving the CAN
// protocol on a Unix SOCK_SEQPACKET socket. Any number of clients may connect; every
// controller frame goes to all of them (a listen-only client just reads the telemetry).
// SIGTERM or SIGINT stops it cleanly and removes the socket file; SIGUSR1 restores the link
// after --fault heartbeat-loss (the controller talks again).
#include "protocol/icd/yaml_reader.hpp"
#include "server/tools.hpp"
#include "simulators/arm/arm_sim.hpp"

#include <CLI/CLI.hpp>
#include <fmt/core.h>

#include <csignal>
#include <pthread.h>

namespace sta {

int arm_sim_tool_main(int argc, char** argv) {
  CLI::App app{"Arm controller simulator serving the CAN protocol on a Unix SOCK_SEQPACKET socket"};
  std::string socket_path;
  std::vector<std::string> fault_specs;
  std::string config_file;
  double rate_hz = 0;
  int seed = -1;
  app.add_option("--socket", socket_path, "Unix socket path to listen on")->required();
  app.add_option("--fault", fault_specs, "inject: no-reply, fault:CODE, heartbeat-loss (until SIGUSR1), wrong-pose[:MM] (repeatable)");
  app.add_option("--config", config_file, "simulator configuration YAML (config/arm/arm_sim.yaml)");
  app.add_option("--rate", rate_hz, "telemetry rate in Hz (overrides the configuration)")->check(CLI::Range(1.0, 1000.0));
  app.add_option("--seed", seed, "telemetry noise seed (overrides the configuration)")->check(CLI::NonNegativeNumber);
  CLI11_PARSE(app, argc, argv);

  try {
    ArmSimConfig config;
    if (!config_file.empty()) config = parse_arm_sim_config(YamlNode::load_file(config_file, config_file));
    if (rate_hz > 0) config.telemetry_rate_hz = rate_hz;
    if (seed >= 0) config.seed = static_cast<uint64_t>(seed);
    ArmSimFaults faults;
    for (const auto& spec : fault_specs) apply_fault_spec(faults, spec);

    // Block the stop signals in every thread, then wait for them here.
    sigset_t stop_signals;
    sigemptyset(&stop_signals);
    sigaddset(&stop_signals, SIGTERM);
    sigaddset(&stop_signals, SIGINT);
    sigaddset(&stop_signals, SIGUSR1);  // not a stop: the silent link restored
    pthread_sigmask(SIG_BLOCK, &stop_signals, nullptr);

    ArmSimulator sim(config);
    sim.set_faults(faults);
    sim.listen(socket_path);
    sim.start();
    fmt::print("arm-sim: listening on {} (telemetry {} Hz, heartbeat {} ms)\n", socket_path, config.telemetry_rate_hz,
               config.heartbeat_period_s * 1e3);
    std::fflush(stdout);
    int sig = 0;
    while (sigwait(&stop_signals, &sig) == 0 && sig == SIGUSR1) {
      sim.restore_link();
      fmt::print("arm-sim: link restored (SIGUSR1): state {}\n", can::to_string(sim.status().state));
      std::fflush(stdout);
    }
    sim.stop();
    const auto st = sim.status();
    // The state and pose it ended in: what a fault test checks when the controller was silent.
    const Eigen::Vector3d at = sim.T_base_flange().translation();
    fmt::print("arm-sim: stopped by signal {}: {} moves accepted, {} rejected, {} telemetry samples, {} torn transfers; "
               "final state {}, flange at [{:.4f}, {:.4f}, {:.4f}] m\n",
               sig, st.moves_accepted, st.moves_rejected, st.telemetry_sent, st.torn_transfers, can::to_string(st.state),
               at.x(), at.y(), at.z());
    return 0;
  } catch (const std::exception& e) {
    fmt::print(stderr, "sta arm-sim: {}\n", e.what());
    return 2;
  }
}

}  // namespace sta
