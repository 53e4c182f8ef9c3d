// `sta bench-can`: round-trip latency of CAN protocol commands between CanArm and the arm
// simulator over the SOCK_SEQPACKET transport, in-process (socket pair, simulator thread)
// and to the simulator as a separate process (`sta arm-sim --socket PATH`).
// Ping: one frame each way. Move ack: the 5-frame move transfer, its CRC check and the ack.
#include "drivers/arm/can_arm.hpp"
#include "server/tools.hpp"
#include "simulators/arm/arm_sim.hpp"

#include <CLI/CLI.hpp>
#include <fmt/core.h>
#include <nlohmann/json.hpp>

#include <fcntl.h>
#include <signal.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <filesystem>
#include <thread>

extern char** environ;

namespace sta {

namespace {

using Clock = std::chrono::steady_clock;

struct Stats {
  std::string path, command;
  size_t n = 0;
  double min_us = 0, median_us = 0, p99_us = 0, max_us = 0;
};

Stats summarise(std::string path, std::string command, std::vector<double> us) {
  std::sort(us.begin(), us.end());
  Stats s{std::move(path), std::move(command), us.size()};
  if (us.empty()) return s;
  auto rank = [&](double q) { return us[std::min(us.size() - 1, static_cast<size_t>(std::ceil(q * static_cast<double>(us.size()))) - (q > 0 ? 1 : 0))]; };
  s.min_us = us.front();
  s.median_us = rank(0.5);
  s.p99_us = rank(0.99);
  s.max_us = us.back();
  return s;
}

std::vector<Stats> measure(CanArm& arm, const std::string& path, int pings, int moves) {
  for (int i = 0; i < 20; ++i) arm.ping();  // warm-up: threads scheduled, caches warm
  std::vector<double> ping_us;
  for (int i = 0; i < pings; ++i) ping_us.push_back(std::chrono::duration<double, std::micro>(arm.ping()).count());
  std::vector<double> move_us;
  const Pose home = arm.telemetry().T_base_flange;
  Pose target = home;
  for (int i = 0; i < moves; ++i) {
    target.translation() = home.translation() + Eigen::Vector3d(0, (i % 2 == 0) ? 1e-3 : 0.0, 0);
    const auto t0 = Clock::now();
    arm.move_to(target, 0.05);
    move_us.push_back(std::chrono::duration<double, std::micro>(Clock::now() - t0).count());
    arm.wait_until_settled(std::chrono::milliseconds(3000));
  }
  return {summarise(path, "ping", ping_us), summarise(path, "move-ack", move_us)};
}

CanArmOptions bench_options() {
  CanArmOptions o;
  o.limits.min_m = Eigen::Vector3d(-2, -2, -2);
  o.limits.max_m = Eigen::Vector3d(2, 2, 2);
  o.ack_timeout = std::chrono::milliseconds(1000);
  return o;
}

// Runs `sta arm-sim --socket PATH` and stops it with SIGTERM when destroyed.
class SimProcess {
 public:
  explicit SimProcess(const std::string& socket_path) {
    posix_spawn_file_actions_t actions;
    posix_spawn_file_actions_init(&actions);
    posix_spawn_file_actions_addopen(&actions, STDOUT_FILENO, "/dev/null", O_WRONLY, 0);
    std::string self = std::filesystem::read_symlink("/proc/self/exe").string();
    std::vector<std::string> args = {self, "arm-sim", "--socket", socket_path};
    std::vector<char*> argv;
    for (auto& a : args) argv.push_back(a.data());
    argv.push_back(nullptr);
    const int rc = posix_spawn(&pid_, self.c_str(), &actions, nullptr, argv.data(), environ);
    posix_spawn_file_actions_destroy(&actions);
    if (rc != 0) throw std::runtime_error("cannot start " + self + " arm-sim: " + std::strerror(rc));
  }
  ~SimProcess() {
    ::kill(pid_, SIGTERM);
    int status = 0;
    ::waitpid(pid_, &status, 0);
  }
  SimProcess(const SimProcess&) = delete;
  SimProcess& operator=(const SimProcess&) = delete;

 private:
  pid_t pid_ = -1;
};

std::unique_ptr<can::SeqPacketTransport> connect_with_retry(const std::string& path) {
  const auto deadline = Clock::now() + std::chrono::seconds(5);
  for (;;) {
    try {
      return can::SeqPacketTransport::connect(path);
    } catch (const can::TransportError&) {
      if (Clock::now() > deadline) throw;
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
    }
  }
}

}  // namespace

int bench_can_tool_main(int argc, char** argv) {
  CLI::App app{"Round-trip latency of CAN protocol commands to the arm simulator"};
  int pings = 2000;
  int moves = 20;
  bool json = false;
  bool no_process = false;
  app.add_option("-n,--pings", pings, "ping round trips per path")->check(CLI::Range(1, 1000000));
  app.add_option("--moves", moves, "move-ack round trips per path (each move then settles)")->check(CLI::Range(1, 10000));
  app.add_flag("--json", json, "print JSON instead of a table");
  app.add_flag("--in-process-only", no_process, "skip the separate simulator process");
  CLI11_PARSE(app, argc, argv);

  try {
    std::vector<Stats> results;
    {
      ArmSimulator sim;
      auto [client_end, sim_end] = can::SeqPacketTransport::make_pair();
      sim.add_port(std::move(sim_end));
      sim.start();
      CanArm arm(std::move(client_end), bench_options());
      arm.connect();
      for (auto& s : measure(arm, "in-process socketpair", pings, moves)) results.push_back(s);
    }
    if (!no_process) {
      const std::string path = (std::filesystem::temp_directory_path() / fmt::format("sta-bench-can-{}.sock", ::getpid())).string();
      SimProcess proc(path);
      CanArm arm(connect_with_retry(path), bench_options());
      arm.connect();
      for (auto& s : measure(arm, "separate process (unix seqpacket)", pings, moves)) results.push_back(s);
    }
    if (json) {
      nlohmann::json j = nlohmann::json::array();
      for (const auto& s : results)
        j.push_back({{"path", s.path}, {"command", s.command}, {"n", s.n}, {"min_us", s.min_us},
                     {"median_us", s.median_us}, {"p99_us", s.p99_us}, {"max_us", s.max_us}});
      fmt::print("{}\n", j.dump(2));
    } else {
      fmt::print("{:<36} {:<9} {:>6} {:>9} {:>10} {:>9} {:>9}\n", "path", "command", "n", "min_us", "median_us", "p99_us", "max_us");
      for (const auto& s : results)
        fmt::print("{:<36} {:<9} {:>6} {:>9.1f} {:>10.1f} {:>9.1f} {:>9.1f}\n", s.path, s.command, s.n, s.min_us, s.median_us,
                   s.p99_us, s.max_us);
    }
    return 0;
  } catch (const std::exception& e) {
    fmt::print(stderr, "sta bench-can: {}\n", e.what());
    return 2;
  }
}

}  // namespace sta
