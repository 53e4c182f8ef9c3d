// Each stage of the Bit Carousel localizer on a constructed input (stages.hpp): what it is
// given is known exactly, so each test says what that stage alone must do.
#include "algorithms/bit_carousel/stages.hpp"
#include "algorithms/geometry/camera_projection.hpp"
#include "algorithms/geometry/pose.hpp"
#include "algorithms/geometry/viewpoint.hpp"
#include "tests/algorithms/bit_carousel/synthetic_carousel.hpp"
#include "tests/test_support.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <random>

namespace sta::bit_carousel {
namespace {

const BitCarouselModel& model() { return test::icd().bit_carousel; }
const CameraModel& camera() {
  static const CameraModel cam = scaled_camera(test::icd().camera, 0.5);
  return cam;
}
// The far viewpoint with a small extra rotation and offset, so that nothing is aligned.
Pose truth_pose(const std::string& viewpoint = "far") {
  return pose_from_rotvec(Eigen::Vector3d(0.02, -0.015, 0.03), Eigen::Vector3d(0.004, -0.003, 0.006)) *
         viewpoint_T_cam_target(test::icd(), "bit_carousel", viewpoint);
}

// A detection exactly where pose T puts a socket centre (distorted and undistorted pixels).
BoltDetection exact_detection(const Pose& T, const Eigen::Vector3d& center, double sigma_px = 0.02) {
  CircleFeature f;
  f.center_target = center;
  f.radius_m = model().bolt_socket_radius_m;
  CirclePnpOptions distorted, undistorted;
  distorted.distortion = DistortionHandling::kInModel;
  undistorted.distortion = DistortionHandling::kUndistortedPoints;
  BoltDetection d;
  d.center_px = circle_feature_prediction(camera(), f, T, distorted);
  d.rough_px = d.center_px;
  d.center_undist_px = circle_feature_prediction(camera(), f, T, undistorted);
  d.sigma_px = sigma_px;
  return d;
}

std::vector<BoltDetection> exact_static_detections(const Pose& T) {
  std::vector<BoltDetection> det;
  for (const auto& c : model().static_bolt_centers()) det.push_back(exact_detection(T, c));
  return det;
}

ExpectedBoltSize expected_for(const Pose& prior) {
  return expected_bolt_size(camera(), model(), prior, PriorUncertainty{});
}

// ---- ring model ----

TEST(BitCarouselStages, RingModelFromThePriorReproducesItsProjections) {
  const Pose prior = truth_pose();
  const auto pred = predict_ring(camera(), model(), prior, PriorUncertainty{}, expected_for(prior));
  ASSERT_TRUE(pred.ok()) << pred.stop;
  const auto stat = project_all(camera(), prior, model().static_bolt_centers());
  ASSERT_EQ(pred.ring.rho.size(), stat.size());
  const Circle2 c0{pred.ring.c0, pred.ring.R0};
  for (size_t i = 0; i < stat.size(); ++i) EXPECT_LT((pred.ring.point(pred.ring.rho[i], pred.ring.phi[i], c0, 0.0) - stat[i]).norm(), 1e-9);
  EXPECT_EQ(pred.ring.rho_dyn.size(), model().dynamic_bolts.angles_deg.size());
  // Bounds that contain the prior's own instance, a threshold under half the closest spacing.
  EXPECT_LT(pred.r_lo, pred.ring.R0);
  EXPECT_GT(pred.r_hi, pred.ring.R0);
  EXPECT_GT(pred.tau, 0.5 * expected_for(prior).socket_nominal);
  double min_spacing = 1e300;
  for (size_t i = 0; i < stat.size(); ++i)
    for (size_t j = i + 1; j < stat.size(); ++j) min_spacing = std::min(min_spacing, (stat[i] - stat[j]).norm());
  EXPECT_LE(pred.tau, 0.45 * min_spacing + 1e-9);
  EXPECT_GT(pred.dphi_max, 3.0 * PriorUncertainty{}.rotation_rad);
  EXPECT_EQ(pred.expected_visible, 12);  // the far view shows the whole ring
}

TEST(BitCarouselStages, RingModelNeedsACircleThroughTheStaticPoints) {
  EXPECT_FALSE(build_ring_model({{0, 0}, {1, 1}}, {}));
  EXPECT_FALSE(build_ring_model({{5, 5}, {5, 5}, {5, 5}, {5, 5}}, {}));
}

// ---- assign ----

TEST(BitCarouselStages, AssignmentLeavesAMissingBoltUnmatchedAndAnExtraDetectionUnclaimed) {
  const Pose truth = truth_pose();
  // The prior one sigma off: the stage must take the ring instance from the detections.
  const Pose prior = pose_from_rotvec(Eigen::Vector3d(0.03, -0.02, 0.04), Eigen::Vector3d(0.01, -0.015, 0.02)) * truth;
  const auto pred = predict_ring(camera(), model(), prior, PriorUncertainty{}, expected_for(prior));
  ASSERT_TRUE(pred.ok()) << pred.stop;
  std::vector<Eigen::Vector2d> det;
  const auto stat = project_all(camera(), truth, model().static_bolt_centers());
  constexpr size_t kMissing = 4;
  for (size_t i = 0; i < stat.size(); ++i)
    if (i != kMissing) det.push_back(stat[i]);
  const auto hub = project_all(camera(), truth, model().dynamic_bolt_centers(23.0));
  for (const auto& p : hub) det.push_back(p);
  const Eigen::Vector2d extra = pred.ring.c0 + Eigen::Vector2d(0.3 * pred.ring.R0, -0.2 * pred.ring.R0);  // on the hub face
  det.push_back(extra);
  const auto a = assign_detections(pred, det, LocalizerOptions{});
  ASSERT_TRUE(a.ok()) << a.stop;
  EXPECT_GT(a.ransac_iterations, 0);
  ASSERT_EQ(a.static_detection.size(), stat.size());
  for (size_t i = 0; i < stat.size(); ++i) {
    if (i == kMissing) {
      EXPECT_EQ(a.static_detection[i], -1);
      continue;
    }
    ASSERT_GE(a.static_detection[i], 0) << "bolt " << i;
    EXPECT_LT((det[static_cast<size_t>(a.static_detection[i])] - stat[i]).norm(), 1e-9) << "bolt " << i;
  }
  // Every hub detection is claimed by the hub, none by the static ring; the extra by nobody.
  EXPECT_EQ(a.dynamic_matches.size(), hub.size());
  const int extra_index = static_cast<int>(det.size()) - 1;
  for (const auto& [k, j] : a.dynamic_matches) {
    EXPECT_GE(j, static_cast<int>(stat.size()) - 1);
    EXPECT_NE(j, extra_index);
  }
  EXPECT_EQ(std::count(a.static_detection.begin(), a.static_detection.end(), extra_index), 0);
  EXPECT_EQ(a.model_px.size(), stat.size() + hub.size());
}

TEST(BitCarouselStages, AssignmentNeedsFourDetections) {
  const Pose prior = truth_pose();
  const auto pred = predict_ring(camera(), model(), prior, PriorUncertainty{}, expected_for(prior));
  const auto stat = project_all(camera(), prior, model().static_bolt_centers());
  const auto a = assign_detections(pred, {stat[0], stat[1], stat[2]}, LocalizerOptions{});
  EXPECT_FALSE(a.ok());
  EXPECT_EQ(a.stop, "only 3 bolt-like circles were detected (4 or more are needed)");
  // Four detections nowhere near the ring: no instance explains them.
  const Eigen::Vector2d c = pred.ring.c0;
  const auto b = assign_detections(pred, {c, c + Eigen::Vector2d(3, 0), c + Eigen::Vector2d(0, 5), c + Eigen::Vector2d(7, 7)},
                                   LocalizerOptions{});
  EXPECT_FALSE(b.ok());
  EXPECT_NE(b.stop.find("no instance"), std::string::npos) << b.stop;
}

// ---- pose, re-associate, outlier test ----

TEST(BitCarouselStages, PoseFromExactDetectionsIsTheTruth) {
  const Pose truth = truth_pose();
  const auto det = exact_static_detections(truth);
  std::vector<int> assoc(det.size());
  for (size_t i = 0; i < det.size(); ++i) assoc[i] = static_cast<int>(i);
  const Pose prior = pose_from_rotvec(Eigen::Vector3d(0.03, -0.02, 0.04), Eigen::Vector3d(0.01, -0.015, 0.02)) * truth;
  const auto fit = fit_pose(camera(), model(), prior, det, assoc, LocalizerOptions{});
  ASSERT_TRUE(fit.ok()) << fit.stop;
  EXPECT_EQ(fit.matched(), 12);
  EXPECT_EQ(fit.features.size(), 12u);
  const auto e = pose_error(fit.solution->T_cam_target, truth);
  EXPECT_LT(e.translation_m.norm(), 1e-7);
  EXPECT_LT(e.rotation_rad.norm(), 1e-7);
  // Three matches are not enough.
  std::vector<int> three(det.size(), -1);
  three[0] = 0, three[3] = 3, three[7] = 7;
  const auto f3 = fit_pose(camera(), model(), prior, det, three, LocalizerOptions{});
  EXPECT_FALSE(f3.ok());
  EXPECT_EQ(f3.stop, "only 3 static bolts were matched (4 or more are needed)");
}

TEST(BitCarouselStages, ReassociationTradesADecoyForTheBoltsOwnDetection) {
  const Pose truth = truth_pose();
  auto det = exact_static_detections(truth);
  const auto expected = expected_for(truth);
  // A decoy 0.8 socket radii from bolt 5 (inside the ring stage's threshold, outside the
  // re-association's half radius), matched in its place.
  BoltDetection decoy = det[5];
  decoy.center_px += Eigen::Vector2d(0.8 * expected.socket_nominal, 0.0);
  decoy.center_undist_px += Eigen::Vector2d(0.8 * expected.socket_nominal, 0.0);
  det.push_back(decoy);
  std::vector<int> assoc(12);
  for (int i = 0; i < 12; ++i) assoc[static_cast<size_t>(i)] = i;
  assoc[5] = 12;
  const LocalizerOptions opt;
  const auto fit = fit_pose(camera(), model(), truth, det, assoc, opt);
  ASSERT_TRUE(fit.ok()) << fit.stop;
  const auto re = reassociate(fit, camera(), model(), det, expected, opt);
  EXPECT_EQ(re.static_detection[5], 5);
  EXPECT_LT(pose_error(re.solution->T_cam_target, truth).translation_m.norm(), 1e-7);
  EXPECT_LT(re.solution->rms_px, 1e-4);
}

TEST(BitCarouselStages, OutlierTestUnmatchesTheBoltWithAnInjectedBias) {
  const Pose truth = truth_pose();
  auto det = exact_static_detections(truth);
  std::mt19937 rng(3);
  std::normal_distribution<double> noise(0.0, 0.02);
  for (auto& d : det) {
    const Eigen::Vector2d n(noise(rng), noise(rng));
    d.center_px += n;
    d.center_undist_px += n;
  }
  det[8].center_px += Eigen::Vector2d(0.5, -0.4);  // a glint: 30 sigmas off
  det[8].center_undist_px += Eigen::Vector2d(0.5, -0.4);
  std::vector<int> assoc(12);
  for (int i = 0; i < 12; ++i) assoc[static_cast<size_t>(i)] = i;
  LocalizerOptions opt;
  opt.feature_sigma_floor_px = 0.0;
  const auto fit = fit_pose(camera(), model(), truth, det, assoc, opt);
  ASSERT_TRUE(fit.ok()) << fit.stop;
  const auto out = reject_outlier_bolts(fit, camera(), opt);
  EXPECT_EQ(out.static_detection[8], -1);
  EXPECT_EQ(out.matched(), 11);
  EXPECT_EQ(out.features.size(), 11u);
  EXPECT_LT(out.solution->chi2 / out.solution->dof, 3.0);
  EXPECT_LT(pose_error(out.solution->T_cam_target, truth).translation_m.norm(),
            pose_error(fit.solution->T_cam_target, truth).translation_m.norm());
  // Never below min_static_ok bolts: with 12 required nothing is dropped.
  opt.min_static_ok = 12;
  EXPECT_EQ(reject_outlier_bolts(fit, camera(), opt).matched(), 12);
}

TEST(BitCarouselStages, HubRotationFromMatchedHubBolts) {
  const Pose truth = truth_pose();
  std::vector<BoltDetection> det;
  std::vector<std::pair<int, int>> matches;
  const auto hub = model().dynamic_bolt_centers(23.0);
  for (size_t k = 0; k < hub.size(); ++k) {
    BoltDetection d;
    d.center_px = project_point<double>(camera(), truth * hub[k]);
    det.push_back(d);
    matches.emplace_back(static_cast<int>(k), static_cast<int>(k));
  }
  EXPECT_NEAR(hub_rotation_deg(camera(), model(), truth, matches, det), 23.0, 1e-6);
  EXPECT_EQ(hub_rotation_deg(camera(), model(), truth, {}, det), 0.0);
}

// ---- guided search, glove (on a rendered image) ----

struct Rendered {
  Pose truth;
  cv::Mat image;
};
const Rendered& rendered() {
  static const Rendered r = [] {
    Rendered s;
    s.truth = truth_pose();
    test::SynthCarousel opt;
    opt.hub_rotation_deg = 17.0;
    opt.glove_offset_m = {0.0012, -0.0021};
    opt.blur_sigma_px = 0.5 * camera().defocus_blur_px(s.truth.translation().z()) / 2.0 + 0.3;
    s.image = test::render_carousel(camera(), model(), s.truth, opt);
    return s;
  }();
  return r;
}

TEST(BitCarouselStages, GuidedSearchFindsTheUnmatchedBoltsWherePoseSaysAndSkipsMatchedOnes) {
  const auto& r = rendered();
  const auto expected = expected_for(r.truth);
  std::vector<int> assoc(12, -1);
  assoc[0] = 0;  // matched: not searched
  // The pose 0.3 px off in the image (1 mm sideways at 0.8 m is ~1.6 px at this scale).
  const Pose T = make_pose(Eigen::Matrix3d::Identity(), Eigen::Vector3d(0.0002, -0.0001, 0.0)) * r.truth;
  const auto finds = guided_search(r.image, cv::Mat(), camera(), model(), T, assoc, expected);
  ASSERT_EQ(finds.size(), 11u);
  const auto stat3 = model().static_bolt_centers();
  for (const auto& f : finds) {
    EXPECT_NE(f.bolt, 0);
    EXPECT_TRUE(f.measured) << "bolt " << f.bolt;
    EXPECT_TRUE(std::isfinite(f.detection.sigma_px));
    const Eigen::Vector2d t = exact_detection(r.truth, stat3[static_cast<size_t>(f.bolt)]).center_px;
    EXPECT_LT((f.detection.center_px - t).norm(), 0.1) << "bolt " << f.bolt;
  }
  // Bolts painted over with the face's radiance around them: nothing the pose may use. (The
  // ray fit on the log crop does return a circle through the noise at each of them, kept as
  // an unmeasured find: guided_detections counts them too. Reported in issue 12's notes.)
  cv::Mat painted = r.image.clone();
  const double r_head = expected.head_nominal;
  for (size_t i = 1; i < 12; ++i) {
    const Eigen::Vector2d q = exact_detection(r.truth, stat3[i]).center_px;
    const float face = r.image.at<float>(static_cast<int>(q.y()), static_cast<int>(q.x() + 2.0 * r_head + 3.0));
    cv::circle(painted, cv::Point(static_cast<int>(q.x()), static_cast<int>(q.y())), static_cast<int>(r_head + 4.0),
               cv::Scalar(face), -1);
  }
  const auto none = guided_search(painted, cv::Mat(), camera(), model(), T, assoc, expected);
  for (const auto& f : none) {
    EXPECT_FALSE(f.measured) << "bolt " << f.bolt;
    EXPECT_FALSE(std::isfinite(f.detection.sigma_px));
  }
}

TEST(BitCarouselStages, AdoptedGuidedFindsJoinThePoseOnlyWhenMeasured) {
  const Pose truth = truth_pose();
  auto det = exact_static_detections(truth);
  std::vector<int> assoc(12);
  for (int i = 0; i < 12; ++i) assoc[static_cast<size_t>(i)] = i < 10 ? i : -1;
  const LocalizerOptions opt;
  auto fit = fit_pose(camera(), model(), truth, det, assoc, opt);
  ASSERT_TRUE(fit.ok());
  GuidedFind measured{10, exact_detection(truth, model().static_bolt_centers()[10]), true};
  GuidedFind ray_only{11, exact_detection(truth, model().static_bolt_centers()[11]), false};
  ray_only.detection.sigma_px = std::numeric_limits<double>::infinity();
  std::vector<BoltDetection> dets(det.begin(), det.begin() + 10);
  const auto out = adopt_guided_finds(fit, {measured, ray_only}, dets, camera(), model(), opt);
  EXPECT_EQ(dets.size(), 12u);  // both kept as detections
  EXPECT_EQ(out.static_detection[10], 10);
  EXPECT_EQ(out.static_detection[11], -1);
  EXPECT_EQ(out.features.size(), 11u);
}

CirclePnpSolution exact_solution(const Pose& T) {
  CirclePnpSolution s;
  s.T_cam_target = T;
  return s;
}

TEST(BitCarouselStages, GloveOffsetFromItsMarksForAGivenPose) {
  const auto& r = rendered();
  const auto g = refine_glove(r.image, cv::Mat(), camera(), model(), exact_solution(r.truth), expected_for(r.truth));
  ASSERT_TRUE(g.offset_m) << g.problem;
  EXPECT_NEAR(g.offset_m->x(), 0.0012, 5e-5);
  EXPECT_NEAR(g.offset_m->y(), -0.0021, 5e-5);
  EXPECT_EQ(g.marks.size(), model().glove_mark_offsets_m.size());
  // The camera's calibration sigmas carry into the offset even with an exact pose.
  EXPECT_GT(g.cov_calibration_m2.trace(), 0.0);
  // A pose that puts the glove behind the camera says so.
  Pose behind = r.truth;
  behind.translation().z() = -behind.translation().z();
  EXPECT_EQ(refine_glove(r.image, cv::Mat(), camera(), model(), exact_solution(behind), expected_for(r.truth)).problem,
            "the glove is behind the camera");
}

// ---- status ----

TEST(BitCarouselStages, StatusAddsTheGloveRulesAfterThePoseRules) {
  const Pose prior = truth_pose();
  const auto expected = expected_for(prior);
  LocalizerOptions opt;
  CirclePnpSolution pose = exact_solution(prior);
  pose.rms_px = 0.1 * expected.blur_px;
  GloveResult glove;
  glove.offset_m = Eigen::Vector2d(0.0005, -0.0005);
  EXPECT_EQ(carousel_status(pose, 12, prior, glove, model(), expected, opt).status, LocalizationStatus::kOk);
  GloveResult far_glove = glove;
  far_glove.offset_m = Eigen::Vector2d(0.0, 1.6 * model().glove_mechanical_error_m);
  const auto v1 = carousel_status(pose, 12, prior, far_glove, model(), expected, opt);
  EXPECT_EQ(v1.status, LocalizationStatus::kAlarm);
  EXPECT_EQ(v1.reason, "the glove offset is beyond its mechanical tolerance");
  GloveResult lost;
  lost.problem = "only 1 of 5 glove marks were found near their expected positions";
  EXPECT_EQ(carousel_status(pose, 12, prior, lost, model(), expected, opt).reason, "the pose is good but " + lost.problem);
  // The pose's own rule names the error first.
  const auto v2 = carousel_status(pose, 4, prior, lost, model(), expected, opt);
  EXPECT_EQ(v2.reason, "only 4 static bolts support the pose (5 are needed for a trusted answer)");
}

// ---- the chain ----

TEST(BitCarouselStages, TheTraceNamesEveryStageAndTheOneThatStopped) {
  const auto& r = rendered();
  const auto L = localize(r.image, cv::Mat(), camera(), model(), r.truth, LocalizerOptions{});
  ASSERT_EQ(L.status, "ok") << L.error;
  std::vector<std::string> names;
  for (const auto& s : L.trace.records()) {
    names.push_back(s.name);
    EXPECT_TRUE(s.stop.empty()) << s.name;
    EXPECT_GE(s.ms, 0.0);
  }
  EXPECT_EQ(names, (std::vector<std::string>{"detect", "ring model", "assign", "pose", "re-associate", "guided search",
                                             "outlier test", "hub", "glove", "status"}));
  EXPECT_DOUBLE_EQ(L.detect_ms, L.trace.records()[0].ms);
  const CameraModel small = scaled_camera(test::icd().camera, 0.25);
  const cv::Mat blank(small.height, small.width, CV_32F, cv::Scalar(300.0f));
  const auto B = localize(blank, cv::Mat(), small, model(), viewpoint_T_cam_target(test::icd(), "bit_carousel", "far"),
                          LocalizerOptions{});
  ASSERT_FALSE(B.trace.records().empty());
  EXPECT_EQ(B.trace.records().back().name, "assign");
  EXPECT_EQ(B.trace.records().back().stop, B.error);
  EXPECT_EQ(B.status, "failed");
}

}  // namespace
}  // namespace sta::bit_carousel
