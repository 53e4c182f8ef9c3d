// Projection through the ICD camera model (pinhole + Brown-Conrady, OpenCV order).
// Pure functions; templated where Ceres needs to differentiate through them.
#pragma once

#include "algorithms/model/icd_types.hpp"

#include <Eigen/Core>
#include <optional>

namespace sta {

// Applies the distortion to normalised coordinates (x/z, y/z).
template <typename T>
Eigen::Matrix<T, 2, 1> distort_normalized(const CameraModel& cam, const Eigen::Matrix<T, 2, 1>& n) {
  const T x = n.x(), y = n.y();
  const T r2 = x * x + y * y;
  const T radial = T(1.0) + r2 * (T(cam.k1) + r2 * (T(cam.k2) + r2 * T(cam.k3)));
  const T xd = x * radial + T(2.0 * cam.p1) * x * y + T(cam.p2) * (r2 + T(2.0) * x * x);
  const T yd = y * radial + T(cam.p1) * (r2 + T(2.0) * y * y) + T(2.0 * cam.p2) * x * y;
  return {xd, yd};
}

template <typename T>
Eigen::Matrix<T, 2, 1> normalized_to_pixel(const CameraModel& cam, const Eigen::Matrix<T, 2, 1>& nd) {
  return {T(cam.fx) * nd.x() + T(cam.cx), T(cam.fy) * nd.y() + T(cam.cy)};
}

// Projects a point in the camera frame (z > 0) to distorted pixel coordinates.
template <typename T>
Eigen::Matrix<T, 2, 1> project_point(const CameraModel& cam, const Eigen::Matrix<T, 3, 1>& p_cam) {
  const Eigen::Matrix<T, 2, 1> n(p_cam.x() / p_cam.z(), p_cam.y() / p_cam.z());
  return normalized_to_pixel(cam, distort_normalized(cam, n));
}

// Pinhole projection without distortion.
Eigen::Vector2d project_pinhole(const CameraModel& cam, const Eigen::Vector3d& p_cam);

// Inverts the distortion: distorted pixel -> undistorted normalised coordinates.
// Gauss-Newton on the forward model, converged to 1e-12 in normalised units.
Eigen::Vector2d undistort_to_normalized(const CameraModel& cam, const Eigen::Vector2d& px);

// Distorted pixel -> undistorted pixel (same intrinsics, no distortion).
Eigen::Vector2d undistort_pixel(const CameraModel& cam, const Eigen::Vector2d& px);

// Unit ray in the camera frame through a distorted pixel.
Eigen::Vector3d pixel_ray(const CameraModel& cam, const Eigen::Vector2d& px);

// Image-plane centre of the projection of a 3D circle (centre c, unit normal n, radius r,
// all in the camera frame) under the pinhole model: the centre of the image ellipse, which
// is not the projection of the circle centre. Returned in undistorted normalised coordinates.
Eigen::Vector2d projected_circle_center_normalized(const Eigen::Vector3d& center_cam,
                                                   const Eigen::Vector3d& normal_cam, double radius);

// The camera with its sensor scaled by `s` (0.5: half resolution; tests and fast
// simulation): the same field of view, pixel (0,0) still centred at 0 (the ICD convention),
// the diffraction PSF and the pixel pitch scaled with it.
CameraModel scaled_camera(CameraModel cam, double s);

}  // namespace sta
