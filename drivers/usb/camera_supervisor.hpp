// Keeps one camera connected. It learns of a loss from the camera itself (the stream error
// handler, or a `disconnected` error the owner reports) or from USB hot-plug (`left` of the
// matching device), and reconnects when the matching device arrives again — or, for
// cameras without USB events (GigE), by retrying at a fixed interval.
// Reconnects run on the supervisor's own thread: never on the camera's acquisition thread.
#pragma once

#include "drivers/camera/camera.hpp"
#include "drivers/usb/usb_watcher.hpp"

#include <condition_variable>
#include <mutex>
#include <thread>

namespace sta {

// Which USB device is "our" camera; 0 / empty fields match anything.
struct UsbCameraMatch {
  uint16_t vendor_id = 0, product_id = 0;
  std::string serial;
  [[nodiscard]] bool matches(const UsbEvent& e) const;
};

struct CameraSupervisorOptions {
  UsbCameraMatch match;
  // A device that has just arrived needs a moment to enumerate its interfaces: try this
  // often, this far apart, before waiting for the next event.
  int attempts_per_arrival = 5;
  std::chrono::milliseconds attempt_interval{500};
  // > 0: also retry this often while disconnected, whatever USB says (GigE cameras).
  std::chrono::milliseconds poll_interval{0};
};

class CameraSupervisor {
 public:
  enum class State { connected, disconnected };

  // Installs itself as the camera's stream error handler. The camera must outlive it.
  CameraSupervisor(Camera& camera, CameraSupervisorOptions options);
  ~CameraSupervisor();
  CameraSupervisor(const CameraSupervisor&) = delete;
  CameraSupervisor& operator=(const CameraSupervisor&) = delete;

  void on_usb_event(const UsbEvent& event);          // from UsbWatcher (any thread)
  void on_camera_error(const CameraError& error);  // e.g. a grab() that threw

  [[nodiscard]] State state() const;
  [[nodiscard]] int reconnects() const;
  // Blocks until the state is `s` or the time is up; true when reached.
  bool wait_for(State s, std::chrono::milliseconds limit) const;

 private:
  void loop();

  Camera& camera_;
  CameraSupervisorOptions options_;
  mutable std::mutex mutex_;
  mutable std::condition_variable cv_;
  State state_ = State::connected;
  int attempts_left_ = 0;  // granted by a matching arrival
  int reconnects_ = 0;
  bool stop_ = false;
  std::thread thread_;
};

const char* to_string(CameraSupervisor::State s);

}  // namespace sta
