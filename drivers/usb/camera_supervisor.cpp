#include "drivers/usb/camera_supervisor.hpp"

namespace sta {

bool UsbCameraMatch::matches(const UsbEvent& e) const {
  if (e.kind == UsbCameraKind::none) return false;
  if (vendor_id != 0 && e.vendor_id != vendor_id) return false;
  if (product_id != 0 && e.product_id != product_id) return false;
  // A serial we could not read (permissions) does not rule the device out.
  if (!serial.empty() && !e.serial.empty() && e.serial != serial) return false;
  return true;
}

const char* to_string(CameraSupervisor::State s) {
  return s == CameraSupervisor::State::connected ? "connected" : "disconnected";
}

CameraSupervisor::CameraSupervisor(Camera& camera, CameraSupervisorOptions options)
    : camera_(camera), options_(std::move(options)) {
  camera_.set_stream_error_handler([this](const CameraError& e) { on_camera_error(e); });
  thread_ = std::thread([this] { loop(); });
}

CameraSupervisor::~CameraSupervisor() {
  {
    std::lock_guard lock(mutex_);
    stop_ = true;
  }
  cv_.notify_all();
  thread_.join();
  camera_.set_stream_error_handler(nullptr);
}

void CameraSupervisor::on_usb_event(const UsbEvent& e) {
  if (!options_.match.matches(e)) return;
  std::lock_guard lock(mutex_);
  if (e.type == UsbEvent::Type::left) {
    state_ = State::disconnected;
    attempts_left_ = 0;
  } else if (state_ == State::disconnected) {
    attempts_left_ = options_.attempts_per_arrival;
  }
  cv_.notify_all();
}

void CameraSupervisor::on_camera_error(const CameraError& e) {
  if (e.kind() != CameraErrorKind::disconnected) return;
  std::lock_guard lock(mutex_);
  state_ = State::disconnected;
  cv_.notify_all();
}

CameraSupervisor::State CameraSupervisor::state() const {
  std::lock_guard lock(mutex_);
  return state_;
}

int CameraSupervisor::reconnects() const {
  std::lock_guard lock(mutex_);
  return reconnects_;
}

bool CameraSupervisor::wait_for(State s, std::chrono::milliseconds limit) const {
  std::unique_lock lock(mutex_);
  return cv_.wait_for(lock, limit, [&] { return state_ == s; });
}

void CameraSupervisor::loop() {
  std::unique_lock lock(mutex_);
  while (!stop_) {
    const bool polling = options_.poll_interval.count() > 0;
    if (state_ == State::connected || (attempts_left_ == 0 && !polling)) {
      cv_.wait(lock, [&] { return stop_ || (state_ == State::disconnected && (attempts_left_ > 0 || polling)); });
      continue;
    }
    if (attempts_left_ > 0) --attempts_left_;
    lock.unlock();
    const bool back = camera_.reconnect();
    lock.lock();
    if (back) {
      state_ = State::connected;
      attempts_left_ = 0;
      ++reconnects_;
      cv_.notify_all();
      continue;
    }
    const auto pause = attempts_left_ > 0 ? options_.attempt_interval : options_.poll_interval;
    if (pause.count() > 0) cv_.wait_for(lock, pause, [&] { return stop_; });
  }
}

}  // namespace sta
