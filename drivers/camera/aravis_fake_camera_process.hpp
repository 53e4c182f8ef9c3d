// Aravis's own fake GigE Vision camera (`arv-fake-gv-camera-0.8 -i ADDRESS`) as a child
// process: what `sta bench-camera` measures against and what the Aravis backend's tests drive.
// Only one can bind ADDRESS:3956 at a time.
#pragma once

#include <chrono>
#include <string>

#include <sys/types.h>

namespace sta {

class AravisFakeCameraProcess {
 public:
  // Starts it and returns once it answers its control channel (a direct open by address, no
  // discovery broadcast); throws std::runtime_error naming the address when it exits at
  // start (not installed, or the port taken) or does not answer within `ready_timeout`.
  AravisFakeCameraProcess(std::string address, std::chrono::milliseconds ready_timeout);
  ~AravisFakeCameraProcess() { stop(); }
  AravisFakeCameraProcess(const AravisFakeCameraProcess&) = delete;
  AravisFakeCameraProcess& operator=(const AravisFakeCameraProcess&) = delete;

  [[nodiscard]] pid_t pid() const { return pid_; }
  [[nodiscard]] const std::string& address() const { return address_; }
  // Starts it again after kill_now() or stop(); nothing when it runs.
  void start();
  // SIGKILL: the camera vanishes as if unplugged, without a goodbye.
  void kill_now();
  // SIGTERM, a second for a clean exit, then SIGKILL: either way the port is free afterwards.
  void stop();

 private:
  std::string address_;
  std::chrono::milliseconds ready_timeout_;
  pid_t pid_ = -1;
};

}  // namespace sta
