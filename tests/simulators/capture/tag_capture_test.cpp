// Tag-board captures (os_lid, workbench): clutter and viewpoint tilt drawn from the seed and
// recorded in the truth with every tag's visibility, shadow and viewing angle; the prior's
// documented default; bad tag options rejected.
#include "algorithms/geometry/pose.hpp"
#include "protocol/capture/capture_format.hpp"
#include "simulators/capture/capture_writer.hpp"
#include "tests/simulators/render/sim_test_context.hpp"
#include "tests/test_support.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <set>

namespace sta::sim {
namespace {

namespace fs = std::filesystem;
using json = nlohmann::json;

CaptureRequest tag_request(const std::string& target, const std::string& viewpoint, uint64_t seed) {
  return quick_request(target, viewpoint, seed);
}

CaptureManifest write_tag_capture(const CaptureRequest& req, const std::string& name) { return write_small(req, "tag_capture_" + name); }

const json& layout_entry(const json& tags, int id) {
  for (const json& t : tags["list"])
    if (t["id"] == id && t["role"] == "layout") return t;
  throw std::runtime_error("no layout tag " + std::to_string(id));
}

TEST(TagCapture, NominalViewSeesEveryLayoutTagNearlyHeadOn) {
  for (const std::string target : {"os_lid", "workbench"})
    for (const std::string vp : {"far", "close"}) {
      const CaptureManifest m = write_tag_capture(tag_request(target, vp, 7), target + "_" + vp);
      const json& tags = m.truth["tags"];
      EXPECT_FALSE(tags["clutter"].get<bool>());
      EXPECT_FALSE(m.truth.contains("view_perturbation"));
      EXPECT_EQ(tags["layout_tags_in_view"], 4) << target << " " << vp;
      const TagBoardModel& board = target == "os_lid" ? test::icd().os_lid : test::icd().workbench;
      const Pose T = pose_from_json(m.truth["T_cam_target"], "truth");
      const Eigen::Vector3d eye = T.inverse().translation();
      for (const TagMarker& tm : board.tags) {
        const json& t = layout_entry(tags, tm.id);
        // The camera sits 5 cm off the tool axis, the workbench tags up to 9.4 cm off the origin:
        // at the 0.37 m close distance up to about 20 deg off the normal.
        const double angle = t["viewing_angle_deg"].get<double>();
        EXPECT_LT(angle, 22.0) << target << " " << vp << " tag " << tm.id;
        EXPECT_NEAR(angle, rad2deg(std::acos((eye - tm.center_m).normalized().z())), 1e-9);
        EXPECT_EQ(t["unoccluded_corners"], 4);
        EXPECT_DOUBLE_EQ(t["visible_fraction"].get<double>(), 1.0);
        // Corners: the projection of the truth pose.
        EXPECT_EQ(t["corners_px"].size(), 4u);
      }
      EXPECT_DOUBLE_EQ(m.truth["prior_sigma"]["translation_m"].get<double>(), 0.020);
      EXPECT_DOUBLE_EQ(m.truth["prior_sigma"]["rotation_deg"].get<double>(), 3.0);
      EXPECT_NE(m.truth["prior_sigma"]["source"].get<std::string>().find("tag_board_prior_error"), std::string::npos);
    }
}

TEST(TagCapture, TiltedViewsAreSteepAndRecorded) {
  double steepest = 0;
  for (uint64_t seed = 1; seed <= 6; ++seed) {
    CaptureRequest req = tag_request("workbench", "close", seed);
    req.tilt_max_deg = 60;
    const CaptureManifest m = write_tag_capture(req, "tilt" + std::to_string(seed));
    const json& p = m.truth["view_perturbation"];
    const double tilt = p["tilt_deg"].get<double>();
    EXPECT_LE(tilt, 60.0);
    EXPECT_LE(std::abs(p["roll_deg"].get<double>()), 30.0);
    // Every tag is seen at about the tilt (the camera orbits the board origin; it sits 5 cm off
    // the tool axis, and the workbench tags up to 9.4 cm off the origin: up to about 20 deg apart).
    for (const json& t : m.truth["tags"]["list"]) {
      EXPECT_NEAR(t["viewing_angle_deg"].get<double>(), tilt, 25.0) << "seed " << seed;
      steepest = std::max(steepest, t["viewing_angle_deg"].get<double>());
    }
    // The same seed untilted differs only by the view: prior sigma, arm and sun alike.
    const CaptureManifest flat = write_tag_capture(tag_request("workbench", "close", seed), "untilt" + std::to_string(seed));
    EXPECT_EQ(flat.truth["sun_azimuth_deg"], m.truth["sun_azimuth_deg"]);
    const Pose a = pose_from_json(m.truth["T_cam_target"], "a"), b = pose_from_json(flat.truth["T_cam_target"], "b");
    EXPECT_NEAR(rad2deg(std::acos(std::clamp(a.linear().col(2).dot(b.linear().col(2)), -1.0, 1.0))), tilt, 0.5);
  }
  EXPECT_GT(steepest, 40.0);
}

TEST(TagCapture, TiltMinimumKeepsTheViewSteep) {
  for (uint64_t seed = 1; seed <= 4; ++seed) {
    CaptureRequest req = tag_request("os_lid", "far", seed);
    req.tilt_max_deg = 70;
    req.tilt_min_deg = 50;
    const CaptureManifest m = write_tag_capture(req, "tiltmin" + std::to_string(seed));
    const json& p = m.truth["view_perturbation"];
    EXPECT_GE(p["tilt_deg"].get<double>(), 50.0) << "seed " << seed;
    EXPECT_LE(p["tilt_deg"].get<double>(), 70.0) << "seed " << seed;
    EXPECT_EQ(p["tilt_min_deg"].get<double>(), 50.0);
  }
}

TEST(TagCapture, ClutterIsRecordedAndHidesOrShadowsTags) {
  int partly_hidden = 0, shadowed = 0, strays = 0;
  std::set<std::string> roles;
  for (uint64_t seed = 1; seed <= 8; ++seed) {
    CaptureRequest req = tag_request("os_lid", "close", seed);
    req.clutter = true;
    req.sun_azimuth_deg = 20;
    req.sun_elevation_deg = 35;
    const CaptureManifest m = write_tag_capture(req, "clutter" + std::to_string(seed));
    const json& tags = m.truth["tags"];
    EXPECT_TRUE(tags["clutter"].get<bool>());
    for (const json& t : tags["list"]) {
      roles.insert(t["role"].get<std::string>());
      const double vis = t["visible_fraction"].get<double>(), sh = t["shadowed_fraction"].get<double>();
      EXPECT_TRUE(vis >= 0 && vis <= 1 && sh >= 0 && sh <= 1);
      if (t["role"] != "layout") {
        ++strays;
        continue;
      }
      partly_hidden += vis < 1.0;
      shadowed += sh > 0.0;
    }
    for (const json& o : tags["occluders"]) EXPECT_EQ(o["visible"].get<bool>(), o["kind"] != "cable");
  }
  std::printf("8 cluttered os_lid captures: %d layout tags partly hidden, %d partly shadowed, %d strays\n", partly_hidden,
              shadowed, strays);
  EXPECT_GT(partly_hidden, 0);
  EXPECT_GT(shadowed, 0);
  EXPECT_GT(strays, 0);
  EXPECT_TRUE(roles.count("layout"));
}

TEST(TagCapture, TagOptionsAreRejectedElsewhereAndOutOfRange) {
  CaptureRequest bc = tag_request("bit_carousel", "far", 1);
  bc.clutter = true;
  expect_rejected(small_context(), bc, "tag boards (os_lid, workbench) only", "clutter_bc");
  CaptureRequest steep = tag_request("os_lid", "far", 1);
  steep.tilt_max_deg = 80;
  expect_rejected(small_context(), steep, "--tilt-max-deg must be in [0, 75]", "tilt80");
  steep.tilt_max_deg = -1;
  expect_rejected(small_context(), steep, "--tilt-max-deg must be in [0, 75]", "tiltneg");
  steep.tilt_max_deg = 40;
  steep.tilt_min_deg = 50;
  expect_rejected(small_context(), steep, "--tilt-min-deg must be in [0, --tilt-max-deg]", "tiltmin");
  CaptureRequest pose = tag_request("os_lid", "", 1);
  pose.T_cam_target = make_pose(Eigen::Matrix3d::Identity(), {0, 0, 0.4});
  pose.tilt_max_deg = 10;
  expect_rejected(small_context(), pose, "not an explicit --pose", "tiltpose");
}

}  // namespace
}  // namespace sta::sim
