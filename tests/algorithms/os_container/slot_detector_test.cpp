#include "algorithms/os_container/slot_detector.hpp"

#include "algorithms/common/circle_pnp.hpp"
#include "algorithms/geometry/pose.hpp"
#include "algorithms/geometry/viewpoint.hpp"
#include "algorithms/preprocess/tonemap.hpp"
#include "tests/algorithms/os_container/synthetic_os.hpp"
#include "tests/test_support.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <map>

namespace sta::os_container {
namespace {

const Icd& icd() { return test::icd(); }
const OsContainerModel& os() { return icd().os_container; }

struct Scene {
  CameraModel cam;
  Pose truth;
  std::vector<bool> occupied;
  cv::Mat radiance, tonemapped;
};

// Every other slot holds a tube, in a pattern that is not the rings' symmetry.
std::vector<bool> occupancy() {
  std::vector<bool> o(static_cast<size_t>(os().slot_count()));
  for (size_t i = 0; i < o.size(); ++i) o[i] = (i * 7 + 3) % 5 < 2;
  return o;
}

// Renders are the slow part of these tests: each scene is drawn once per binary. The truth is
// the viewpoint on slot 17 with a small extra rotation, so nothing is aligned with the pixels.
const Scene& scene(const std::string& viewpoint) {
  static std::map<std::string, Scene> cache;
  if (auto it = cache.find(viewpoint); it != cache.end()) return it->second;
  Scene s;
  s.cam = icd().camera;
  const Pose vp = viewpoint_T_cam_target(icd(), "os_container", viewpoint, 17);
  s.truth = pose_from_rotvec(Eigen::Vector3d(0.06, -0.08, 0.2), Eigen::Vector3d(0.003, -0.004, 0.005)) * vp;
  s.occupied = occupancy();
  test::SynthOs opt;
  opt.occupied = s.occupied;
  opt.blur_sigma_px = 0.5 * s.cam.defocus_blur_px(s.truth.translation().z()) / 2.0 + 0.5;
  s.radiance = test::render_os(s.cam, os(), s.truth, opt);
  preprocess::Tonemapper tm;
  tm.apply(s.radiance, 5.0, s.tonemapped, CV_32F);
  return cache.emplace(viewpoint, s).first->second;
}

// The feature circle a detection names, and the centre of its image ellipse (undistorted
// pixels) under the true pose: what the detector must find.
Eigen::Vector2d truth_center(const Scene& s, int slot, SlotContent content) {
  const Eigen::Vector3d top = os().slot_center(slot);
  double r = os().hole_radius_m, h = 0.0;
  if (content == SlotContent::kTube) r = os().tube_core_radius_m, h = os().tube_protrusion_m;
  CircleFeature f{top + h * Eigen::Vector3d::UnitZ(), Eigen::Vector3d::UnitZ(), r, {}, {}, 0.1};
  return circle_feature_prediction(s.cam, f, s.truth, CirclePnpOptions{});
}

struct Scored {
  int slots_in_view = 0, found = 0, wrong_content = 0, unmatched = 0;
  double worst_px = 0.0;
};

// Each detection is matched to the nearest slot (by its boss centre's projection); slots fully
// in view and clear of `invalid` must be found.
Scored score(const Scene& s, const std::vector<SlotDetection>& det, const cv::Mat& invalid) {
  Scored out;
  std::vector<int> hit(static_cast<size_t>(os().slot_count()), 0);
  for (const auto& d : det) {
    int best = -1;
    double best_d = 1e9;
    for (int i = 0; i < os().slot_count(); ++i) {
      const double e = (project_point<double>(s.cam, s.truth * os().slot_center(i)) - d.rough_px).norm();
      if (e < best_d) best_d = e, best = i;
    }
    const double boss_px = s.cam.fx * os().chamfer_radius_m / (s.truth * os().slot_center(best)).z();
    if (best_d > 0.5 * boss_px) {
      ++out.unmatched;  // a bolt, a plate, anything that is not a slot
      continue;
    }
    ++hit[static_cast<size_t>(best)];
    const SlotContent want = s.occupied[static_cast<size_t>(best)] ? SlotContent::kTube : SlotContent::kEmpty;
    if (d.content != want) ++out.wrong_content;
    EXPECT_TRUE(std::isfinite(d.sigma_px)) << "slot " << best << " not refined";
    const double e = (d.center_undist_px - truth_center(s, best, d.content)).norm();
    out.worst_px = std::max(out.worst_px, e);
  }
  for (int i = 0; i < os().slot_count(); ++i) {
    const Eigen::Vector3d c = s.truth * os().slot_center(i);
    const Eigen::Vector2d q = project_point<double>(s.cam, c);
    const double r = s.cam.fx * os().chamfer_radius_m / c.z() + 3;
    if (q.x() < r || q.y() < r || q.x() > s.cam.width - 1 - r || q.y() > s.cam.height - 1 - r) continue;
    if (!invalid.empty()) {
      // A slot centred on unusable pixels must not be reported; one the region only touches
      // may be (its rim is fitted on the usable part), or not.
      if (invalid.at<unsigned char>(static_cast<int>(std::lround(q.y())), static_cast<int>(std::lround(q.x()))) != 0) {
        EXPECT_EQ(hit[static_cast<size_t>(i)], 0) << "slot " << i << " reported from an invalid region";
        continue;
      }
      cv::Mat disc = cv::Mat::zeros(invalid.size(), CV_8U);
      cv::circle(disc, cv::Point(static_cast<int>(q.x()), static_cast<int>(q.y())), static_cast<int>(r), 255, -1);
      if (cv::countNonZero(disc & invalid) > 0) continue;
    }
    ++out.slots_in_view;
    if (hit[static_cast<size_t>(i)] > 0) ++out.found;
    EXPECT_LE(hit[static_cast<size_t>(i)], 1) << "slot " << i << " reported twice";
  }
  return out;
}

TEST(SlotDetector, ExpectedSizeBracketsTheTruthUnderThePriorBound) {
  const Scene& s = scene("far");
  // A prior off by the far bound: 15 cm and 15 deg.
  const Pose prior = pose_from_rotvec(Eigen::Vector3d(0.15, 0.15, -0.1).normalized() * deg2rad(15.0),
                                      Eigen::Vector3d(0.05, -0.06, 0.12)) * s.truth;
  const auto sz = expected_slot_size(s.cam, os(), prior, PriorBound{});
  for (int i = 0; i < os().slot_count(); ++i) {
    const double r = s.cam.fx * os().chamfer_radius_m / (s.truth * os().slot_center(i)).z();
    EXPECT_GE(r, sz.boss_min_px) << i;
    EXPECT_LE(r, sz.boss_max_px) << i;
  }
  EXPECT_GT(sz.min_axis_ratio, 0.5);
  EXPECT_LT(sz.min_axis_ratio, 1.0);
  // Distractor bolt heads are far below the smallest boss: they cannot pass the size gate.
  EXPECT_LT(s.cam.fx * os().distractor_head_radius_m / (s.truth.translation().z() - 0.15) + 2, sz.boss_min_px);
}

class SlotDetectorView : public ::testing::TestWithParam<const char*> {};

TEST_P(SlotDetectorView, FindsEverySlotInViewWithItsContent) {
  const Scene& s = scene(GetParam());
  const auto sz = expected_slot_size(s.cam, os(), s.truth, PriorBound{});
  DetectorStats st;
  const auto det = detect_slots(s.tonemapped, s.radiance, cv::Mat(), s.cam, os(), sz, {}, &st);
  const Scored sc = score(s, det, cv::Mat());
  std::printf("%s: level %d, %d circles, %d clusters, %d candidates, %d refined; found %d/%d, worst centre %.3f px; "
              "edges %.1f ms cluster %.1f ms refine %.1f ms\n",
              GetParam(), st.pyramid_level, st.circles, st.clusters, st.candidates, st.refined, sc.found, sc.slots_in_view,
              sc.worst_px, st.edges_ms, st.cluster_ms, st.refine_ms);
  EXPECT_GE(sc.slots_in_view, 20);
  EXPECT_EQ(sc.found, sc.slots_in_view);
  EXPECT_EQ(sc.wrong_content, 0);
  EXPECT_EQ(sc.unmatched, 0) << "bolts or plates taken for slots";
  // Measured worst: far 0.033 px, close 0.022 px (hole rims and tube cores, 30 slots each).
  EXPECT_LT(sc.worst_px, 0.085);
}

TEST_P(SlotDetectorView, ReportsNothingFromAnInvalidRegion) {
  const Scene& s = scene(GetParam());
  const auto sz = expected_slot_size(s.cam, os(), s.truth, PriorBound{});
  // A band across the lower middle, where the held tube would stand.
  cv::Mat invalid = cv::Mat::zeros(s.radiance.size(), CV_8U);
  const Eigen::Vector2d q = project_point<double>(s.cam, s.truth * os().slot_center(17));
  cv::rectangle(invalid, cv::Rect(static_cast<int>(q.x()) - 150, static_cast<int>(q.y()) - 60, 300, s.cam.height), 255, -1);
  const auto det = detect_slots(s.tonemapped, s.radiance, invalid, s.cam, os(), sz);
  const Scored sc = score(s, det, invalid);
  EXPECT_GE(sc.slots_in_view, 8);
  EXPECT_EQ(sc.found, sc.slots_in_view);
  EXPECT_EQ(sc.unmatched, 0);
}

INSTANTIATE_TEST_SUITE_P(Viewpoints, SlotDetectorView, ::testing::Values("far", "close"));

// A low sun's long shadows: deep (sky light a twentieth of the sun's, as the low-sun renders
// show) with their edges across the rims, holes and caps of every other slot at various
// angles and offsets, so that the rim's step in linear radiance is many times weaker on the
// shaded side than the shadow's own edge next to it.
const Scene& shadowed_scene() {
  static const Scene s = [] {
    Scene sc;
    sc.cam = icd().camera;
    const Pose vp = viewpoint_T_cam_target(icd(), "os_container", "close", 17);
    sc.truth = pose_from_rotvec(Eigen::Vector3d(0.06, -0.08, 0.2), Eigen::Vector3d(0.003, -0.004, 0.005)) * vp;
    sc.occupied = occupancy();
    test::SynthOs opt;
    opt.occupied = sc.occupied;
    opt.blur_sigma_px = 0.5 * sc.cam.defocus_blur_px(sc.truth.translation().z()) / 2.0 + 0.5;
    opt.sky = 0.05;
    for (int i = 0; i < os().slot_count(); i += 2) {
      const Eigen::Vector3d c = sc.truth * os().slot_center(i);
      const Eigen::Vector2d q = project_point<double>(sc.cam, c);
      const double r = sc.cam.fx * os().hole_radius_m / c.z();
      const double a = 0.9 * i + 0.3;
      test::SynthOs::ShadowBand b;
      b.normal = Eigen::Vector2d(std::cos(a), std::sin(a));
      b.point = q + (0.2 + 0.3 * ((i / 2) % 3)) * r * b.normal;  // the edge 0.2-0.8 hole radii off the centre
      b.width_px = 1.6 * r;
      b.penumbra_px = 3.0;
      opt.shadow_bands.push_back(b);
    }
    sc.radiance = test::render_os(sc.cam, os(), sc.truth, opt);
    preprocess::Tonemapper tm;
    tm.apply(sc.radiance, 5.0, sc.tonemapped, CV_32F);
    return sc;
  }();
  return s;
}

TEST(SlotDetector, CastShadowEdgesNeitherPullCentresNorFlipContent) {
  const Scene& s = shadowed_scene();
  const auto sz = expected_slot_size(s.cam, os(), s.truth, PriorBound{});
  const auto det = detect_slots(s.tonemapped, s.radiance, cv::Mat(), s.cam, os(), sz);
  int in_view = 0, measured = 0, wrong_content = 0, confident_wrong = 0;
  double worst_over_sigma = 0.0;
  for (int i = 0; i < os().slot_count(); ++i) {
    const Eigen::Vector3d c = s.truth * os().slot_center(i);
    const Eigen::Vector2d q = project_point<double>(s.cam, c);
    const double r = s.cam.fx * os().chamfer_radius_m / c.z();
    if (q.x() < r + 3 || q.y() < r + 3 || q.x() > s.cam.width - 4 - r || q.y() > s.cam.height - 4 - r) continue;
    ++in_view;
    for (const auto& d : det) {
      if ((d.rough_px - q).norm() > 0.5 * r) continue;
      const SlotContent want = s.occupied[static_cast<size_t>(i)] ? SlotContent::kTube : SlotContent::kEmpty;
      if (d.content != SlotContent::kUnknown && d.content != want) {
        ++wrong_content;
        std::printf("slot %d: content %s, truth %s\n", i, d.content == SlotContent::kTube ? "tube" : "empty",
                    want == SlotContent::kTube ? "tube" : "empty");
      }
      if (!std::isfinite(d.sigma_px)) continue;
      ++measured;
      // The centre may be off only by what its sigma claims (with the localizer's floor).
      const double e = (d.center_undist_px - truth_center(s, i, d.content)).norm();
      const double sig = std::hypot(d.sigma_px, 0.02);
      worst_over_sigma = std::max(worst_over_sigma, e / sig);
      if (e > std::max(0.1, 5.0 * sig)) {
        ++confident_wrong;
        std::printf("slot %d: centre %.3f px off, sigma %.4f px\n", i, e, d.sigma_px);
      }
    }
  }
  std::printf("shadowed close: %d slots in view, %d measured, worst error/sigma %.2f\n", in_view, measured, worst_over_sigma);
  EXPECT_EQ(wrong_content, 0);
  EXPECT_EQ(confident_wrong, 0);
  // Shadows this deep across every other slot leave few rims the blurred-step fit can measure
  // (6 of 30 measured); the others stay rough finds, which the pose does not use.
  EXPECT_GE(measured, 4);
}

TEST(SlotDetector, EmptyImageGivesNothing) {
  const CameraModel& cam = icd().camera;
  const cv::Mat flat(cam.height, cam.width, CV_32F, cv::Scalar(300.0f));
  cv::Mat tm;
  preprocess::Tonemapper().apply(flat, 5.0, tm, CV_32F);
  const Pose vp = viewpoint_T_cam_target(icd(), "os_container", "far", 3);
  const auto det = detect_slots(tm, flat, cv::Mat(), cam, os(), expected_slot_size(cam, os(), vp, PriorBound{}));
  EXPECT_TRUE(det.empty());
}

}  // namespace
}  // namespace sta::os_container
