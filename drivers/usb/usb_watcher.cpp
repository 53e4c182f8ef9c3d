#include "drivers/usb/usb_watcher.hpp"

#include <libusb.h>

#include <algorithm>

namespace sta {
namespace {

UsbDescriptorSummary summarize(libusb_device* dev) {
  UsbDescriptorSummary s;
  libusb_device_descriptor d{};
  if (libusb_get_device_descriptor(dev, &d) != 0) return s;
  s.vendor_id = d.idVendor;
  s.product_id = d.idProduct;
  s.device_class = d.bDeviceClass;
  s.device_subclass = d.bDeviceSubClass;
  s.device_protocol = d.bDeviceProtocol;
  libusb_config_descriptor* config = nullptr;
  if (libusb_get_active_config_descriptor(dev, &config) != 0 &&
      libusb_get_config_descriptor(dev, 0, &config) != 0)
    return s;
  for (int i = 0; i < config->bNumInterfaces; ++i)
    for (int a = 0; a < config->interface[i].num_altsetting; ++a) {
      const auto& alt = config->interface[i].altsetting[a];
      s.interfaces.push_back({alt.bInterfaceClass, alt.bInterfaceSubClass, alt.bInterfaceProtocol});
    }
  libusb_free_config_descriptor(config);
  return s;
}

std::string read_serial(libusb_device* dev) {
  libusb_device_descriptor d{};
  if (libusb_get_device_descriptor(dev, &d) != 0 || d.iSerialNumber == 0) return {};
  libusb_device_handle* h = nullptr;
  if (libusb_open(dev, &h) != 0) return {};  // no permission: the serial stays unknown
  unsigned char buf[256] = {};
  const int n = libusb_get_string_descriptor_ascii(h, d.iSerialNumber, buf, sizeof buf);
  libusb_close(h);
  return n > 0 ? std::string(reinterpret_cast<const char*>(buf), static_cast<size_t>(n)) : std::string();
}

}  // namespace

UsbWatcher::UsbWatcher(Callback callback, bool all_devices) : callback_(std::move(callback)), all_devices_(all_devices) {}

UsbWatcher::~UsbWatcher() { stop(); }

bool UsbWatcher::start() {
  if (running_) return true;
  reason_.clear();
  if (const int r = libusb_init(&ctx_); r != 0) {
    reason_ = std::string("libusb_init failed: ") + libusb_error_name(r);
    ctx_ = nullptr;
    return false;
  }
  if (!libusb_has_capability(LIBUSB_CAP_HAS_HOTPLUG)) {
    reason_ = "libusb has no hot-plug support on this system";
    libusb_exit(ctx_);
    ctx_ = nullptr;
    return false;
  }
  // Arrivals of devices already present are queued now and reported by the thread.
  const int r = libusb_hotplug_register_callback(
      ctx_, static_cast<libusb_hotplug_event>(LIBUSB_HOTPLUG_EVENT_DEVICE_ARRIVED | LIBUSB_HOTPLUG_EVENT_DEVICE_LEFT),
      LIBUSB_HOTPLUG_ENUMERATE, LIBUSB_HOTPLUG_MATCH_ANY, LIBUSB_HOTPLUG_MATCH_ANY, LIBUSB_HOTPLUG_MATCH_ANY,
      [](libusb_context* c, libusb_device* d, libusb_hotplug_event e, void* self) {
        return hotplug_trampoline(c, d, static_cast<int>(e), self);
      },
      this, &handle_);
  if (r != LIBUSB_SUCCESS) {
    reason_ = std::string("libusb_hotplug_register_callback failed: ") + libusb_error_name(r);
    libusb_exit(ctx_);
    ctx_ = nullptr;
    return false;
  }
  running_ = true;
  thread_ = std::thread([this] { loop(); });
  return true;
}

// libusb calls this from its event handling; device I/O (the serial number) is not allowed
// here, so the event is queued for the watcher thread.
int UsbWatcher::hotplug_trampoline(libusb_context*, libusb_device* dev, int event, void* self) {
  auto* w = static_cast<UsbWatcher*>(self);
  std::lock_guard lock(w->pending_mutex_);
  w->pending_.push_back({event == LIBUSB_HOTPLUG_EVENT_DEVICE_ARRIVED ? UsbEvent::Type::arrived : UsbEvent::Type::left,
                         libusb_ref_device(dev)});
  return 0;  // stay registered
}

void UsbWatcher::loop() {
  while (running_) {
    timeval tv{0, 100000};
    libusb_handle_events_timeout_completed(ctx_, &tv, nullptr);
    std::vector<Pending> batch;
    {
      std::lock_guard lock(pending_mutex_);
      batch.swap(pending_);
    }
    for (const auto& p : batch) {
      process(p);
      libusb_unref_device(p.device);
    }
  }
}

void UsbWatcher::process(const Pending& p) {
  const int bus = libusb_get_bus_number(p.device), address = libusb_get_device_address(p.device);
  auto known = std::find_if(present_.begin(), present_.end(),
                            [&](const UsbEvent& e) { return e.bus == bus && e.address == address; });
  UsbEvent e;
  if (p.type == UsbEvent::Type::arrived) {
    if (known != present_.end()) return;  // ENUMERATE and a real arrival can both report a device
    const UsbDescriptorSummary s = summarize(p.device);
    e.kind = classify_usb_device(s);
    e.vendor_id = s.vendor_id;
    e.product_id = s.product_id;
    e.bus = bus;
    e.address = address;
    if (e.kind != UsbCameraKind::none) e.serial = read_serial(p.device);
    present_.push_back(e);
  } else {
    if (known == present_.end()) return;
    e = *known;
    present_.erase(known);
  }
  e.type = p.type;
  if ((all_devices_ || e.kind != UsbCameraKind::none) && callback_) callback_(e);
}

void UsbWatcher::stop() {
  if (!ctx_) return;
  running_ = false;
  // libusb_hotplug_deregister_callback wakes the event loop, so the thread sees running_.
  libusb_hotplug_deregister_callback(ctx_, handle_);
  if (thread_.joinable()) thread_.join();
  for (const auto& p : pending_) libusb_unref_device(p.device);
  pending_.clear();
  present_.clear();
  libusb_exit(ctx_);
  ctx_ = nullptr;
}

}  // namespace sta
