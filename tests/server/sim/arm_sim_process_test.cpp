// The arm simulator as its own process (`sta arm-sim --socket PATH`), driven by CanArm over
// a Unix SOCK_SEQPACKET socket, as the daemon will drive it.
#include "algorithms/geometry/pose.hpp"
#include "drivers/arm/can_arm.hpp"
#include "simulators/arm/arm_sim.hpp"
#include "tests/support/arm_socket.hpp"
#include "tests/test_support.hpp"

#include <gtest/gtest.h>

#include <signal.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <thread>

extern char** environ;

namespace sta {
namespace {

using namespace std::chrono_literals;

const std::string kSta = std::string(STA_BINARY_DIR) + "/server/sta";

// Starts the simulator; SIGKILLs it if a test left it running (never leaves it behind).
class SimProcess {
 public:
  explicit SimProcess(std::vector<std::string> args) {
    if (!std::filesystem::exists(kSta)) {
      ADD_FAILURE() << kSta << " does not exist: build the sta target first";
      return;
    }
    args.insert(args.begin(), {kSta, "arm-sim"});
    std::vector<char*> argv;
    for (auto& a : args) argv.push_back(a.data());
    argv.push_back(nullptr);
    if (posix_spawn(&pid_, kSta.c_str(), nullptr, nullptr, argv.data(), environ) != 0) pid_ = -1;
  }
  ~SimProcess() {
    if (pid_ > 0 && !exited_) {
      ::kill(pid_, SIGKILL);
      ::waitpid(pid_, nullptr, 0);
    }
  }
  SimProcess(const SimProcess&) = delete;
  SimProcess& operator=(const SimProcess&) = delete;

  // Exit status after SIGTERM (or the process ending on its own), -1 if it hangs.
  int terminate_and_wait(bool send_term, std::chrono::milliseconds limit = test::kGenerous) {
    if (send_term) ::kill(pid_, SIGTERM);
    int status = 0;
    if (!test::wait_until([&] { return ::waitpid(pid_, &status, WNOHANG) == pid_; }, limit)) return -1;
    exited_ = true;
    return WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
  }
  [[nodiscard]] bool started() const { return pid_ > 0; }

 private:
  pid_t pid_ = -1;
  bool exited_ = false;
};

using test::connect_when_ready;

// A process that has just started may answer its first heartbeat late on a loaded machine.
CanArmOptions patient() {
  CanArmOptions o;
  o.connect_timeout = test::kGenerous;
  o.ack_timeout = 2000ms;
  o.heartbeat_timeout = 2000ms;
  return o;
}

TEST(ArmSimProcess, MoveRoundTripAndCleanShutdownOnSigterm) {
  const auto dir = test::scratch_dir("arm_sim_process_move");
  const std::string path = (dir / "arm.sock").string();
  SimProcess sim({"--socket", path, "--rate", "50"});
  ASSERT_TRUE(sim.started());
  {
    CanArm arm(connect_when_ready(path), patient());
    arm.connect();
    auto listener = connect_when_ready(path);  // a listen-only second client
    EXPECT_EQ(arm.advertised_telemetry_rate_hz(), 50);
    Pose target = ArmSimConfig::default_home();
    target.translation() += Eigen::Vector3d(0.03, 0.01, -0.02);
    target.linear() = target.linear() * rot_z(deg2rad(5));
    arm.move_to(target, 0.2);
    const ArmTelemetry t = arm.wait_until_settled(test::kGenerous);
    EXPECT_EQ(t.state, ArmState::idle);
    EXPECT_LT(pose_error(t.T_base_flange, target).translation_m.norm(), 1e-4);
    EXPECT_GT(arm.ping().count(), 0);
    size_t telemetry_frames = 0;
    EXPECT_TRUE(test::wait_until(
        [&] {
          if (const auto f = listener->receive(20ms); f && f->can_id == can::kIdTelemetry) ++telemetry_frames;
          return telemetry_frames > 0;
        },
        test::kGenerous, 0ms));
  }
  EXPECT_EQ(sim.terminate_and_wait(true), 0);
  EXPECT_FALSE(std::filesystem::exists(path));  // the socket file is removed
}

TEST(ArmSimProcess, InjectedFaultFromTheCommandLine) {
  const auto dir = test::scratch_dir("arm_sim_process_fault");
  const std::string path = (dir / "arm.sock").string();
  SimProcess sim({"--socket", path, "--fault", "fault:0x33"});
  ASSERT_TRUE(sim.started());
  {
    CanArm arm(connect_when_ready(path), patient());
    arm.connect();
    Pose target = ArmSimConfig::default_home();
    target.translation().x() += 0.1;
    arm.move_to(target, 0.2);
    try {
      arm.wait_until_settled(test::kGenerous);
      ADD_FAILURE() << "expected a fault";
    } catch (const ArmError& e) {
      EXPECT_EQ(e.kind(), ArmErrorKind::fault) << e.what();
      EXPECT_EQ(e.fault_code(), 0x33);
    }
  }
  EXPECT_EQ(sim.terminate_and_wait(true), 0);
}

TEST(ArmSimProcess, BadFaultSpecExitsWithAnError) {
  const auto dir = test::scratch_dir("arm_sim_process_bad");
  SimProcess sim({"--socket", (dir / "arm.sock").string(), "--fault", "explode"});
  ASSERT_TRUE(sim.started());
  EXPECT_EQ(sim.terminate_and_wait(false), 2);
}

}  // namespace
}  // namespace sta
