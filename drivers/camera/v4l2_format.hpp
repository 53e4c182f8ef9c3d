// The pure parts of the V4L2 backend, factored out so they are tested without a device:
// pixel-format conversion (GREY, Y16, Y10, Y12 and the MIPI-packed Y10P, Y12P) to the DN
// images of camera.hpp, exposure and gain mapping onto a queried control range, and the
// ROI <-> crop rectangle mapping.
#pragma once

#include "drivers/camera/camera.hpp"

#include <cstddef>
#include <cstdint>
#include <optional>
#include <vector>

namespace sta::v4l2 {

constexpr uint32_t fourcc(char a, char b, char c, char d) {
  return static_cast<uint32_t>(static_cast<unsigned char>(a)) |
         (static_cast<uint32_t>(static_cast<unsigned char>(b)) << 8) |
         (static_cast<uint32_t>(static_cast<unsigned char>(c)) << 16) |
         (static_cast<uint32_t>(static_cast<unsigned char>(d)) << 24);
}
inline constexpr uint32_t kGrey = fourcc('G', 'R', 'E', 'Y');
inline constexpr uint32_t kY10 = fourcc('Y', '1', '0', ' ');
inline constexpr uint32_t kY12 = fourcc('Y', '1', '2', ' ');
inline constexpr uint32_t kY16 = fourcc('Y', '1', '6', ' ');
inline constexpr uint32_t kY10P = fourcc('Y', '1', '0', 'P');  // MIPI RAW10: 4 pixels in 5 bytes
inline constexpr uint32_t kY12P = fourcc('Y', '1', '2', 'P');  // MIPI RAW12: 2 pixels in 3 bytes

std::string fourcc_name(uint32_t code);

// The camera.hpp format a fourcc is delivered as (Y10 is a 10-bit DN in a Mono12-style
// 16-bit container), or nothing for formats this backend does not read.
std::optional<PixelFormat> delivered_format(uint32_t code);

// The fourcc to ask the device for, from those it offers, for a requested format;
// prefers unpacked over packed and deeper over shallower.
std::optional<uint32_t> choose_fourcc(PixelFormat wanted, const std::vector<uint32_t>& offered);

// Minimum bytes per line of a fourcc at a width.
size_t min_bytes_per_line(uint32_t code, int width);

// One V4L2 buffer to a CV_8UC1 (GREY) or CV_16UC1 image of DN values (little-endian words;
// packed formats unpacked). Throws CameraError(device_error) naming the fourcc when the
// buffer is shorter than the format needs.
cv::Mat convert_frame(uint32_t code, const uint8_t* data, size_t bytes, int width, int height,
                      size_t bytes_per_line);

struct ControlRange {
  int64_t minimum = 0, maximum = 0, step = 1, default_value = 0;
};

// Nearest value on the control's grid (minimum + k * step), clamped to the range.
int64_t to_control(double value, const ControlRange& range);

// V4L2_CID_EXPOSURE_ABSOLUTE counts 100 us units.
int64_t exposure_us_to_units(double us, const ControlRange& range);
double units_to_exposure_us(int64_t units);

// ROI (0 size = all) to an absolute crop rectangle inside the crop bounds, and back.
struct Rect {
  int left = 0, top = 0, width = 0, height = 0;
};
// Throws CameraError(invalid_parameter) naming the ROI when it leaves the bounds.
Rect roi_to_crop(const Roi& roi, const Rect& bounds);
Roi crop_to_roi(const Rect& crop, const Rect& bounds);

}  // namespace sta::v4l2
