#include "algorithms/bit_carousel/bit_carousel_localizer.hpp"
#include "algorithms/common/conic_fit.hpp"
#include "algorithms/common/edge_circle.hpp"
#include "algorithms/common/hungarian.hpp"
#include "algorithms/geometry/camera_projection.hpp"
#include "algorithms/geometry/pose.hpp"

#include <opencv2/imgproc.hpp>

#include <Eigen/Dense>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <numbers>
#include <random>

namespace sta::bit_carousel {

namespace {

using Clock = std::chrono::steady_clock;
double ms_since(Clock::time_point t0) { return std::chrono::duration<double, std::milli>(Clock::now() - t0).count(); }

double wrap_pi(double a) {
  while (a > std::numbers::pi) a -= 2 * std::numbers::pi;
  while (a < -std::numbers::pi) a += 2 * std::numbers::pi;
  return a;
}

// The published 2D ring model: the prior projections of the bolt centres in polar
// coordinates about the least-squares circle through the static ones, radii normalised by
// that circle's radius. An instance is a circle (centre, radius) and a rotation.
struct RingModel {
  Eigen::Vector2d c0 = Eigen::Vector2d::Zero();
  double R0 = 0.0;
  std::vector<double> rho, phi;          // static bolts
  std::vector<double> rho_dyn, phi_dyn;  // hub bolts at the nominal hub rotation
  [[nodiscard]] Eigen::Vector2d point(double rho_i, double phi_i, const Circle2& c, double dphi) const {
    return c.center + c.radius * rho_i * Eigen::Vector2d(std::cos(phi_i + dphi), std::sin(phi_i + dphi));
  }
};

std::optional<RingModel> build_ring_model(const std::vector<Eigen::Vector2d>& stat, const std::vector<Eigen::Vector2d>& dyn) {
  const auto c = fit_circle(stat);
  if (!c) return std::nullopt;
  RingModel m;
  m.c0 = c->center;
  m.R0 = c->radius;
  for (const auto& p : stat) {
    m.rho.push_back((p - m.c0).norm() / m.R0);
    m.phi.push_back(std::atan2(p.y() - m.c0.y(), p.x() - m.c0.x()));
  }
  for (const auto& p : dyn) {
    m.rho_dyn.push_back((p - m.c0).norm() / m.R0);
    m.phi_dyn.push_back(std::atan2(p.y() - m.c0.y(), p.x() - m.c0.x()));
  }
  return m;
}

std::vector<Eigen::Vector2d> project_all(const CameraModel& cam, const Pose& T, const std::vector<Eigen::Vector3d>& pts) {
  std::vector<Eigen::Vector2d> out;
  for (const auto& p : pts) out.push_back(project_point<double>(cam, T * p));
  return out;
}

// Rotation of an instance that best aligns the model with points (mean angle difference).
double mean_rotation(const RingModel& m, const Circle2& c, const std::vector<Eigen::Vector2d>& pts) {
  double s = 0, co = 0;
  for (size_t i = 0; i < pts.size(); ++i) {
    const double a = std::atan2(pts[i].y() - c.center.y(), pts[i].x() - c.center.x()) - m.phi[i];
    s += std::sin(a);
    co += std::cos(a);
  }
  return std::atan2(s, co);
}

// How far the similarity-only ring model can be from the true image when the prior is off
// by three sigmas: perturb the prior, project, re-fit the model, take the largest residual.
double ring_model_tolerance(const CameraModel& cam, const Pose& prior, const std::vector<Eigen::Vector3d>& stat,
                            const RingModel& m, const PriorUncertainty& sg) {
  double worst = 0.0;
  const double a = 3.0 * sg.rotation_rad, t = 3.0 * sg.translation_m;
  std::vector<Pose> perturbed;
  for (int axis = 0; axis < 2; ++axis)
    for (const double sign : {-1.0, 1.0}) {
      Eigen::Vector3d rv = Eigen::Vector3d::Zero();
      rv[axis] = sign * a;
      Pose T = prior;
      T.linear() = pose_from_rotvec(rv, Eigen::Vector3d::Zero()).linear() * prior.linear();  // about the target origin
      perturbed.push_back(T);
      Pose U = prior;
      U.translation()[axis] += sign * t;
      perturbed.push_back(U);
    }
  for (const auto& T : perturbed) {
    const auto p = project_all(cam, T, stat);
    const auto c = fit_circle(p);
    if (!c) continue;
    const double dphi = mean_rotation(m, *c, p);
    for (size_t i = 0; i < p.size(); ++i) worst = std::max(worst, (m.point(m.rho[i], m.phi[i], *c, dphi) - p[i]).norm());
  }
  return worst;
}

struct RansacResult {
  Circle2 circle;
  double dphi = 0.0;
  int inliers = 0;
  double mean_error = 0.0;
  int iterations = 0;
};

// RANSAC over the detections: three detections define a circle, the irregular bolt angles
// fix the rotation, the instance is scored by its truncated squared errors (MSAC).
std::optional<RansacResult> ransac_ring(const RingModel& m, const std::vector<Eigen::Vector2d>& det, double tau,
                                        double r_lo, double r_hi, double dphi_max, int expected_visible,
                                        const LocalizerOptions& opt) {
  const int n = static_cast<int>(det.size());
  if (n < 3) return std::nullopt;
  std::mt19937_64 rng(opt.seed);
  std::uniform_int_distribution<int> pick(0, n - 1);
  std::optional<RansacResult> best;
  double best_cost = 1e300;
  const int nm = static_cast<int>(m.rho.size());
  // Hub bolts sit on a ring of known radius at an unknown angle: a detection there is
  // explained too, so that an instance that lays the static ring over the hub bolts (and
  // leaves the real static bolts unexplained) scores worse than the right one.
  double rho_hub = 0.0;
  for (const double r : m.rho_dyn) rho_hub += r / static_cast<double>(m.rho_dyn.size());
  std::vector<double> det_cost(det.size());
  auto score = [&](const Circle2& c, double dphi, double& cost, double& mean_err) {
    int in = 0;
    cost = 0.0;
    double sum = 0.0;
    for (size_t j = 0; j < det.size(); ++j) {
      const double radial = std::abs((det[j] - c.center).norm() - rho_hub * c.radius);
      det_cost[j] = m.rho_dyn.empty() ? tau * tau : std::min(tau * tau, radial * radial);
    }
    for (int i = 0; i < nm; ++i) {
      const Eigen::Vector2d p = m.point(m.rho[static_cast<size_t>(i)], m.phi[static_cast<size_t>(i)], c, dphi);
      double dmin = 1e300;
      size_t jmin = 0;
      for (size_t j = 0; j < det.size(); ++j) {
        const double d2 = (det[j] - p).squaredNorm();
        if (d2 < dmin) {
          dmin = d2;
          jmin = j;
        }
      }
      if (dmin < tau * tau) {
        ++in;
        cost += dmin;
        sum += std::sqrt(dmin);
        det_cost[jmin] = std::min(det_cost[jmin], dmin);
      } else {
        cost += tau * tau;
      }
    }
    for (const double dc : det_cost) cost += dc;
    mean_err = in > 0 ? sum / in : 1e300;
    return in;
  };
  int it = 0;
  for (; it < opt.ransac_max_iterations; ++it) {
    const int i = pick(rng), j = pick(rng), k = pick(rng);
    if (i == j || j == k || i == k) continue;
    const auto c = circle_from_3_points(det[static_cast<size_t>(i)], det[static_cast<size_t>(j)], det[static_cast<size_t>(k)]);
    if (!c || c->radius < r_lo || c->radius > r_hi) continue;
    const Eigen::Vector2d d0 = det[static_cast<size_t>(i)] - c->center;
    const double th = std::atan2(d0.y(), d0.x());
    for (int q = 0; q < nm; ++q) {
      const double dphi = wrap_pi(th - m.phi[static_cast<size_t>(q)]);
      if (std::abs(dphi) > dphi_max) continue;
      double cost = 0, mean_err = 0;
      const int in = score(*c, dphi, cost, mean_err);
      if (in >= 3 && cost < best_cost) {
        best_cost = cost;
        best = RansacResult{*c, dphi, in, mean_err, 0};
      }
    }
    // Stop once every bolt expected in view is explained well.
    if (best && best->inliers >= expected_visible && best->mean_error < 0.5 * tau) break;
  }
  if (!best) return std::nullopt;
  best->iterations = it;
  // Refit the instance on its inliers: circle through the matched detections, mean rotation.
  for (int pass = 0; pass < 2; ++pass) {
    std::vector<Eigen::Vector2d> pts;
    std::vector<int> idx;
    for (int q = 0; q < nm; ++q) {
      const Eigen::Vector2d p = m.point(m.rho[static_cast<size_t>(q)], m.phi[static_cast<size_t>(q)], best->circle, best->dphi);
      int bj = -1;
      double bd = tau;
      for (int j = 0; j < n; ++j)
        if ((det[static_cast<size_t>(j)] - p).norm() < bd) {
          bd = (det[static_cast<size_t>(j)] - p).norm();
          bj = j;
        }
      if (bj >= 0) {
        // Undo the model point's own radius so that the circle fit sees ring points.
        const Eigen::Vector2d d = det[static_cast<size_t>(bj)] - best->circle.center;
        pts.push_back(best->circle.center + d / m.rho[static_cast<size_t>(q)]);
        idx.push_back(q);
      }
    }
    if (pts.size() < 3) break;
    const auto c = fit_circle(pts);
    if (!c || c->radius < r_lo || c->radius > r_hi) break;
    double s = 0, co = 0;
    for (size_t u = 0; u < pts.size(); ++u) {
      const double a = std::atan2(pts[u].y() - c->center.y(), pts[u].x() - c->center.x()) - m.phi[static_cast<size_t>(idx[u])];
      s += std::sin(a);
      co += std::cos(a);
    }
    best->circle = *c;
    best->dphi = std::atan2(s, co);
  }
  double cost = 0, mean_err = 0;
  best->inliers = score(best->circle, best->dphi, cost, mean_err);
  best->mean_error = mean_err;
  return best;
}

CircleFeature bolt_feature(const Eigen::Vector3d& center, double socket_r, const BoltDetection& d, double sigma_floor_px) {
  CircleFeature f;
  f.center_target = center;
  f.normal_target = Eigen::Vector3d::UnitZ();
  f.radius_m = socket_r;
  f.measured_px = d.center_px;
  f.measured_undist_px = d.center_undist_px;
  f.sigma_px = std::hypot(d.sigma_px, sigma_floor_px);
  return f;
}

// Glove: bright mark circles on the glove face near their reprojection for the pose.
struct GloveResult {
  std::optional<Eigen::Vector2d> offset_m;
  Eigen::Matrix2d cov_m2 = Eigen::Matrix2d::Zero();
  Eigen::Matrix2d cov_calibration_m2 = Eigen::Matrix2d::Zero();
  std::vector<GloveMarkMatch> marks;
  std::string problem;
};

GloveResult refine_glove(const cv::Mat& radiance, const cv::Mat& invalid, const CameraModel& cam,
                         const BitCarouselModel& model, const CirclePnpSolution& pose, const ExpectedBoltSize& bolt_size) {
  GloveResult g;
  const Pose& T = pose.T_cam_target;
  const Eigen::Vector3d g0 = model.glove_nominal_center_m;
  const Eigen::Vector3d gc = T * g0;
  if (gc.z() <= 0) {
    g.problem = "the glove is behind the camera";
    return g;
  }
  const double f = 0.5 * (cam.fx + cam.fy);
  const double px_per_m = f / gc.z();
  const Eigen::Vector2d center_px = project_point<double>(cam, gc);
  const double mark_r = model.glove_mark_radius_m * px_per_m;
  const double reach = model.glove_face_radius_m + std::sqrt(2.0) * model.glove_mechanical_error_m + model.glove_mark_radius_m;
  const int half = static_cast<int>(std::ceil(reach * px_per_m + 3.0 * bolt_size.blur_px));
  const cv::Rect roi = cv::Rect(static_cast<int>(center_px.x()) - half, static_cast<int>(center_px.y()) - half, 2 * half + 1,
                                2 * half + 1) &
                       cv::Rect(0, 0, radiance.cols, radiance.rows);
  if (roi.width < 8 || roi.height < 8) {
    g.problem = "the glove is out of the field of view";
    return g;
  }
  // The marks' nominal positions for the estimated pose.
  const double e = bolt_size.blur_px;
  std::vector<Eigen::Vector3d> marks3;
  std::vector<Eigen::Vector2d> pred;
  CirclePnpOptions po;  // ellipse centre
  po.distortion = DistortionHandling::kInModel;  // the marks are measured in distorted pixels
  for (const auto& o : model.glove_mark_offsets_m) {
    marks3.emplace_back(g0.x() + o.x(), g0.y() + o.y(), g0.z());
    CircleFeature cf;
    cf.center_target = marks3.back();
    cf.radius_m = model.glove_mark_radius_m;
    pred.push_back(circle_feature_prediction(cam, cf, T, po));
  }
  // A blob filter tuned to a mark (Laplacian of Gaussian at the mark's scale, sign flipped
  // so bright marks respond positively) on the linear radiance. No albedo threshold: the
  // glove's specular sheen and sky light change the mark/face ratio, not the blob shape.
  const double blob_sigma = std::sqrt(0.5 * mark_r * mark_r + e * e);
  cv::Mat smooth, response;
  cv::GaussianBlur(radiance(roi), smooth, cv::Size(0, 0), blob_sigma, blob_sigma, cv::BORDER_REPLICATE);
  cv::Laplacian(smooth, response, CV_32F, 3);
  response = -response;
  auto resp = [&](const Eigen::Vector2d& p) {
    const auto v = sample_bilinear(response, p.x() - roi.x, p.y() - roi.y);
    return v ? static_cast<double>(*v) : 0.0;
  };
  // The marks move together with the glove: the offset of the whole pattern that best
  // explains the response, searched over the glove's mechanical tolerance (both axes at
  // their limit) plus the edge spread. Each mark then refines on its own edges.
  const double search = std::sqrt(2.0) * model.glove_mechanical_error_m * px_per_m + e;
  const int ns = static_cast<int>(std::ceil(search));
  double best_score = -1e300;
  Eigen::Vector2d shift = Eigen::Vector2d::Zero();
  for (int dy = -ns; dy <= ns; ++dy)
    for (int dx = -ns; dx <= ns; ++dx) {
      if (dx * dx + dy * dy > search * search) continue;
      double sc = 0.0;
      for (const auto& p : pred) sc += resp(p + Eigen::Vector2d(dx, dy));
      if (sc > best_score) {
        best_score = sc;
        shift = Eigen::Vector2d(dx, dy);
      }
    }
  std::vector<GloveMarkMatch> matches;
  for (size_t k = 0; k < pred.size(); ++k) {
    EdgeCircleOptions eo;
    eo.r_min_px = 0.4 * mark_r;
    eo.r_max_px = std::min(1.6 * mark_r + e, 1.7 * mark_r + 1.0);  // the next mark is 3.5 mark radii away
    eo.polarity = -1;
    eo.rays = std::clamp(static_cast<int>(std::lround(std::numbers::pi * mark_r)), 16, 64);
    eo.min_edge_points = 8;
    eo.model_band_max_px = 3.0 * e + 2.0;
    const auto ec = refine_edge_circle(radiance, invalid, pred[k] + shift, eo, nullptr);
    if (!ec || (ec->ellipse.center - pred[k] - shift).norm() > mark_r) continue;
    const double r_fit = std::sqrt(ec->ellipse.semi_major * ec->ellipse.semi_minor);
    if (r_fit < 0.5 * mark_r * std::sqrt(bolt_size.min_axis_ratio) || r_fit > 1.5 * mark_r + e) continue;
    matches.push_back({static_cast<int>(k), pred[k], ec->ellipse.center});
  }
  // All marks move together: a match whose shift disagrees with the median by more than a
  // mark radius belongs to something else.
  if (matches.size() >= 2) {
    std::vector<double> sx, sy;
    for (const auto& m : matches) {
      sx.push_back(m.detected_px.x() - m.predicted_px.x());
      sy.push_back(m.detected_px.y() - m.predicted_px.y());
    }
    std::nth_element(sx.begin(), sx.begin() + static_cast<std::ptrdiff_t>(sx.size() / 2), sx.end());
    std::nth_element(sy.begin(), sy.begin() + static_cast<std::ptrdiff_t>(sy.size() / 2), sy.end());
    const Eigen::Vector2d med(sx[sx.size() / 2], sy[sy.size() / 2]);
    std::vector<GloveMarkMatch> kept;
    for (const auto& m : matches)
      if ((m.detected_px - m.predicted_px - med).norm() < mark_r) kept.push_back(m);
    matches = kept;
  }
  g.marks = matches;
  // One mark alone cannot be told from a glint: two or more that move together can.
  if (matches.size() < 2) {
    g.problem = "only " + std::to_string(matches.size()) + " of " + std::to_string(pred.size()) +
                " glove marks were found near their expected positions";
    return g;
  }
  // Glove centre offset in the target's x/y (the glove face plane): Gauss-Newton on the
  // marks' predicted ellipse centres, which turns the pixel shift into metres with the
  // intrinsics, the distortion and the estimated depth.
  auto predict = [&](const CameraModel& c, const Pose& Tp, const GloveMarkMatch& m, const Eigen::Vector2d& off) {
    CircleFeature cf;
    cf.center_target = marks3[static_cast<size_t>(m.mark)] + Eigen::Vector3d(off.x(), off.y(), 0.0);
    cf.radius_m = model.glove_mark_radius_m;
    return circle_feature_prediction(c, cf, Tp, po);
  };
  Eigen::Matrix2d JtJ = Eigen::Matrix2d::Zero();
  double ss = 0.0;
  auto solve_offset = [&](const CameraModel& c, const Pose& Tp, Eigen::Vector2d o) {
    for (int it = 0; it < 8; ++it) {
      JtJ.setZero();
      Eigen::Vector2d Jtr = Eigen::Vector2d::Zero();
      ss = 0.0;
      for (const auto& m : matches) {
        const Eigen::Vector2d r = predict(c, Tp, m, o) - m.detected_px;
        Eigen::Matrix2d J;
        constexpr double h = 1e-6;
        for (int a = 0; a < 2; ++a) {
          Eigen::Vector2d dp = o;
          dp[a] += h;
          J.col(a) = (predict(c, Tp, m, dp) - predict(c, Tp, m, o)) / h;
        }
        JtJ += J.transpose() * J;
        Jtr += J.transpose() * r;
        ss += r.squaredNorm();
      }
      const Eigen::Vector2d step = -JtJ.ldlt().solve(Jtr);
      o += step;
      if (step.norm() < 1e-12) break;
    }
    return o;
  };
  const Eigen::Vector2d o = solve_offset(cam, T, Eigen::Vector2d::Zero());
  const double dof = std::max(1.0, 2.0 * static_cast<double>(matches.size()) - 2.0);
  const Eigen::Matrix2d cov_marks = JtJ.inverse() * (matches.size() > 1 ? ss / dof : 1.0);
  // The offset is measured relative to the pose: the pose's own error carries into it, and
  // so do the intrinsics, directly and through the pose (total derivative along
  // d(pose)/d(intrinsics)). Central differences of the re-solved offset.
  Eigen::Matrix<double, 2, 6> d_dpose, d_dintr;
  for (int k = 0; k < 6; ++k) {
    Eigen::Matrix<double, 6, 1> dx = Eigen::Matrix<double, 6, 1>::Zero();
    dx[k] = 1e-5;  // rad or m
    d_dpose.col(k) = (solve_offset(cam, perturb_pose(T, dx), o) - solve_offset(cam, perturb_pose(T, -dx), o)) / 2e-5;
    const double h = kIntrinsicDiffStep[static_cast<size_t>(k)];
    const Eigen::Matrix<double, 6, 1> dT = pose.d_pose_d_intrinsics.col(k) * h;
    d_dintr.col(k) = (solve_offset(perturb_intrinsic(cam, k, h), perturb_pose(T, dT), o) -
                      solve_offset(perturb_intrinsic(cam, k, -h), perturb_pose(T, -dT), o)) /
                     (2.0 * h);
  }
  g.offset_m = o;
  g.cov_calibration_m2 = d_dintr * cam.calibration_sigma.covariance() * d_dintr.transpose();
  g.cov_m2 = cov_marks + d_dpose * pose.measurement_covariance * d_dpose.transpose() + g.cov_calibration_m2;
  for (auto& m : g.marks) m.predicted_px = predict(cam, T, m, Eigen::Vector2d::Zero());
  return g;
}

}  // namespace

Localization localize(const cv::Mat& radiance, const cv::Mat& invalid, const CameraModel& cam,
                      const BitCarouselModel& model, const Pose& prior, const LocalizerOptions& opt) {
  Localization L;
  auto t0 = Clock::now();
  L.expected = expected_bolt_size(cam, model, prior, opt.prior_sigma);
  if (!(L.expected.socket_min > 0)) {
    L.error = "the prior puts the Bit Carousel behind the camera";
    return L;
  }
  L.detections = detect_bolts(radiance, invalid, cam, model, L.expected, &L.detector,
                              bolt_search_region(cam, model, prior, opt.prior_sigma, L.expected));
  L.detect_ms = ms_since(t0);
  t0 = Clock::now();

  const auto stat3 = model.static_bolt_centers();
  const auto dyn3 = model.dynamic_bolt_centers(model.hub_rotation_nominal_deg);
  const auto ring = build_ring_model(project_all(cam, prior, stat3), project_all(cam, prior, dyn3));
  if (!ring) {
    L.error = "the prior projects the static bolt ring to a degenerate circle";
    return L;
  }
  std::vector<Eigen::Vector2d> det;
  for (const auto& d : L.detections) det.push_back(d.center_px);
  if (det.size() < 4) {
    L.error = "only " + std::to_string(det.size()) + " bolt-like circles were detected (4 or more are needed)";
    return L;
  }
  // Tolerances from the prior's uncertainty: the model's own shape error, plus half a
  // socket radius for a detection, never more than half the closest model-point spacing.
  const double tau_model = ring_model_tolerance(cam, prior, stat3, *ring, opt.prior_sigma);
  double min_spacing = 1e300;
  {
    std::vector<Eigen::Vector2d> all = project_all(cam, prior, stat3);
    for (const auto& p : project_all(cam, prior, dyn3)) all.push_back(p);
    for (size_t i = 0; i < all.size(); ++i)
      for (size_t j = i + 1; j < all.size(); ++j) min_spacing = std::min(min_spacing, (all[i] - all[j]).norm());
  }
  const double tau = std::min(tau_model + 0.5 * L.expected.socket_nominal, 0.45 * min_spacing);
  double zc = (prior * Eigen::Vector3d::Zero()).z();
  const double dz = 3.0 * opt.prior_sigma.translation_m + 3.0 * opt.prior_sigma.rotation_rad * model.static_bolts.ring_radius_m;
  const double r_lo = ring->R0 * zc / (zc + dz), r_hi = ring->R0 * zc / std::max(0.5 * zc, zc - dz);
  const double dphi_max = 3.0 * opt.prior_sigma.rotation_rad + tau / ring->R0;
  int visible = 0;
  for (size_t i = 0; i < stat3.size(); ++i) {
    const Eigen::Vector2d p = project_point<double>(cam, prior * stat3[i]);
    visible += p.x() >= 0 && p.y() >= 0 && p.x() <= cam.width - 1 && p.y() <= cam.height - 1;
  }
  const auto rr = ransac_ring(*ring, det, tau, r_lo, r_hi, dphi_max, std::max(visible, 4), opt);
  if (!rr || rr->inliers < 4) {
    L.error = "no instance of the bolt ring model explains 4 or more detections";
    L.match_ms = ms_since(t0);
    return L;
  }
  L.ransac_iterations = rr->iterations;
  // Hub rotation (in the image, modulo the hub's bolt spacing) from the detections near the
  // hub ring: the hub turns by an unknown angle, its bolts are matched but never used for pose.
  const size_t ndyn = ring->rho_dyn.size();
  double hub_dphi = 0.0;
  if (ndyn > 0) {
    double s = 0, c = 0;
    for (const auto& d : det) {
      const Eigen::Vector2d v = d - rr->circle.center;
      const double rho = v.norm() / rr->circle.radius;
      if (std::abs(rho - ring->rho_dyn[0]) * rr->circle.radius > tau) continue;
      const double a = std::atan2(v.y(), v.x()) - (ring->phi_dyn[0] + rr->dphi);
      s += std::sin(a * static_cast<double>(ndyn));
      c += std::cos(a * static_cast<double>(ndyn));
    }
    if (s != 0 || c != 0) hub_dphi = std::atan2(s, c) / static_cast<double>(ndyn);
  }
  L.ring_model_px.clear();
  for (size_t i = 0; i < ring->rho.size(); ++i) L.ring_model_px.push_back(ring->point(ring->rho[i], ring->phi[i], rr->circle, rr->dphi));
  for (size_t i = 0; i < ndyn; ++i)
    L.ring_model_px.push_back(ring->point(ring->rho_dyn[i], ring->phi_dyn[i], rr->circle, rr->dphi + hub_dphi));
  // Kuhn-Munkres between all instantiated model points and the detections.
  Eigen::MatrixXd cost(static_cast<Eigen::Index>(L.ring_model_px.size()), static_cast<Eigen::Index>(det.size()));
  for (Eigen::Index i = 0; i < cost.rows(); ++i)
    for (Eigen::Index j = 0; j < cost.cols(); ++j)
      cost(i, j) = (L.ring_model_px[static_cast<size_t>(i)] - det[static_cast<size_t>(j)]).norm();
  const auto pairs = solve_assignment(cost, tau);
  std::vector<int> det_of_static(stat3.size(), -1);
  for (const auto& p : pairs) {
    if (p.row < static_cast<int>(stat3.size())) {
      det_of_static[static_cast<size_t>(p.row)] = p.col;
    } else {
      L.dynamic_matches.emplace_back(p.row - static_cast<int>(stat3.size()), p.col);
    }
  }
  L.match_ms = ms_since(t0);
  t0 = Clock::now();

  auto features_of = [&](const std::vector<int>& assoc) {
    std::vector<CircleFeature> f;
    for (size_t i = 0; i < assoc.size(); ++i)
      if (assoc[i] >= 0) f.push_back(bolt_feature(stat3[i], model.bolt_socket_radius_m, L.detections[static_cast<size_t>(assoc[i])], opt.feature_sigma_floor_px));
    return f;
  };
  auto count = [](const std::vector<int>& v) { return static_cast<int>(std::count_if(v.begin(), v.end(), [](int x) { return x >= 0; })); };
  if (count(det_of_static) < 4) {
    L.error = "only " + std::to_string(count(det_of_static)) + " static bolts were matched (4 or more are needed)";
    L.pose_ms = ms_since(t0);
    return L;
  }
  auto feats = features_of(det_of_static);
  const Pose T_init = circle_pnp_initial(cam, feats).value_or(prior);
  auto sol = circle_pnp_refine(cam, feats, T_init, opt.pnp);
  if (!sol) {
    L.error = "the pose refinement did not converge";
    L.pose_ms = ms_since(t0);
    return L;
  }
  // Where the pose puts static bolt i's socket centre, in distorted pixels (where the
  // detections are), by the exact projection.
  auto predicted_socket = [&](size_t i, const Pose& T) {
    CirclePnpOptions exact;
    exact.distortion = DistortionHandling::kInModel;
    CircleFeature f;
    f.center_target = stat3[i];
    f.radius_m = model.bolt_socket_radius_m;
    return circle_feature_prediction(cam, f, T, exact);
  };
  // Re-associate with the exact projection of the pose: a detection further than half a
  // socket radius from a predicted socket centre is some other object.
  {
    Eigen::MatrixXd c2(static_cast<Eigen::Index>(stat3.size()), static_cast<Eigen::Index>(det.size()));
    for (size_t i = 0; i < stat3.size(); ++i) {
      const Eigen::Vector2d p = predicted_socket(i, sol->T_cam_target);
      for (size_t j = 0; j < det.size(); ++j) c2(static_cast<Eigen::Index>(i), static_cast<Eigen::Index>(j)) = (p - det[j]).norm();
    }
    std::vector<int> assoc(stat3.size(), -1);
    for (const auto& p : solve_assignment(c2, 0.5 * L.expected.socket_nominal)) assoc[static_cast<size_t>(p.row)] = p.col;
    if (count(assoc) >= 4) {
      auto f2 = features_of(assoc);
      if (auto s2 = circle_pnp_refine(cam, f2, sol->T_cam_target, opt.pnp)) {
        det_of_static = assoc;
        feats = f2;
        sol = s2;
      }
    }
  }
  // Static bolts in the frame that the detector missed are looked for where the pose puts
  // them. The blob stage loses a socket whose light a cast shadow's edge splits (part of its
  // floor sunlit, part of its head shaded): neither a dark blob of socket size nor a bright
  // ring around it, yet its rim still shows. Seeded at the predicted centre with a band of a
  // few blur widths about the predicted radius, the edge fit finds it; the pose takes it
  // only when the blurred-step fit measures its centre, and the chi-square test below still
  // judges it.
  {
    bool added = false;
    for (size_t i = 0; i < stat3.size(); ++i) {
      if (det_of_static[i] >= 0) continue;
      const Eigen::Vector3d p_cam = sol->T_cam_target * stat3[i];
      if (p_cam.z() <= 0) continue;
      const Eigen::Vector2d q = predicted_socket(i, sol->T_cam_target);
      const double f_px = 0.5 * (cam.fx + cam.fy);
      const double r_socket = f_px * model.bolt_socket_radius_m / p_cam.z(), r_head = f_px * model.bolt_head_radius_m / p_cam.z();
      if (q.x() < r_head || q.y() < r_head || q.x() > cam.width - 1 - r_head || q.y() > cam.height - 1 - r_head) continue;
      EdgeCircleOptions eo;
      const double band = 2.0 * L.expected.blur_px + 1.0;
      eo.r_min_px = std::max(1.0, r_socket - band);
      eo.r_max_px = std::min(r_socket + band, 0.5 * (r_socket + r_head));
      eo.polarity = +1;
      eo.rays = std::clamp(static_cast<int>(std::lround(2.0 * std::numbers::pi * r_socket)), 24, 64);
      eo.model_band_max_px = 3.0 * L.expected.blur_px + 2.0;
      // On log radiance, where the rim's step is the same on both sides of a shadow edge
      // (in linear radiance the shaded part's edges are many times weaker than the sunlit
      // part's and the ray fit drops them). A local crop: the log of the whole frame would
      // cost more than the search.
      const int half = static_cast<int>(std::ceil(r_head + 4.0));
      const cv::Rect roi = cv::Rect(static_cast<int>(std::lround(q.x())) - half, static_cast<int>(std::lround(q.y())) - half,
                                    2 * half + 1, 2 * half + 1) & cv::Rect(0, 0, radiance.cols, radiance.rows);
      cv::Mat logi;
      cv::max(radiance(roi), 1e-6, logi);
      cv::log(logi, logi);
      const Eigen::Vector2d o(roi.x, roi.y);
      EdgeCircleOptions rays = eo;
      rays.model_fit = false;
      auto found = refine_edge_circle(logi, invalid.empty() ? invalid : invalid(roi), q - o, rays, nullptr);
      if (!found || (found->ellipse.center + o - q).norm() > 0.5 * r_socket) continue;
      found->ellipse.center += o;
      for (auto& e : found->edge_points) e += o;
      // Then the blurred-step fit on the radiance itself. Where one light does not cover the
      // whole rim that fit fails: the bolt is found but its centre is not trusted for the pose
      // (a ray fit's centre carries pixel-locking bias its sigma does not show).
      const auto ec = refine_edge_circle_model(radiance, invalid, *found, eo, &cam);
      BoltDetection d;
      d.rough_px = q;
      d.center_px = found->ellipse.center;
      d.socket_radius_px = r_socket;
      d.annulus_radius_px = std::sqrt(std::max(0.0, r_head * r_head - r_socket * r_socket));
      ++L.guided_detections;
      if (!ec || !ec->undistorted) {
        d.sigma_px = std::numeric_limits<double>::infinity();
        L.detections.push_back(d);
        det.push_back(d.center_px);
        continue;
      }
      d.center_px = ec->ellipse.center;
      d.center_undist_px = ec->undistorted->center;
      d.sigma_px = std::sqrt(0.5 * ec->center_covariance.trace());
      det_of_static[i] = static_cast<int>(L.detections.size());
      L.detections.push_back(d);
      det.push_back(d.center_px);
      added = true;
    }
    if (added) {
      auto f2 = features_of(det_of_static);
      if (auto s2 = circle_pnp_refine(cam, f2, sol->T_cam_target, opt.pnp)) {
        feats = f2;
        sol = s2;
      }
    }
  }
  // Drop the worst bolt while its residual fails a chi-square test (2 dof, 0.999) against
  // the scatter of the others: a partly shaded socket or a glint biases one centre.
  constexpr double kChi2_2dof_999 = 13.82;
  while (count(det_of_static) > opt.min_static_ok && sol->dof > 2) {
    size_t worst = 0;
    double wr = -1;
    for (size_t i = 0; i < feats.size(); ++i) {
      const double r2 = sol->residuals_px[i].squaredNorm() / (feats[i].sigma_px * feats[i].sigma_px);
      if (r2 > wr) {
        wr = r2;
        worst = i;
      }
    }
    const double s2_others = (sol->chi2 - wr) / std::max(1, sol->dof - 2);
    if (wr < kChi2_2dof_999 * std::max(1.0, s2_others)) break;
    int k = -1;
    for (size_t i = 0; i < det_of_static.size(); ++i)
      if (det_of_static[i] >= 0 && ++k == static_cast<int>(worst)) det_of_static[i] = -1;
    auto f2 = features_of(det_of_static);
    auto s2 = circle_pnp_refine(cam, f2, sol->T_cam_target, opt.pnp);
    if (!s2) break;
    feats = f2;
    sol = s2;
  }
  for (size_t i = 0; i < det_of_static.size(); ++i)
    if (det_of_static[i] >= 0) L.static_matches.emplace_back(static_cast<int>(i), det_of_static[i]);
  L.T_cam_target = sol->T_cam_target;
  L.covariance = sol->covariance;
  L.covariance_measurement = sol->measurement_covariance;
  L.covariance_calibration = sol->calibration_covariance;
  L.crb = sol->crb;
  L.reprojection_rms_px = sol->rms_px;
  L.chi2_per_dof = sol->dof > 0 ? sol->chi2 / sol->dof : 0.0;
  // Hub rotation in the target frame (modulo the spacing), from the matched hub bolts.
  if (!L.dynamic_matches.empty() && ndyn > 0) {
    const Pose Ti = sol->T_cam_target.inverse();
    double s = 0, c = 0;
    for (const auto& [k, j] : L.dynamic_matches) {
      const Eigen::Vector3d ray = pixel_ray(cam, det[static_cast<size_t>(j)]);
      const Eigen::Vector3d o_t = Ti.translation(), r_t = Ti.linear() * ray;
      const double lam = (model.dynamic_bolts.z_m - o_t.z()) / r_t.z();
      const Eigen::Vector3d p = o_t + lam * r_t;
      const double a = std::atan2(p.y(), p.x()) - deg2rad(model.dynamic_bolts.angles_deg[static_cast<size_t>(k)]);
      s += std::sin(a * static_cast<double>(ndyn));
      c += std::cos(a * static_cast<double>(ndyn));
    }
    L.hub_rotation_deg = rad2deg(std::atan2(s, c) / static_cast<double>(ndyn));
  }
  L.pose_ms = ms_since(t0);
  t0 = Clock::now();

  // Credibility: an answer is only "ok" when enough bolts agree with the model to the
  // precision the optics allow.
  const int n_static = count(det_of_static);
  const PoseError dp = pose_error(sol->T_cam_target, prior);
  const double prior_dev_t = dp.translation_m.norm() / opt.prior_sigma.translation_m;
  const double prior_dev_r = dp.rotation_rad.norm() / opt.prior_sigma.rotation_rad;
  L.status = "ok";
  if (n_static < opt.min_static_ok) {
    L.status = "alarm";
    L.error = "only " + std::to_string(n_static) + " static bolts support the pose (" + std::to_string(opt.min_static_ok) +
              " are needed for a trusted answer)";
  } else if (sol->rms_px > L.expected.blur_px) {
    L.status = "alarm";
    L.error = "the static bolts fit the pose with " + std::to_string(sol->rms_px) + " px RMS, more than the " +
              std::to_string(L.expected.blur_px) + " px edge spread of the optics";
  } else if (prior_dev_t > 6.0 * std::sqrt(3.0) || prior_dev_r > 6.0 * std::sqrt(3.0)) {
    L.status = "alarm";
    L.error = "the pose is further from the prior than six prior sigmas per axis";
  }
  const auto glove = refine_glove(radiance, invalid, cam, model, *sol, L.expected);
  L.glove_marks = glove.marks;
  if (glove.offset_m) {
    L.glove_offset_mm = *glove.offset_m * 1000.0;
    L.glove_covariance_mm2 = glove.cov_m2 * 1e6;
    L.glove_covariance_calibration_mm2 = glove.cov_calibration_m2 * 1e6;
    const double lim = model.glove_mechanical_error_m * 1000.0;
    if (L.status == "ok" && (std::abs(L.glove_offset_mm->x()) > 1.5 * lim || std::abs(L.glove_offset_mm->y()) > 1.5 * lim)) {
      L.status = "alarm";
      L.error = "the glove offset is beyond its mechanical tolerance";
    }
  } else if (L.status == "ok") {
    L.status = "alarm";
    L.error = "the pose is good but " + glove.problem;
  }
  L.glove_ms = ms_since(t0);
  return L;
}

}  // namespace sta::bit_carousel
