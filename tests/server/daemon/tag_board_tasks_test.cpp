// The tag boards' daemon geometry (issue 14): the OS lid's grasp and pick-and-place plan, the
// workbench tube rest point's covariance in the base frame, and the shipped configurations
// that serve them (every pose they command inside the arm's workspace).
#include "server/daemon/tag_board_tasks.hpp"

#include "algorithms/geometry/pose.hpp"
#include "algorithms/geometry/viewpoint.hpp"
#include "drivers/arm/arm.hpp"
#include "protocol/icd/yaml_reader.hpp"
#include "server/daemon/config.hpp"
#include "tests/test_support.hpp"

#include <gtest/gtest.h>

#include <fstream>
#include <random>
#include <sstream>

namespace sta::daemon {
namespace {

namespace fs = std::filesystem;

Pose some_pose(double a, double b, double c, const Eigen::Vector3d& t) {
  return make_pose(rot_z(deg2rad(a)) * rot_y(deg2rad(b)) * rot_x(deg2rad(c)), t);
}

// The grasp puts the end effector on the target origin, facing it as the viewpoints do: the
// far viewpoint is the grasp backed off along the target z by its distance.
TEST(TagBoardTasks, GraspIsTheEndEffectorOnTheTargetOriginFacingIt) {
  const Icd& icd = test::icd();
  const Pose T_target_flange = grasp_T_target_flange(icd.hand_eye);
  const Pose T_target_tool = T_target_flange * icd.hand_eye.tools.at(kGraspTool).T_flange_tool;
  EXPECT_LT(T_target_tool.translation().norm(), 1e-12);
  EXPECT_NEAR(T_target_tool.linear().col(2).dot(Eigen::Vector3d::UnitZ()), -1.0, 1e-12);  // tool z into the face
  EXPECT_NEAR(T_target_tool.linear().col(0).dot(Eigen::Vector3d::UnitX()), 1.0, 1e-12);
  const Pose far = viewpoint_T_target_flange(icd, "os_lid", "far");
  EXPECT_LT((far.translation() - (T_target_flange.translation() + 0.30 * Eigen::Vector3d::UnitZ())).norm(), 1e-12);
  EXPECT_LT((far.linear() - T_target_flange.linear()).norm(), 1e-12);
}

// The held target keeps its grasp relation: at the place pose it lands exactly on the seat,
// and every hover pose is the grasp backed off along the target's own z.
TEST(TagBoardTasks, PickPlacePlanSetsTheHeldTargetOnTheSeat) {
  const Icd& icd = test::icd();
  const Pose T_base_lid = some_pose(6, 1, -2, {0.75, -0.25, 0.25});
  const Pose T_base_os = some_pose(-3, 2, 1, {0.80, 0.30, 0.30});
  const Pose T_os_seat = make_pose(rot_z(deg2rad(10)), {0.0, 0.0, 0.02});
  const auto p = plan_pick_place(icd.hand_eye, T_base_lid, T_base_os, T_os_seat, 0.1);
  const Pose T_flange_lid = p.grasp.inverse() * T_base_lid;  // how the lid is held
  const PoseError landed = pose_error(p.place * T_flange_lid, T_base_os * T_os_seat);
  EXPECT_LT(landed.translation_m.norm(), 1e-12);
  EXPECT_LT(landed.rotation_rad.norm(), 1e-12);
  Pose up = Pose::Identity();
  up.translation().z() = 0.1;
  EXPECT_LT((p.pre_grasp.matrix() - (T_base_lid * up * T_flange_lid.inverse()).matrix()).norm(), 1e-12);
  EXPECT_LT((p.over.matrix() - (p.T_base_target_seat * up * T_flange_lid.inverse()).matrix()).norm(), 1e-12);
  EXPECT_LT((p.lift.matrix() - p.pre_grasp.matrix()).norm(), 1e-15);
  EXPECT_THROW(plan_pick_place(icd.hand_eye, T_base_lid, T_base_os, T_os_seat, 0.0), std::invalid_argument);
}

// The tube rest point's covariance against a Monte Carlo of the pose error drawn from the
// 6x6 (rotation vector then translation, camera frame, applied on the left).
TEST(TagBoardTasks, TubeRestCovarianceMatchesMonteCarloOfThePoseCovariance) {
  const Pose T_base_cam = some_pose(20, -10, 95, {0.3, 0.1, 0.3});
  const Pose T_cam_target = some_pose(4, 170, -3, {0.02, -0.01, 0.45});
  const Eigen::Vector3d rest(0.0, 0.0, 0.010);
  Eigen::Matrix<double, 6, 1> sd;
  sd << 2e-4, 3e-4, 1e-4, 2e-5, 3e-5, 8e-5;
  Eigen::Matrix<double, 6, 6> A = Eigen::Matrix<double, 6, 6>::Identity();
  A(3, 0) = 0.4;  // a correlation between rotation and translation
  A(5, 1) = -0.3;
  const Eigen::Matrix<double, 6, 6> L = A * sd.asDiagonal();
  const Eigen::Matrix<double, 6, 6> cov = L * L.transpose();
  const PointInBase pt = target_point_in_base(T_base_cam, T_cam_target, cov, rest);
  EXPECT_LT((pt.p_base - T_base_cam * (T_cam_target * rest)).norm(), 1e-15);

  std::mt19937 rng(3);
  std::normal_distribution<double> n(0.0, 1.0);
  const int N = 40000;
  Eigen::Matrix3d mc = Eigen::Matrix3d::Zero();
  for (int i = 0; i < N; ++i) {
    Eigen::Matrix<double, 6, 1> z;
    for (int k = 0; k < 6; ++k) z(k) = n(rng);
    const Eigen::Matrix<double, 6, 1> d = L * z;
    Pose T = T_cam_target;
    T.linear() = pose_from_rotvec(d.head<3>(), Eigen::Vector3d::Zero()).linear() * T_cam_target.linear();
    T.translation() += d.tail<3>();
    const Eigen::Vector3d e = T_base_cam * (T * rest) - pt.p_base;
    mc += e * e.transpose() / N;
  }
  // 40000 draws: each entry within a few percent of the largest.
  EXPECT_LT((mc - pt.covariance_base).cwiseAbs().maxCoeff(), 0.03 * pt.covariance_base.diagonal().maxCoeff())
      << "analytic\n" << pt.covariance_base << "\nMonte Carlo\n" << mc;
}

DaemonConfig shipped(const std::string& file) { return load_daemon_config(fs::path(STA_SOURCE_DIR) / "config/server" / file); }

// The shipped tag-board configurations: one target each (the one the simulated camera renders),
// far and close placed from the teach point or the truth inside the workspace, and for the lid
// every pick-and-place pose (from the teach point or the truth) too.
TEST(TagBoardTasks, ShippedTagBoardConfigsReachEveryPoseTheyCommand) {
  const Icd& icd = test::icd();
  for (const auto& [file, target] : {std::pair{"sim-lid.yaml", "os_lid"}, std::pair{"sim-workbench.yaml", "workbench"}}) {
    SCOPED_TRACE(file);
    const auto c = shipped(file);
    ASSERT_EQ(c.taught_T_base_target.size(), 1u);
    ASSERT_TRUE(c.simulation.has_value());
    for (const Pose& T : {c.taught_T_base_target.at(target), c.simulation->world_T_base_target.at(target)}) {
      for (const char* vp : {"far", "close"})
        EXPECT_EQ(workspace_violation(c.arm.workspace, T * viewpoint_T_target_flange(icd, target, vp)), "") << vp;
      if (!c.placements.count(target)) continue;
      const PlacementConfig& pl = c.placements.at(target);
      const auto p = plan_pick_place(icd.hand_eye, T, pl.T_base_onto, pl.T_onto_target, pl.hover_m);
      for (const Pose* m : {&p.pre_grasp, &p.grasp, &p.over, &p.place}) EXPECT_EQ(workspace_violation(c.arm.workspace, *m), "");
    }
  }
  const auto lid = shipped("sim-lid.yaml");
  ASSERT_TRUE(lid.placements.count("os_lid"));
  EXPECT_EQ(lid.placements.at("os_lid").onto, "os_container");
  // The daemon's OS pose is the surveyed one: the world's, so placement errors are the lid's.
  EXPECT_LT((lid.placements.at("os_lid").T_base_onto.matrix() - lid.simulation->world_T_base_target.at("os_container").matrix())
                .norm(),
            1e-12);
}

// A placement's errors name the key.
TEST(TagBoardTasks, PlacementConfigErrorsNameTheKey) {
  std::ifstream in(fs::path(STA_SOURCE_DIR) / "config/server/sim-lid.yaml");
  std::stringstream ss;
  ss << in.rdbuf();
  const std::string base = ss.str();
  const auto error_of = [&](const std::string& from, const std::string& to) -> std::string {
    std::string text = base;
    const auto pos = text.find(from);
    EXPECT_NE(pos, std::string::npos) << from;
    if (pos == std::string::npos) return "";
    text.replace(pos, from.size(), to);
    // Beside the shipped file, so that its relative paths hold.
    const fs::path file = fs::path(STA_SOURCE_DIR) / "config/server" / ".test-placement.yaml";
    std::ofstream(file) << text;
    std::string what;
    try {
      load_daemon_config(file);
    } catch (const ConfigError& e) {
      what = e.what();
    }
    fs::remove(file);
    return what;
  };
  EXPECT_NE(error_of("onto: os_container", "onto: os_lid").find("placement.os_lid.onto"), std::string::npos);
  EXPECT_NE(error_of("onto: os_container", "onto: the_bench").find("placement.os_lid.onto"), std::string::npos);
  EXPECT_NE(error_of("hover_m: 0.10", "hover_m: -0.1").find("placement.os_lid.hover_m"), std::string::npos);
  EXPECT_NE(error_of("hover_m: 0.10", "hover_mm: 100").find("hover_mm"), std::string::npos);
  EXPECT_NE(error_of("  os_lid:\n    onto:", "  workbench:\n    onto:").find("placement.workbench"), std::string::npos);
}

}  // namespace
}  // namespace sta::daemon
