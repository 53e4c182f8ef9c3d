#include "algorithms/model/icd_types.hpp"

#include "algorithms/geometry/pose.hpp"

#include <cmath>
#include <stdexcept>

namespace sta {

Eigen::Matrix<double, 6, 6> CalibrationUncertainty::covariance() const {
  const Eigen::Matrix<double, 6, 1> s = (Eigen::Matrix<double, 6, 1>() << fx, fy, cx, cy, k1, k2).finished();
  Eigen::Matrix<double, 6, 6> C = s.cwiseAbs2().asDiagonal();
  C(0, 1) = C(1, 0) = fx * fy;
  return C;
}

double CameraModel::half_diagonal_px() const {
  return 0.5 * std::hypot(static_cast<double>(width), static_cast<double>(height));
}

double CameraModel::vignetting_at(double x_px, double y_px) const {
  const double r = std::hypot(x_px - cx, y_px - cy) / half_diagonal_px();
  const double r2 = r * r;
  return 1.0 + vignetting_a1 * r2 + vignetting_a2 * r2 * r2;
}

double CameraModel::defocus_blur_px(double z_m) const {
  const double f = focal_length_mm * 1e-3;
  const double s = focus_distance_m;
  const double c_m = (f / f_number) * f / (s - f) * std::abs(z_m - s) / z_m;
  return c_m / (pixel_pitch_um * 1e-6);
}

std::vector<Eigen::Vector3d> BitCarouselModel::static_bolt_centers() const {
  std::vector<Eigen::Vector3d> out;
  out.reserve(static_bolts.angles_deg.size());
  for (double a : static_bolts.angles_deg) {
    out.emplace_back(static_bolts.ring_radius_m * std::cos(deg2rad(a)),
                     static_bolts.ring_radius_m * std::sin(deg2rad(a)), static_bolts.z_m);
  }
  return out;
}

std::vector<Eigen::Vector3d> BitCarouselModel::dynamic_bolt_centers(double hub_rotation_deg) const {
  std::vector<Eigen::Vector3d> out;
  out.reserve(dynamic_bolts.angles_deg.size());
  for (double a : dynamic_bolts.angles_deg) {
    const double t = deg2rad(a + hub_rotation_deg);
    out.emplace_back(dynamic_bolts.ring_radius_m * std::cos(t),
                     dynamic_bolts.ring_radius_m * std::sin(t), dynamic_bolts.z_m);
  }
  return out;
}

int OsContainerModel::slot_count() const {
  int n = 0;
  for (const auto& ring : slot_rings) n += static_cast<int>(ring.angles_deg.size());
  return n;
}

Eigen::Vector3d OsContainerModel::slot_center(int index) const {
  if (index < 0) throw std::out_of_range("slot index " + std::to_string(index) + " is negative");
  int i = index;
  for (const auto& ring : slot_rings) {
    if (i < static_cast<int>(ring.angles_deg.size())) {
      const double t = deg2rad(ring.angles_deg[static_cast<size_t>(i)]);
      const double r = ring.ring_radius_m;
      return {r * std::cos(t), r * std::sin(t), dome_z(r) + top_above_dome_m};
    }
    i -= static_cast<int>(ring.angles_deg.size());
  }
  throw std::out_of_range("slot index " + std::to_string(index) + " is beyond the model's " +
                          std::to_string(slot_count()) + " slots");
}

}  // namespace sta
