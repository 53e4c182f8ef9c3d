#include "algorithms/preprocess/undistort.hpp"

#include "algorithms/preprocess/sensor_model.hpp"

#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>

namespace sta::preprocess {

Undistorter::Undistorter(const CameraModel& camera) : size_(camera.width, camera.height) {
  if (camera.width <= 0 || camera.height <= 0) throw PreprocessError("camera model: resolution must be > 0");
  if (!(camera.fx > 0 && camera.fy > 0)) throw PreprocessError("camera model: intrinsics fx and fy must be > 0");
  const cv::Matx33d K(camera.fx, 0, camera.cx, 0, camera.fy, camera.cy, 0, 0, 1);
  const cv::Vec<double, 5> dist(camera.k1, camera.k2, camera.p1, camera.p2, camera.k3);
  cv::Mat map_x, map_y;
  cv::initUndistortRectifyMap(K, dist, cv::noArray(), K, size_, CV_32FC1, map_x, map_y);
  cv::convertMaps(map_x, map_y, map_xy_, map_frac_, CV_16SC2);
}

void Undistorter::apply(const cv::Mat& in, cv::Mat& out) const {
  if (in.size() != size_)
    throw PreprocessError("undistort input is " + std::to_string(in.cols) + "x" + std::to_string(in.rows) +
                          " but the camera is " + std::to_string(size_.width) + "x" + std::to_string(size_.height));
  cv::remap(in, out, map_xy_, map_frac_, cv::INTER_LINEAR, cv::BORDER_CONSTANT);
}

}  // namespace sta::preprocess
