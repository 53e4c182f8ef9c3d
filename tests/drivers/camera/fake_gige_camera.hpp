// Starts and stops `arv-fake-gv-camera-0.8 -i 127.0.0.1` as a child process for a test.
// Only one can bind 127.0.0.1:3956 at a time: the CTest RESOURCE_LOCK "gige_fake_camera"
// keeps test processes apart.
#pragma once

#include "tests/support/gige_device.hpp"
#include "tests/support/wait.hpp"

#include <chrono>
#include <csignal>
#include <stdexcept>
#include <string>
#include <thread>

#include <fcntl.h>
#include <sys/wait.h>
#include <unistd.h>

namespace sta::test {

class FakeGigeCamera {
 public:
  static constexpr const char* kAddress = "127.0.0.1";

  FakeGigeCamera() { start(); }
  ~FakeGigeCamera() { stop(); }
  FakeGigeCamera(const FakeGigeCamera&) = delete;
  FakeGigeCamera& operator=(const FakeGigeCamera&) = delete;

  [[nodiscard]] pid_t pid() const { return pid_; }

  void start() {
    if (pid_ > 0) return;
    pid_ = fork();
    if (pid_ < 0) throw std::runtime_error("fork failed");
    if (pid_ == 0) {
      const int null = ::open("/dev/null", O_WRONLY);
      dup2(null, STDOUT_FILENO);
      dup2(null, STDERR_FILENO);
      execlp("arv-fake-gv-camera-0.8", "arv-fake-gv-camera-0.8", "-i", kAddress, static_cast<char*>(nullptr));
      _exit(127);
    }
    // Ready when it answers its control channel (a direct open, no discovery).
    bool exited = false;
    const bool ready = wait_until(
        [&] {
          if (waitpid(pid_, nullptr, WNOHANG) == pid_) return exited = true;
          return gige_device_answers(kAddress);
        },
        kGenerous, std::chrono::milliseconds(100));
    if (exited) {
      pid_ = -1;
      throw std::runtime_error("arv-fake-gv-camera-0.8 exited at start (is 127.0.0.1:3956 taken?)");
    }
    if (ready) return;
    stop();
    throw std::runtime_error("arv-fake-gv-camera-0.8 did not answer within 30 s");
  }

  // SIGKILL: the camera vanishes as if unplugged, without a goodbye.
  void kill_now() {
    if (pid_ <= 0) return;
    ::kill(pid_, SIGKILL);
    waitpid(pid_, nullptr, 0);
    pid_ = -1;
  }

  void stop() {
    if (pid_ <= 0) return;
    ::kill(pid_, SIGTERM);
    // A second for a clean exit, then SIGKILL: either way the port is free afterwards.
    if (wait_until([&] { return waitpid(pid_, nullptr, WNOHANG) == pid_; }, std::chrono::seconds(1), std::chrono::milliseconds(20))) {
      pid_ = -1;
      return;
    }
    kill_now();
  }

 private:
  pid_t pid_ = -1;
};

}  // namespace sta::test
