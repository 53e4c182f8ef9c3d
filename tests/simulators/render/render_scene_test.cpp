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

#include <cstdio>
#include <map>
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

// The ids libapriltag decodes in an irradiance image (scaled to 8 bits).
std::set<int> detected_ids(const cv::Mat& e_per_s) {
  cv::Mat img8;
  double mx = 0;
  cv::minMaxLoc(e_per_s, nullptr, &mx);
  e_per_s.convertTo(img8, CV_8U, 255.0 / mx);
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
  return ids;
}

std::set<int> layout_ids(const TagBoardModel& board) {
  std::set<int> ids;
  for (const auto& t : board.tags) ids.insert(t.id);
  return ids;
}

TEST(RenderScene, TagBoardsCarryRealTag36h11CodesThatTheDetectorDecodes) {
  const Icd& icd = test::icd();
  for (const std::string target : {"os_lid", "workbench"}) {
    SceneSpec spec = random_scene_spec(icd, target, 3);
    spec.sun_azimuth_deg = 10;
    spec.sun_elevation_deg = 50;
    const Scene scene = build_scene(icd, spec);
    const Irradiance irr = render_irradiance(scene, icd.camera, rays(), viewpoint_T_cam_target(icd, target, "far"), options());
    EXPECT_EQ(detected_ids(irr.e_per_s), layout_ids(target == "os_lid" ? icd.os_lid : icd.workbench)) << target;
  }
}

TEST(RenderScene, TagClutterIsSeededVariedAndClearOfTheLayout) {
  const Icd& icd = test::icd();
  std::map<std::string, int> kinds;
  int other = 0, foreign = 0, clean = 0;
  for (const std::string target : {"os_lid", "workbench"}) {
    const TagBoardModel& board = target == "os_lid" ? icd.os_lid : icd.workbench;
    const TagBoardModel& other_board = target == "os_lid" ? icd.workbench : icd.os_lid;
    for (uint64_t seed = 1; seed <= 100; ++seed) {
      const Vec3 sun = sun_direction(target, 20.0 * static_cast<double>(seed % 9) - 80.0, 40.0);
      const TagClutter c = random_tag_clutter(icd, target, sun, seed);
      const TagClutter again = random_tag_clutter(icd, target, sun, seed);
      ASSERT_EQ(c.occluders.size(), again.occluders.size());
      ASSERT_EQ(c.strays.size(), again.strays.size());
      clean += c.empty();
      for (size_t k = 0; k < c.occluders.size(); ++k) {
        const Occluder& o = c.occluders[k];
        ++kinds[o.kind];
        EXPECT_EQ(o.a, again.occluders[k].a);
        EXPECT_EQ(o.visible, o.kind != "cable");
        // In front of the board, never through it.
        const double lowest = o.shape == Shape::cylinder ? std::min(o.a.z(), o.b.z()) - o.radius_m : o.c.z() - o.half_n;
        EXPECT_GT(lowest, 0.0) << o.kind;
        if (o.kind == "cable") {
          EXPECT_GT(sun.normalized().z(), 0.15) << "a shadow caster with the sun behind the board";
        }
      }
      for (const StrayTag& t : c.strays) {
        if (t.origin == "other_layout") {
          ++other;
          EXPECT_TRUE(layout_ids(other_board).count(t.id)) << t.id;
        } else {
          ++foreign;
          EXPECT_EQ(t.origin, "foreign");
          EXPECT_FALSE(layout_ids(board).count(t.id) || layout_ids(other_board).count(t.id)) << t.id;
          EXPECT_TRUE(t.id >= 0 && t.id < 587) << t.id;
        }
        // Clear of every layout tag's printed square (white ring included), at any rotation.
        for (const TagMarker& m : board.tags) {
          const double reach = 1.25 * m.size_m / 2 + 1.25 * t.size_m / 2 * std::sqrt(2.0);
          EXPECT_TRUE(std::abs(t.center_m.x() - m.center_m.x()) > reach || std::abs(t.center_m.y() - m.center_m.y()) > reach)
              << target << " seed " << seed << ": stray " << t.id << " over tag " << m.id;
        }
      }
    }
  }
  std::printf("200 clutter draws: %d rods, %d fingers, %d cables, %d other-layout and %d foreign strays, %d clean\n",
              kinds["rod"], kinds["finger"], kinds["cable"], other, foreign, clean);
  EXPECT_GT(kinds["rod"], 40);
  EXPECT_GT(kinds["finger"], 25);
  EXPECT_GT(kinds["cable"], 20);
  EXPECT_GT(other, 40);
  EXPECT_GT(foreign, 40);
  EXPECT_GT(clean, 5);  // some captures stay uncluttered
  EXPECT_THROW(random_tag_clutter(icd, "bit_carousel", Vec3::UnitZ(), 1), std::invalid_argument);
}

TEST(RenderScene, StrayTagsAreRealCodesAndOccludersHideWhatTheTruthSaysTheyHide) {
  const Icd& icd = test::icd();
  SceneSpec spec = random_scene_spec(icd, "os_lid", 5);
  spec.sun_azimuth_deg = 10;
  spec.sun_elevation_deg = 50;
  // A stray of the other layout in the middle of the lid, a foreign one rotated below it, and
  // a rod 2 cm above tag 0 through its centre.
  spec.clutter.strays = {{11, 0.020, {0.0, 0.012, 0.0}, 30.0, "other_layout"}, {200, 0.016, {0.0, -0.035, 0.0}, -70.0, "foreign"}};
  Occluder rod;
  rod.kind = "rod";
  rod.radius_m = 0.003;
  rod.a = {-0.09, 0.0, 0.02};
  rod.b = {-0.01, 0.08, 0.02};  // through (-0.045, 0.045, 0.02) at 45 deg, its shadow clear of tag 1
  spec.clutter.occluders = {rod};
  const Scene scene = build_scene(icd, spec);
  const Pose T = viewpoint_T_cam_target(icd, "os_lid", "close");
  const Irradiance irr = render_irradiance(scene, icd.camera, rays(), T, options());
  std::set<int> want = layout_ids(icd.os_lid);
  want.insert({11, 200});
  std::set<int> got = detected_ids(irr.e_per_s);
  got.insert(0);  // the rod may or may not break tag 0's decoding; the others must decode
  EXPECT_EQ(got, want);
  // Where segment_hits says the rod hides tag 0's centre, the renderer sees the rod.
  const std::vector<Prim> occ = occluder_prims(spec.clutter.occluders, 0);
  ASSERT_EQ(occ.size(), 3u);  // wall and two end discs
  const Vec3 eye = T.inverse().translation();
  int hidden = 0, checked = 0;
  for (double du = -0.015; du <= 0.0151; du += 0.003)
    for (double dv = -0.015; dv <= 0.0151; dv += 0.003) {
      const Vec3 x(-0.045 + du, 0.045 + dv, 0.0);
      const Eigen::Vector2d px = project_point(icd.camera, Eigen::Vector3d(T * x));
      const int u = static_cast<int>(std::lround(px.x())), v = static_cast<int>(std::lround(px.y()));
      const float depth = irr.depth_m.at<float>(v, u);
      const bool rod_seen = depth < (T * x).z() - 0.01;
      // Skip pixels on the rod's silhouette, where a pixel centre and its rounded point disagree.
      const Eigen::Vector3d ray = (x - eye).normalized();
      const Eigen::Vector3d axis = (rod.b - rod.a).normalized();
      const Eigen::Vector3d w = rod.a - eye;
      const Eigen::Vector3d nrm = ray.cross(axis).normalized();
      const double miss = std::abs(w.dot(nrm));  // ray-to-axis distance
      if (std::abs(miss - rod.radius_m) < 0.0006) continue;
      ++checked;
      hidden += rod_seen;
      EXPECT_EQ(segment_hits(occ, scene, eye, x), rod_seen) << du << ", " << dv;
    }
  EXPECT_GT(hidden, 3);
  EXPECT_GT(checked - hidden, 30);
}

TEST(RenderScene, AWorldSceneHoldsSeveralTargetsWhereTheyStand) {
  // The OS lid and the OS container where config/sim/sim.yaml puts them (0.6 m apart): seen
  // from the lid's close viewpoint the world looks as the lid alone does, its tags decode.
  const Icd& icd = test::icd();
  Eigen::Matrix3d R;
  R << 0, 0, -1, -1, 0, 0, 0, 1, 0;
  const Pose T_base_lid = make_pose(R, {0.70, -0.30, 0.20}), T_base_os = make_pose(R, {0.80, 0.30, 0.30});
  SceneSpec lid = random_scene_spec(icd, "os_lid", 4), os = random_scene_spec(icd, "os_container", 4);
  for (SceneSpec* s : {&lid, &os}) {
    s->sun_azimuth_deg = 15;
    s->sun_elevation_deg = 40;
  }
  const Scene alone = build_scene(icd, lid);
  const Scene world = build_world_scene(icd, {{lid, T_base_lid}, {os, T_base_os}});
  const Scene os_alone = build_scene(icd, os);
  EXPECT_EQ(world.prims.size(), alone.prims.size() + os_alone.prims.size());
  EXPECT_EQ(world.materials.size(), alone.materials.size() + os_alone.materials.size());
  EXPECT_LT((world.sun.direction - R * alone.sun.direction).norm(), 1e-12);
  const Pose T_lid_cam = viewpoint_T_cam_target(icd, "os_lid", "close").inverse();
  RenderOptions o = options();
  o.blur = false;
  o.arm.enabled = false;  // the wrist's shadow may cross a tag with this sun: not what is tested here
  const Irradiance a = render_irradiance(alone, icd.camera, rays(), T_lid_cam.inverse(), o);
  const Irradiance w = render_irradiance(world, icd.camera, rays(), (T_base_lid * T_lid_cam).inverse(), o);
  EXPECT_LT(cv::norm(a.e_per_s, w.e_per_s, cv::NORM_L1), 1e-4 * cv::norm(a.e_per_s, cv::NORM_L1));
  EXPECT_EQ(detected_ids(w.e_per_s), layout_ids(icd.os_lid));
  // Seen from the OS far viewpoint, the container is there (its face fills the middle).
  const Pose T_os_cam = viewpoint_T_cam_target(icd, "os_container", "far", 0).inverse();
  const Irradiance c = render_irradiance(world, icd.camera, rays(), (T_base_os * T_os_cam).inverse(), o);
  EXPECT_LT(c.depth_m.at<float>(1024, 1224), 2.0f);
  const Irradiance c_alone = render_irradiance(os_alone, icd.camera, rays(), T_os_cam.inverse(), o);
  EXPECT_NEAR(c.depth_m.at<float>(1024, 1224), c_alone.depth_m.at<float>(1024, 1224), 1e-4);
  SceneSpec rga = random_scene_spec(icd, "rga", 1);
  EXPECT_THROW(build_world_scene(icd, {{lid, T_base_lid}, {rga, Pose::Identity()}}), std::invalid_argument);
  EXPECT_THROW(build_world_scene(icd, {}), std::invalid_argument);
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

TEST(RenderScene, TheWristShadowStartsAtTheFlangeInFrontOfTheCamera) {
  // The wrist cylinder runs from the flange back along -flange z. With the ICD hand-eye the
  // flange is 27 cm in front of the camera (camera frame (0, 0.05, 0.27)): the cylinder passes
  // beside the camera. A board 0.5 m ahead, the sun behind the camera and to its left, so the
  // shadow of the cylinder's part 20 cm in front of the camera falls at (0.09, 0.06) on the
  // board; the housing's shadow falls further right (x >= 0.099), a mounting inverted by
  // mistake (the flange 27 cm behind the camera) shadows only x >= 0.23.
  const Icd& icd = test::icd();
  Scene scene;
  const int mat = scene.add_material({0.5, 0.0, 1.0});
  Prim board;
  board.shape = Shape::rect;
  board.c = {0, 0, 0.5};
  board.n = {0, 0, -1};
  board.u = {1, 0, 0};
  board.half_u = board.half_v = 1.0;
  board.material = board.inner_material = mat;
  board.casts_shadow = false;
  scene.prims.push_back(board);
  scene.sun.direction = Vec3(-0.3, 0.0, -1.0).normalized();
  const Pose T_cam_scene = Pose::Identity();
  auto irradiance_at = [&](const Vec3& x) {
    const Eigen::Vector2d px = project_point(icd.camera, Eigen::Vector3d(x));
    RenderOptions o = test_support::plain_options(cv::Rect(static_cast<int>(px.x()) - 2, static_cast<int>(px.y()) - 2, 4, 4));
    o.arm.enabled = true;
    o.arm.T_cam_flange = icd.hand_eye.T_flange_cam.inverse();
    return cv::mean(render_irradiance(scene, icd.camera, rays(), T_cam_scene, o).e_per_s)[0];
  };
  const Eigen::Vector3d flange = (icd.hand_eye.T_flange_cam.inverse() * Eigen::Vector3d::Zero());
  ASSERT_NEAR(flange.z(), 0.27, 1e-9) << "test set-up: the ICD hand-eye changed";
  const double lit = irradiance_at({-0.09, 0.06, 0.5});
  const double wrist = irradiance_at({0.09, 0.06, 0.5});
  EXPECT_GT(lit, 0.0);
  EXPECT_LT(wrist, 0.2 * lit) << "no wrist shadow where the wrist is";
  // arm_occluder_prims: the housing box around the camera, the link from the flange.
  RenderOptions o;
  o.arm.T_cam_flange = icd.hand_eye.T_flange_cam.inverse();
  const auto prims = arm_occluder_prims(o.arm, T_cam_scene.inverse());
  ASSERT_EQ(prims.size(), 2u);
  EXPECT_LT((prims[1].c - flange).norm(), 1e-12);
  EXPECT_LT((prims[1].n - Vec3(0, 0, -1)).norm(), 1e-12);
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
