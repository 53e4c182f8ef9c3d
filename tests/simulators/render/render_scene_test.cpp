// Scenes: randomisation within the ICD tolerances, determinism, real tag codes, shadows.
#include "algorithms/geometry/camera_projection.hpp"
#include "algorithms/geometry/pose.hpp"
#include "algorithms/geometry/viewpoint.hpp"
#include "simulators/render/renderer.hpp"
#include "simulators/render/scene_frame_source.hpp"
#include "simulators/render/sensor.hpp"
#include "tests/simulators/render/render_test_support.hpp"
#include "tests/test_support.hpp"

#include <apriltag/apriltag.h>
#include <apriltag/tag36h11.h>
#include <gtest/gtest.h>

#include <set>

namespace sta::render {
namespace {

const RayTable& rays() {
  static const auto r = make_ray_table(test::icd().camera, 2);
  return *r;
}

RenderOptions options(cv::Rect roi = {}) {
  RenderOptions o;
  o.threads = 2;
  o.roi = roi;
  o.arm.T_cam_flange = test::icd().hand_eye.T_flange_cam.inverse();
  return o;
}

TEST(RenderScene, RandomParametersStayWithinTheIcdTolerances) {
  const Icd& icd = test::icd();
  std::set<double> hubs;
  for (uint64_t seed = 0; seed < 200; ++seed) {
    const SceneSpec s = random_scene_spec(icd, "bit_carousel", seed);
    EXPECT_LE(std::abs(s.hub_rotation_deg - icd.bit_carousel.hub_rotation_nominal_deg), icd.bit_carousel.hub_rotation_tolerance_deg);
    EXPECT_LE(s.glove_offset_m.cwiseAbs().maxCoeff(), icd.bit_carousel.glove_mechanical_error_m);
    EXPECT_GE(s.sun_elevation_deg, 0.0);
    EXPECT_LE(s.sun_elevation_deg, 90.0);
    hubs.insert(s.hub_rotation_deg);
    const SceneSpec r = random_scene_spec(icd, "rga", seed);
    const double incl = rad2deg(std::asin(std::abs(r.T_terrain_rga.linear()(2, 0))));
    EXPECT_LE(incl, icd.rga.max_axis_inclination_deg + 1e-9);
  }
  EXPECT_EQ(hubs.size(), 200u);  // really random
  EXPECT_EQ(random_scene_spec(icd, "os_container", 5).occupied_slots, random_scene_spec(icd, "os_container", 5).occupied_slots);
  EXPECT_THROW(random_scene_spec(icd, "no_such_target", 1), std::invalid_argument);
}

TEST(RenderScene, SameSeedGivesTheSameBytesWhateverTheThreadCount) {
  const Icd& icd = test::icd();
  const Scene scene = build_scene(icd, random_scene_spec(icd, "bit_carousel", 7));
  const Pose T = viewpoint_T_cam_target(icd, "bit_carousel", "close");
  RenderOptions o1 = options({1000, 900, 320, 320});
  o1.threads = 1;
  RenderOptions o2 = o1;
  o2.threads = 2;
  const Irradiance a = render_irradiance(scene, icd.camera, rays(), T, o1);
  const Irradiance b = render_irradiance(scene, icd.camera, rays(), T, o2);
  EXPECT_EQ(cv::norm(a.e_per_s, b.e_per_s, cv::NORM_INF), 0.0);
  ExposeOptions e1, e2;
  e1.threads = 1;
  e2.threads = 2;
  const cv::Mat f1 = expose(a.e_per_s, a.roi.tl(), icd.camera, 800, 42, e1);
  const cv::Mat f2 = expose(b.e_per_s, b.roi.tl(), icd.camera, 800, 42, e2);
  EXPECT_EQ(cv::norm(f1, f2, cv::NORM_INF), 0.0);
  const cv::Mat f3 = expose(a.e_per_s, a.roi.tl(), icd.camera, 800, 43, e1);
  EXPECT_GT(cv::norm(f1, f3, cv::NORM_INF), 0.0);  // another frame, other noise
}

TEST(RenderScene, TerrainIsTheSameWhateverTheThreadCountAndTheRenderWindow) {
  // The sand's lattice table covers only the terrain a render's window sees: a small window
  // and a larger one around it, on one or two threads, must agree on every common pixel.
  const Icd& icd = test::icd();
  const Scene scene = build_scene(icd, random_scene_spec(icd, "rga", 5));
  Eigen::Matrix3d R;
  R << 1, 0, 0, 0, -1, 0, 0, 0, -1;  // looking down the terrain normal from 0.40 m
  const Pose T = make_pose(R, scene.T_scene_target.translation() + Vec3(0, 0, 0.40)).inverse();
  RenderOptions small = options({1100, 900, 96, 96});
  small.blur = false;
  small.threads = 1;
  RenderOptions large = options({1000, 800, 320, 320});
  large.blur = false;
  const Irradiance a = render_irradiance(scene, icd.camera, rays(), T, small);
  const Irradiance b = render_irradiance(scene, icd.camera, rays(), T, large);
  EXPECT_EQ(cv::norm(a.e_per_s, b.e_per_s(cv::Rect(100, 100, 96, 96)), cv::NORM_INF), 0.0);
  cv::Scalar mean, stddev;
  cv::meanStdDev(a.e_per_s, mean, stddev);
  EXPECT_GT(stddev[0], 0.02 * mean[0]);  // textured sand, not a flat plane
}

TEST(RenderScene, TagBoardsCarryRealTag36h11CodesThatTheDetectorDecodes) {
  const Icd& icd = test::icd();
  for (const std::string target : {"os_lid", "workbench"}) {
    SceneSpec spec = random_scene_spec(icd, target, 3);
    spec.sun_azimuth_deg = 10;
    spec.sun_elevation_deg = 50;
    const Scene scene = build_scene(icd, spec);
    const Irradiance irr = render_irradiance(scene, icd.camera, rays(), viewpoint_T_cam_target(icd, target, "far"), options());
    cv::Mat img8;
    double mx = 0;
    cv::minMaxLoc(irr.e_per_s, nullptr, &mx);
    irr.e_per_s.convertTo(img8, CV_8U, 255.0 / mx);
    apriltag_family_t* tf = tag36h11_create();
    apriltag_detector_t* td = apriltag_detector_create();
    apriltag_detector_add_family(td, tf);
    td->quad_decimate = 2;
    image_u8_t im{img8.cols, img8.rows, static_cast<int32_t>(img8.step), img8.data};
    zarray_t* dets = apriltag_detector_detect(td, &im);
    std::set<int> ids;
    for (int i = 0; i < zarray_size(dets); ++i) {
      apriltag_detection_t* d;
      zarray_get(dets, i, &d);
      ids.insert(d->id);
    }
    apriltag_detections_destroy(dets);
    apriltag_detector_destroy(td);
    tag36h11_destroy(tf);
    const TagBoardModel& board = target == "os_lid" ? icd.os_lid : icd.workbench;
    std::set<int> want;
    for (const auto& t : board.tags) want.insert(t.id);
    EXPECT_EQ(ids, want) << target;
  }
}

TEST(RenderScene, ArmAndHousingCastShadowsWhenTheSunIsBehindTheCamera) {
  const Icd& icd = test::icd();
  SceneSpec spec = random_scene_spec(icd, "bit_carousel", 1);
  spec.sun_azimuth_deg = 0;   // sun straight behind the camera: along the face normal
  spec.sun_elevation_deg = 12;
  const Scene scene = build_scene(icd, spec);
  const Pose T = viewpoint_T_cam_target(icd, "bit_carousel", "intermediate");
  RenderOptions with = options({0, 0, 2448, 2048});
  with.blur = false;
  RenderOptions without = with;
  without.arm.enabled = false;
  const Irradiance a = render_irradiance(scene, icd.camera, rays(), T, with);
  const Irradiance b = render_irradiance(scene, icd.camera, rays(), T, without);
  // The shadow darkens a good part of the view down to the sky level.
  cv::Mat darker = a.e_per_s < 0.5 * b.e_per_s;
  EXPECT_GT(cv::countNonZero(darker), static_cast<int>(0.02 * a.e_per_s.total()));
  EXPECT_LT(cv::sum(a.e_per_s)[0], cv::sum(b.e_per_s)[0]);
}

TEST(RenderScene, SunlitMetalClipsWhereShadowsStayDark) {
  const Icd& icd = test::icd();
  SceneSpec spec = random_scene_spec(icd, "bit_carousel", 2);
  spec.sun_azimuth_deg = 25;
  spec.sun_elevation_deg = 30;
  const Scene scene = build_scene(icd, spec);
  const Irradiance irr = render_irradiance(scene, icd.camera, rays(), viewpoint_T_cam_target(icd, "bit_carousel", "far"), options());
  const BracketPlan plan = auto_bracket(irr.e_per_s, icd.camera);
  ASSERT_GE(plan.exposures_us.size(), 2u) << "an HDR bracket is needed";
  ExposeOptions eo;
  eo.threads = 2;
  const cv::Mat longest = expose(irr.e_per_s, {0, 0}, icd.camera, plan.exposures_us.back(), 1, eo);
  EXPECT_GT(cv::countNonZero(longest >= icd.camera.max_dn()), 1000);  // highlights clip at the shadow exposure
  const cv::Mat shortest = expose(irr.e_per_s, {0, 0}, icd.camera, plan.exposures_us.front(), 1, eo);
  EXPECT_LT(cv::countNonZero(shortest >= icd.camera.max_dn()), static_cast<int>(0.002 * shortest.total()));
}

TEST(RenderScene, FrameSourceFollowsThePoseAndCachesTheRender) {
  const Icd& icd = test::icd();
  const Scene scene = build_scene(icd, random_scene_spec(icd, "os_container", 4));
  const CameraModel cam = test_support::quarter_camera(icd.camera);  // keeps the test fast
  Pose T_base_cam = viewpoint_T_cam_target(icd, "os_container", "far", 0).inverse();
  RenderOptions ro = options();
  SceneFrameSource src(cam, scene, [&] { return T_base_cam; }, Pose::Identity(), ro, ExposeOptions{}, 9);
  FrameRequest req;
  req.exposure_us = 500;
  const cv::Mat a = src.render(req);
  req.exposure_us = 2000;
  const cv::Mat b = src.render(req);
  EXPECT_EQ(src.renders(), 1);  // the bracket reused the irradiance
  EXPECT_GT(cv::mean(b)[0], 3.0 * (cv::mean(a)[0] - 16.0));
  T_base_cam = T_base_cam * make_pose(Eigen::Matrix3d::Identity(), Vec3(0.05, 0, 0));
  const cv::Mat c = src.render(req);
  EXPECT_EQ(src.renders(), 2);
  EXPECT_GT(cv::norm(b, c, cv::NORM_L1), 0.0);
  EXPECT_EQ(c.type(), CV_16UC1);
  EXPECT_EQ(c.cols, cam.width);
}

}  // namespace
}  // namespace sta::render
