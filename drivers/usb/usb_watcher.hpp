// Watches USB for cameras arriving and leaving (libusb hot-plug callbacks, serviced by one
// small thread). Devices already plugged in are reported as `arrived` at start.
#pragma once

#include "drivers/usb/usb_device_class.hpp"

#include <atomic>
#include <functional>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

struct libusb_context;
struct libusb_device;

namespace sta {

struct UsbEvent {
  enum class Type { arrived, left } type = Type::arrived;
  UsbCameraKind kind = UsbCameraKind::none;
  uint16_t vendor_id = 0, product_id = 0;
  int bus = 0, address = 0;
  std::string serial;  // empty when the device cannot be opened to read it (permissions)
  [[nodiscard]] std::string id() const { return usb_id_string(vendor_id, product_id); }
};

class UsbWatcher {
 public:
  using Callback = std::function<void(const UsbEvent&)>;

  // all_devices: report every USB device, not only USB3 Vision and UVC cameras.
  explicit UsbWatcher(Callback callback, bool all_devices = false);
  ~UsbWatcher();
  UsbWatcher(const UsbWatcher&) = delete;
  UsbWatcher& operator=(const UsbWatcher&) = delete;

  // False (with unavailable_reason()) when libusb cannot start or has no hot-plug support
  // on this system; the caller then falls back to periodic reconnect attempts.
  bool start();
  void stop();
  [[nodiscard]] bool running() const { return running_; }
  [[nodiscard]] const std::string& unavailable_reason() const { return reason_; }

 private:
  struct Pending {
    UsbEvent::Type type;
    libusb_device* device;  // referenced until processed
  };
  static int hotplug_trampoline(libusb_context* ctx, libusb_device* dev, int event, void* self);
  void loop();
  void process(const Pending& p);

  Callback callback_;
  bool all_devices_;
  libusb_context* ctx_ = nullptr;
  int handle_ = 0;
  std::atomic<bool> running_{false};
  std::string reason_;
  std::thread thread_;
  std::mutex pending_mutex_;
  std::vector<Pending> pending_;
  // What each present device was when it arrived: a device that left can no longer be read.
  std::vector<UsbEvent> present_;
};

}  // namespace sta
