// A small independent renderer of the OS container face for the detector tests: supersampled
// ray casting of the ICD model (paraboloid dome, slot bosses with their holes, inserted tubes
// with cap and core, distractor bolts, plates) through the distorting camera, Lambertian sun
// plus sky, Gaussian blur, noise. It knows nothing of the detector; it is the test's truth.
#pragma once

#include "algorithms/geometry/camera_projection.hpp"
#include "algorithms/geometry/pose.hpp"
#include "algorithms/model/icd_types.hpp"
#include "tests/support/undistort_grid.hpp"

#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>
#include <random>
#include <vector>

namespace sta::test {

struct SynthOs {
  std::vector<bool> occupied;                        // per slot; empty: none
  Eigen::Vector3d sun_target = Eigen::Vector3d(0.3, 0.5, 0.8).normalized();  // towards the sun, target frame
  double sky = 0.25;                                 // sky light, relative to a face-on sun
  double blur_sigma_px = 0.9;
  double noise_rel = 0.01;                           // Gaussian noise relative to the chamfer's radiance
  int supersample = 3;
  unsigned seed = 1;
  // Cast shadows laid in the image: the sun is blocked inside each straight band (its edges
  // ramp over penumbra_px), so shadow edges cross rims, holes and caps as a low sun's long
  // shadows lay them (this renderer casts none of its own); sky light stays.
  struct ShadowBand {
    Eigen::Vector2d point = Eigen::Vector2d::Zero();   // on the band's first edge, pixels
    Eigen::Vector2d normal = Eigen::Vector2d::UnitX();  // across the band, into it
    double width_px = 40.0, penumbra_px = 2.0;
  };
  std::vector<ShadowBand> shadow_bands;
};

namespace synth_os_detail {

// Nearest positive t of the ray o + t d on the vertical cylinder |xy - c| = r, z0 <= z <= z1.
inline double hit_cylinder(const Eigen::Vector3d& o, const Eigen::Vector3d& d, const Eigen::Vector2d& c, double r, double z0,
                           double z1) {
  const double ox = o.x() - c.x(), oy = o.y() - c.y();
  const double a = d.x() * d.x() + d.y() * d.y();
  if (a < 1e-18) return -1;
  const double b = 2 * (ox * d.x() + oy * d.y()), cc = ox * ox + oy * oy - r * r;
  const double disc = b * b - 4 * a * cc;
  if (disc < 0) return -1;
  const double t = (-b - std::sqrt(disc)) / (2 * a);  // the outer wall, seen from outside
  if (t <= 0) return -1;
  const double z = o.z() + t * d.z();
  return z >= z0 && z <= z1 ? t : -1;
}

}  // namespace synth_os_detail

// Linear radiance (CV_32F, face-on sunlit chamfer ~ 1000) of the face seen at T_cam_target.
inline cv::Mat render_os(const CameraModel& cam, const OsContainerModel& m, const Pose& T_cam_target, const SynthOs& opt) {
  using synth_os_detail::hit_cylinder;
  auto mat = [&](const char* n) { return m.materials.at(n).albedo; };
  const double a_face = mat("face"), a_slot = mat("slot"), a_chamfer = mat("chamfer"), a_cap = mat("tube_cap"),
               a_core = mat("tube_core"), a_bolt = mat("bolt"), a_plate = mat("plate");
  struct Slot {
    Eigen::Vector2d c;
    double top;
    bool tube;
  };
  std::vector<Slot> slots;
  for (int i = 0; i < m.slot_count(); ++i) {
    const Eigen::Vector3d c = m.slot_center(i);
    slots.push_back({c.head<2>(), c.z(), !opt.occupied.empty() && opt.occupied[static_cast<size_t>(i)]});
  }
  std::vector<Eigen::Vector2d> bolts;
  for (double a : m.distractor_bolts.angles_deg)
    bolts.emplace_back(m.distractor_bolts.ring_radius_m * std::cos(deg2rad(a)), m.distractor_bolts.ring_radius_m * std::sin(deg2rad(a)));
  const Eigen::Vector3d s = opt.sun_target.normalized();
  double sun_seen = 1.0;  // of the current sample: the shadow bands' share of the sun
  auto shade = [&](const Eigen::Vector3d& n) { return opt.sky + sun_seen * std::max(0.0, n.dot(s)); };
  auto sun_at = [&](double x, double y) {
    double lit = 1.0;
    for (const auto& b : opt.shadow_bands) {
      const double d = b.normal.normalized().dot(Eigen::Vector2d(x, y) - b.point), h = 0.5 * b.penumbra_px;
      auto ramp = [&](double t) { return std::clamp(0.5 + t / std::max(2.0 * h, 1e-9), 0.0, 1.0); };
      lit *= 1.0 - ramp(d) * ramp(b.width_px - d);  // inside: both ramps 1
    }
    return lit;
  };
  const double Rc = m.curvature_radius_m;

  // Radiance along one ray (target frame).
  auto radiance = [&](const Eigen::Vector3d& o, const Eigen::Vector3d& d) -> double {
    // The dome first: its hit bounds where anything standing on it can be met.
    const double qa = d.x() * d.x() + d.y() * d.y(), qb = 2 * (o.x() * d.x() + o.y() * d.y()) + 2 * Rc * d.z(),
                 qc = o.x() * o.x() + o.y() * o.y() + 2 * Rc * o.z();
    double t_dome = -1;
    if (qa < 1e-18) t_dome = -qc / qb;
    else if (const double disc = qb * qb - 4 * qa * qc; disc >= 0) {
      const double r0 = (-qb - std::sqrt(disc)) / (2 * qa), r1 = (-qb + std::sqrt(disc)) / (2 * qa);
      t_dome = r0 > 0 ? r0 : r1;
    }
    if (t_dome <= 0) return 0.05 * shade(Eigen::Vector3d::UnitZ());
    const Eigen::Vector3d pd = o + t_dome * d;
    double best_t = t_dome, value = -1;
    if (pd.head<2>().norm() > m.face_radius_m) value = 0.05 * shade(Eigen::Vector3d::UnitZ());  // background
    else value = a_face * shade(Eigen::Vector3d(pd.x() / Rc, pd.y() / Rc, 1.0).normalized());
    auto consider = [&](double t, double v) {
      if (t > 0 && t < best_t) {
        best_t = t;
        value = v;
      }
    };
    const Eigen::Vector3d up = Eigen::Vector3d::UnitZ();
    constexpr double kReach = 0.012;  // how far from the dome hit a raised part can still be met
    for (const Slot& sl : slots) {
      if ((pd.head<2>() - sl.c).norm() > m.chamfer_radius_m + kReach) continue;
      // Boss top: hole, chamfer.
      const double tt = (sl.top - o.z()) / d.z();
      const Eigen::Vector2d pt = (o + tt * d).head<2>();
      const double rt = (pt - sl.c).norm();
      if (rt < m.chamfer_radius_m) consider(tt, (rt < m.hole_radius_m ? a_slot : a_chamfer) * shade(up));
      // Boss side, down to the dome.
      const double zb = m.dome_z(sl.c.norm() + m.chamfer_radius_m) - 0.001;
      if (const double tc = hit_cylinder(o, d, sl.c, m.chamfer_radius_m, zb, sl.top); tc > 0) {
        const Eigen::Vector3d p = o + tc * d;
        consider(tc, a_chamfer * shade(Eigen::Vector3d(p.x() - sl.c.x(), p.y() - sl.c.y(), 0).normalized()));
      }
      if (sl.tube) {
        const double zc = sl.top + m.tube_protrusion_m;
        const double tk = (zc - o.z()) / d.z();
        const double rk = ((o + tk * d).head<2>() - sl.c).norm();
        if (rk < m.tube_cap_radius_m) consider(tk, (rk < m.tube_core_radius_m ? a_core : a_cap) * shade(up));
        if (const double tc = hit_cylinder(o, d, sl.c, m.tube_cap_radius_m, sl.top, zc); tc > 0) {
          const Eigen::Vector3d p = o + tc * d;
          consider(tc, a_cap * shade(Eigen::Vector3d(p.x() - sl.c.x(), p.y() - sl.c.y(), 0).normalized()));
        }
      }
    }
    for (const auto& b : bolts) {
      if ((pd.head<2>() - b).norm() > m.distractor_head_radius_m + kReach) continue;
      const double ztop = m.dome_z(b.norm()) + m.distractor_head_height_m;
      const double tt = (ztop - o.z()) / d.z();
      const double rt = ((o + tt * d).head<2>() - b).norm();
      if (rt < m.distractor_head_radius_m) consider(tt, (rt < m.distractor_socket_radius_m ? a_slot : a_bolt) * shade(up));
      if (const double tc = hit_cylinder(o, d, b, m.distractor_head_radius_m, ztop - 0.004, ztop); tc > 0) {
        const Eigen::Vector3d p = o + tc * d;
        consider(tc, a_bolt * shade(Eigen::Vector3d(p.x() - b.x(), p.y() - b.y(), 0).normalized()));
      }
    }
    for (const OsPlate& p : m.plates) {
      const double zt = m.dome_z(p.center_m.norm()) + 0.001;
      const double tt = (zt - o.z()) / d.z();
      const Eigen::Vector2d q = (o + tt * d).head<2>() - p.center_m;
      const double ca = std::cos(deg2rad(p.angle_deg)), sa = std::sin(deg2rad(p.angle_deg));
      const double u = ca * q.x() + sa * q.y(), v = -sa * q.x() + ca * q.y();
      if (std::abs(u) < 0.5 * p.size_m.x() && std::abs(v) < 0.5 * p.size_m.y()) consider(tt, a_plate * shade(up));
    }
    return value;
  };

  // Only the face's neighbourhood is ray cast; the rest of the frame is the dark background.
  const Pose Ti = T_cam_target.inverse();
  const Eigen::Vector3d o = Ti.translation();
  double x0 = 1e9, y0 = 1e9, x1 = -1e9, y1 = -1e9;
  for (int k = 0; k < 64; ++k) {
    const double a = 2 * M_PI * k / 64;
    const double r = m.face_radius_m + 0.01;
    const Eigen::Vector3d p = T_cam_target * Eigen::Vector3d(r * std::cos(a), r * std::sin(a), m.dome_z(r));
    const Eigen::Vector2d q = project_point<double>(cam, p);
    x0 = std::min(x0, q.x()), y0 = std::min(y0, q.y()), x1 = std::max(x1, q.x()), y1 = std::max(y1, q.y());
  }
  const int bx0 = std::clamp(static_cast<int>(x0) - 8, 0, cam.width), bx1 = std::clamp(static_cast<int>(x1) + 8, 0, cam.width);
  const int by0 = std::clamp(static_cast<int>(y0) - 8, 0, cam.height), by1 = std::clamp(static_cast<int>(y1) + 8, 0, cam.height);
  const double norm = 1000.0 / (a_chamfer * (opt.sky + 1.0));
  const float background = static_cast<float>(norm * 0.05 * (opt.sky + std::max(0.0, s.z())));
  cv::Mat img(cam.height, cam.width, CV_32F, cv::Scalar(background));
  const UndistortGrid undist(cam);
  const int ss = opt.supersample;
  for (int y = by0; y < by1; ++y)
    for (int x = bx0; x < bx1; ++x) {
      double acc = 0.0;
      for (int sy = 0; sy < ss; ++sy)
        for (int sx = 0; sx < ss; ++sx) {
          const double px = x - 0.5 + (sx + 0.5) / ss, py = y - 0.5 + (sy + 0.5) / ss;
          const Eigen::Vector2d n = undist(px, py);
          sun_seen = opt.shadow_bands.empty() ? 1.0 : sun_at(px, py);
          acc += radiance(o, Ti.linear() * Eigen::Vector3d(n.x(), n.y(), 1.0));
        }
      img.at<float>(y, x) = static_cast<float>(norm * acc / (ss * ss));
    }
  if (opt.blur_sigma_px > 0) cv::GaussianBlur(img, img, cv::Size(0, 0), opt.blur_sigma_px);
  std::mt19937 rng(opt.seed);
  std::normal_distribution<float> noise(0.0f, static_cast<float>(opt.noise_rel * 1000.0));
  for (int y = 0; y < img.rows; ++y)
    for (int x = 0; x < img.cols; ++x) img.at<float>(y, x) = std::max(1.0f, img.at<float>(y, x) + noise(rng));
  return img;
}

}  // namespace sta::test
