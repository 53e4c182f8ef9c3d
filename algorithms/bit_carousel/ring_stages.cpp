// Stages "ring model" and "assign" of the Bit Carousel localizer (stages.hpp).
#include "algorithms/bit_carousel/stages.hpp"
#include "algorithms/common/hungarian.hpp"
#include "algorithms/geometry/camera_projection.hpp"
#include "algorithms/geometry/pose.hpp"

#include <algorithm>
#include <cmath>
#include <numbers>
#include <random>

namespace sta::bit_carousel {

namespace {

double wrap_pi(double a) {
  while (a > std::numbers::pi) a -= 2 * std::numbers::pi;
  while (a < -std::numbers::pi) a += 2 * std::numbers::pi;
  return a;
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

}  // namespace

std::vector<Eigen::Vector2d> project_all(const CameraModel& cam, const Pose& T, const std::vector<Eigen::Vector3d>& pts) {
  std::vector<Eigen::Vector2d> out;
  for (const auto& p : pts) out.push_back(project_point<double>(cam, T * p));
  return out;
}

std::vector<Eigen::Vector2d> detection_centers(const std::vector<BoltDetection>& detections) {
  std::vector<Eigen::Vector2d> det;
  det.reserve(detections.size());
  for (const auto& d : detections) det.push_back(d.center_px);
  return det;
}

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

RingPrediction predict_ring(const CameraModel& cam, const BitCarouselModel& model, const Pose& prior,
                            const PriorUncertainty& sigma, const ExpectedBoltSize& expected) {
  RingPrediction r;
  const auto stat3 = model.static_bolt_centers();
  const auto stat2 = project_all(cam, prior, stat3);
  const auto dyn2 = project_all(cam, prior, model.dynamic_bolt_centers(model.hub_rotation_nominal_deg));
  const auto ring = build_ring_model(stat2, dyn2);
  if (!ring) {
    r.stop = "the prior projects the static bolt ring to a degenerate circle";
    return r;
  }
  r.ring = *ring;
  // Tolerances from the prior's uncertainty: the model's own shape error, plus half a
  // socket radius for a detection, never more than half the closest model-point spacing.
  const double tau_model = ring_model_tolerance(cam, prior, stat3, r.ring, sigma);
  double min_spacing = 1e300;
  {
    std::vector<Eigen::Vector2d> all = stat2;
    for (const auto& p : dyn2) all.push_back(p);
    for (size_t i = 0; i < all.size(); ++i)
      for (size_t j = i + 1; j < all.size(); ++j) min_spacing = std::min(min_spacing, (all[i] - all[j]).norm());
  }
  r.tau = std::min(tau_model + 0.5 * expected.socket_nominal, 0.45 * min_spacing);
  const double zc = (prior * Eigen::Vector3d::Zero()).z();
  const double dz = 3.0 * sigma.translation_m + 3.0 * sigma.rotation_rad * model.static_bolts.ring_radius_m;
  r.r_lo = r.ring.R0 * zc / (zc + dz);
  r.r_hi = r.ring.R0 * zc / std::max(0.5 * zc, zc - dz);
  r.dphi_max = 3.0 * sigma.rotation_rad + r.tau / r.ring.R0;
  int visible = 0;
  for (const auto& p : stat2) visible += p.x() >= 0 && p.y() >= 0 && p.x() <= cam.width - 1 && p.y() <= cam.height - 1;
  r.expected_visible = std::max(visible, 4);
  return r;
}

std::optional<RansacResult> ransac_ring(const RingPrediction& pred, const std::vector<Eigen::Vector2d>& det,
                                        const LocalizerOptions& opt) {
  const RingModel& m = pred.ring;
  const double tau = pred.tau, r_lo = pred.r_lo, r_hi = pred.r_hi;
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
      if (std::abs(dphi) > pred.dphi_max) continue;
      double cost = 0, mean_err = 0;
      const int in = score(*c, dphi, cost, mean_err);
      if (in >= 3 && cost < best_cost) {
        best_cost = cost;
        best = RansacResult{*c, dphi, in, mean_err, 0};
      }
    }
    // Stop once every bolt expected in view is explained well.
    if (best && best->inliers >= pred.expected_visible && best->mean_error < 0.5 * tau) break;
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

RingAssignment assign_detections(const RingPrediction& pred, const std::vector<Eigen::Vector2d>& det,
                                 const LocalizerOptions& opt) {
  RingAssignment a;
  if (det.size() < 4) {
    a.stop = "only " + std::to_string(det.size()) + " bolt-like circles were detected (4 or more are needed)";
    return a;
  }
  const RingModel& ring = pred.ring;
  const double tau = pred.tau;
  const auto rr = ransac_ring(pred, det, opt);
  if (!rr || rr->inliers < 4) {
    a.stop = "no instance of the bolt ring model explains 4 or more detections";
    return a;
  }
  a.instance = *rr;
  a.ransac_iterations = rr->iterations;
  // Hub rotation (in the image, modulo the hub's bolt spacing) from the detections near the
  // hub ring: the hub turns by an unknown angle, its bolts are matched but never used for pose.
  const size_t ndyn = ring.rho_dyn.size();
  if (ndyn > 0) {
    double s = 0, c = 0;
    for (const auto& d : det) {
      const Eigen::Vector2d v = d - rr->circle.center;
      const double rho = v.norm() / rr->circle.radius;
      if (std::abs(rho - ring.rho_dyn[0]) * rr->circle.radius > tau) continue;
      const double ang = std::atan2(v.y(), v.x()) - (ring.phi_dyn[0] + rr->dphi);
      s += std::sin(ang * static_cast<double>(ndyn));
      c += std::cos(ang * static_cast<double>(ndyn));
    }
    if (s != 0 || c != 0) a.hub_dphi_image = std::atan2(s, c) / static_cast<double>(ndyn);
  }
  for (size_t i = 0; i < ring.rho.size(); ++i) a.model_px.push_back(ring.point(ring.rho[i], ring.phi[i], rr->circle, rr->dphi));
  for (size_t i = 0; i < ndyn; ++i)
    a.model_px.push_back(ring.point(ring.rho_dyn[i], ring.phi_dyn[i], rr->circle, rr->dphi + a.hub_dphi_image));
  // Kuhn-Munkres between all instantiated model points and the detections: hub bolts are
  // claimed by the hub's model points, never by the static ring's.
  Eigen::MatrixXd cost(static_cast<Eigen::Index>(a.model_px.size()), static_cast<Eigen::Index>(det.size()));
  for (Eigen::Index i = 0; i < cost.rows(); ++i)
    for (Eigen::Index j = 0; j < cost.cols(); ++j) cost(i, j) = (a.model_px[static_cast<size_t>(i)] - det[static_cast<size_t>(j)]).norm();
  const int nstat = static_cast<int>(ring.rho.size());
  a.static_detection.assign(ring.rho.size(), -1);
  for (const auto& p : solve_assignment(cost, tau)) {
    if (p.row < nstat) {
      a.static_detection[static_cast<size_t>(p.row)] = p.col;
    } else {
      a.dynamic_matches.emplace_back(p.row - nstat, p.col);
    }
  }
  return a;
}

}  // namespace sta::bit_carousel
