// Stages "model fit", "pose", "re-associate", "outlier test", "ambiguity" and "status" of the
// OS container localizer (stages.hpp).
#include "algorithms/common/edge_circle.hpp"
#include "algorithms/common/hungarian.hpp"
#include "algorithms/common/pose_outliers.hpp"
#include "algorithms/geometry/camera_projection.hpp"
#include "algorithms/geometry/pose.hpp"
#include "algorithms/os_container/stages.hpp"

#include <algorithm>
#include <cmath>
#include <complex>
#include <cstdint>
#include <numbers>
#include <unordered_set>

namespace sta::os_container {

namespace {

using Complex = std::complex<double>;

int matched_count(const std::vector<int>& v) {
  return static_cast<int>(std::count_if(v.begin(), v.end(), [](int x) { return x >= 0; }));
}

bool in_frame(const CameraModel& cam, const Eigen::Vector2d& q, double margin) {
  return q.x() >= margin && q.y() >= margin && q.x() <= cam.width - 1 - margin && q.y() <= cam.height - 1 - margin;
}

double focal(const CameraModel& cam) { return 0.5 * (cam.fx + cam.fy); }

// The target turned by `deg` about its own z axis: the pose that puts slot i where pose T
// puts the slot `deg` further round.
Pose turned(const Pose& T, double deg) {
  Pose U = T;
  U.linear() = T.linear() * rot_z(deg2rad(deg));
  return U;
}

}  // namespace

int SlotPoseFit::matched() const { return matched_count(slot_detection); }

std::vector<Eigen::Vector3d> slot_centers(const OsContainerModel& model) {
  std::vector<Eigen::Vector3d> c;
  for (int i = 0; i < model.slot_count(); ++i) c.push_back(model.slot_center(i));
  return c;
}

std::vector<Eigen::Vector3d> distractor_bolt_centers(const OsContainerModel& model) {
  std::vector<Eigen::Vector3d> c;
  const double r = model.distractor_bolts.ring_radius_m;
  for (const double a : model.distractor_bolts.angles_deg)
    c.emplace_back(r * std::cos(deg2rad(a)), r * std::sin(deg2rad(a)), model.dome_z(r) + model.distractor_head_height_m);
  return c;
}

Eigen::Vector2d detection_px(const SlotDetection& d) { return std::isfinite(d.sigma_px) ? d.center_px : d.rough_px; }

CircleFeature slot_feature(const Eigen::Vector3d& slot_center, const SlotDetection& d, double sigma_floor_px) {
  CircleFeature f;
  f.center_target = slot_center + Eigen::Vector3d(0, 0, d.feature_height_m);
  f.normal_target = Eigen::Vector3d::UnitZ();
  f.radius_m = d.feature_radius_m;
  f.measured_px = d.center_px;
  f.measured_undist_px = d.center_undist_px;
  f.sigma_px = std::hypot(d.sigma_px, sigma_floor_px);
  return f;
}

Eigen::Vector2d predicted_feature_px(const CameraModel& cam, const Eigen::Vector3d& slot_center, const SlotDetection& d,
                                     const Pose& T) {
  CirclePnpOptions exact;
  exact.distortion = DistortionHandling::kInModel;
  CircleFeature f;
  f.center_target = slot_center + Eigen::Vector3d(0, 0, d.feature_height_m);
  f.radius_m = d.feature_radius_m;
  return circle_feature_prediction(cam, f, T, exact);
}

std::vector<bool> slots_expected_in_view(const CameraModel& cam, const OsContainerModel& model, const Pose& T,
                                         const std::optional<HeldTube>& tube) {
  std::vector<bool> e;
  for (int i = 0; i < model.slot_count(); ++i) {
    const Eigen::Vector3d p = T * model.slot_center(i);
    if (p.z() <= 0) {
      e.push_back(false);
      continue;
    }
    const double r_px = focal(cam) * model.chamfer_radius_m / p.z();
    bool seen = in_frame(cam, project_point<double>(cam, p), r_px);
    if (seen && tube) seen = !tube_hides(*tube, p, model.chamfer_radius_m);
    e.push_back(seen);
  }
  return e;
}

FitGates fit_gates(const CameraModel& cam, const OsContainerModel& model, const Pose& prior, const PriorBound& bound) {
  FitGates g;
  const auto c = slot_centers(model);
  double min_spacing = 1e300;
  for (size_t i = 0; i < c.size(); ++i)
    for (size_t j = i + 1; j < c.size(); ++j) min_spacing = std::min(min_spacing, (c[i] - c[j]).head<2>().norm());
  // Distance of the camera from the face plane (along target z) by the prior, and how far the
  // bound can move it: the translation error plus the tilt of the target normal against the
  // line of sight (the rotation error swings the face about the camera).
  const Eigen::Vector3d t = prior.translation();
  const Eigen::Vector3d n = prior.linear().col(2);
  const double cz = -n.dot(t);
  const double alpha = std::acos(std::clamp(-n.dot(t.normalized()), -1.0, 1.0));
  const double dz = bound.translation_m + t.norm() * std::abs(std::cos(alpha) - std::cos(alpha + bound.rotation_rad)) + 0.02;
  g.scale_lo = 1.0 / (cz + dz);
  g.scale_hi = 1.0 / std::max(0.5 * cz, cz - dz);
  const double f = focal(cam);
  g.tau_px = 0.45 * min_spacing * f * g.scale_lo;
  g.tau_fine_px = 0.5 * model.chamfer_radius_m * f * g.scale_lo;
  // The in-plane share of the rotation error, plus what the tilt and the detection noise add
  // to a two-point estimate. Wider than half the period: the MSAC cost breaks the tie between
  // periods in favour of the prior's, and the ambiguity stage compares them on evidence.
  g.theta_max_rad = bound.rotation_rad + deg2rad(6.0);
  return g;
}

namespace {

// Rectified coordinates of the prior's fronto-parallel view: for a pose R = R_prior Rz(theta),
// t = -R_prior C, a model point p lands at w = (Rz(theta) p_xy - C_xy) / (C_z - p_z), which is
// the similarity w (1 - s p_z) = a p + b with a = s e^{i theta}, b = -s C_xy, s = 1 / C_z.
struct Rectified {
  std::vector<Complex> w;
  std::vector<bool> usable;
};

Rectified rectify(const CameraModel& cam, const Pose& prior, const std::vector<Eigen::Vector2d>& px) {
  Rectified r;
  const Eigen::Matrix3d Rt = prior.linear().transpose();
  for (const auto& q : px) {
    const Eigen::Vector2d n = undistort_to_normalized(cam, q);
    const Eigen::Vector3d v = Rt * Eigen::Vector3d(n.x(), n.y(), 1.0);
    r.usable.push_back(v.z() < -1e-9);  // the ray must reach the face from its front
    r.w.emplace_back(r.usable.back() ? Complex(-v.x() / v.z(), -v.y() / v.z()) : Complex(0, 0));
  }
  return r;
}

Pose pose_from_similarity(const Pose& prior, Complex a, Complex b) {
  const double s = std::abs(a);
  const double theta = std::arg(a);
  const Eigen::Vector3d C(-b.real() / s, -b.imag() / s, 1.0 / s);
  return make_pose(prior.linear() * rot_z(theta), -(prior.linear() * C));
}

// MSAC over the slots a pose puts in view, each min(d^2, tau^2) to its nearest detection (a
// detection whose content contradicts the known occupancy does not explain it), plus tau^2
// for every detection no slot explains: an instance that puts most of the pattern outside the
// frame explains few detections and pays for the rest.
struct Scorer {
  const CameraModel& cam;
  const OsContainerModel& model;
  const std::vector<Eigen::Vector3d>& slots;
  const std::vector<Eigen::Vector2d>& det;
  const std::vector<SlotDetection>& detections;
  const ViewContext& view;
  std::vector<SlotContent> expected_content;
  mutable std::vector<char> explained_;  // scratch

  // Scoring stops once the cost passes `limit` (the caller keeps nothing that costly).
  double operator()(const Pose& T, double tau, int* inliers, std::vector<int>* nearest, double limit = 1e300) const {
    const double tau2 = tau * tau;
    double cost = 0;
    int in = 0;
    if (nearest) nearest->assign(slots.size(), -1);
    std::vector<char>& explained = explained_;
    explained.assign(det.size(), 0);
    const double f = focal(cam);
    for (size_t i = 0; i < slots.size() && cost <= limit; ++i) {
      const Eigen::Vector3d p = T * slots[i];
      if (p.z() <= 0) continue;
      const Eigen::Vector2d q = project_point<double>(cam, p);
      if (!in_frame(cam, q, f * model.chamfer_radius_m / p.z())) continue;
      if (view.held_tube && tube_hides(*view.held_tube, p, model.chamfer_radius_m)) continue;
      double best = tau2;
      int bj = -1;
      for (size_t j = 0; j < det.size(); ++j) {
        const double d2 = (det[j] - q).squaredNorm();
        if (d2 >= best) continue;
        const SlotContent c = detections[j].content;
        if (c != SlotContent::kUnknown && expected_content[i] != SlotContent::kUnknown && c != expected_content[i]) continue;
        best = d2;
        bj = static_cast<int>(j);
      }
      cost += best;
      if (bj >= 0) {
        ++in;
        explained[static_cast<size_t>(bj)] = 1;
        if (nearest) (*nearest)[i] = bj;
      }
    }
    for (const char e : explained) cost += e ? 0.0 : tau2;
    if (inliers) *inliers = in;
    return cost;
  }
};

std::vector<SlotContent> expected_contents(const OsContainerModel& model, const ViewContext& view) {
  std::vector<SlotContent> c(static_cast<size_t>(model.slot_count()), SlotContent::kUnknown);
  if (!view.occupied) return c;
  std::fill(c.begin(), c.end(), SlotContent::kEmpty);
  for (const int i : *view.occupied)
    if (i >= 0 && i < model.slot_count()) c[static_cast<size_t>(i)] = SlotContent::kTube;
  return c;
}

// Kuhn-Munkres between the slots' predicted features (pose T) and the detections.
std::vector<int> assign_slots(const CameraModel& cam, const std::vector<Eigen::Vector3d>& slots,
                              const std::vector<SlotDetection>& detections, const std::vector<SlotContent>& expected_content,
                              const Pose& T, double gate) {
  Eigen::MatrixXd cost(static_cast<Eigen::Index>(slots.size()), static_cast<Eigen::Index>(detections.size()));
  for (size_t i = 0; i < slots.size(); ++i) {
    const bool front = (T * slots[i]).z() > 0;
    for (size_t j = 0; j < detections.size(); ++j) {
      const SlotDetection& d = detections[j];
      const bool contradicts = d.content != SlotContent::kUnknown && expected_content[i] != SlotContent::kUnknown &&
                               d.content != expected_content[i];
      cost(static_cast<Eigen::Index>(i), static_cast<Eigen::Index>(j)) =
          front && !contradicts ? (predicted_feature_px(cam, slots[i], d, T) - detection_px(d)).norm() : 1e9;
    }
  }
  std::vector<int> assoc(slots.size(), -1);
  for (const auto& p : solve_assignment(cost, gate)) assoc[static_cast<size_t>(p.row)] = p.col;
  return assoc;
}

// Matches to detections whose centre was not measured (infinite sigma: rough only) explain
// their slot but carry no weight in a pose: they are left out of the features.
std::vector<int> measured_only(std::vector<int> assoc, const std::vector<SlotDetection>& detections) {
  for (int& j : assoc)
    if (j >= 0 && !std::isfinite(detections[static_cast<size_t>(j)].sigma_px)) j = -1;
  return assoc;
}

std::vector<CircleFeature> features_of(const std::vector<Eigen::Vector3d>& slots, const std::vector<SlotDetection>& detections,
                                       std::vector<int> assoc, double sigma_floor_px) {
  assoc = measured_only(std::move(assoc), detections);
  std::vector<CircleFeature> f;
  for (size_t i = 0; i < assoc.size(); ++i)
    if (assoc[i] >= 0) f.push_back(slot_feature(slots[i], detections[static_cast<size_t>(assoc[i])], sigma_floor_px));
  return f;
}

// A quick pose for an instance's matches: refinement from the instance's own pose (close to
// it by construction), the global start when that fails.
std::optional<Pose> quick_pose(const CameraModel& cam, const std::vector<CircleFeature>& f, const Pose& start) {
  if (f.size() < 4) return std::nullopt;
  CirclePnpOptions o;
  o.center_model = CenterModel::kPointProjection;  // centimetre-level start: no ellipse centres yet
  o.max_iterations = 15;
  if (auto s = circle_pnp_refine(cam, f, start, o); s && s->T_cam_target.translation().z() > 0) return s->T_cam_target;
  return circle_pnp_initial(cam, f);
}

}  // namespace

InstanceSearch search_instances(const CameraModel& cam, const OsContainerModel& model, const Pose& prior,
                                const std::vector<SlotDetection>& detections, const ViewContext& view,
                                const FitGates& gates, const LocalizerOptions& opt) {
  InstanceSearch out;
  if (detections.size() < 4) {
    out.stop = "only " + std::to_string(detections.size()) + " slot-like circles were detected (4 or more are needed)";
    return out;
  }
  const auto slots = slot_centers(model);
  std::vector<Eigen::Vector2d> det;
  for (const auto& d : detections) det.push_back(detection_px(d));
  const Rectified rect = rectify(cam, prior, det);
  const Scorer score{cam, model, slots, det, detections, view, expected_contents(model, view), {}};

  // Slot pairs close enough that the rectified view keeps their vector close to a
  // similarity's even with the prior tilted by its bound: neighbours within a ring and across.
  const double pair_max_m = 0.055;
  std::vector<std::pair<int, int>> slot_pairs;
  for (size_t i = 0; i < slots.size(); ++i)
    for (size_t l = 0; l < slots.size(); ++l)
      if (i != l && (slots[i] - slots[l]).head<2>().norm() < pair_max_m) slot_pairs.emplace_back(static_cast<int>(i), static_cast<int>(l));
  auto complex_of = [&](int i) { return Complex(slots[static_cast<size_t>(i)].x(), slots[static_cast<size_t>(i)].y()); };

  // Hypotheses, scored at the coarse gate; a small prior term breaks exact ties between
  // periods (and only those: it stays far below one slot's gate cost).
  struct Hyp {
    Pose T;
    double cost;
  };
  std::vector<Hyp> ranked;
  const double tau2 = gates.tau_px * gates.tau_px;
  std::unordered_set<std::int64_t> cells;
  double best_coarse = 1e300;
  const double w_max = pair_max_m * gates.scale_hi * 1.05, w_min = 0.01 * gates.scale_lo;
  for (size_t j = 0; j < det.size(); ++j) {
    if (!rect.usable[j]) continue;
    for (size_t k = 0; k < det.size(); ++k) {
      if (k == j || !rect.usable[k]) continue;
      const Complex dw = rect.w[k] - rect.w[j];
      if (std::abs(dw) > w_max || std::abs(dw) < w_min) continue;
      for (const auto& [i, l] : slot_pairs) {
        if (i > l && k < j) continue;  // (j,k)<->(i,l) is (k,j)<->(l,i)
        const Complex pi = complex_of(i), pl = complex_of(l);
        Complex a = dw / (pl - pi);
        if (std::abs(std::arg(a)) > gates.theta_max_rad || std::abs(a) < gates.scale_lo || std::abs(a) > gates.scale_hi) continue;
        // With the boss heights: w (1 - s z) = a p + b, s = |a|; two passes converge.
        Complex b = rect.w[j] - a * pi;
        for (int pass = 0; pass < 2; ++pass) {
          const double s = std::abs(a);
          const Complex wj = rect.w[j] * (1.0 - s * slots[static_cast<size_t>(i)].z());
          const Complex wk = rect.w[k] * (1.0 - s * slots[static_cast<size_t>(l)].z());
          a = (wk - wj) / (pl - pi);
          b = wj - a * pi;
        }
        // Most pairs give an instance already scored: one per cell of (rotation, camera position).
        const double sa = std::abs(a);
        const std::int64_t key = (static_cast<std::int64_t>(std::lround(std::arg(a) / deg2rad(1.0))) * 4096 +
                                  std::lround(-b.real() / sa / 0.004)) * 4096 * 4096 +
                                 std::lround(-b.imag() / sa / 0.004) * 4096 + std::lround(1.0 / sa / 0.01);
        if (!cells.insert(key).second) continue;
        const Pose T = pose_from_similarity(prior, a, b);
        ++out.hypotheses;
        int in = 0;
        const double th = std::arg(a);
        const double cost = score(T, gates.tau_px, &in, nullptr, 2.0 * best_coarse) + 1e-3 * tau2 * th * th;
        if (in >= 4 && cost <= 2.0 * best_coarse) {
          ranked.push_back({T, cost});
          best_coarse = std::min(best_coarse, cost);
        }
      }
    }
  }
  if (ranked.empty()) {
    out.stop = "no instance of the slot pattern explains 4 or more detections";
    return out;
  }
  std::sort(ranked.begin(), ranked.end(), [](const Hyp& x, const Hyp& y) { return x.cost < y.cost; });

  // The best few distinct instances, each refined: matches by nearest slot, a quick pose,
  // Kuhn-Munkres on the pose's projection, a second pose; scored at the fine gate.
  const auto content = expected_contents(model, view);
  double best_cost = 1e300;
  int refined = 0;
  std::vector<Pose> tried;
  for (const auto& h : ranked) {
    if (refined >= 4) break;
    bool seen = false;
    for (const auto& U : tried)
      seen |= (U.translation() - h.T.translation()).norm() < 0.005 && rotvec(U.linear() * h.T.linear().transpose()).norm() < deg2rad(2.0);
    if (seen) continue;
    tried.push_back(h.T);
    ++refined;
    std::vector<int> assoc;
    score(h.T, gates.tau_px, nullptr, &assoc);
    Pose T = h.T;
    bool ok = true;
    for (int round = 0; round < 2 && ok; ++round) {
      const auto f = features_of(slots, detections, assoc, opt.feature_sigma_floor_px);
      const auto P = quick_pose(cam, f, T);
      if (!P) {
        ok = false;
        break;
      }
      T = *P;
      assoc = assign_slots(cam, slots, detections, content, T, round == 0 ? gates.tau_px : gates.tau_fine_px);
      if (matched_count(assoc) < 4) ok = false;
    }
    if (!ok) continue;
    const double cost = score(T, gates.tau_fine_px, nullptr, nullptr) / (gates.tau_fine_px * gates.tau_fine_px);
    if (cost < best_cost) {
      best_cost = cost;
      out.T = T;
      out.slot_detection = assoc;
      out.cost = cost;
    }
  }
  if (best_cost >= 1e300) out.stop = "no instance of the slot pattern gave a pose on 4 or more slots";
  return out;
}

SlotPoseFit fit_slot_pose(const CameraModel& cam, const OsContainerModel& model, const Pose& start,
                          const std::vector<SlotDetection>& detections, std::vector<int> slot_detection,
                          const LocalizerOptions& opt) {
  SlotPoseFit fit;
  fit.slot_detection = measured_only(std::move(slot_detection), detections);
  if (fit.matched() < 4) {
    fit.stop = "only " + std::to_string(fit.matched()) + " slots were matched (4 or more are needed)";
    return fit;
  }
  fit.features = features_of(slot_centers(model), detections, fit.slot_detection, opt.feature_sigma_floor_px);
  fit.solution = circle_pnp_refine(cam, fit.features, start, opt.pnp);
  if (!fit.solution) {
    if (const auto T0 = circle_pnp_initial(cam, fit.features)) fit.solution = circle_pnp_refine(cam, fit.features, *T0, opt.pnp);
  }
  if (!fit.solution) fit.stop = "the pose refinement did not converge";
  return fit;
}

SlotPoseFit reassociate_slots(SlotPoseFit fit, const CameraModel& cam, const OsContainerModel& model,
                              const std::vector<SlotDetection>& detections, const FitGates& gates,
                              const LocalizerOptions& opt) {
  const auto slots = slot_centers(model);
  auto assoc = measured_only(assign_slots(cam, slots, detections, std::vector<SlotContent>(slots.size(), SlotContent::kUnknown),
                                         fit.solution->T_cam_target, gates.tau_fine_px),
                            detections);
  if (matched_count(assoc) < 4) return fit;
  auto f2 = features_of(slots, detections, assoc, opt.feature_sigma_floor_px);
  if (auto s2 = circle_pnp_refine(cam, f2, fit.solution->T_cam_target, opt.pnp)) {
    fit.slot_detection = std::move(assoc);
    fit.features = std::move(f2);
    fit.solution = std::move(s2);
  }
  return fit;
}

SlotPoseFit reject_outlier_slots(SlotPoseFit fit, const CameraModel& cam, const LocalizerOptions& opt) {
  auto r = reject_outliers(cam, std::move(fit.features), std::move(*fit.solution), opt.min_slots_ok, opt.pnp);
  fit.slot_detection = keep_matched(fit.slot_detection, r.kept);
  fit.features = std::move(r.features);
  fit.solution = std::move(r.solution);
  return fit;
}

namespace {

// An instance beyond the prior's bound costs as much as this many unexplained features.
constexpr double kOutsidePriorCost = 3.0;

// The detection nearest to where pose T puts slot_center's circle, within `gate`; -1: none.
int nearest_detection(const CameraModel& cam, const Eigen::Vector3d& slot_center, const std::vector<SlotDetection>& detections,
                      const Pose& T, double gate) {
  int bj = -1;
  for (size_t j = 0; j < detections.size(); ++j) {
    const double d = (predicted_feature_px(cam, slot_center, detections[j], T) - detection_px(detections[j])).norm();
    if (d < gate) {
      gate = d;
      bj = static_cast<int>(j);
    }
  }
  return bj;
}

struct Evidence {
  double slots_cost = 0;  // unexplained expected slots + occupancy contradictions
  int bolts_found = 0;
  bool outside_prior = false;
};

Evidence evidence_of(const CameraModel& cam, const OsContainerModel& model, const Pose& T, const Pose& prior,
                     const std::vector<SlotDetection>& detections, const ViewContext& view, const FitGates& gates,
                     const PriorBound& bound, const FitImages& images) {
  Evidence e;
  const auto slots = slot_centers(model);
  const auto content = expected_contents(model, view);
  const auto expected = slots_expected_in_view(cam, model, T, view.held_tube);
  std::vector<char> used(detections.size(), 0);
  for (size_t i = 0; i < slots.size(); ++i) {
    if (!expected[i]) continue;
    const int bj = nearest_detection(cam, slots[i], detections, T, gates.tau_fine_px);
    if (bj < 0) {
      e.slots_cost += 1.0;
      continue;
    }
    used[static_cast<size_t>(bj)] = 1;
    const SlotContent c = detections[static_cast<size_t>(bj)].content;
    if (c != SlotContent::kUnknown && content[i] != SlotContent::kUnknown && c != content[i]) e.slots_cost += 1.0;
  }
  // Distractor bolts: a detection the slots leave over where this instance puts a bolt, or
  // the bolt's socket in the image there.
  for (const auto& b : distractor_bolt_centers(model)) {
    const Eigen::Vector3d p = T * b;
    if (p.z() <= 0) continue;
    const Eigen::Vector2d q = project_point<double>(cam, p);
    const double head_px = focal(cam) * model.distractor_head_radius_m / p.z();
    if (!in_frame(cam, q, head_px)) continue;
    if (view.held_tube && tube_hides(*view.held_tube, p, model.distractor_head_radius_m)) continue;
    bool found = false;
    for (size_t j = 0; j < detections.size() && !found; ++j)
      found = !used[j] && (detection_px(detections[j]) - q).norm() < gates.tau_fine_px;
    if (!found && !images.radiance.empty())
      found = bolt_in_image(images, q, focal(cam) * model.distractor_socket_radius_m / p.z(), head_px);
    e.bolts_found += found ? 1 : 0;
  }
  const PoseError pe = pose_error(T, prior);
  e.outside_prior = pe.rotation_rad.norm() > 1.1 * bound.rotation_rad || pe.translation_m.norm() > 1.1 * bound.translation_m;
  return e;
}

}  // namespace

std::vector<SlotDetection> guided_slot_search(const FitImages& img, const CameraModel& cam, const OsContainerModel& model,
                                              const Pose& T, const std::vector<int>& slot_detection,
                                              const std::vector<SlotDetection>& detections, const ViewContext& view,
                                              const ExpectedSlotSize& size, const FitGates& gates) {
  std::vector<SlotDetection> finds;
  if (img.radiance.empty()) return finds;
  const auto slots = slot_centers(model);
  const auto expected = slots_expected_in_view(cam, model, T, view.held_tube);
  const auto content = expected_contents(model, view);
  const double f = focal(cam);
  const double blur = std::max(size.blur_px, 1.0);
  for (size_t i = 0; i < slots.size(); ++i) {
    if (!expected[i] || slot_detection[i] >= 0) continue;
    if (nearest_detection(cam, slots[i], detections, T, gates.tau_fine_px) >= 0) continue;
    struct Kind {
      SlotContent content;
      double radius_m, height_m, outer_m;  // the dark circle, its plane, the bright ring's outer radius
    };
    std::vector<Kind> kinds;
    if (content[i] != SlotContent::kTube) kinds.push_back({SlotContent::kEmpty, model.hole_radius_m, 0.0, model.chamfer_radius_m});
    if (content[i] != SlotContent::kEmpty)
      kinds.push_back({SlotContent::kTube, model.tube_core_radius_m, model.tube_protrusion_m, model.tube_cap_radius_m});
    for (const auto& k : kinds) {
      SlotDetection d;
      d.content = k.content;
      d.feature_radius_m = k.radius_m;
      d.feature_height_m = k.height_m;
      const Eigen::Vector3d p = T * (slots[i] + Eigen::Vector3d(0, 0, k.height_m));
      const double r = f * k.radius_m / p.z(), r_out = f * k.outer_m / p.z();
      const double band = 2.0 * blur + 1.0;
      GuidedCircleSearch gs;
      gs.predicted = predicted_feature_px(cam, slots[i], d, T);
      gs.r_min_px = std::max(1.0, r - band);
      gs.r_max_px = std::min(r + band, 0.5 * (r + r_out));
      gs.crop_half_px = r_out + 4.0;
      gs.max_offset_px = 0.3 * r;
      gs.blur_px = blur;
      gs.rim_radius_px = r;
      const GuidedCircle g = guided_edge_circle(img.radiance, img.invalid, cam, gs);
      if (!g.ray_fit) continue;
      // The rim must have the slot's size: a shadow edge or a neighbour is some other circle.
      const double a = g.ray_fit->ellipse.semi_major, b = g.ray_fit->ellipse.semi_minor;
      if (a > 1.25 * r + blur || b < 0.6 * r - blur) continue;
      d.rough_px = gs.predicted;
      d.radius_px = f * model.chamfer_radius_m / p.z();
      d.center_px = g.ray_fit->ellipse.center;
      // Measured only when the step fit agrees with the edge the pixels show (a shadow edge
      // across its band pulls it: slot_detector.hpp agreed_center).
      if (const auto agreed = g.model_fit ? agreed_center(img.radiance, img.invalid, g.model_fit->ellipse,
                                                          std::sqrt(0.5 * g.model_fit->center_covariance.trace()), blur)
                                          : std::nullopt) {
        d.center_px = g.model_fit->ellipse.center + agreed->shift_px;
        d.center_undist_px = g.model_fit->undistorted->center + undistort_pixel(cam, d.center_px) -
                             undistort_pixel(cam, g.model_fit->ellipse.center);
        d.sigma_px = agreed->sigma_px;
      }
      finds.push_back(d);
      break;
    }
  }
  return finds;
}

bool bolt_in_image(const FitImages& img, const Eigen::Vector2d& q, double socket_px, double head_px) {
  if (socket_px < 1.5 || head_px < socket_px + 1.5) return false;
  // Mean radiance over the socket's middle and over the head's ring between socket and rim
  // (both kept a blur width from the edges they lie between).
  double in = 0, ring = 0;
  int n_in = 0, n_ring = 0;
  const double r_in = 0.6 * socket_px, r0 = std::min(socket_px + 1.0, 0.5 * (socket_px + head_px)), r1 = std::max(r0, head_px - 1.0);
  const int h = static_cast<int>(std::ceil(r1));
  for (int dy = -h; dy <= h; ++dy)
    for (int dx = -h; dx <= h; ++dx) {
      const double r = std::hypot(dx, dy);
      const bool inner = r <= r_in, outer = r >= r0 && r <= r1;
      if (!inner && !outer) continue;
      const double x = q.x() + dx, y = q.y() + dy;
      if (!img.invalid.empty()) {
        const int xi = static_cast<int>(std::lround(x)), yi = static_cast<int>(std::lround(y));
        if (xi < 0 || yi < 0 || xi >= img.invalid.cols || yi >= img.invalid.rows || img.invalid.at<unsigned char>(yi, xi)) return false;
      }
      const auto v = sample_bilinear(img.radiance, x, y);
      if (!v) return false;
      if (inner) {
        in += *v;
        ++n_in;
      } else {
        ring += *v;
        ++n_ring;
      }
    }
  if (n_in == 0 || n_ring == 0) return false;
  in /= n_in;
  ring /= n_ring;
  return ring > 0 && in < 0.6 * ring;
}

RivalScores rival_instances(const CameraModel& cam, const OsContainerModel& model, const Pose& prior,
                            const std::vector<SlotDetection>& detections, const ViewContext& view,
                            const CirclePnpSolution& pose, const std::vector<int>& slot_detection,
                            const FitGates& gates, const LocalizerOptions& opt, const FitImages& images) {
  struct Rival {
    std::string name;
    int period = 0;
    Pose T;
    Evidence e;
    double extra = 0;  // the mirror's worse fit, in unexplained-feature units
  };
  std::vector<Rival> rivals;
  for (int k = -2; k <= 2; ++k) {
    const Pose T = turned(pose.T_cam_target, k * kSlotPeriodDeg);
    rivals.push_back({k == 0 ? "chosen" : "period " + std::to_string(k), k, T,
                      evidence_of(cam, model, T, prior, detections, view, gates, opt.prior_bound, images), 0.0});
  }
  // The mirror: the face tilted the other way about the line of sight (the two-fold
  // ambiguity of a planar target under weak perspective), refined on the same matches.
  {
    const Eigen::Vector3d l = pose.T_cam_target.translation().normalized();
    const Eigen::Vector3d n = pose.T_cam_target.linear().col(2);
    const Eigen::Vector3d n2 = 2.0 * n.dot(l) * l - n;
    const Eigen::Quaterniond q = Eigen::Quaterniond::FromTwoVectors(n, n2);
    const Pose start = make_pose(q.toRotationMatrix() * pose.T_cam_target.linear(), pose.T_cam_target.translation());
    const auto f = features_of(slot_centers(model), detections, slot_detection, opt.feature_sigma_floor_px);
    if (auto s = circle_pnp_refine(cam, f, start, opt.pnp);
        s && rotvec(s->T_cam_target.linear() * pose.T_cam_target.linear().transpose()).norm() > deg2rad(1.0)) {
      rivals.push_back({"mirror", 0, s->T_cam_target, evidence_of(cam, model, s->T_cam_target, prior, detections, view, gates, opt.prior_bound, images),
                        std::max(0.0, s->chi2 - pose.chi2) / kChi2_2dof_999});
    }
  }
  int bolts_max = 0;
  for (const auto& r : rivals) bolts_max = std::max(bolts_max, r.e.bolts_found);
  auto cost = [&](const Rival& r) {
    return r.e.slots_cost + (bolts_max - r.e.bolts_found) + (r.e.outside_prior ? kOutsidePriorCost : 0.0) + r.extra;
  };
  // The chosen instance: the cheapest period (the mirror only ever competes).
  size_t best = 2;
  for (size_t i = 0; i < 5; ++i)
    if (cost(rivals[i]) < cost(rivals[best]) - 1e-9) best = i;
  RivalScores out;
  out.chosen_cost = cost(rivals[best]);
  out.chosen_period = rivals[best].period;
  out.chosen_T = rivals[best].T;
  out.runner_up_cost = 1e9;
  for (size_t i = 0; i < rivals.size(); ++i) {
    if (i == best) continue;
    if (cost(rivals[i]) < out.runner_up_cost) {
      out.runner_up_cost = cost(rivals[i]);
      out.runner_up = rivals[i].name;
    }
  }
  return out;
}

StatusVerdict os_status(const CirclePnpSolution& pose, int matched, int expected, int unexplained, double rival_ratio,
                        const Pose& prior, const ExpectedSlotSize& size, const LocalizerOptions& opt) {
  PoseStatusRules rules;
  rules.features = "slots";
  rules.min_support = opt.min_slots_ok;
  rules.max_rms_px = std::max(size.blur_px, 0.5);
  // The prior is off by at most its bound (not a Gaussian): "six sigmas" is the bound + 10 %.
  rules.prior_sigma_translation_m = 1.1 * opt.prior_bound.translation_m / (6.0 * std::sqrt(3.0));
  rules.prior_sigma_rotation_rad = 1.1 * opt.prior_bound.rotation_rad / (6.0 * std::sqrt(3.0));
  StatusVerdict v = pose_status(PoseEvidence{matched, pose.rms_px, pose_error(pose.T_cam_target, prior)}, rules);
  // Centres that scatter about the pose by far more than their own noise (whitened residuals
  // 5x their sigma, RMS) are not the modelled slots, whatever the RMS in pixels says: a slot
  // measured on the wrong edge, or a wrong content (the tube cap's plane), pulls the pose
  // while the chi-square scaling only widens its covariance. The development renders stay
  // below 0.5; 25 is the 5-sigma line of "confident wrong".
  if (pose.dof > 0 && pose.chi2 / pose.dof > 25.0)
    v.alarm("the matched slots scatter about the pose by " + std::to_string(std::lround(std::sqrt(pose.chi2 / pose.dof))) +
            " times their stated noise (chi2/dof " + std::to_string(std::lround(pose.chi2 / pose.dof)) + ")");
  // A pose that leaves slots it should show unexplained is not the container as modelled:
  // a few misses are the detector's (glare, a cast shadow), more is a wrong instance.
  const int allowed = std::max(2, expected / 5);
  if (unexplained > allowed)
    v.alarm(std::to_string(unexplained) + " of the " + std::to_string(expected) +
            " slots the pose puts in view, unoccluded, have no detection");
  if (rival_ratio < 2.0)
    v.alarm("another instance of the slot pattern explains the image almost as well (cost ratio " +
            std::to_string(rival_ratio) + ")");
  return v;
}

namespace {

void record_times(Localization& L) {
  L.detect_ms = L.trace.ms({"detect"});
  L.match_ms = L.trace.ms({"model fit"});
  L.pose_ms = L.trace.ms({"pose", "re-associate", "outlier test", "guided search", "ambiguity", "status"});
}

}  // namespace

void fit_detections(Localization& L, const CameraModel& cam, const OsContainerModel& model, const Pose& prior,
                    const ViewContext& view, const LocalizerOptions& opt, const FitImages& images) {
  auto stop = [&L](const std::string& why) {
    L.trace.finish(why);
    L.status = "failed";
    L.error = why;
    record_times(L);
  };
  L.trace.start("model fit");
  const FitGates gates = fit_gates(cam, model, prior, opt.prior_bound);
  const InstanceSearch inst = search_instances(cam, model, prior, L.detections, view, gates, opt);
  L.hypotheses = inst.hypotheses;
  if (!inst.ok()) return stop(inst.stop);

  L.trace.start("pose");
  SlotPoseFit fit = fit_slot_pose(cam, model, inst.T, L.detections, inst.slot_detection, opt);
  if (!fit.ok()) return stop(fit.stop);

  L.trace.start("re-associate");
  fit = reassociate_slots(std::move(fit), cam, model, L.detections, gates, opt);

  L.trace.start("outlier test");
  fit = reject_outlier_slots(std::move(fit), cam, opt);

  if (!images.radiance.empty()) {
    L.trace.start("guided search");
    const auto finds = guided_slot_search(images, cam, model, fit.solution->T_cam_target, fit.slot_detection, L.detections,
                                          view, L.expected, gates);
    if (!finds.empty()) {
      L.detections.insert(L.detections.end(), finds.begin(), finds.end());
      fit = reassociate_slots(std::move(fit), cam, model, L.detections, gates, opt);
      fit = reject_outlier_slots(std::move(fit), cam, opt);
    }
  }

  // Ambiguity: when the evidence puts the pattern one period round (a prior beyond its
  // bound), the pose is redone on that instance; the rivals are scored again from it.
  L.trace.start("ambiguity");
  RivalScores rivals = rival_instances(cam, model, prior, L.detections, view, *fit.solution, fit.slot_detection, gates, opt, images);
  if (rivals.chosen_period != 0) {
    SlotPoseFit turned_fit = fit;
    turned_fit.solution->T_cam_target = rivals.chosen_T;
    turned_fit = reassociate_slots(std::move(turned_fit), cam, model, L.detections, gates, opt);
    turned_fit = reject_outlier_slots(std::move(turned_fit), cam, opt);
    fit = std::move(turned_fit);
    rivals = rival_instances(cam, model, prior, L.detections, view, *fit.solution, fit.slot_detection, gates, opt, images);
  }
  L.runner_up_cost_ratio = rivals.ratio();

  L.trace.start("status");
  const CirclePnpSolution& sol = *fit.solution;
  for (size_t i = 0; i < fit.slot_detection.size(); ++i)
    if (fit.slot_detection[i] >= 0) L.matches.emplace_back(static_cast<int>(i), fit.slot_detection[i]);
  const auto expected = slots_expected_in_view(cam, model, sol.T_cam_target, view.held_tube);
  int n_expected = 0;
  for (size_t i = 0; i < expected.size(); ++i) {
    if (!expected[i]) continue;
    ++n_expected;
    // Explained by any detection there: a rough-only one or an outlier still shows the slot.
    if (fit.slot_detection[i] < 0 && nearest_detection(cam, model.slot_center(static_cast<int>(i)), L.detections,
                                                       sol.T_cam_target, gates.tau_fine_px) < 0)
      L.unexplained_slots.push_back(static_cast<int>(i));
  }
  // Most of what the pose should show is not there: not the container as modelled (no pose).
  const int unexplained = static_cast<int>(L.unexplained_slots.size());
  if (2 * unexplained > n_expected) {
    return stop("the best pose leaves " + std::to_string(unexplained) + " of the " + std::to_string(n_expected) +
                " slots it puts in view without a detection");
  }
  adopt_pose_solution(L, sol);
  const StatusVerdict v =
      os_status(sol, fit.matched(), n_expected, unexplained, L.runner_up_cost_ratio, prior, L.expected, opt);
  L.status = to_string(v.status);
  L.error = v.reason;
  L.trace.finish();
  record_times(L);
}

}  // namespace sta::os_container
