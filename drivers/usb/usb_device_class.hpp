// Which USB devices are cameras: pure classification from descriptor values.
//   USB3 Vision (U3V spec 1.x): device class 0xEF/0x02/0x01 (miscellaneous, interface
//     association) and an interface of class 0xEF (miscellaneous), subclass 0x05
//     (protocol 0 control, 1 event, 2 streaming).
//   UVC: an interface of class 0x0E (video), subclass 1 (control) or 2 (streaming).
#pragma once

#include <cstdint>
#include <string>
#include <vector>

namespace sta {

struct UsbInterfaceClass {
  uint8_t cls = 0, subclass = 0, protocol = 0;
};

struct UsbDescriptorSummary {
  uint16_t vendor_id = 0, product_id = 0;
  uint8_t device_class = 0, device_subclass = 0, device_protocol = 0;
  std::vector<UsbInterfaceClass> interfaces;  // every alternate setting of the active config
};

enum class UsbCameraKind { none, usb3_vision, uvc };
const char* to_string(UsbCameraKind kind);

inline constexpr uint8_t kUsbClassMiscellaneous = 0xEF;
inline constexpr uint8_t kUsbSubclassU3V = 0x05;
inline constexpr uint8_t kUsbClassVideo = 0x0E;

UsbCameraKind classify_usb_device(const UsbDescriptorSummary& d);

// "vvvv:pppp" in lower-case hex, as lsusb prints it.
std::string usb_id_string(uint16_t vendor_id, uint16_t product_id);

}  // namespace sta
