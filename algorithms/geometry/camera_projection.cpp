#include "algorithms/geometry/camera_projection.hpp"

#include <Eigen/Dense>
#include <cmath>

namespace sta {

Eigen::Vector2d project_pinhole(const CameraModel& cam, const Eigen::Vector3d& p_cam) {
  return {cam.fx * p_cam.x() / p_cam.z() + cam.cx, cam.fy * p_cam.y() / p_cam.z() + cam.cy};
}

Eigen::Vector2d undistort_to_normalized(const CameraModel& cam, const Eigen::Vector2d& px) {
  const Eigen::Vector2d target((px.x() - cam.cx) / cam.fx, (px.y() - cam.cy) / cam.fy);
  Eigen::Vector2d n = target;  // distortion is mild: the distorted point is a good start
  for (int it = 0; it < 30; ++it) {
    const Eigen::Vector2d f = distort_normalized<double>(cam, n) - target;
    if (f.squaredNorm() < 1e-26) break;
    // Jacobian by central differences: exact enough for a polynomial this smooth.
    constexpr double h = 1e-7;
    Eigen::Matrix2d J;
    for (int k = 0; k < 2; ++k) {
      Eigen::Vector2d dp = n, dm = n;
      dp[k] += h;
      dm[k] -= h;
      J.col(k) = (distort_normalized<double>(cam, dp) - distort_normalized<double>(cam, dm)) / (2 * h);
    }
    n -= J.lu().solve(f);
  }
  return n;
}

Eigen::Vector2d undistort_pixel(const CameraModel& cam, const Eigen::Vector2d& px) {
  const Eigen::Vector2d n = undistort_to_normalized(cam, px);
  return {cam.fx * n.x() + cam.cx, cam.fy * n.y() + cam.cy};
}

Eigen::Vector3d pixel_ray(const CameraModel& cam, const Eigen::Vector2d& px) {
  const Eigen::Vector2d n = undistort_to_normalized(cam, px);
  return Eigen::Vector3d(n.x(), n.y(), 1.0).normalized();
}

Eigen::Vector2d projected_circle_center_normalized(const Eigen::Vector3d& center_cam,
                                                   const Eigen::Vector3d& normal_cam, double radius) {
  // Plane basis (u, v) orthogonal to the normal; H maps plane coordinates (a, b, 1) to the
  // homogeneous normalised image point. The circle a^2 + b^2 = r^2 maps to the conic
  // M = H^-T diag(1, 1, -r^2) H^-1, whose centre is -M22^-1 m.
  const Eigen::Vector3d n = normal_cam.normalized();
  Eigen::Vector3d u = n.unitOrthogonal();
  Eigen::Vector3d v = n.cross(u);
  Eigen::Matrix3d H;
  H.col(0) = u;
  H.col(1) = v;
  H.col(2) = center_cam;
  const Eigen::Matrix3d Hi = H.inverse();
  const Eigen::Matrix3d C = Eigen::Vector3d(1.0, 1.0, -radius * radius).asDiagonal();
  const Eigen::Matrix3d M = Hi.transpose() * C * Hi;
  const Eigen::Matrix2d M22 = M.topLeftCorner<2, 2>();
  const Eigen::Vector2d m = M.topRightCorner<2, 1>();
  return -M22.ldlt().solve(m);
}

CameraModel scaled_camera(CameraModel c, double s) {
  if (s == 1.0) return c;
  c.width = static_cast<int>(std::lround(c.width * s));
  c.height = static_cast<int>(std::lround(c.height * s));
  c.fx *= s;
  c.fy *= s;
  c.cx = (c.cx + 0.5) * s - 0.5;
  c.cy = (c.cy + 0.5) * s - 0.5;
  // The calibration's pixel sigmas are pixels of this sensor too (k1, k2 are normalised).
  c.calibration_sigma.fx *= s;
  c.calibration_sigma.fy *= s;
  c.calibration_sigma.cx *= s;
  c.calibration_sigma.cy *= s;
  c.pixel_pitch_um /= s;
  c.diffraction_psf_sigma_px *= s;
  c.name += "_x" + std::to_string(s);
  return c;
}

}  // namespace sta
