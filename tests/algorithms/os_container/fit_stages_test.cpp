// The OS container fit after detection (stages.hpp) on synthetic detections: the model
// projected with a known pose, noise added, occluded and out-of-frame slots dropped,
// distractors at the bolts and at random places, and priors off by up to the ICD bound.
#include "algorithms/geometry/camera_projection.hpp"
#include "algorithms/geometry/pose.hpp"
#include "algorithms/geometry/viewpoint.hpp"
#include "algorithms/os_container/stages.hpp"
#include "tests/test_support.hpp"

#include <gtest/gtest.h>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>
#include <numbers>
#include <random>

namespace sta::os_container {
namespace {

const OsContainerModel& model() { return test::icd().os_container; }
const CameraModel& camera() { return test::icd().camera; }
HeldTube tube() { return held_tube_in_camera(test::icd().hand_eye); }

// A vector of uniform direction and length uniform in [0, r].
Eigen::Vector3d uniform_ball_shell(std::mt19937_64& rng, double r) {
  std::normal_distribution<double> g;
  Eigen::Vector3d v(g(rng), g(rng), g(rng));
  return v.normalized() * std::uniform_real_distribution<double>(0.0, r)(rng);
}

// The prior off by rotation vector dr (of R_prior R_true^T) and dt (t_prior - t_true).
Pose prior_off(const Pose& truth, const Eigen::Vector3d& dr, const Eigen::Vector3d& dt) {
  return make_pose(pose_from_rotvec(dr, Eigen::Vector3d::Zero()).linear() * truth.linear(), truth.translation() + dt);
}

struct FitScene {
  Pose truth;
  std::vector<SlotDetection> detections;
  ViewContext view;
  int slots_shown = 0;
};

// Detections of every slot the truth shows (inside the frame, not behind the tube), with
// Gaussian noise of sigma_px; then `bolts` distractors where the bolt heads are and `random`
// ones anywhere in the frame.
FitScene make_fit_scene(const std::string& viewpoint, int slot, std::mt19937_64& rng, double sigma_px = 0.05, bool bolts = true,
                 int random = 4, double p_full = 0.5, double p_miss = 0.0, bool content_known = true) {
  FitScene s;
  std::normal_distribution<double> g;
  s.truth = pose_from_rotvec(uniform_ball_shell(rng, deg2rad(2.0)), uniform_ball_shell(rng, 0.005)) *
            viewpoint_T_cam_target(test::icd(), "os_container", viewpoint, slot);
  std::vector<int> occupied;
  for (int i = 0; i < model().slot_count(); ++i)
    if (std::bernoulli_distribution(p_full)(rng)) occupied.push_back(i);
  s.view.occupied = occupied;
  s.view.served_slot = slot;
  s.view.held_tube = tube();
  const auto shown = slots_expected_in_view(camera(), model(), s.truth, s.view.held_tube);
  CirclePnpOptions distorted, undistorted;
  distorted.distortion = DistortionHandling::kInModel;
  undistorted.distortion = DistortionHandling::kUndistortedPoints;
  for (int i = 0; i < model().slot_count(); ++i) {
    if (!shown[static_cast<size_t>(i)]) continue;
    ++s.slots_shown;
    if (std::bernoulli_distribution(p_miss)(rng)) continue;
    const bool full = std::find(occupied.begin(), occupied.end(), i) != occupied.end();
    SlotDetection d;
    d.content = full ? SlotContent::kTube : SlotContent::kEmpty;
    d.feature_radius_m = full ? model().tube_cap_radius_m : model().hole_radius_m;
    d.feature_height_m = full ? model().tube_protrusion_m : 0.0;
    CircleFeature f;
    f.center_target = model().slot_center(i) + Eigen::Vector3d(0, 0, d.feature_height_m);
    f.radius_m = d.feature_radius_m;
    const Eigen::Vector2d n(sigma_px * g(rng), sigma_px * g(rng));
    d.center_px = circle_feature_prediction(camera(), f, s.truth, distorted) + n;
    d.center_undist_px = undistort_pixel(camera(), d.center_px);
    d.rough_px = d.center_px + Eigen::Vector2d(g(rng), g(rng));
    d.radius_px = camera().fx * model().chamfer_radius_m / (s.truth * f.center_target).z();
    d.sigma_px = sigma_px;
    if (!content_known) {  // a detector that cannot tell: the boss rim, whatever the slot holds
      d.content = SlotContent::kUnknown;
      d.feature_radius_m = model().chamfer_radius_m;
      d.feature_height_m = 0.0;
      f.center_target = model().slot_center(i);
      f.radius_m = d.feature_radius_m;
      d.center_px = circle_feature_prediction(camera(), f, s.truth, distorted) + n;
      d.center_undist_px = undistort_pixel(camera(), d.center_px);
    }
    s.detections.push_back(d);
  }
  auto distractor = [&](const Eigen::Vector2d& q) {
    SlotDetection d;
    d.rough_px = d.center_px = q;
    d.center_undist_px = undistort_pixel(camera(), q);
    d.radius_px = 10;
    s.detections.push_back(d);
  };
  if (bolts)
    for (const auto& b : distractor_bolt_centers(model())) {
      const Eigen::Vector3d p = s.truth * b;
      const Eigen::Vector2d q = project_point<double>(camera(), p);
      if (q.x() > 0 && q.y() > 0 && q.x() < camera().width - 1 && q.y() < camera().height - 1) distractor(q);
    }
  for (int k = 0; k < random; ++k)
    distractor({std::uniform_real_distribution<double>(0, camera().width - 1)(rng),
                std::uniform_real_distribution<double>(0, camera().height - 1)(rng)});
  std::shuffle(s.detections.begin(), s.detections.end(), rng);
  return s;
}

Localization run(const FitScene& s, const Pose& prior) {
  Localization L;
  L.detections = s.detections;
  L.expected.blur_px = 2.0;
  fit_detections(L, camera(), model(), prior, s.view, LocalizerOptions{});
  return L;
}

struct Stats {
  int runs = 0, ok = 0;  // errors are those of the ok answers
  double worst_t = 0, worst_r = 0, worst_sigma = 0;
  double match_ms = 0, pose_ms = 0, hypotheses = 0;
};

struct SweepOptions {
  double sigma_px = 0.05, p_miss = 0.0;
  bool content_known = true;
  int random = 4;
};

Stats sweep(const std::string& viewpoint, int runs, std::uint64_t seed, const SweepOptions& so = {}) {
  std::mt19937_64 rng(seed);
  Stats st;
  for (int r = 0; r < runs; ++r) {
    const int slot = std::uniform_int_distribution<int>(0, 29)(rng);
    const FitScene s = make_fit_scene(viewpoint, slot, rng, so.sigma_px, true, so.random, 0.5, so.p_miss, so.content_known);
    const Pose prior = prior_off(s.truth, uniform_ball_shell(rng, deg2rad(15.0)), uniform_ball_shell(rng, 0.15));
    const Localization L = run(s, prior);
    ++st.runs;
    st.match_ms += L.match_ms / runs;
    st.pose_ms += L.pose_ms / runs;
    st.hypotheses += static_cast<double>(L.hypotheses) / runs;
    if (L.status == "ok") ++st.ok;
    EXPECT_EQ(L.status, "ok") << viewpoint << " run " << r << " slot " << slot << ": " << L.error;
    if (L.status != "ok") continue;
    const PoseError e = pose_error(*L.T_cam_target, s.truth);
    st.worst_t = std::max(st.worst_t, e.translation_m.norm());
    st.worst_r = std::max(st.worst_r, e.rotation_rad.norm());
    for (int k = 0; k < 3; ++k) {
      st.worst_sigma = std::max(st.worst_sigma, std::abs(e.rotation_rad[k]) / std::sqrt(L.covariance(k, k)));
      st.worst_sigma = std::max(st.worst_sigma, std::abs(e.translation_m[k]) / std::sqrt(L.covariance(k + 3, k + 3)));
    }
  }
  std::printf("%s: %d/%d ok, worst |t| %.3f mm, worst |r| %.4f deg, worst error/sigma %.2f; mean %.0f hypotheses, "
              "model fit %.1f ms, pose to status %.1f ms\n",
              viewpoint.c_str(), st.ok, st.runs, st.worst_t * 1e3, rad2deg(st.worst_r), st.worst_sigma, st.hypotheses,
              st.match_ms, st.pose_ms);
  return st;
}

TEST(OsContainerFit, SurvivesPriorsOffByTheIcdBoundAtEveryViewpoint) {
  for (const std::string vp : {"far", "intermediate", "close"}) {
    const Stats st = sweep(vp, 25, 7 + vp.size());
    EXPECT_EQ(st.ok, st.runs) << vp;
    // About 2.5x the worst error measured (far 0.13 mm / 0.10 deg, intermediate 0.056 mm /
    // 0.032 deg, close 0.046 mm / 0.040 deg at 0.05 px noise).
    const double bound_t = vp == "far" ? 0.33e-3 : 0.14e-3, bound_r = deg2rad(vp == "far" ? 0.25 : 0.1);
    EXPECT_LT(st.worst_t, bound_t) << vp;
    EXPECT_LT(st.worst_r, bound_r) << vp;
    EXPECT_LT(st.worst_sigma, 5.0) << vp;
  }
}

TEST(OsContainerFit, SurvivesMissedSlotsUnknownContentAndMoreDistractors) {
  SweepOptions so;
  so.sigma_px = 0.15;
  so.p_miss = 0.05;
  so.content_known = false;
  so.random = 15;
  for (const std::string vp : {"far", "intermediate", "close"}) {
    const Stats st = sweep(vp, 25, 101 + vp.size(), so);
    EXPECT_EQ(st.ok, st.runs) << vp;
    EXPECT_LT(st.worst_sigma, 5.0) << vp;
  }
}

TEST(OsContainerFit, APriorOffByMoreThanHalfThePeriodIsNeverAConfidentOk) {
  std::mt19937_64 rng(3);
  for (int r = 0; r < 12; ++r) {
    const int slot = std::uniform_int_distribution<int>(0, 29)(rng);
    // All full half the time: the occupancy then says nothing about the period, the bolts do.
    const FitScene s = make_fit_scene("far", slot, rng, 0.05, true, 4, r % 4 < 2 ? 1.0 : 0.5);
    // 25 deg about the face normal (camera frame), either way: the pattern one period round
    // is then closer to the prior than the truth.
    const Eigen::Vector3d axis = s.truth.linear().col(2);
    const double sign = r % 2 ? 1.0 : -1.0;
    const Pose prior = prior_off(s.truth, sign * deg2rad(25.0) * axis, Eigen::Vector3d(0.01, -0.01, 0.02));
    const Localization L = run(s, prior);
    EXPECT_NE(L.status, "ok") << "run " << r;
    if (L.T_cam_target)
      std::printf("run %d: %s (%s), error %.2f deg, ratio %.2f\n", r, L.status.c_str(), L.error.c_str(),
                  rad2deg(pose_error(*L.T_cam_target, s.truth).rotation_rad.norm()), L.runner_up_cost_ratio);
  }
}

TEST(OsContainerFit, APriorFarOutsideTheBoundIsNeverOk) {
  std::mt19937_64 rng(21);
  for (int r = 0; r < 6; ++r) {
    const FitScene s = make_fit_scene(r % 2 ? "far" : "close", std::uniform_int_distribution<int>(0, 29)(rng), rng);
    const Eigen::Vector3d dr = uniform_ball_shell(rng, 1.0).normalized() * deg2rad(40.0);
    const Eigen::Vector3d dt = uniform_ball_shell(rng, 1.0).normalized() * 0.40;
    const Localization L = run(s, prior_off(s.truth, dr, dt));
    EXPECT_NE(L.status, "ok") << "run " << r;
    EXPECT_FALSE(L.error.empty());
  }
}

TEST(OsContainerFit, TooFewDetectionsFail) {
  std::mt19937_64 rng(5);
  FitScene s = make_fit_scene("far", 3, rng, 0.05, false, 0);
  s.detections.resize(3);
  const Localization L = run(s, s.truth);
  EXPECT_EQ(L.status, "failed");
  EXPECT_NE(L.error.find("only 3 slot-like circles were detected"), std::string::npos) << L.error;
  EXPECT_FALSE(L.T_cam_target.has_value());
}

// Centres 25x noisier than they claim: the pose is near the truth, but the slots do not fit
// the model to their stated precision, so the answer is not a confident ok.
TEST(OsContainerFit, CentresFarNoisierThanTheirSigmasAreNotOk) {
  std::mt19937_64 rng(21);
  FitScene s = make_fit_scene("intermediate", 7, rng, 0.5, false, 0);
  const Localization honest = run(s, s.truth);  // the sigmas say what the noise is
  EXPECT_EQ(honest.status, "ok") << honest.error;
  for (auto& d : s.detections) d.sigma_px = 0.02;
  const Localization L = run(s, s.truth);
  EXPECT_EQ(L.status, "alarm") << L.error;
  EXPECT_NE(L.error.find("times their stated noise"), std::string::npos) << L.error;
}

TEST(OsContainerFit, MissingSlotsTheyShouldShowAreNotOk) {
  std::mt19937_64 rng(9);
  FitScene s = make_fit_scene("far", 12, rng, 0.05, false, 0);
  // Keep 8 slot detections only: the pose is right but most expected slots are unexplained.
  s.detections.resize(8);
  const Localization L = run(s, s.truth);
  EXPECT_NE(L.status, "ok") << L.error;
  EXPECT_FALSE(L.unexplained_slots.empty());
}

}  // namespace
}  // namespace sta::os_container

namespace sta::os_container {
namespace {

TEST(OsContainerFit, BoltProbeSeesADarkSocketInABrightHeadAndNotThePlainFace) {
  FitImages img;
  img.radiance = cv::Mat(100, 100, CV_32F, cv::Scalar(600.0f));
  cv::circle(img.radiance, {50, 50}, 9, cv::Scalar(800.0f), -1);
  cv::circle(img.radiance, {50, 50}, 4, cv::Scalar(30.0f), -1);
  EXPECT_TRUE(bolt_in_image(img, {50, 50}, 4.0, 9.0));
  EXPECT_FALSE(bolt_in_image(img, {20, 20}, 4.0, 9.0));   // plain face
  EXPECT_FALSE(bolt_in_image(img, {50, 50}, 1.0, 3.0));   // too small to tell
  EXPECT_FALSE(bolt_in_image(img, {97, 50}, 4.0, 9.0));   // partly outside the image
  img.invalid = cv::Mat::zeros(100, 100, CV_8U);
  img.invalid.at<unsigned char>(50, 52) = 255;
  EXPECT_FALSE(bolt_in_image(img, {50, 50}, 4.0, 9.0));   // an unusable pixel under it
}

}  // namespace
}  // namespace sta::os_container
