// Frame information stamped into the first pixels of a 16-bit frame, as cameras embed it (FLIR's
// "embedded image information"): what the sensor really applied to that frame, so that a
// frame taken at another exposure than the one the camera acknowledged is caught from the
// frame itself. `sta sim-gige --frame-info` writes it; AravisCamera reads it.
// Layout: kFrameInfoWords little-endian 16-bit words: two magic words no 12-bit pixel can
// hold, the exposure in whole microseconds (low, high 16 bits), the gain in hundredths.
#pragma once

#include <opencv2/core.hpp>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <optional>

namespace sta {

inline constexpr uint16_t kFrameInfoMagic0 = 0x5354, kFrameInfoMagic1 = 0x4649;  // "ST", "FI"
inline constexpr int kFrameInfoWords = 5;

struct FrameInfoStamp {
  double exposure_us = 0, gain = 0;
};

// Writes the stamp over the first kFrameInfoWords pixels of little-endian 16-bit data.
inline void write_frame_info_stamp(uint8_t* data, unsigned exposure_us, double gain) {
  const uint16_t words[kFrameInfoWords] = {kFrameInfoMagic0, kFrameInfoMagic1, static_cast<uint16_t>(exposure_us & 0xffff),
                                           static_cast<uint16_t>(exposure_us >> 16),
                                           static_cast<uint16_t>(std::lround(std::clamp(gain * 100.0, 0.0, 65535.0)))};
  for (int k = 0; k < kFrameInfoWords; ++k) {
    data[2 * k] = static_cast<uint8_t>(words[k] & 0xff);
    data[2 * k + 1] = static_cast<uint8_t>(words[k] >> 8);
  }
}

// The stamp of a CV_16UC1 frame, if it carries one; the stamp's pixels then take the value of
// the pixel after them, so that no pixel is out of the sensor's 12-bit range.
inline std::optional<FrameInfoStamp> take_frame_info_stamp(cv::Mat& image) {
  if (image.type() != CV_16UC1 || image.cols <= kFrameInfoWords || image.rows < 1) return std::nullopt;
  auto* p = image.ptr<uint16_t>(0);
  if (p[0] != kFrameInfoMagic0 || p[1] != kFrameInfoMagic1) return std::nullopt;
  FrameInfoStamp s{static_cast<double>(uint32_t(p[2]) | uint32_t(p[3]) << 16), p[4] / 100.0};
  std::fill(p, p + kFrameInfoWords, p[kFrameInfoWords]);
  return s;
}

}  // namespace sta
