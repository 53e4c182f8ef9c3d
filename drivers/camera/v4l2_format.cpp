#include "drivers/camera/v4l2_format.hpp"

#include <algorithm>
#include <cmath>
#include <string>

namespace sta::v4l2 {

std::string fourcc_name(uint32_t code) {
  std::string s;
  for (int k = 0; k < 4; ++k) {
    const char c = static_cast<char>((code >> (8 * k)) & 0xff);
    s += (c >= 32 && c < 127) ? c : '?';
  }
  while (!s.empty() && s.back() == ' ') s.pop_back();
  return s;
}

std::optional<PixelFormat> delivered_format(uint32_t code) {
  if (code == kGrey) return PixelFormat::mono8;
  if (code == kY10 || code == kY12 || code == kY10P || code == kY12P) return PixelFormat::mono12;
  if (code == kY16) return PixelFormat::mono16;
  return std::nullopt;
}

std::optional<uint32_t> choose_fourcc(PixelFormat wanted, const std::vector<uint32_t>& offered) {
  std::vector<uint32_t> preference;
  switch (wanted) {
    case PixelFormat::mono8: preference = {kGrey}; break;
    case PixelFormat::mono12: preference = {kY12, kY12P, kY10, kY10P}; break;
    case PixelFormat::mono16: preference = {kY16}; break;
  }
  for (uint32_t p : preference)
    if (std::find(offered.begin(), offered.end(), p) != offered.end()) return p;
  return std::nullopt;
}

size_t min_bytes_per_line(uint32_t code, int width) {
  const auto w = static_cast<size_t>(width);
  if (code == kGrey) return w;
  if (code == kY10P) return (w * 5 + 3) / 4;
  if (code == kY12P) return (w * 3 + 1) / 2;
  return 2 * w;
}

cv::Mat convert_frame(uint32_t code, const uint8_t* data, size_t bytes, int width, int height,
                      size_t bytes_per_line) {
  if (!delivered_format(code))
    throw CameraError(CameraErrorKind::invalid_parameter, "v4l2: pixel format " + fourcc_name(code) + " is not supported");
  if (width <= 0 || height <= 0)
    throw CameraError(CameraErrorKind::device_error, "v4l2: frame size " + std::to_string(width) + "x" +
                                                         std::to_string(height) + " is not positive");
  const size_t line = std::max(bytes_per_line, min_bytes_per_line(code, width));
  const size_t need = line * static_cast<size_t>(height - 1) + min_bytes_per_line(code, width);
  if (data == nullptr || bytes < need)
    throw CameraError(CameraErrorKind::device_error, "v4l2: " + fourcc_name(code) + " buffer holds " +
                                                         std::to_string(bytes) + " bytes, " + std::to_string(width) +
                                                         "x" + std::to_string(height) + " needs " + std::to_string(need));
  if (code == kGrey) {
    cv::Mat out(height, width, CV_8UC1);
    for (int y = 0; y < height; ++y) std::copy_n(data + line * static_cast<size_t>(y), width, out.ptr<uint8_t>(y));
    return out;
  }
  cv::Mat out(height, width, CV_16UC1);
  for (int y = 0; y < height; ++y) {
    const uint8_t* s = data + line * static_cast<size_t>(y);
    auto* d = out.ptr<uint16_t>(y);
    if (code == kY10P) {
      // Bytes 0..3: the 8 high bits of pixels 0..3; byte 4: their 2 low bits, pixel 0 lowest.
      for (int x = 0; x < width; ++x) {
        const uint8_t* g = s + (x / 4) * 5;
        const int k = x % 4;
        d[x] = static_cast<uint16_t>((g[k] << 2) | ((g[4] >> (2 * k)) & 0x3));
      }
    } else if (code == kY12P) {
      // Bytes 0, 1: the 8 high bits of pixels 0, 1; byte 2: low nibble pixel 0, high nibble pixel 1.
      for (int x = 0; x < width; ++x) {
        const uint8_t* g = s + (x / 2) * 3;
        const int k = x % 2;
        d[x] = static_cast<uint16_t>((g[k] << 4) | ((g[2] >> (4 * k)) & 0xf));
      }
    } else {
      // Y10, Y12, Y16: little-endian 16-bit words; Y10/Y12 keep their DN in the low bits.
      const uint16_t mask = code == kY10 ? 0x03ff : code == kY12 ? 0x0fff : 0xffff;
      for (int x = 0; x < width; ++x)
        d[x] = static_cast<uint16_t>((s[2 * x] | (s[2 * x + 1] << 8)) & mask);
    }
  }
  return out;
}

int64_t to_control(double value, const ControlRange& r) {
  const int64_t step = r.step > 0 ? r.step : 1;
  if (!std::isfinite(value)) return r.default_value;
  const double k = std::round((value - static_cast<double>(r.minimum)) / static_cast<double>(step));
  const int64_t max_k = (r.maximum - r.minimum) / step;  // the largest grid point inside the range
  return r.minimum + std::clamp<int64_t>(static_cast<int64_t>(std::max(0.0, std::min(k, 9e18))), 0, max_k) * step;
}

int64_t exposure_us_to_units(double us, const ControlRange& range) { return to_control(us / 100.0, range); }

double units_to_exposure_us(int64_t units) { return static_cast<double>(units) * 100.0; }

Rect roi_to_crop(const Roi& roi, const Rect& b) {
  const int w = roi.width == 0 ? b.width - roi.x : roi.width;
  const int h = roi.height == 0 ? b.height - roi.y : roi.height;
  if (roi.x < 0 || roi.y < 0 || w <= 0 || h <= 0 || roi.x + w > b.width || roi.y + h > b.height)
    throw CameraError(CameraErrorKind::invalid_parameter,
                      "ROI x=" + std::to_string(roi.x) + " y=" + std::to_string(roi.y) + " w=" + std::to_string(roi.width) +
                          " h=" + std::to_string(roi.height) + " lies outside the " + std::to_string(b.width) + "x" +
                          std::to_string(b.height) + " crop bounds");
  return {b.left + roi.x, b.top + roi.y, w, h};
}

Roi crop_to_roi(const Rect& c, const Rect& b) { return {c.left - b.left, c.top - b.top, c.width, c.height}; }

}  // namespace sta::v4l2
