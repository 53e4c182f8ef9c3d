// Distortion correction: an undistorted image with the SAME intrinsics (fx, fy, cx, cy)
// and no distortion, so that a pixel of it equals sta::undistort_pixel of the distorted
// pixel. The remap table is built once per camera model, in OpenCV's fixed-point form
// (source pixel + 1/32 px fraction). On a CPU with AVX2, 8-bit images (what the detectors
// take) are remapped here, gathering eight source pixel pairs at a time, with OpenCV's
// bilinear weights and rounding: the output equals cv::remap's bit for bit, at about a third
// of its time. Other depths and CPUs go through cv::remap.
#pragma once

#include "algorithms/model/icd_types.hpp"

#include <opencv2/core.hpp>

#include <vector>

namespace sta::preprocess {

class Undistorter {
 public:
  explicit Undistorter(const CameraModel& camera);

  // in: the camera's size, any depth OpenCV remaps (CV_8U, CV_16U, CV_32F); outside the
  // distorted image the output is 0. out is reused. Rows are split over OpenCV's thread pool.
  void apply(const cv::Mat& in, cv::Mat& out) const;
  [[nodiscard]] cv::Size size() const { return size_; }

 private:
  cv::Size size_;
  cv::Mat map_xy_;   // CV_16SC2 integer source positions
  cv::Mat map_frac_; // CV_16UC1 interpolation table index: 32 * y fraction + x fraction
  // Per output row, the columns [lo, hi) whose 2x2 source neighbourhood lies inside the
  // image with a 4-byte read to spare (the vector path); the rest take the border path.
  std::vector<int> inner_lo_, inner_hi_;
};

}  // namespace sta::preprocess
