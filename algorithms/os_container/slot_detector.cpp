#include "algorithms/os_container/slot_detector.hpp"

#include "algorithms/common/clock.hpp"
#include "algorithms/common/dbscan.hpp"
#include "algorithms/common/edge_circle.hpp"
#include "algorithms/common/median.hpp"
#include "algorithms/geometry/camera_projection.hpp"

#include <opencv2/imgproc.hpp>
#include <opencv2/ximgproc/edge_drawing.hpp>

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <numbers>
#include <optional>

namespace sta::os_container {

namespace {

// A slot's hole rim rises from below this fraction of the chamfer's level: the hole (0.03 /
// 0.85 in albedo) or the ring round a cap, blurred; a plate (0.35) on the face (0.60) is above it.
constexpr double kRimDark = 0.4;

bool invalid_at(const cv::Mat& invalid, double x, double y) {
  if (invalid.empty()) return false;
  const int xi = static_cast<int>(std::floor(x + 0.5)), yi = static_cast<int>(std::floor(y + 0.5));
  if (xi < 0 || yi < 0 || xi >= invalid.cols || yi >= invalid.rows) return true;
  return invalid.at<unsigned char>(yi, xi) != 0;
}

// A circle or ellipse from EDCircles, full-resolution pixels.
struct Ring {
  Eigen::Vector2d c;
  double major = 0, minor = 0, angle_rad = 0;
};

// EDCircles: [cx, cy, r, 0, 0, 0] for a circle, [cx, cy, 0, a, b, theta_deg] for an ellipse
// (a and b the semi-axes), on the pyramid level; pixel centres map as (x + 0.5) s - 0.5.
std::vector<Ring> ed_circles(const cv::Mat& gray8, double scale) {
  auto ed = cv::ximgproc::createEdgeDrawing();
  // Sigma >= 1: below it EdgeDrawing blurs its input in place (FIELD-NOTES; the input here is
  // our own copy anyway).
  ed->params.Sigma = 1.0f;
  ed->params.GradientThresholdValue = 12;
  ed->params.AnchorThresholdValue = 4;
  ed->params.MinPathLength = 10;
  ed->detectEdges(gray8);
  std::vector<cv::Vec6d> found;
  ed->detectEllipses(found);
  std::vector<Ring> out;
  out.reserve(found.size());
  for (const auto& e : found) {
    Ring r;
    r.c = Eigen::Vector2d((e[0] + 0.5) * scale - 0.5, (e[1] + 0.5) * scale - 0.5);
    if (e[2] > 0) {
      r.major = r.minor = e[2] * scale;
    } else {
      r.major = std::max(e[3], e[4]) * scale;
      r.minor = std::min(e[3], e[4]) * scale;
      r.angle_rad = e[5] * std::numbers::pi / 180.0 + (e[3] >= e[4] ? 0.0 : 0.5 * std::numbers::pi);
    }
    if (r.minor > 0 && std::isfinite(r.c.x()) && std::isfinite(r.c.y())) out.push_back(r);
  }
  return out;
}

// Median radiance over angles at radii 0, step, 2 step, ... r_max about c (NaN where fewer
// than half the samples are usable): the slot's rings, free of the few angles that a
// neighbour, a shadow edge or the held tube take.
std::vector<double> radial_profile(const cv::Mat& radiance, const cv::Mat& invalid, const Eigen::Vector2d& c, double r_max,
                                   double step, double r_from = 0.0) {
  constexpr int kAngles = 48;
  static const auto dirs = [] {
    std::array<Eigen::Vector2d, kAngles> d;
    for (int k = 0; k < kAngles; ++k) {
      const double a = 2.0 * std::numbers::pi * (k + 0.5) / kAngles;
      d[static_cast<size_t>(k)] = Eigen::Vector2d(std::cos(a), std::sin(a));
    }
    return d;
  }();
  const int n = static_cast<int>(r_max / step) + 1;
  std::vector<double> prof(static_cast<size_t>(n));
  std::array<double, kAngles> v{};
  for (int j = static_cast<int>(r_from / step); j < n; ++j) {
    int m = 0;
    const double r = j * step;
    for (int k = 0; k < (j == 0 ? 1 : kAngles); ++k) {
      const Eigen::Vector2d p = c + r * dirs[static_cast<size_t>(k)];
      if (invalid_at(invalid, p.x(), p.y())) continue;
      if (const auto s = sample_bilinear(radiance, p.x(), p.y())) v[static_cast<size_t>(m++)] = *s;
    }
    if (j == 0 ? m == 0 : 2 * m < kAngles) {
      prof[static_cast<size_t>(j)] = std::numeric_limits<double>::quiet_NaN();
      continue;
    }
    std::nth_element(v.begin(), v.begin() + m / 2, v.begin() + m);
    prof[static_cast<size_t>(j)] = v[static_cast<size_t>(m / 2)];
  }
  return prof;
}

// The dark core of a tube cap: the 10 % quantile of the radiance over a disc about c, and the
// centroid of the samples below `dark` (the core sits off the boss centre by the cap's parallax,
// up to about its own radius at a steep view).
struct DarkSpot {
  double q10 = std::numeric_limits<double>::quiet_NaN();
  Eigen::Vector2d centroid = Eigen::Vector2d::Zero();
  int n_dark = 0;
};
DarkSpot dark_spot(const cv::Mat& radiance, const cv::Mat& invalid, const Eigen::Vector2d& c, double radius, double step,
                   double dark_fraction_of_q90) {
  std::vector<std::pair<float, Eigen::Vector2d>> v;
  const int rings = std::max(2, static_cast<int>(radius / step));
  for (int j = 0; j <= rings; ++j) {
    const double r = radius * j / rings;
    const int na = j == 0 ? 1 : std::max(8, static_cast<int>(2.0 * std::numbers::pi * r / step));
    for (int k = 0; k < na; ++k) {
      const double a = 2.0 * std::numbers::pi * (k + 0.5) / na;
      const Eigen::Vector2d p = c + r * Eigen::Vector2d(std::cos(a), std::sin(a));
      if (invalid_at(invalid, p.x(), p.y())) continue;
      if (const auto s = sample_bilinear(radiance, p.x(), p.y())) v.emplace_back(*s, p);
    }
  }
  DarkSpot out;
  if (v.size() < 16) return out;
  std::vector<float> vals;
  vals.reserve(v.size());
  for (const auto& e : v) vals.push_back(e.first);
  auto q = [&](double f) {
    std::vector<float> w = vals;
    const auto it = w.begin() + static_cast<std::ptrdiff_t>(f * static_cast<double>(w.size() - 1));
    std::nth_element(w.begin(), it, w.end());
    return static_cast<double>(*it);
  };
  out.q10 = q(0.1);
  const double lim = dark_fraction_of_q90 * q(0.9);
  for (const auto& e : v)
    if (e.first < lim) {
      out.centroid += e.second;
      ++out.n_dark;
    }
  if (out.n_dark > 0) out.centroid /= out.n_dark;
  return out;
}

// Median over angles of the ratio, along the same ray, of the mean radiance over the radii
// [in0, in1] to that over [out0, out1] about c (NaN with fewer than half the rays usable): a
// material's albedo against its neighbour's in the same light. A cast shadow that takes part
// of a slot darkens both ends of its rays alike, where a ratio of medians over all angles
// would compare a shaded inside with a sunlit outside.
double ray_ratio(const cv::Mat& radiance, const cv::Mat& invalid, const Eigen::Vector2d& c, double in0, double in1,
                 double out0, double out1) {
  constexpr int kAngles = 48;
  std::vector<double> ratios;
  ratios.reserve(kAngles);
  auto mean_along = [&](const Eigen::Vector2d& dir, double r0, double r1, double& m) {
    const int n = std::max(2, static_cast<int>(std::ceil(r1 - r0)) + 1);
    double sum = 0.0;
    for (int j = 0; j < n; ++j) {
      const Eigen::Vector2d p = c + (r0 + (r1 - r0) * j / (n - 1)) * dir;
      if (invalid_at(invalid, p.x(), p.y())) return false;
      const auto v = sample_bilinear(radiance, p.x(), p.y());
      if (!v) return false;
      sum += *v;
    }
    m = sum / n;
    return true;
  };
  for (int k = 0; k < kAngles; ++k) {
    const double a = 2.0 * std::numbers::pi * (k + 0.5) / kAngles;
    const Eigen::Vector2d dir(std::cos(a), std::sin(a));
    double in = 0, out = 0;
    if (mean_along(dir, in0, in1, in) && mean_along(dir, out0, out1, out) && out > 0) ratios.push_back(in / out);
  }
  if (2 * static_cast<int>(ratios.size()) < kAngles) return std::numeric_limits<double>::quiet_NaN();
  return median(std::move(ratios));
}

// Statistics of a profile over the radii [r0, r1] (NaN samples left out).
double profile_stat(const std::vector<double>& prof, double step, double r0, double r1, int kind /* -1 min, 0 median, 1 max */) {
  std::vector<double> v;
  for (int j = std::max(0, static_cast<int>(std::ceil(r0 / step))); j <= static_cast<int>(r1 / step) && j < static_cast<int>(prof.size()); ++j)
    if (std::isfinite(prof[static_cast<size_t>(j)])) v.push_back(prof[static_cast<size_t>(j)]);
  if (v.empty()) return std::numeric_limits<double>::quiet_NaN();
  if (kind < 0) return *std::min_element(v.begin(), v.end());
  if (kind > 0) return *std::max_element(v.begin(), v.end());
  return median(std::move(v));
}

double albedo(const OsContainerModel& m, const char* name, double fallback) {
  const auto it = m.materials.find(name);
  return it == m.materials.end() ? fallback : it->second.albedo;
}

}  // namespace

ExpectedSlotSize expected_slot_size(const CameraModel& cam, const OsContainerModel& model, const Pose& prior,
                                    const PriorBound& bound) {
  ExpectedSlotSize s;
  double zmin = 1e300, zmax = 0.0, zsum = 0.0, cos_min = 1.0;
  int n = 0;
  const Eigen::Vector3d n_cam = prior.linear() * Eigen::Vector3d::UnitZ();
  for (int i = 0; i < model.slot_count(); ++i) {
    const Eigen::Vector3d p = prior * model.slot_center(i);
    if (p.z() <= 0) continue;
    zmin = std::min(zmin, p.z());
    zmax = std::max(zmax, p.z());
    zsum += p.z();
    ++n;
    cos_min = std::min(cos_min, std::abs(n_cam.dot(p.normalized())));
  }
  if (n == 0) return s;
  // Depth: the prior's translation bound along the axis and its rotation bound tilting the face
  // about its centre; tilt: the worst viewing angle of a slot plus the rotation bound.
  const double dz = bound.translation_m + std::sin(bound.rotation_rad) * model.face_radius_m;
  const double z_lo = std::max(0.5 * zmin, zmin - dz), z_hi = zmax + dz, zc = zsum / n;
  const double theta_max = std::min(std::acos(std::clamp(cos_min, 0.0, 1.0)) + bound.rotation_rad, 0.45 * std::numbers::pi);
  s.min_axis_ratio = std::cos(theta_max);
  const double f = 0.5 * (cam.fx + cam.fy);
  const double b = std::max(cam.defocus_blur_px(z_lo), cam.defocus_blur_px(z_hi));
  s.blur_px = std::sqrt(0.25 * b * b + cam.diffraction_psf_sigma_px * cam.diffraction_psf_sigma_px);
  s.boss_nominal_px = f * model.chamfer_radius_m / zc;
  s.hole_nominal_px = f * model.hole_radius_m / zc;
  s.cap_nominal_px = f * model.tube_cap_radius_m / (zc - model.tube_protrusion_m);
  // The semi-major axis is not foreshortened; an edge detector may put the rim up to the
  // edge spread either way.
  s.boss_min_px = f * model.chamfer_radius_m / z_hi - s.blur_px - 1.0;
  s.boss_max_px = f * model.chamfer_radius_m / z_lo + s.blur_px + 1.0;
  return s;
}

EdgeAgreement edge_agreement(const cv::Mat& radiance, const cv::Mat& invalid, const Ellipse2& fit, double blur_px,
                             int polarity, int rays, double min_step_ratio) {
  EdgeAgreement out;
  const double b = std::max(blur_px, 0.7);
  const double w = 3.0 * b + 2.0;       // window either side of the fitted edge
  const double s = 1.5 * b + 1.0;       // the step is read this far either side of its position
  constexpr double kStep = 0.25;
  const int n = static_cast<int>(std::ceil((w + s + 1.0) / kStep));
  const double ca = std::cos(fit.angle_rad), sa = std::sin(fit.angle_rad);
  const double min_step = std::log(min_step_ratio);
  std::vector<double> f(static_cast<size_t>(2 * n + 1));
  std::vector<Eigen::Vector3d> rows;  // (1, n_x, n_y)
  std::vector<double> offs;
  for (int k = 0; k < rays; ++k) {
    const double phi = 2.0 * std::numbers::pi * (k + 0.5) / rays;
    const Eigen::Vector2d q(fit.semi_major * std::cos(phi), fit.semi_minor * std::sin(phi));
    const Eigen::Vector2d p = fit.center + Eigen::Vector2d(ca * q.x() - sa * q.y(), sa * q.x() + ca * q.y());
    const Eigen::Vector2d g(std::cos(phi) / fit.semi_major, std::sin(phi) / fit.semi_minor);
    const Eigen::Vector2d nrm = Eigen::Vector2d(ca * g.x() - sa * g.y(), sa * g.x() + ca * g.y()).normalized();
    bool usable = true;
    for (int j = -n; j <= n && usable; ++j) {
      const Eigen::Vector2d x = p + j * kStep * nrm;
      const auto v = sample_bilinear(radiance, x.x(), x.y());
      if (!v || invalid_at(invalid, x.x(), x.y())) usable = false;
      else f[static_cast<size_t>(j + n)] = std::log(std::max(static_cast<double>(*v), 1e-6));
    }
    if (!usable) continue;
    ++out.rays;
    // The derivative over +-1 px (the log of a dark hole is noisy), strongest in the window.
    const int d = static_cast<int>(std::lround(1.0 / kStep)), jw = static_cast<int>(w / kStep);
    auto deriv = [&](int j) { return polarity * (f[static_cast<size_t>(j + n + d)] - f[static_cast<size_t>(j + n - d)]); };
    int best = 0;
    double best_d = -1e300;
    for (int j = -jw; j <= jw; ++j)
      if (const double dv = deriv(j); dv > best_d) best_d = dv, best = j;
    if (best == -jw || best == jw) continue;  // still rising at the window's end: no edge in it
    const int js = static_cast<int>(std::lround(s / kStep));
    const int lo = std::max(-n, best - js), hi = std::min(n, best + js);
    if (polarity * (f[static_cast<size_t>(hi + n)] - f[static_cast<size_t>(lo + n)]) < min_step) continue;
    const double dm = deriv(best - 1), d0 = deriv(best), dp = deriv(best + 1), den = dm - 2 * d0 + dp;
    const double sub = den < 0 ? std::clamp(0.5 * (dm - dp) / den, -0.5, 0.5) : 0.0;
    ++out.with_edge;
    rows.emplace_back(1.0, nrm.x(), nrm.y());
    offs.push_back((best + sub) * kStep);
  }
  if (rows.size() < 8) return out;
  // Least squares in (c0, shift), then once more without the rays beyond 3 robust sigmas (a
  // ray that took a shadow's edge near the rim).
  std::vector<char> keep(rows.size(), 1);
  Eigen::Vector3d x = Eigen::Vector3d::Zero();
  Eigen::Matrix3d N = Eigen::Matrix3d::Zero();
  double rms = 0.0;
  int m = 0;
  for (int round = 0; round < 2; ++round) {
    N.setZero();
    Eigen::Vector3d r = Eigen::Vector3d::Zero();
    for (size_t i = 0; i < rows.size(); ++i)
      if (keep[i]) N += rows[i] * rows[i].transpose(), r += rows[i] * offs[i];
    if (std::abs(N.determinant()) < 1e-9) return out;
    x = N.ldlt().solve(r);
    std::vector<double> res;
    for (size_t i = 0; i < rows.size(); ++i) res.push_back(std::abs(offs[i] - rows[i].dot(x)));
    const double lim = std::max(3.0 * 1.4826 * median(res), 0.3);
    double ss = 0.0;
    m = 0;
    for (size_t i = 0; i < rows.size(); ++i) {
      keep[i] = res[i] <= lim;
      if (keep[i] && round == 1) ss += res[i] * res[i], ++m;
    }
    if (round == 1) rms = m > 3 ? std::sqrt(ss / (m - 3)) : std::numeric_limits<double>::quiet_NaN();
  }
  if (!(m >= 8) || !std::isfinite(rms)) return out;
  out.shift_px = x.tail<2>();
  out.radius_offset_px = x[0];
  const Eigen::Matrix3d cov = N.ldlt().solve(Eigen::Matrix3d::Identity()) * (rms * rms);
  out.shift_sigma_px = std::sqrt(0.5 * (cov(1, 1) + cov(2, 2)));
  out.residual_rms_px = rms;
  return out;
}

std::optional<AgreedCenter> agreed_center(const cv::Mat& radiance, const cv::Mat& invalid, const Ellipse2& fit,
                                          double fit_sigma_px, double blur_px, int polarity) {
  // At least half the fitted edge must show the step. The rays' own sampling (bilinear
  // interpolation locks them towards the pixel grid) leaves their centre within about 0.1 px
  // of a clean edge's, so a shift within kAgreePx or 2.5 of its sigmas is agreement (clean
  // rims measured: up to 0.06 px and 2.4 sigmas; rims pulled by a shadow edge 0.16-3 px).
  // Their residuals about the edge they settle on are a few tenths of a pixel on a rim
  // (0.12-0.16 px measured on clean ones): a larger scatter is not one circle.
  constexpr double kAgreePx = 0.1, kRayBiasPx = 0.1, kAgreeSigmas = 2.5, kMaxRimRmsPx = 0.6, kFollowPx = 0.5;
  auto usable = [](const EdgeAgreement& a) { return a.rays > 0 && 2 * a.with_edge >= a.rays && std::isfinite(a.shift_sigma_px); };
  EdgeAgreement a = edge_agreement(radiance, invalid, fit, blur_px, polarity);
  if (!usable(a)) return std::nullopt;
  AgreedCenter c;
  c.sigma_px = fit_sigma_px;
  const double shift = a.shift_px.norm();
  if (shift <= std::max(kAgreePx, kAgreeSigmas * a.shift_sigma_px))
    return a.residual_rms_px <= kMaxRimRmsPx ? std::optional<AgreedCenter>(c) : std::nullopt;
  // A few tenths of a pixel: which of the two is right is not known (the rays' own bias is
  // of that order where the shading varies along the rim): the claim covers both.
  if (shift < kFollowPx) {
    c.sigma_px = std::hypot(fit_sigma_px, shift);
    return a.residual_rms_px <= kMaxRimRmsPx ? std::optional<AgreedCenter>(c) : std::nullopt;
  }
  // Pulled: follow the rays' edge (a shift of several pixels leaves part of the edge outside
  // the first window) until it stays.
  Ellipse2 e = fit;
  for (int it = 0; it < 4; ++it) {
    e.center += a.shift_px;
    c.shift_px += a.shift_px;
    e.semi_major = std::max(1.0, e.semi_major + a.radius_offset_px);
    e.semi_minor = std::max(1.0, e.semi_minor + a.radius_offset_px);
    if (a.shift_px.norm() < 0.05) break;
    a = edge_agreement(radiance, invalid, e, blur_px, polarity);
    if (!usable(a)) return std::nullopt;
  }
  // It must settle, on one circle.
  if (a.shift_px.norm() > std::max(kAgreePx, kAgreeSigmas * a.shift_sigma_px) || a.residual_rms_px > kMaxRimRmsPx) return std::nullopt;
  c.sigma_px = std::hypot(a.shift_sigma_px, kRayBiasPx);
  return c;
}

std::vector<SlotDetection> detect_slots(const cv::Mat& tonemapped, const cv::Mat& radiance, const cv::Mat& invalid,
                                        const CameraModel& cam, const OsContainerModel& model,
                                        const ExpectedSlotSize& size, const DetectorOptions& opt, DetectorStats* stats) {
  CV_Assert(radiance.type() == CV_32F);
  CV_Assert(tonemapped.type() == CV_32F || tonemapped.type() == CV_8U);
  CV_Assert(tonemapped.size() == radiance.size());
  CV_Assert(invalid.empty() || (invalid.type() == CV_8U && invalid.size() == radiance.size()));
  std::vector<SlotDetection> out;
  DetectorStats st;
  if (!(size.boss_min_px > 0) || !(size.boss_max_px >= size.boss_min_px)) {
    if (stats) *stats = st;
    return out;
  }
  const auto t0 = std::chrono::steady_clock::now();
  // The coarsest level that keeps the boss about 12 px in radius: EDCircles needs an
  // arc of that size to fit a circle; its cost falls about 4x per level.
  int level = 0;
  while (size.boss_nominal_px / std::pow(2.0, level + 1) >= 12.0 && level < 4) ++level;
  const double scale = std::pow(2.0, level);
  cv::Mat small, gray8;
  if (level == 0) small = tonemapped;
  else cv::resize(tonemapped, small, cv::Size(), 1.0 / scale, 1.0 / scale, cv::INTER_AREA);
  if (small.type() == CV_8U) gray8 = small.clone();  // EdgeDrawing may write into its input
  else small.convertTo(gray8, CV_8U, 255.0);
  std::vector<Ring> rings = ed_circles(gray8, scale);
  st.pyramid_level = level;
  st.circles = static_cast<int>(rings.size());
  st.edges_ms = ms_since(t0);

  const auto t1 = std::chrono::steady_clock::now();
  // No slot feature is larger than a boss can appear, rounder than the tilt allows (a boss
  // merged with its cast shadow), nor centred on an unusable pixel.
  std::erase_if(rings, [&](const Ring& r) {
    return r.major > size.boss_max_px || r.minor / r.major < size.min_axis_ratio - 0.1 || invalid_at(invalid, r.c.x(), r.c.y());
  });
  std::vector<Eigen::Vector2d> centres;
  centres.reserve(rings.size());
  for (const auto& r : rings) centres.push_back(r.c);
  const double eps = std::max(1.0, opt.dbscan_eps_boss * size.boss_nominal_px);
  const std::vector<int> label = centres.empty() ? std::vector<int>{} : dbscan(centres, eps, 1);
  int clusters = 0;
  for (int l : label) clusters = std::max(clusters, l + 1);
  st.clusters = clusters;
  // Per cluster its circles by decreasing radius: the greatest (published) is the boss when
  // it was found; the next ones are tried when it fails the slot's tests.
  std::vector<std::vector<int>> members(static_cast<size_t>(clusters));
  for (size_t i = 0; i < rings.size(); ++i) members[static_cast<size_t>(label[i])].push_back(static_cast<int>(i));
  for (auto& mb : members)
    std::stable_sort(mb.begin(), mb.end(), [&](int x, int y) { return rings[static_cast<size_t>(x)].major > rings[static_cast<size_t>(y)].major; });
  st.cluster_ms = ms_since(t1);

  const auto t2 = std::chrono::steady_clock::now();
  const double a_slot = albedo(model, "slot", 0.03), a_chamfer = albedo(model, "chamfer", 0.85),
               a_cap = albedo(model, "tube_cap", 0.75), a_core = albedo(model, "tube_core", 0.06);
  // Thresholds halfway (in log) between the materials that each test tells apart.
  const double dark_hole = std::sqrt(a_slot / a_chamfer), dark_core = std::sqrt(a_core / a_cap);
  const double bright_cap = std::sqrt(a_cap / a_chamfer * a_slot / a_chamfer);
  const double Rb = model.chamfer_radius_m, Rh = model.hole_radius_m, Rk = model.tube_cap_radius_m,
               Rz = model.tube_core_radius_m;
  // The hole rim may appear from the smallest boss size times the hole's share, to the largest.
  const double hole_min = size.boss_min_px * Rh / Rb, hole_max = size.boss_max_px * Rh / Rb;

  // A slot about one EDCircles circle, or nullopt: its scale, content and the edge to refine.
  struct Candidate {
    SlotDetection d;
    EdgeCircleOptions eo;
    double k = 0;      // pixels per metre at the slot
    Eigen::Vector2d core_px = Eigen::Vector2d::Zero();  // tube: the dark core's rough centre
  };
  auto examine = [&](const Ring& big) -> std::optional<Candidate> {
    // The circle must be a slot's: the boss, the hole or the cap rim. Bolts, tube cores and
    // plate corners are smaller.
    if (big.major < size.boss_min_px * Rk / Rb) return std::nullopt;
    // The hole rim is the strongest dark-to-bright step from the centre out at a radius a hole
    // can have, in every slot (empty: hole to chamfer; tube: the dark ring round the cap to the
    // chamfer; the tube core is far smaller, a boss's cast shadow ends further out): its radius
    // gives the slot's scale whichever circle this is.
    const double step = std::max(0.25, big.major / 32.0);
    const double reach = std::max(hole_max, big.major) * Rb / Rh * 1.1;
    // First only the radii a hole rim can have.
    std::vector<double> prof = radial_profile(radiance, invalid, big.c, hole_max + 2 * step, step, std::max(0.0, hole_min - 2 * step));
    auto strongest_rise = [&](const std::vector<double>& pr, double lo, double hi, double& rise) {
      int jh = -1;
      rise = 0.0;
      for (int j = std::max(1, static_cast<int>(std::floor(lo / step))); j + 1 < static_cast<int>(pr.size()) && j * step <= hi; ++j) {
        const double a = pr[static_cast<size_t>(j - 1)], b = pr[static_cast<size_t>(j + 1)];
        if (std::isfinite(a) && std::isfinite(b) && b - a > rise) {
          rise = b - a;
          jh = j;
        }
      }
      return jh;
    };
    double rise_max = 0.0;
    const int jh = strongest_rise(prof, hole_min, hole_max, rise_max);
    if (jh < 0) return std::nullopt;
    double k = jh * step / Rh;  // pixels per metre at this slot
    // Centre on the hole rim itself (gradient maxima along rays, an ellipse through them): a
    // circle off the slot's centre (a boss merged with its cast shadow, the shadow's own
    // outline) would mix the rings that the tests below read.
    Eigen::Vector2d centre = big.c;
    {
      EdgeCircleOptions ec_opt;
      ec_opt.polarity = +1;
      ec_opt.r_min_px = 0.45 * k * Rh;
      ec_opt.r_max_px = 1.2 * k * Rh;
      ec_opt.rays = 32;
      ec_opt.step_px = 0.5;
      ec_opt.model_fit = false;
      if (const auto ec = refine_edge_circle(radiance, invalid, big.c, ec_opt, nullptr);
          ec && (ec->ellipse.center - big.c).norm() < 0.5 * k * Rb && std::abs(ec->ellipse.semi_major / (k * Rh) - 1.0) < 0.25) {
        centre = ec->ellipse.center;
        k = ec->ellipse.semi_major / Rh;
      }
    }
    prof = radial_profile(radiance, invalid, centre, reach, step);
    // No more than a third of the boss may lie on unusable pixels (the held tube).
    int bad = 0;
    constexpr int kN = 48;
    for (int i = 0; i < kN; ++i) {
      const double a = 2.0 * std::numbers::pi * (i + 0.5) / kN;
      bad += invalid_at(invalid, centre.x() + k * Rb * std::cos(a), centre.y() + k * Rb * std::sin(a)) ? 1 : 0;
    }
    if (3 * bad > kN) return std::nullopt;
    // Content from the rings' levels, radii on the target (metres) times k.
    auto band = [&](double r0_m, double r1_m, int kind) { return profile_stat(prof, step, k * r0_m, k * r1_m, kind); };
    const double chamfer = band(Rh + 0.25 * (Rb - Rh), Rb - 0.25 * (Rb - Rh), 0);
    // The hole's inside and the cap against the chamfer, ray by ray (in the same light).
    const double chamfer_r0 = k * (Rh + 0.25 * (Rb - Rh)), chamfer_r1 = k * (Rb - 0.25 * (Rb - Rh));
    const double hole_ratio = ray_ratio(radiance, invalid, centre, k * 0.3 * Rh, k * 0.85 * Rh, chamfer_r0, chamfer_r1);
    const double cap_ratio = ray_ratio(radiance, invalid, centre, k * (Rz + 0.25 * (Rk - Rz)), k * (Rk - 0.25 * (Rk - Rz)),
                                       chamfer_r0, chamfer_r1);
    const double cap = band(Rz + 0.25 * (Rk - Rz), Rk - 0.25 * (Rk - Rz), 1);
    const DarkSpot core = dark_spot(radiance, invalid, centre, k * (Rk - 0.5 * Rz), std::max(1.0, step), dark_core);
    const double rim_inside = band(Rk, Rh, -1);
    // Every slot's hole rim starts dark (the hole, or the ring round a cap that its wall and
    // the parallax may narrow to a blurred pixel or two): the step from a plate or a shadow
    // onto the face does not.
    if (!(chamfer > 0) || !(rim_inside < kRimDark * chamfer)) return std::nullopt;
    Candidate c;
    c.k = k;
    SlotDetection& d = c.d;
    d.rough_px = centre;
    d.radius_px = big.major;
    if (hole_ratio < dark_hole) d.content = SlotContent::kEmpty;
    else if (cap_ratio > bright_cap && core.q10 < dark_core * cap && core.n_dark > 0) {
      d.content = SlotContent::kTube;
      c.core_px = core.centroid;
    }
    EdgeCircleOptions& eo = c.eo;
    eo.model_band_max_px = 3.0 * size.blur_px + 2.0;
    if (d.content == SlotContent::kTube) {
      // The dark core on the bright cap, protrusion_m above the boss top: a clean circle. The
      // cap's own rim is not: the tube's sunlit side widens it on one side at any tilt.
      d.feature_radius_m = Rz;
      d.feature_height_m = model.tube_protrusion_m;
      eo.polarity = +1;
      eo.r_min_px = k * 0.5 * Rz;
      eo.r_max_px = k * 0.5 * (Rz + Rk);
      eo.model_band_outside = 0.6 * (Rk - Rz) / Rz;
    } else {
      // Empty (or content unclear): the hole rim, dark inside the bright chamfer, on the boss top.
      d.feature_radius_m = Rh;
      d.feature_height_m = 0.0;
      eo.polarity = +1;
      eo.r_min_px = k * 0.5 * (Rk + Rh);
      eo.r_max_px = k * 0.5 * (Rh + Rb);
      eo.model_band_outside = 0.6 * (Rb - Rh) / Rh;
      eo.model_band_inside = d.content == SlotContent::kEmpty ? 0.5 : 0.6 * (Rh - Rk) / Rh;
    }
    eo.rays = std::clamp(static_cast<int>(std::lround(std::numbers::pi * eo.r_max_px)), 24, 96);
    d.center_px = d.rough_px;
    d.center_undist_px = undistort_pixel(cam, d.rough_px);
    return c;
  };

  std::vector<double> out_strength;  // per detection: its refined rim's edge strength
  for (int l = 0; l < clusters; ++l) {
    // The cluster's circles, largest first (published): the first whose rings read as a slot
    // and whose named edge refines is the slot. A circle off the slot's centre (a boss merged
    // with its cast shadow, the shadow's own outline) mixes the rings, so its edge fails the
    // refinement's checks and the next circle is tried; with none refined, the first that read
    // as a slot stays as a rough detection.
    auto refine = [&](Candidate& c, double& strength) {
      SlotDetection& d = c.d;
      const Eigen::Vector2d start = d.content == SlotContent::kTube ? c.core_px : d.rough_px;
      const auto ec = refine_edge_circle(radiance, invalid, start, c.eo, &cam);
      // The edge found must be the named circle: its size (the major axis is not foreshortened),
      // near the rough centre (the core's parallax is a few tenths of the boss radius).
      if (!ec || !ec->undistorted || std::abs(ec->ellipse.semi_major / (c.k * d.feature_radius_m) - 1.0) >= 0.2 ||
          (ec->ellipse.center - start).norm() >= 0.3 * c.k * Rb)
        return false;
      // The fit must agree with the edge the rays see in the log radiance (a cast shadow's
      // edge across its band pulls it while its own covariance stays small).
      const auto agreed = agreed_center(radiance, invalid, ec->ellipse, std::sqrt(0.5 * ec->center_covariance.trace()),
                                        size.blur_px, c.eo.polarity);
      if (!agreed) return false;
      d.center_px = ec->ellipse.center + agreed->shift_px;
      // The undistortion is smooth over a shift of a few pixels: move the undistorted centre
      // by the shift's image there.
      d.center_undist_px = ec->undistorted->center + undistort_pixel(cam, d.center_px) - undistort_pixel(cam, ec->ellipse.center);
      d.sigma_px = agreed->sigma_px;
      strength = ec->edge_strength;
      return true;
    };
    std::optional<Candidate> cand, rough;
    double strength = 0.0;
    for (int i : members[static_cast<size_t>(l)]) {
      auto c = examine(rings[static_cast<size_t>(i)]);
      if (!c) continue;
      if (!opt.refine) {
        cand = std::move(c);
        break;
      }
      if (refine(*c, strength)) {
        cand = std::move(c);
        ++st.refined;
        break;
      }
      if (!rough) rough = std::move(c);
    }
    if (!cand) cand = std::move(rough);
    if (!cand) continue;
    ++st.candidates;
    SlotDetection& d = cand->d;
    d.cluster_size = static_cast<int>(members[static_cast<size_t>(l)].size());
    // Two slots' centres lie at least two boss radii apart (1.8 at the steepest tilt): a
    // candidate closer to another one is the same slot twice, or a boss's cast shadow whose
    // outline EDCircles took for a circle. The stronger rim edge wins (a shadow's penumbra is
    // softer and its contrast lower), a refined one over a rough one.
    bool dup = false;
    for (size_t o = 0; o < out.size(); ++o)
      if ((out[o].rough_px - d.rough_px).norm() < 1.4 * cand->k * Rb) {
        const bool refined = std::isfinite(d.sigma_px), o_refined = std::isfinite(out[o].sigma_px);
        if (refined != o_refined ? refined : strength > out_strength[o]) {
          out[o] = d;
          out_strength[o] = strength;
        }
        dup = true;
        break;
      }
    if (!dup) {
      out.push_back(d);
      out_strength.push_back(strength);
    }
  }
  st.refine_ms = ms_since(t2);
  if (stats) *stats = st;
  return out;
}

}  // namespace sta::os_container
