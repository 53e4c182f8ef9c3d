// The simulated bench through the bench camera driver, as separate processes: `sta arm-sim`
// (the arm over its CAN protocol), `sta sim-gige` (a GigE Vision device on 127.0.0.1
// rendering the world from the arm's pose) and `sta egsed` (camera backend aravis:ADDRESS, so
// every frame goes through AravisCamera); consoles send commands over DDS on the loopback
// configuration. Used by the Aravis end-to-end test and the camera fault tests.
#pragma once

#include "simulators/gige/gige_world.hpp"
#include "tests/server/daemon/process.hpp"
#include "tests/support/wait.hpp"
#include "tests/test_support.hpp"

#include <filesystem>
#include <fstream>
#include <memory>
#include <regex>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

namespace sta::test {

inline std::string source_path(const std::string& rel) { return std::string(STA_SOURCE_DIR) + "/" + rel; }

struct AravisBenchOptions {
  std::string name = "egsed-aravis";   // scratch folder and server id
  uint32_t domain = 181;
  std::string camera_address = "127.0.0.1";  // what egsed opens (a relay may stand in between)
  uint64_t seed = 7;
  double sun_azimuth_deg = 25, sun_elevation_deg = 35;
  // Extra edits of config/server/sim-gige.yaml: regex -> replacement (each must match).
  std::vector<std::pair<std::string, std::string>> config_edits;
  std::vector<std::string> gige_args;  // more `sta sim-gige` options (fault injection)
};

// The world exactly as sim-gige is asked to build it.
inline gige::GigeWorldRequest aravis_world_request(const AravisBenchOptions& o) {
  gige::GigeWorldRequest r;
  r.icd_dir = STA_TEST_ICD_DIR;
  r.config_file = source_path("config/sim/sim.yaml");
  r.target = "bit_carousel";
  r.seed = o.seed;
  r.sun_azimuth_deg = o.sun_azimuth_deg;
  r.sun_elevation_deg = o.sun_elevation_deg;
  return r;
}

// The three processes; every one is stopped (SIGTERM, then SIGKILL by ~Process) whatever
// happens in the test.
class AravisBench {
 public:
  explicit AravisBench(AravisBenchOptions options = {}) : o_(std::move(options)) {
    namespace fs = std::filesystem;
    dir_ = scratch_dir(o_.name);
    archive_ = dir_ / "archive";
    // A short path of its own (sun_path holds 108 bytes; build trees can be deep).
    socket_ = (fs::temp_directory_path() / ("sta-" + o_.name + "-" + std::to_string(::getpid()) + ".sock")).string();
    fs::remove(socket_);
    // No telemetry noise: sim-gige renders from the pose the daemon archives.
    std::ofstream(dir_ / "arm_sim.yaml") << "noise_position_m: 0\nnoise_rotation_deg: 0\n";
  }
  ~AravisBench() {
    for (auto* p : {&egsed_, &gige_, &arm_})
      if (*p && (*p)->running()) {
        (*p)->signal(SIGTERM);
        (*p)->wait(std::chrono::seconds(10));
      }
    std::filesystem::remove(socket_);
  }
  AravisBench(const AravisBench&) = delete;
  AravisBench& operator=(const AravisBench&) = delete;

  // Starts arm-sim, then sim-gige once the arm listens, then egsed once the camera serves.
  void start() {
    using namespace std::chrono_literals;
    arm_ = std::make_unique<Process>(
        std::vector<std::string>{"arm-sim", "--socket", socket_, "--config", (dir_ / "arm_sim.yaml").string()},
        file("arm.out"), file("arm.err"));
    if (!wait_until([&] { return std::filesystem::exists(socket_) || !arm_->running(); }) || !arm_->running())
      throw std::runtime_error("sta arm-sim did not listen on " + socket_ + ": " + arm_->err());
    start_gige();
    config_ = dir_ / "egsed.yaml";
    std::ofstream(config_) << egsed_config();
    egsed_ = std::make_unique<Process>(std::vector<std::string>{"egsed", "--config", config_.string()}, file("egsed.out"),
                                       file("egsed.err"));
  }

  // (Re)starts sim-gige and waits until it serves (it prints "serving" once the device answers).
  void start_gige() {
    using namespace std::chrono_literals;
    const auto w = aravis_world_request(o_);
    const std::string k = std::to_string(gige_starts_++);
    std::vector<std::string> args = {"sim-gige", "--arm-socket", socket_, "--icd", w.icd_dir, "--config", w.config_file,
                                     "--target", w.target, "--seed", std::to_string(w.seed), "--sun",
                                     std::to_string(o_.sun_azimuth_deg) + "," + std::to_string(o_.sun_elevation_deg),
                                     "--threads", "2"};
    args.insert(args.end(), o_.gige_args.begin(), o_.gige_args.end());
    gige_ = std::make_unique<Process>(args, file("gige" + k + ".out"), file("gige" + k + ".err"));
    if (!wait_until([&] { return gige_->out().find("serving") != std::string::npos || !gige_->running(); }, 60s) ||
        !gige_->running())
      throw std::runtime_error("sta sim-gige did not start serving: " + gige_->err());
  }

  ConsoleRun console(const std::vector<std::string>& args, std::chrono::seconds timeout) const {
    return run_console(dir_.string(), o_.domain, args, timeout, 60);
  }

  [[nodiscard]] std::string egsed_log() const { return Process::slurp(file("egsed.err")); }
  [[nodiscard]] std::string logs() const {
    std::string s = "\n--- egsed stderr:\n" + egsed_log();
    for (int k = 0; k < gige_starts_; ++k)
      s += "\n--- sim-gige " + std::to_string(k) + " stderr:\n" + Process::slurp(file("gige" + std::to_string(k) + ".err"));
    return s + "\n--- arm-sim stderr:\n" + Process::slurp(file("arm.err"));
  }
  [[nodiscard]] const std::filesystem::path& dir() const { return dir_; }
  [[nodiscard]] const std::filesystem::path& archive() const { return archive_; }
  [[nodiscard]] const AravisBenchOptions& options() const { return o_; }
  Process& egsed() { return *egsed_; }
  Process& gige() { return *gige_; }

 private:
  [[nodiscard]] std::string file(const std::string& name) const { return (dir_ / name).string(); }

  // config/server/sim-gige.yaml with absolute paths, this bench's socket, domain, archive,
  // camera address and the extra edits.
  [[nodiscard]] std::string egsed_config() const {
    std::string y = Process::slurp(source_path("config/server/sim-gige.yaml"));
    const std::string src = source_path("config/");
    std::vector<std::pair<std::string, std::string>> edits = {
        {"icd_dir: \\.\\./icd", "icd_dir: " + src + "icd"},
        {"config: \\.\\./dds/loopback.xml", "config: " + src + "dds/loopback.xml"},
        {"model: \\.\\./icd/", "model: " + src + "icd/"},
        {"archive_dir: [^\\n]*", "archive_dir: " + archive_.string()},
        {"domain: 0", "domain: " + std::to_string(o_.domain)},
        {"backend: sim:[^ ]*", "backend: sim:" + socket_},
        {"backend: aravis:[^ ]*", "backend: aravis:" + o_.camera_address},
        {"server_id: [^\\n]*", "server_id: " + o_.name},
    };
    edits.insert(edits.end(), o_.config_edits.begin(), o_.config_edits.end());
    for (const auto& [pattern, replacement] : edits) {
      const std::string before = y;
      y = std::regex_replace(y, std::regex(pattern), replacement);
      if (y == before && pattern.find("aravis") == std::string::npos)
        throw std::runtime_error("config/server/sim-gige.yaml: no '" + pattern + "' to replace");
    }
    return y;
  }

  AravisBenchOptions o_;
  std::filesystem::path dir_, archive_, config_;
  std::string socket_;
  int gige_starts_ = 0;
  std::unique_ptr<Process> arm_, gige_, egsed_;
};

}  // namespace sta::test
