#include "drivers/usb/usb_device_class.hpp"

#include <cstdio>

namespace sta {

const char* to_string(UsbCameraKind kind) {
  switch (kind) {
    case UsbCameraKind::none: return "none";
    case UsbCameraKind::usb3_vision: return "USB3 Vision";
    case UsbCameraKind::uvc: return "UVC";
  }
  return "unknown";
}

UsbCameraKind classify_usb_device(const UsbDescriptorSummary& d) {
  bool uvc = false;
  for (const auto& i : d.interfaces) {
    // The U3V interface decides even when the device descriptor does not announce the
    // IAD triple (some cameras report class 0 at device level).
    if (i.cls == kUsbClassMiscellaneous && i.subclass == kUsbSubclassU3V) return UsbCameraKind::usb3_vision;
    if (i.cls == kUsbClassVideo && (i.subclass == 0x01 || i.subclass == 0x02)) uvc = true;
  }
  return uvc ? UsbCameraKind::uvc : UsbCameraKind::none;
}

std::string usb_id_string(uint16_t vendor_id, uint16_t product_id) {
  char buf[16];
  std::snprintf(buf, sizeof buf, "%04x:%04x", vendor_id, product_id);
  return buf;
}

}  // namespace sta
