// The tag-board localizer: detect (libapriltag), refine (radiance edge lines), then one pose
// from every corner of every layout tag that agrees with the others.
//
// Robustness: each tag alone gives two planar poses (IPPE); the hypothesis that explains the
// most tags' corners (then the lowest error) picks the tags that enter the joint fit, so a
// misdecoded id (its corners at another tag's place) is left out before it can pull the pose.
// The joint fit starts from SQPnP and from both IPPE solutions of all kept corners; the other
// planar minimum's cost over the chosen one's is the ambiguity ratio.
#include "algorithms/common/pose_outliers.hpp"
#include "algorithms/common/pose_status.hpp"
#include "algorithms/geometry/camera_projection.hpp"
#include "algorithms/geometry/pose.hpp"
#include "algorithms/tag_board/stages.hpp"

#include <opencv2/calib3d.hpp>

#include <Eigen/Eigenvalues>

#include <algorithm>
#include <cmath>
#include <limits>
#include <optional>

namespace sta::tag_board {

namespace {

std::vector<CircleFeature> tag_features(const CameraModel& cam, const TagBoardModel& model, const TagDetection& d,
                                        double sigma_floor, bool full_covariance) {
  std::vector<CircleFeature> f;
  const auto c = tag_corners_target(model.tags[static_cast<size_t>(d.tag_index)]);
  for (size_t k = 0; k < 4; ++k) {
    CircleFeature x;
    x.center_target = c[k];
    x.normal_target = Eigen::Vector3d::UnitZ();
    x.radius_m = 0.0;
    x.measured_px = d.corners_px[k];
    x.measured_undist_px = undistort_pixel(cam, d.corners_px[k]);
    x.sigma_px = std::hypot(d.corner_sigma_px[k], sigma_floor);
    // The floor is isotropic (what the edge model leaves out), added to the fitted covariance.
    if (full_covariance && !d.corner_covariance_px[k].isZero(0.0) && d.corner_covariance_px[k].allFinite()) {
      // Symmetrised, negative rounding clipped: the floor then keeps it positive definite.
      const Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d> es(0.5 * (d.corner_covariance_px[k] + d.corner_covariance_px[k].transpose()));
      const Eigen::Vector2d ev = es.eigenvalues().cwiseMax(0.0).array() + sigma_floor * sigma_floor;
      if (ev.minCoeff() > 0) x.covariance_px = es.eigenvectors() * ev.asDiagonal() * es.eigenvectors().transpose();
    }
    f.push_back(x);
  }
  return f;
}

// Both IPPE solutions of coplanar (z = 0) features, on undistorted normalised points.
std::vector<Pose> ippe_poses(const CameraModel& cam, const std::vector<CircleFeature>& f) {
  std::vector<cv::Point3d> obj;
  std::vector<cv::Point2d> img;
  for (const auto& x : f) {
    obj.emplace_back(x.center_target.x(), x.center_target.y(), x.center_target.z());
    const Eigen::Vector2d n((x.measured_undist_px.x() - cam.cx) / cam.fx, (x.measured_undist_px.y() - cam.cy) / cam.fy);
    img.emplace_back(n.x(), n.y());
  }
  std::vector<cv::Mat> rvecs, tvecs;
  std::vector<Pose> out;
  try {
    cv::solvePnPGeneric(obj, img, cv::Matx33d::eye(), cv::noArray(), rvecs, tvecs, false, cv::SOLVEPNP_IPPE);
  } catch (const cv::Exception&) {
    return out;  // degenerate corner set
  }
  for (size_t i = 0; i < rvecs.size(); ++i) {
    const Eigen::Vector3d rv(rvecs[i].at<double>(0), rvecs[i].at<double>(1), rvecs[i].at<double>(2));
    const Eigen::Vector3d tv(tvecs[i].at<double>(0), tvecs[i].at<double>(1), tvecs[i].at<double>(2));
    const Pose T = pose_from_rotvec(rv, tv);
    if (T.matrix().allFinite() && T.translation().z() > 0) out.push_back(T);
  }
  return out;
}

// RMS distance (distorted px) between a tag's measured corners and their projection at T.
double tag_rms_px(const CameraModel& cam, const std::vector<CircleFeature>& f, const Pose& T) {
  double ss = 0;
  for (const auto& x : f) {
    const Eigen::Vector3d p = T * x.center_target;
    if (p.z() <= 0) return std::numeric_limits<double>::infinity();
    ss += (project_point<double>(cam, p) - x.measured_px).squaredNorm();
  }
  return std::sqrt(ss / static_cast<double>(f.size()));
}

double rotation_between_rad(const Pose& a, const Pose& b) {
  return Eigen::AngleAxisd(a.linear() * b.linear().transpose()).angle();
}

}  // namespace

Localization localize(const cv::Mat& tonemapped, const cv::Mat& radiance, const cv::Mat& invalid, const CameraModel& cam,
                      const TagBoardModel& model, const Pose& prior_T_cam_target, const LocalizerOptions& opt) {
  Localization L;
  auto stop = [&](const std::string& why) {
    L.status = "failed";
    L.error = why;
    L.trace.finish(why);
    L.detect_ms = L.trace.ms({"detect", "pattern search"});
    L.refine_ms = L.trace.ms({"refine"});
    L.pose_ms = L.trace.ms({"pose"});
    return L;
  };
  L.trace.start("detect");
  if (const std::string why = detail::input_problem(tonemapped, radiance, invalid, cam, model, opt.detector); !why.empty())
    return stop(why);
  const auto expected = detail::expected_tags(cam, model, prior_T_cam_target);
  detail::AprilTagDetector detector(opt.detector);
  L.detections = detail::find_tags(detector, tonemapped, cam, model, expected, opt.detector, L.detector);
  {
    // The guided search looks where the tags found put the missing ones (their raw corners
    // suffice for a few px), else where the prior does.
    std::vector<CircleFeature> found;
    int found_tags = 0;
    for (const auto& d : L.detections)
      if (d.tag_index >= 0) {
        ++found_tags;
        for (auto& f : tag_features(cam, model, d, opt.corner_sigma_floor_px, false)) found.push_back(f);
      }
    const std::optional<Pose> guide = circle_pnp_initial(cam, found);
    const double margin = !guide            ? detail::kSearchMarginPriorEdges
                          : found_tags >= 2 ? detail::kSearchMarginTwoTagsEdges
                                            : detail::kSearchMarginTagsEdges;
    detail::search_missing_tags(detector, L.detections, tonemapped, radiance, cam, model, guide ? *guide : prior_T_cam_target,
                                margin, opt.detector, L.detector);
  }

  L.trace.start("refine");
  if (opt.detector.refine_on_radiance) detail::refine_detections(L.detections, radiance, invalid, cam, model, expected);
  // No tag whose corners can carry a pose (none found, or every one with edges that could
  // not be fitted): the layout's own patterns registered around the prior.
  if (opt.detector.refine_on_radiance && opt.detector.search_pattern &&
      std::none_of(L.detections.begin(), L.detections.end(), [](const TagDetection& d) { return d.tag_index >= 0 && d.refined; })) {
    L.trace.start("pattern search");
    detail::add_pattern_tags(L.detections, radiance, invalid, cam, model, prior_T_cam_target, expected, opt.detector, L.detector);
  }
  if (L.detector.used == 0) return stop("no layout tag detected");

  L.trace.start("pose");
  std::vector<int> cand;  // detection indices of the used tags
  std::vector<std::vector<CircleFeature>> feats;
  for (size_t i = 0; i < L.detections.size(); ++i) {
    if (L.detections[i].tag_index < 0) continue;
    cand.push_back(static_cast<int>(i));
    feats.push_back(tag_features(cam, model, L.detections[i], opt.corner_sigma_floor_px, opt.full_corner_covariance));
  }
  // Tag consensus: every single-tag IPPE pose is a hypothesis; a tag agrees with it when its
  // corners reproject within a few pixels (a single small tag's pose carries a fraction of a
  // pixel to its neighbours; a wrong id or the planar flip misses them by tens).
  auto consensus_px = [&](size_t j, const Pose& T) {
    const TagMarker& tm = model.tags[static_cast<size_t>(L.detections[static_cast<size_t>(cand[j])].tag_index)];
    const double edge_px = cam.fx * tm.size_m / std::max(1e-6, (T * tm.center_m).z());
    return std::max(opt.consensus_min_px, opt.consensus_edge_fraction * edge_px);
  };
  auto suspect = [&](size_t j) { return detail::corners_suspect(L.detections[static_cast<size_t>(cand[j])]); };
  // Every single-tag hypothesis: the tags that agree with it.
  struct Hypothesis {
    Pose T;
    std::vector<bool> in;
    std::vector<double> rms;
    int count = 0, refined = 0;
    double err = 0;
  };
  std::vector<Hypothesis> hyps;
  for (size_t h = 0; h < feats.size(); ++h) {
    for (const Pose& T : ippe_poses(cam, feats[h])) {
      Hypothesis y{T, std::vector<bool>(feats.size(), false), std::vector<double>(feats.size(), 0.0)};
      for (size_t j = 0; j < feats.size(); ++j) {
        const double e = tag_rms_px(cam, feats[j], T);
        y.rms[j] = e;
        if (e < consensus_px(j, T)) {
          y.in[j] = true;
          ++y.count;
          y.refined += suspect(j) ? 0 : 1;
          y.err += e * e;
        }
      }
      hyps.push_back(std::move(y));
    }
  }
  // Most tags agreeing first, then most refined ones among them (a tag whose edge fit failed
  // has corners 0.5-20 px off: against a refined tag it is the one to doubt), then the lowest
  // error.
  size_t best_h = hyps.empty() ? hyps.size() : 0;
  for (size_t h = 1; h < hyps.size(); ++h) {
    const Hypothesis &a = hyps[h], &b = hyps[best_h];
    if (a.count > b.count || (a.count == b.count && a.refined > b.refined) ||
        (a.count == b.count && a.refined == b.refined && a.err < b.err))
      best_h = h;
  }
  // The tags left out of a hypothesis that count against it: with a refined tag in, only the
  // refined ones (a tag whose edges could not be fitted is no evidence against refined tags).
  auto disagreeing = [&](const std::vector<bool>& in) {
    bool refined_in = false;
    int dropped = 0, dropped_refined = 0;
    for (size_t j = 0; j < feats.size(); ++j) {
      refined_in |= in[j] && !suspect(j);
      if (!in[j]) ++dropped, dropped_refined += suspect(j) ? 0 : 1;
    }
    return refined_in ? dropped_refined : dropped;
  };
  // Would they outvote it (the "tags disagree" alarm below)?
  auto outvoted = [&](const Hypothesis& y) {
    const int n = disagreeing(y.in);
    return n > 0 && n >= y.count;
  };
  // The corners cannot tell which tags are right (one refined tag against another, an edge
  // fitted to an occluder lying along it): the board's cell pattern at each hypothesis can.
  std::optional<detail::BoardPatternScorer> scorer;
  auto board_scorer = [&]() -> detail::BoardPatternScorer& {
    if (!scorer) scorer.emplace(radiance, cam, model);
    return *scorer;
  };
  bool arbitrated = false;
  if (best_h < hyps.size() && opt.pattern_arbitration && !radiance.empty() && outvoted(hyps[best_h])) {
    std::vector<double> sc(hyps.size());
    size_t top = 0;
    for (size_t h = 0; h < hyps.size(); ++h) {
      sc[h] = board_scorer().score(hyps[h].T, detail::kBoardPatternShiftPx);
      if (sc[h] > sc[top]) top = h;
    }
    // The best rival: a hypothesis that keeps another set of tags.
    double rival = 0;
    for (size_t h = 0; h < hyps.size(); ++h)
      if (hyps[h].in != hyps[top].in) rival = std::max(rival, sc[h]);
    L.arbitration_score = sc[top];
    L.arbitration_rival_score = rival;
    if (sc[top] >= opt.arbitration_min_score && sc[top] >= opt.arbitration_ratio * rival) {
      best_h = top;
      arbitrated = true;
    }
  }
  std::vector<bool> best_in;
  std::vector<double> best_rms;
  if (best_h < hyps.size()) best_in = hyps[best_h].in, best_rms = hyps[best_h].rms;
  if (best_in.empty()) return stop("no pose fits the detected tags' corners");
  // Tags that agree but whose edge fit failed only vote (the planar flip below); refined
  // tags carry the pose when there are any: the suspect corners' errors are systematic (the
  // whole quad shifted or skewed by what sits on an edge) and, in the joint fit, bent the
  // refined tags' residuals to many times their noise.
  bool any_refined_in = false;
  for (size_t j = 0; j < feats.size(); ++j) any_refined_in |= best_in[j] && !suspect(j);
  std::vector<CircleFeature> features;
  std::vector<int> feature_det;  // detection index per feature
  std::vector<size_t> voters;    // agreeing suspect tags left out of the fit (index into feats)
  int pose_tags = 0;
  for (size_t j = 0; j < feats.size(); ++j) {
    TagDetection& d = L.detections[static_cast<size_t>(cand[j])];
    d.consensus_rms_px = best_rms[j];
    if (!best_in[j]) {
      d.rejected = arbitrated ? "its corners disagree with the other tags and with the board's cell pattern"
                              : "its corners disagree with the other tags";
      d.tag_index = -1;
      continue;
    }
    if (any_refined_in && suspect(j)) {
      d.rejected = "its edges could not be fitted (" + d.refine_failure + "): it agrees, but the refined tags carry the pose";
      voters.push_back(j);
      continue;
    }
    ++pose_tags;
    for (const auto& f : feats[j]) {
      features.push_back(f);
      feature_det.push_back(cand[j]);
    }
  }
  CirclePnpOptions popt = opt.pnp;
  popt.center_model = CenterModel::kPointProjection;  // corners are points
  std::vector<Pose> starts;
  if (const auto T0 = circle_pnp_initial(cam, features)) starts.push_back(*T0);
  for (const Pose& T : ippe_poses(cam, features)) starts.push_back(T);
  std::vector<CirclePnpSolution> sols;
  for (const Pose& T : starts)
    if (auto s = circle_pnp_refine(cam, features, T, popt)) sols.push_back(std::move(*s));
  if (sols.empty()) return stop("the pose refinement failed on the tag corners");
  std::sort(sols.begin(), sols.end(), [](const auto& a, const auto& b) { return a.chi2 < b.chi2; });
  // The rival: the best minimum that is not the chosen one (the planar flip).
  const CirclePnpSolution* rival = nullptr;
  for (size_t i = 1; i < sols.size() && !rival; ++i)
    if (rotation_between_rad(sols[i].T_cam_target, sols[0].T_cam_target) > 1e-3) rival = &sols[i];
  // Costs against the best's expectation (its dof): a near-perfect best fit must not make any
  // rival look far worse than it is.
  const double best_cost = std::max(sols[0].chi2, static_cast<double>(std::max(1, sols[0].dof)));
  L.ambiguity_cost_ratio = rival ? rival->chi2 / best_cost : 0.0;
  size_t chosen = 0;
  bool ambiguous = pose_tags == 1 && rival && L.ambiguity_cost_ratio < opt.ambiguity_ratio_alarm;
  if (ambiguous && !voters.empty()) {
    // The agreeing tags left out of the fit still tell the two planar minima apart: the flip
    // misses them by tens of pixels.
    const size_t r = static_cast<size_t>(rival - sols.data());
    auto explains = [&](const Pose& T) {
      for (const size_t j : voters)
        if (!(tag_rms_px(cam, feats[j], T) < consensus_px(j, T))) return false;
      return true;
    };
    const bool best_ok = explains(sols[0].T_cam_target), rival_ok = explains(sols[r].T_cam_target);
    if (best_ok != rival_ok) {
      ambiguous = false;
      chosen = best_ok ? 0 : r;
    }
  }
  if (ambiguous && opt.pattern_arbitration && !radiance.empty()) {
    // The board's cell pattern tells them apart where other layout tags are in view: the flip
    // puts their cells tens of pixels off (the tags themselves may have gone unfound).
    const size_t r = static_cast<size_t>(rival - sols.data());
    const double s0 = board_scorer().score(sols[0].T_cam_target, 0), s1 = board_scorer().score(sols[r].T_cam_target, 0);
    L.flip_scores = {s0, s1};
    const double hi = std::max(s0, s1), lo = std::min(s0, s1);
    if (hi >= opt.arbitration_min_score && hi >= opt.arbitration_ratio * lo) {
      ambiguous = false;
      chosen = s0 >= s1 ? 0 : r;
    }
  }
  if (ambiguous) {
    // The prior breaks the tie (it is all it is trusted with).
    const size_t r = static_cast<size_t>(rival - sols.data());
    if (rotation_between_rad(sols[r].T_cam_target, prior_T_cam_target) <
        rotation_between_rad(sols[0].T_cam_target, prior_T_cam_target))
      chosen = r;
  }
  // Corner-level outliers (a corner under a shadow edge or an occluder), on the chosen minimum.
  OutlierTestResult o = reject_outliers(cam, features, sols[chosen], 4, popt);
  adopt_pose_solution(L, o.solution);
  for (const size_t k : o.kept) {
    const int t = L.detections[static_cast<size_t>(feature_det[k])].tag_index;
    if (std::find(L.used_tags.begin(), L.used_tags.end(), t) == L.used_tags.end()) L.used_tags.push_back(t);
  }
  std::sort(L.used_tags.begin(), L.used_tags.end());
  int refined_kept = 0;
  for (const size_t k : o.kept) refined_kept += L.detections[static_cast<size_t>(feature_det[k])].refined ? 1 : 0;

  PoseStatusRules rules;
  rules.features = "tag corners";
  rules.min_support = 4;
  double blur = 0;
  for (const double b : expected.blur_px) blur = std::max(blur, b);
  rules.max_rms_px = std::max(0.5, blur);
  // The ICD gives the tag boards no prior error: the prior is no test of the answer.
  rules.prior_sigma_translation_m = rules.prior_sigma_rotation_rad = std::numeric_limits<double>::infinity();
  StatusVerdict v = pose_status(PoseEvidence{static_cast<int>(o.kept.size()), o.solution.rms_px,
                                             pose_error(o.solution.T_cam_target, prior_T_cam_target)},
                                rules);
  if (o.solution.dof > 0 && o.solution.chi2 / o.solution.dof > 25.0)
    v.alarm("the tag corners scatter about the pose by " +
            std::to_string(std::lround(std::sqrt(o.solution.chi2 / o.solution.dof))) + " times their stated noise");
  if (ambiguous)
    v.alarm("one tag alone: its two planar pose solutions fit nearly alike (cost ratio " +
            std::to_string(L.ambiguity_cost_ratio).substr(0, 4) + ")");
  // libapriltag's corners of a tag whose edges could not be fitted were measured 0.5-8 px off
  // (an occluder or a shadow on them): a pose on those alone is no bench figure.
  if (opt.detector.refine_on_radiance && refined_kept == 0)
    v.alarm("no corner of the pose could be refined on the radiance (" +
            (L.detections[static_cast<size_t>(feature_det[o.kept.front()])].refine_failure.empty()
                 ? std::string("not refined")
                 : L.detections[static_cast<size_t>(feature_det[o.kept.front()])].refine_failure) +
            "): libapriltag's corners alone");
  // Tags that the board's cell pattern outvoted (arbitrated) do not count.
  if (!arbitrated && outvoted(hyps[best_h]))
    v.alarm("the tags disagree: " + std::to_string(disagreeing(best_in)) + " of " + std::to_string(feats.size()) +
            " do not fit the pose of the others");
  L.status = to_string(v.status);
  L.error = v.reason;
  L.trace.finish();
  L.detect_ms = L.trace.ms({"detect", "pattern search"});
  L.refine_ms = L.trace.ms({"refine"});
  L.pose_ms = L.trace.ms({"pose"});
  return L;
}

}  // namespace sta::tag_board
