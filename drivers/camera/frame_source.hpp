// Where the simulated camera's pixels come from. The simulated backend asks its source
// for one frame at a time; the source follows the ICD sensor model (see
// simulators/render for the physically based scene renderer, and the test pattern in
// drivers/camera for a source of known radiance).
#pragma once

#include <opencv2/core.hpp>

#include <cstdint>

namespace sta {

struct FrameRequest {
  double exposure_us = 0.0;
  double gain = 1.0;          // analogue gain multiplier (1 = ICD gain_e_per_dn)
  int roi_x = 0, roi_y = 0, roi_width = 0, roi_height = 0;  // 0 width = full sensor
  uint64_t frame_index = 0;   // drives the temporal noise sequence (same index, same noise)
};

class FrameSource {
 public:
  virtual ~FrameSource() = default;
  // Returns a CV_16UC1 image of raw DN values (black level included, 0..2^bits-1).
  virtual cv::Mat render(const FrameRequest& request) = 0;
  [[nodiscard]] virtual int width() const = 0;
  [[nodiscard]] virtual int height() const = 0;
};

}  // namespace sta
