// Distortion correction: an undistorted image with the SAME intrinsics (fx, fy, cx, cy)
// and no distortion, so that a pixel of it equals sta::undistort_pixel of the distorted
// pixel. The remap table is built once per camera model, in OpenCV's fixed-point form.
#pragma once

#include "algorithms/model/icd_types.hpp"

#include <opencv2/core.hpp>

namespace sta::preprocess {

class Undistorter {
 public:
  explicit Undistorter(const CameraModel& camera);

  // in: the camera's size, any depth OpenCV remaps (CV_8U, CV_16U, CV_32F). out is reused.
  void apply(const cv::Mat& in, cv::Mat& out) const;
  [[nodiscard]] cv::Size size() const { return size_; }

 private:
  cv::Size size_;
  cv::Mat map_xy_;   // CV_16SC2 integer source positions
  cv::Mat map_frac_; // CV_16UC1 interpolation table index
};

}  // namespace sta::preprocess
