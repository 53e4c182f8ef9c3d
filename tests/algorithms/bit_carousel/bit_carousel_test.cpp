#include "algorithms/bit_carousel/bit_carousel_localizer.hpp"
#include "algorithms/geometry/pose.hpp"
#include "algorithms/geometry/viewpoint.hpp"
#include "tests/algorithms/bit_carousel/synthetic_carousel.hpp"
#include "tests/test_support.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <map>
#include <numeric>

namespace sta::bit_carousel {
namespace {

const Icd& icd() { return test::icd(); }

struct Scene {
  CameraModel cam;
  Pose truth;
  cv::Mat image;
};

// Renders are the slow part of these tests: each scene is drawn once per binary.
const Scene& scene(const std::string& viewpoint, double hub_deg = 17.0, Eigen::Vector2d glove = {0.0012, -0.0021}) {
  static std::map<std::string, Scene> cache;
  const std::string key = viewpoint + std::to_string(hub_deg) + std::to_string(glove.x()) + std::to_string(glove.y());
  if (auto it = cache.find(key); it != cache.end()) return it->second;
  Scene s;
  s.cam = scaled_camera(icd().camera, 0.5);
  // The truth is the viewpoint with a small extra rotation and offset, so nothing is aligned.
  const Pose vp = viewpoint_T_cam_target(icd(), "bit_carousel", viewpoint);
  s.truth = pose_from_rotvec(Eigen::Vector3d(0.02, -0.015, 0.03), Eigen::Vector3d(0.004, -0.003, 0.006)) * vp;
  test::SynthCarousel opt;
  opt.hub_rotation_deg = hub_deg;
  opt.glove_offset_m = glove;
  opt.blur_sigma_px = 0.5 * s.cam.defocus_blur_px(s.truth.translation().z()) / 2.0 + 0.3;
  s.image = test::render_carousel(s.cam, icd().bit_carousel, s.truth, opt);
  return cache.emplace(key, s).first->second;
}

// The prior off by about `k` ICD sigmas in every axis (signs alternate).
Pose offset_prior(const Pose& truth, double k) {
  const double t = 0.020 * k, r = deg2rad(3.0) * k;
  return pose_from_rotvec(Eigen::Vector3d(r, -r, 0.7 * r), Eigen::Vector3d::Zero()) *
         make_pose(Eigen::Matrix3d::Identity(), Eigen::Vector3d(-t, t, -0.7 * t)) * truth;
}

TEST(BitCarouselDetector, FindsEveryVisibleBoltWithSubPixelCentres) {
  const Scene& s = scene("far");
  const auto size = expected_bolt_size(s.cam, icd().bit_carousel, s.truth, PriorUncertainty{});
  DetectorStats st;
  const auto det = detect_bolts(s.image, cv::Mat(), s.cam, icd().bit_carousel, size, &st);
  // Truth: ellipse centres of every socket rim (12 static, 6 hub bolts).
  const auto& m = icd().bit_carousel;
  std::vector<Eigen::Vector2d> truth;
  CirclePnpOptions exact;  // predictions in distorted pixels
  exact.distortion = DistortionHandling::kInModel;
  for (const auto& c : m.static_bolt_centers()) {
    CircleFeature f{c, Eigen::Vector3d::UnitZ(), m.bolt_socket_radius_m, {}, {}, 0.1};
    truth.push_back(circle_feature_prediction(s.cam, f, s.truth, exact));
  }
  for (const auto& c : m.dynamic_bolt_centers(17.0)) {
    CircleFeature f{c, Eigen::Vector3d::UnitZ(), m.bolt_socket_radius_m, {}, {}, 0.1};
    truth.push_back(circle_feature_prediction(s.cam, f, s.truth, exact));
  }
  int found = 0;
  double worst = 0.0;
  for (const auto& t : truth) {
    double best = 1e9;
    for (const auto& d : det) best = std::min(best, (d.center_px - t).norm());
    if (best < 2.0) {
      ++found;
      worst = std::max(worst, best);
    }
  }
  EXPECT_EQ(found, 18) << "detections: " << det.size() << " dark " << st.dark_blobs << " bright " << st.bright_blobs;
  std::printf("worst bolt centre error %.4f px\n", worst);
  // Sub-pixel edges, not blob centroids. Regression guard: measured 0.0456 px (deterministic
  // render); the bound is 2.4x that, so a threefold loss fails.
  EXPECT_LT(worst, 0.11);
  EXPECT_LE(static_cast<int>(det.size()), 18 + 2);  // stations and glove marks are not bolts
}

// A cast shadow's edge a little over a head radius beside one bolt and through another: the
// first's socket window once straddled the edge (too bright against its mean to count as
// dark), the second is not a dark disc in a bright ring at all. Both must still be found,
// and the pose must stay right.
TEST(BitCarouselLocalize, FindsBoltsBesideAndAcrossACastShadowEdge) {
  const auto& m = icd().bit_carousel;
  const CameraModel cam = scaled_camera(icd().camera, 0.5);
  const Pose vp = viewpoint_T_cam_target(icd(), "bit_carousel", "far");
  const Pose truth = pose_from_rotvec(Eigen::Vector3d(0.02, -0.015, 0.03), Eigen::Vector3d(0.004, -0.003, 0.006)) * vp;
  std::vector<Eigen::Vector2d> px;
  for (const auto& c : m.static_bolt_centers()) px.push_back(project_point<double>(cam, truth * c));
  std::vector<size_t> by_x(px.size());
  std::iota(by_x.begin(), by_x.end(), 0);
  std::sort(by_x.begin(), by_x.end(), [&](size_t a, size_t b) { return px[a].x() < px[b].x(); });
  const double head_px = cam.fx * m.bolt_head_radius_m / (truth * m.static_bolt_centers()[by_x[0]]).z();
  test::SynthCarousel opt;
  opt.hub_rotation_deg = 17.0;
  opt.blur_sigma_px = 0.5 * cam.defocus_blur_px(truth.translation().z()) / 2.0 + 0.3;
  opt.shadow_from_x = px[by_x[0]].x() + 1.2 * head_px;  // beside the leftmost bolt
  opt.shadow_to_x = px[by_x.back()].x();                 // through the rightmost one
  opt.shadow_light = 0.25;                               // a shadow 4x darker than the sun
  const cv::Mat image = test::render_carousel(cam, m, truth, opt);
  const auto L = localize(image, cv::Mat(), cam, m, offset_prior(truth, 1.0), LocalizerOptions{});
  CirclePnpOptions exact;
  exact.distortion = DistortionHandling::kInModel;
  int found = 0;
  for (const auto& c : m.static_bolt_centers()) {
    const CircleFeature f{c, Eigen::Vector3d::UnitZ(), m.bolt_socket_radius_m, {}, {}, 0.1};
    const Eigen::Vector2d t = circle_feature_prediction(cam, f, truth, exact);
    const double r_socket = cam.fx * m.bolt_socket_radius_m / (truth * c).z();
    found += std::any_of(L.detections.begin(), L.detections.end(),
                         [&](const BoltDetection& d) { return (d.center_px - t).norm() < 0.5 * r_socket; });
  }
  EXPECT_EQ(found, 12) << L.detections.size() << " detections, " << L.guided_detections << " by the guided search";
  EXPECT_LE(L.guided_detections, 1);  // the bolt beside the edge is the blob stage's
  ASSERT_TRUE(L.T_cam_target) << L.error;
  EXPECT_EQ(L.status, "ok") << L.error;
  const PoseError e = pose_error(*L.T_cam_target, truth);
  std::printf("error %.5f mm %.5f deg\n", e.translation_m.norm() * 1000, rad2deg(e.rotation_rad.norm()));
  // Regression guard: measured 0.0121 mm / 0.0526 deg (deterministic render); bounds 2.5x.
  EXPECT_LT(rad2deg(e.rotation_rad.norm()), 0.13) << e.rotation_rad.transpose();
  EXPECT_LT(e.translation_m.norm() * 1000, 0.030) << e.translation_m.transpose();
  // The render's camera is the written one, so only the measurement part of the covariance
  // applies (the total adds ~0.3 mm of calibration sigma and would hide a regression).
  for (int i = 0; i < 3; ++i) {
    EXPECT_LT(std::abs(e.rotation_rad[i]), 5.0 * std::sqrt(L.covariance_measurement(i, i)) + 1e-6);
    EXPECT_LT(std::abs(e.translation_m[i]), 5.0 * std::sqrt(L.covariance_measurement(3 + i, 3 + i)) + 1e-6);
  }
}

// Bounds are regression guards: about 2.5x the error this very case measured (deterministic
// render and localizer, so one run is the figure), so that a threefold loss of accuracy fails.
// The published table's 50 cm figures (0.83 mm, 0.41 deg) are 30-200x looser.
struct Case {
  std::string viewpoint;
  double prior_sigmas;
  double max_mm, max_deg, max_glove_mm;
};

class BitCarouselLocalize : public ::testing::TestWithParam<Case> {};

TEST_P(BitCarouselLocalize, RecoversPoseAndGlove) {
  const auto& c = GetParam();
  const Scene& s = scene(c.viewpoint);
  LocalizerOptions opt;
  const auto L = localize(s.image, cv::Mat(), s.cam, icd().bit_carousel, offset_prior(s.truth, c.prior_sigmas), opt);
  ASSERT_TRUE(L.T_cam_target) << L.error;
  EXPECT_EQ(L.status, "ok") << L.error;
  const auto e = pose_error(*L.T_cam_target, s.truth);
  std::printf("error %.5f mm %.5f deg; glove %.4f %.4f mm\n", e.translation_m.norm() * 1000, rad2deg(e.rotation_rad.norm()),
              L.glove_offset_mm ? L.glove_offset_mm->x() - 1.2 : NAN, L.glove_offset_mm ? L.glove_offset_mm->y() + 2.1 : NAN);
  EXPECT_LT(rad2deg(e.rotation_rad.norm()), c.max_deg) << e.rotation_rad.transpose();
  EXPECT_LT(e.translation_m.norm() * 1000, c.max_mm) << e.translation_m.transpose();
  // Honest uncertainty: the error within a few reported sigmas per axis.
  // The render's camera is the written one, so only the measurement part of the covariance
  // applies (the total adds ~0.3 mm of calibration sigma and would hide a regression).
  for (int i = 0; i < 3; ++i) {
    EXPECT_LT(std::abs(e.rotation_rad[i]), 5.0 * std::sqrt(L.covariance_measurement(i, i)) + 1e-6);
    EXPECT_LT(std::abs(e.translation_m[i]), 5.0 * std::sqrt(L.covariance_measurement(3 + i, 3 + i)) + 1e-6);
  }
  ASSERT_TRUE(L.glove_offset_mm);
  EXPECT_NEAR(L.glove_offset_mm->x(), 1.2, c.max_glove_mm);
  EXPECT_NEAR(L.glove_offset_mm->y(), -2.1, c.max_glove_mm);
}

// Measured (translation, rotation, worst glove axis): far prior 0: 0.0086 mm, 0.0300 deg,
// 0.034 mm; far prior 3: 0.0101 mm, 0.0302 deg, 0.035 mm; close prior 1: 0.0038 mm,
// 0.0043 deg, 0.0022 mm.
INSTANTIATE_TEST_SUITE_P(Viewpoints, BitCarouselLocalize,
                         ::testing::Values(Case{"far", 0.0, 0.022, 0.075, 0.085}, Case{"far", 3.0, 0.025, 0.075, 0.088},
                                           Case{"close", 1.0, 0.0095, 0.011, 0.0055}),
                         [](const ::testing::TestParamInfo<Case>& p) {
                           return p.param.viewpoint + "_prior_" + std::to_string(static_cast<int>(p.param.prior_sigmas)) + "sigma";
                         });

TEST(BitCarouselLocalize, DeterministicForAGivenInputAndSeed) {
  const Scene& s = scene("far");
  LocalizerOptions opt;
  const Pose prior = offset_prior(s.truth, 2.0);
  const auto a = localize(s.image, cv::Mat(), s.cam, icd().bit_carousel, prior, opt);
  const auto b = localize(s.image, cv::Mat(), s.cam, icd().bit_carousel, prior, opt);
  ASSERT_TRUE(a.T_cam_target && b.T_cam_target);
  EXPECT_EQ(a.ransac_iterations, b.ransac_iterations);
  EXPECT_EQ(a.static_matches, b.static_matches);
  EXPECT_TRUE(a.T_cam_target->matrix() == b.T_cam_target->matrix());
}

TEST(BitCarouselLocalize, BlankImageFailsWithAReason) {
  const CameraModel cam = scaled_camera(icd().camera, 0.25);
  const cv::Mat blank(cam.height, cam.width, CV_32F, cv::Scalar(300.0f));
  const auto L = localize(blank, cv::Mat(), cam, icd().bit_carousel,
                          viewpoint_T_cam_target(icd(), "bit_carousel", "far"), LocalizerOptions{});
  EXPECT_EQ(L.status, "failed");
  EXPECT_FALSE(L.T_cam_target);
  EXPECT_NE(L.error.find("detected"), std::string::npos) << L.error;
}

}  // namespace
}  // namespace sta::bit_carousel
