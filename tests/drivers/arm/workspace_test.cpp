// Workspace limits: the check names the limit it hits, the YAML loader names bad keys, and
// the shipped limits admit every ICD viewpoint of targets placed where the bench puts them.
#include "algorithms/geometry/pose.hpp"
#include "algorithms/geometry/viewpoint.hpp"
#include "drivers/arm/arm_config.hpp"
#include "tests/test_support.hpp"

#include <gtest/gtest.h>

namespace sta {
namespace {

const std::string kWorkspaceFile = std::string(STA_SOURCE_DIR) + "/config/arm/workspace.yaml";

Pose pointing_ahead(const Eigen::Vector3d& t) {
  Eigen::Matrix3d R;
  R << 0, 0, 1, -1, 0, 0, 0, -1, 0;
  return make_pose(R, t);
}

TEST(Workspace, InsideTheLimitsIsAccepted) {
  WorkspaceLimits w;
  EXPECT_EQ(workspace_violation(w, pointing_ahead({0.5, 0.0, 0.2})), "");
}

TEST(Workspace, EachBoxFaceIsNamedWhenViolated) {
  WorkspaceLimits w;
  w.min_m = {-0.5, -0.6, -0.7};
  w.max_m = {1.1, 1.2, 1.3};
  const std::string above_x = workspace_violation(w, pointing_ahead({1.2, 0, 0}));
  EXPECT_NE(above_x.find("max_m.x = 1.1000"), std::string::npos) << above_x;
  EXPECT_NE(above_x.find("flange x = 1.2000"), std::string::npos) << above_x;
  EXPECT_NE(workspace_violation(w, pointing_ahead({0, -0.61, 0})).find("min_m.y"), std::string::npos);
  EXPECT_NE(workspace_violation(w, pointing_ahead({0, 0, 1.31})).find("max_m.z"), std::string::npos);
  EXPECT_NE(workspace_violation(w, pointing_ahead({0, 0, -0.71})).find("min_m.z"), std::string::npos);
}

TEST(Workspace, TiltBeyondTheConeIsNamed) {
  WorkspaceLimits w;
  w.approach_axis_base = {1, 0, 0};
  w.max_tilt_deg = 30;
  Pose T = pointing_ahead({0.5, 0, 0});
  EXPECT_EQ(workspace_violation(w, T), "");
  T.linear() = rot_y(deg2rad(-45)) * T.linear();
  const std::string why = workspace_violation(w, T);
  EXPECT_NE(why.find("max_tilt_deg = 30.00"), std::string::npos) << why;
  EXPECT_NE(why.find("45.00 deg"), std::string::npos) << why;
}

TEST(Workspace, BrokenRotationOrNonFinitePoseIsRefused) {
  WorkspaceLimits w;
  Pose T = pointing_ahead({0.5, 0, 0});
  T.linear()(0, 0) = 0.5;
  EXPECT_NE(workspace_violation(w, T).find("orthonormal"), std::string::npos);
  Pose N = pointing_ahead({std::nan(""), 0, 0});
  EXPECT_NE(workspace_violation(w, N).find("non-finite"), std::string::npos);
}

TEST(WorkspaceConfig, ShippedFileLoads) {
  const WorkspaceLimits w = load_workspace_limits(kWorkspaceFile);
  EXPECT_DOUBLE_EQ(w.max_m.x(), 1.40);
  EXPECT_DOUBLE_EQ(w.max_tilt_deg, 120.0);
  EXPECT_DOUBLE_EQ(w.max_speed_m_s, 0.25);
}

std::string parse_error(const std::string& yaml) {
  try {
    (void)parse_workspace_limits(YamlNode::load_string(yaml, "arm.yaml"));
  } catch (const ConfigError& e) {
    return e.what();
  }
  return "";
}

TEST(WorkspaceConfig, BadKeysAreNamed) {
  const std::string ok_rest = "approach_axis_base: [1,0,0]\nmax_tilt_deg: 90\nmax_speed_m_s: 0.2\n";
  EXPECT_EQ(parse_error("min_m: [0,0,0]\nmax_m: [1,1,1]\n" + ok_rest), "");
  EXPECT_NE(parse_error("max_m: [1,1,1]\n" + ok_rest).find("arm.yaml: min_m: missing required key"), std::string::npos);
  EXPECT_NE(parse_error("min_m: [0,0]\nmax_m: [1,1,1]\n" + ok_rest).find("min_m: expected a list of 3 numbers"),
            std::string::npos);
  EXPECT_NE(parse_error("min_m: [0,2,0]\nmax_m: [1,1,1]\n" + ok_rest).find("max_m: the y limit must be above"),
            std::string::npos);
  EXPECT_NE(parse_error("min_m: [0,0,0]\nmax_m: [1,1,1]\napproach_axis_base: [0,0,0]\nmax_tilt_deg: 90\nmax_speed_m_s: 0.2\n")
                .find("approach_axis_base: expected a non-zero direction"),
            std::string::npos);
  EXPECT_NE(parse_error("min_m: [0,0,0]\nmax_m: [1,1,1]\napproach_axis_base: [1,0,0]\nmax_tilt_deg: 200\nmax_speed_m_s: 0.2\n")
                .find("max_tilt_deg: expected an angle"),
            std::string::npos);
  EXPECT_NE(parse_error("min_m: [0,0,0]\nmax_m: [1,1,1]\n" + ok_rest + "max_sped: 3\n").find("max_sped: unknown key"),
            std::string::npos);
  // Embedded in a larger configuration, the key path is the full one.
  try {
    (void)parse_workspace_limits(YamlNode::load_string("arm:\n  workspace:\n    min_m: [0,0,0]\n", "egsed.yaml")["arm"]["workspace"]);
    FAIL();
  } catch (const ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find("egsed.yaml: arm.workspace.max_m: missing required key"), std::string::npos) << e.what();
  }
}

// A vertical target face at x_m ahead of the base, facing the arm (target z = -base x,
// target y = base z), as the daemon's default world places the bench targets.
Pose T_base_target_facing_arm(double x_m, double y_m, double z_m) {
  Eigen::Matrix3d R;
  R.col(0) = Eigen::Vector3d(0, -1, 0);
  R.col(1) = Eigen::Vector3d(0, 0, 1);
  R.col(2) = Eigen::Vector3d(-1, 0, 0);
  return make_pose(R, Eigen::Vector3d(x_m, y_m, z_m));
}

// Calls f(T_base_flange, what) for every ICD viewpoint of targets placed on a grid ahead of
// the arm, where the bench puts them; returns how many.
template <class F>
int for_each_bench_viewpoint(F&& f) {
  const Icd& icd = test::icd();
  int n = 0;
  for (const double x : {0.6, 0.9, 1.2})
    for (const double y : {-0.3, 0.0, 0.3})
      for (const double z : {0.0, 0.3}) {
        const Pose T_base_target = T_base_target_facing_arm(x, y, z);
        for (const auto& [target, tv] : icd.viewpoints.targets)
          for (const auto& [name, vp] : tv.named) {
            const auto slot = target == "os_container" ? std::optional<int>(0) : std::nullopt;
            f(T_base_target * viewpoint_T_target_flange(icd, target, name, slot),
              target + "/" + name + " with the target at (" + std::to_string(x) + ", " + std::to_string(y) + ", " +
                  std::to_string(z) + ")");
            ++n;
          }
      }
  return n;
}

TEST(WorkspaceConfig, ShippedLimitsAdmitEveryIcdViewpointOfTheBenchTargets) {
  const WorkspaceLimits w = load_workspace_limits(kWorkspaceFile);
  const int checked =
      for_each_bench_viewpoint([&](const Pose& T, const std::string& what) { EXPECT_EQ(workspace_violation(w, T), "") << what; });
  EXPECT_GT(checked, 100);
}

TEST(WorkspaceConfig, ShippedLimitsAdmitTheRgaViewsOnTheTerrainAhead) {
  // The RGA lies on the terrain below the base; the camera looks down at it from
  // camera_distance_m, the views rotated about the tube axis (base x here).
  const WorkspaceLimits w = load_workspace_limits(kWorkspaceFile);
  const Icd& icd = test::icd();
  const auto& rga = icd.viewpoints.targets.at("rga");
  for (const double x : {0.4, 0.8})
    for (const double view_deg : rga.views_deg) {
      const Eigen::Vector3d tube(x, 0.0, -0.4);
      const Eigen::Vector3d up = rot_x(deg2rad(view_deg)) * Eigen::Vector3d::UnitZ();
      Eigen::Matrix3d R_base_cam;
      R_base_cam.col(2) = -up;
      R_base_cam.col(0) = Eigen::Vector3d::UnitX();
      R_base_cam.col(1) = R_base_cam.col(2).cross(R_base_cam.col(0));
      const Pose T_base_cam = make_pose(R_base_cam, tube + rga.camera_distance_m * up);
      const Pose T_base_flange = T_base_cam * icd.hand_eye.T_flange_cam.inverse();
      EXPECT_EQ(workspace_violation(w, T_base_flange), "") << "rga view " << view_deg << " deg at x = " << x;
    }
}

// ---- keep-out zones ---------------------------------------------------------------------

KeepOutZone box_zone(const std::string& name, const Eigen::Vector3d& lo, const Eigen::Vector3d& hi) {
  KeepOutZone z;
  z.name = name;
  z.shape = KeepOutZone::Shape::box;
  z.min_m = lo;
  z.max_m = hi;
  return z;
}

KeepOutZone cylinder_zone(const std::string& name, const Eigen::Vector2d& c, double r, double z0, double z1) {
  KeepOutZone z;
  z.name = name;
  z.shape = KeepOutZone::Shape::cylinder;
  z.center_xy_m = c;
  z.radius_m = r;
  z.z_min_m = z0;
  z.z_max_m = z1;
  return z;
}

TEST(KeepOut, ASegmentThroughABoxEntersItAtItsFace) {
  const KeepOutZone box = box_zone("post", {0.3, 0.1, 0.2}, {0.5, 0.2, 0.4});
  const auto t = segment_enters(box, {0.4, 0.0, 0.3}, {0.4, 0.3, 0.3});
  ASSERT_TRUE(t.has_value());
  EXPECT_NEAR(*t, 1.0 / 3.0, 1e-12);  // y = 0.1 of 0 -> 0.3
  EXPECT_FALSE(segment_enters(box, {0.4, 0.0, 0.5}, {0.4, 0.3, 0.5}));  // passes above
  EXPECT_FALSE(segment_enters(box, {0.4, 0.0, 0.3}, {0.4, 0.09, 0.3}));  // stops short
  EXPECT_TRUE(segment_enters(box, {0.4, 0.15, 0.3}, {0.4, 0.15, 0.3}));  // a point inside
  // Diagonal past a corner: clear although both ends' boxes overlap the zone's extent.
  EXPECT_FALSE(segment_enters(box, {0.25, 0.0, 0.3}, {0.35, 0.05, 0.3}));
}

TEST(KeepOut, ASegmentPastACylinderIsClearAndThroughItIsNot) {
  const KeepOutZone mast = cylinder_zone("mast", {0.6, 0.0}, 0.05, 0.0, 0.5);
  const auto t = segment_enters(mast, {0.4, 0.0, 0.3}, {0.8, 0.0, 0.3});
  ASSERT_TRUE(t.has_value());
  EXPECT_NEAR(*t, 0.375, 1e-12);  // x = 0.55 of 0.4 -> 0.8
  EXPECT_FALSE(segment_enters(mast, {0.4, 0.06, 0.3}, {0.8, 0.06, 0.3}));  // beside it
  EXPECT_FALSE(segment_enters(mast, {0.4, 0.0, 0.6}, {0.8, 0.0, 0.6}));    // above it
  // Down through the top: enters at z = 0.5, a quarter of the way from 0.6 to 0.2.
  const auto down = segment_enters(mast, {0.6, 0.0, 0.6}, {0.6, 0.0, 0.2});
  ASSERT_TRUE(down.has_value());
  EXPECT_NEAR(*down, 0.25, 1e-12);
}

TEST(KeepOut, PathViolationNamesTheZoneAndWhereThePathEntersIt) {
  WorkspaceLimits w;
  w.keep_out = {box_zone("lander_deck", {-1.0, -1.0, -1.0}, {0.0, 1.0, 0.0}), box_zone("post", {0.3, 0.1, 0.2}, {0.5, 0.2, 0.4})};
  const std::string why = path_violation(w, {0.4, 0.0, 0.3}, pointing_ahead({0.4, 0.3, 0.3}));
  EXPECT_NE(why.find("keep-out zone 'post'"), std::string::npos) << why;
  EXPECT_NE(why.find("at [0.400, 0.100, 0.300] m (33 % of the way)"), std::string::npos) << why;
  // The same end pose by a waypoint above the post: each leg is clear.
  EXPECT_EQ(path_violation(w, {0.4, 0.0, 0.3}, pointing_ahead({0.4, 0.0, 0.5})), "");
  EXPECT_EQ(path_violation(w, {0.4, 0.0, 0.5}, pointing_ahead({0.4, 0.3, 0.5})), "");
  EXPECT_EQ(path_violation(w, {0.4, 0.3, 0.5}, pointing_ahead({0.4, 0.3, 0.3})), "");
  // The end pose's own limits come first.
  EXPECT_NE(path_violation(w, {0.4, 0.0, 0.3}, pointing_ahead({0.4, 0.0, 1.5})).find("max_m.z"), std::string::npos);
}

TEST(KeepOutConfig, ZonesLoadAndEveryBadKeyIsNamed) {
  const std::string base = "min_m: [-1,-1,-1]\nmax_m: [1,1,1]\napproach_axis_base: [1,0,0]\nmax_tilt_deg: 90\nmax_speed_m_s: 0.2\n";
  const auto w = parse_workspace_limits(YamlNode::load_string(
      base + "keep_out:\n  - {name: deck, box: {min_m: [-1,-1,-1], max_m: [0,1,0]}}\n"
             "  - {name: mast, cylinder: {center_xy_m: [0.6, 0], radius_m: 0.05, z_min_m: 0, z_max_m: 0.5}}\n",
      "arm.yaml"));
  ASSERT_EQ(w.keep_out.size(), 2u);
  EXPECT_EQ(w.keep_out[1].name, "mast");
  EXPECT_EQ(w.keep_out[1].shape, KeepOutZone::Shape::cylinder);
  EXPECT_DOUBLE_EQ(w.keep_out[1].radius_m, 0.05);
  const std::vector<std::pair<std::string, std::string>> bad = {
      {"keep_out: {name: x}\n", "keep_out: expected a list of zones"},
      {"keep_out:\n  - {box: {min_m: [0,0,0], max_m: [1,1,1]}}\n", "keep_out[0].name: missing required key"},
      {"keep_out:\n  - {name: x}\n", "keep_out[0]: expected exactly one of box or cylinder"},
      {"keep_out:\n  - {name: x, box: {min_m: [0,0,0], max_m: [1,0,1]}}\n", "keep_out[0].box.max_m: the y limit must be above"},
      {"keep_out:\n  - {name: x, cylinder: {center_xy_m: [0,0], radius_m: 0, z_min_m: 0, z_max_m: 1}}\n",
       "keep_out[0].cylinder.radius_m"},
      {"keep_out:\n  - {name: x, cylinder: {center_xy_m: [0,0], radius_m: 1, z_min_m: 1, z_max_m: 0}}\n",
       "keep_out[0].cylinder.z_max_m: z_max_m must be above"},
      {"keep_out:\n  - {name: x, cylinder: {center_xy_m: [0,0,0], radius_m: 1, z_min_m: 0, z_max_m: 1}}\n",
       "keep_out[0].cylinder.center_xy_m: expected a list of 2 numbers"},
      {"keep_out:\n  - {name: x, box: {min_m: [0,0,0], max_m: [1,1,1]}, colour: red}\n", "keep_out[0].colour: unknown key"},
      {"keep_out:\n  - {name: x, box: {min_m: [0,0,0], max_m: [1,1,1]}}\n  - {name: x, box: {min_m: [0,0,0], max_m: [1,1,1]}}\n",
       "keep_out[1].name: 'x' names two zones"},
  };
  for (const auto& [yaml, want] : bad) {
    const std::string got = parse_error(base + yaml);
    EXPECT_NE(got.find(want), std::string::npos) << yaml << " -> " << got;
  }
}

TEST(KeepOutConfig, ShippedZonesLeaveTheIcdViewpointsAndHomeClear) {
  const WorkspaceLimits w = load_workspace_limits(kWorkspaceFile);
  ASSERT_FALSE(w.keep_out.empty());
  const Eigen::Vector3d home(0.4, 0.0, 0.3);  // the simulator's and the servers' home
  for (const auto& zone : w.keep_out) EXPECT_FALSE(segment_enters(zone, home, home)) << zone.name;
  // The views themselves are clear; the path to one is the server's to check from where the
  // arm is (a view of a near target from far back may need a waypoint).
  for_each_bench_viewpoint([&](const Pose& T, const std::string& what) {
    EXPECT_EQ(path_violation(w, T.translation(), T), "") << what;
  });
}

}  // namespace
}  // namespace sta
