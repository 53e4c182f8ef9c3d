#include "drivers/camera/aravis_fake_camera_process.hpp"

#include "drivers/camera/aravis_camera.hpp"

#include <csignal>
#include <stdexcept>
#include <thread>

#include <fcntl.h>
#include <sys/wait.h>
#include <unistd.h>

namespace sta {

namespace {

using Clock = std::chrono::steady_clock;

}  // namespace

AravisFakeCameraProcess::AravisFakeCameraProcess(std::string address, std::chrono::milliseconds ready_timeout)
    : address_(std::move(address)), ready_timeout_(ready_timeout) {
  start();
}

void AravisFakeCameraProcess::start() {
  if (pid_ > 0) return;
  pid_ = fork();
  if (pid_ < 0) throw std::runtime_error("fork failed");
  if (pid_ == 0) {
    const int null = ::open("/dev/null", O_WRONLY);
    dup2(null, STDOUT_FILENO);
    dup2(null, STDERR_FILENO);
    execlp("arv-fake-gv-camera-0.8", "arv-fake-gv-camera-0.8", "-i", address_.c_str(), static_cast<char*>(nullptr));
    _exit(127);
  }
  // Polled: readiness is the device answering, which no event announces.
  const auto deadline = Clock::now() + ready_timeout_;
  for (;;) {
    if (waitpid(pid_, nullptr, WNOHANG) == pid_) {
      pid_ = -1;
      throw std::runtime_error("arv-fake-gv-camera-0.8 exited at start (not installed, or " + address_ +
                               ":3956 already taken?)");
    }
    if (aravis_device_answers(address_)) return;
    if (Clock::now() > deadline) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
  }
  stop();
  throw std::runtime_error("arv-fake-gv-camera-0.8 did not answer on " + address_ + " within " +
                           std::to_string(ready_timeout_.count() / 1000.0) + " s");
}

void AravisFakeCameraProcess::kill_now() {
  if (pid_ <= 0) return;
  ::kill(pid_, SIGKILL);
  waitpid(pid_, nullptr, 0);
  pid_ = -1;
}

void AravisFakeCameraProcess::stop() {
  if (pid_ <= 0) return;
  ::kill(pid_, SIGTERM);
  const auto deadline = Clock::now() + std::chrono::seconds(1);
  while (Clock::now() < deadline) {
    if (waitpid(pid_, nullptr, WNOHANG) == pid_) {
      pid_ = -1;
      return;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  kill_now();
}

}  // namespace sta
