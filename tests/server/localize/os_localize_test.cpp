// The OS container through localize_capture and sta-localize: the options and the view the
// dispatch builds from the ICD and the manifest, the check that a prior can be an OS view,
// and the sta-localize contract on OS captures (exit 0 ok / 1 failed or alarm / 2 unreadable,
// the overlay, the diagnostics the daemon and sta-eval read).
#include "algorithms/geometry/pose.hpp"
#include "algorithms/geometry/viewpoint.hpp"
#include "protocol/capture/capture_format.hpp"
#include "server/localize/localize_capture.hpp"
#include "tests/server/localize/sta_cli.hpp"
#include "tests/test_support.hpp"

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include <cmath>
#include <cstdio>
#include <functional>
#include <utility>
#include <vector>

namespace sta {
namespace {

namespace fs = std::filesystem;
using json = nlohmann::json;

using test::read_json;
using test::run;

// ---- in process: options, view, prior check ------------------------------------------

TEST(OsLocalizeOptions, PriorBoundIsTheIcdFarPriorError) {
  const auto o = localize_options_from_icd(test::icd());
  const auto& pe = test::icd().viewpoints.targets.at("os_container").prior_error.at("far");
  EXPECT_DOUBLE_EQ(o.os_container.prior_bound.translation_m, pe.translation_m);
  EXPECT_NEAR(rad2deg(o.os_container.prior_bound.rotation_rad), pe.rotation_deg, 1e-12);
  EXPECT_DOUBLE_EQ(pe.translation_m, 0.150);  // the published robustness: 15 cm, 15 deg
  EXPECT_DOUBLE_EQ(pe.rotation_deg, 15.0);
}

TEST(OsLocalizeOptions, ViewContextFromTheManifestAndTheHandEye) {
  Capture c;
  c.manifest.target = "os_container";
  c.manifest.slot = 17;
  c.manifest.occupied_slots = std::vector<int>{1, 2, 29};
  const auto v = os_view_context(c, test::icd());
  ASSERT_TRUE(v.served_slot);
  EXPECT_EQ(*v.served_slot, 17);
  ASSERT_TRUE(v.occupied);
  EXPECT_EQ(*v.occupied, (std::vector<int>{1, 2, 29}));
  ASSERT_TRUE(v.held_tube);
  // hand_eye.yaml: the tube from the flange to flange z 0.20, the camera at flange
  // (0, -0.05, -0.27): in the camera frame from z 0.27 to 0.47 at y +0.05.
  EXPECT_NEAR(v.held_tube->from_cam.z(), 0.27, 1e-9);
  EXPECT_NEAR(v.held_tube->to_cam.z(), 0.47, 1e-9);
  EXPECT_NEAR(v.held_tube->to_cam.y(), 0.05, 1e-9);
  EXPECT_NEAR(v.held_tube->radius_m, 0.0075, 1e-12);
  // Unknown occupancy stays unknown.
  c.manifest.occupied_slots.reset();
  EXPECT_FALSE(os_view_context(c, test::icd()).occupied);
}

os_container::PriorBound icd_bound() { return localize_options_from_icd(test::icd()).os_container.prior_bound; }

TEST(OsPriorProblem, EveryNominalViewpointAndSlotIsAnOsView) {
  const Icd& icd = test::icd();
  for (const std::string vp : {"far", "intermediate", "close"})
    for (int slot = 0; slot < icd.os_container.slot_count(); ++slot) {
      const Pose T = viewpoint_T_cam_target(icd, "os_container", vp, slot);
      EXPECT_EQ(os_prior_problem(icd, icd.camera, T, icd_bound()), "") << vp << " slot " << slot;
      // Off by the bound in position and rotation, still an OS view.
      const Pose off = make_pose(Eigen::AngleAxisd(deg2rad(15), Eigen::Vector3d(1, 1, 0).normalized()).toRotationMatrix() * T.linear(),
                                 T.translation() + Eigen::Vector3d(0.15, 0, 0));
      EXPECT_EQ(os_prior_problem(icd, icd.camera, off, icd_bound()), "") << vp << " slot " << slot << " off by the bound";
    }
}

TEST(OsPriorProblem, NamesWhyAPriorIsNotAnOsView) {
  const Icd& icd = test::icd();
  const Pose far = viewpoint_T_cam_target(icd, "os_container", "far", 12);
  auto problem = [&](const Pose& T) { return os_prior_problem(icd, icd.camera, T, icd_bound()); };
  // Behind the camera.
  EXPECT_NE(problem(make_pose(far.linear(), Eigen::Vector3d(0, 0, -0.9))).find("behind the camera"), std::string::npos);
  // The face turned away (the camera would see its back).
  const Pose turned = make_pose(Eigen::AngleAxisd(M_PI, Eigen::Vector3d::UnitY()).toRotationMatrix() * far.linear(), far.translation());
  EXPECT_NE(problem(turned).find("away from the camera"), std::string::npos) << problem(turned);
  // Edge-on: 70 deg is beyond what any viewpoint with its error shows.
  const Pose edge = make_pose(Eigen::AngleAxisd(deg2rad(70), Eigen::Vector3d::UnitX()).toRotationMatrix() * far.linear(), far.translation());
  EXPECT_NE(problem(edge).find("away from the camera"), std::string::npos) << problem(edge);
  // Far beyond every viewpoint's distance (3 m), and nearer than any (0.1 m).
  EXPECT_NE(problem(make_pose(far.linear(), Eigen::Vector3d(0, 0, 3.0))).find("m from the camera"), std::string::npos);
  EXPECT_NE(problem(make_pose(far.linear(), Eigen::Vector3d(0, 0, 0.1))).find("m from the camera"), std::string::npos);
  // Out of the frame: 1.5 m to the side at the far distance.
  const Pose side = make_pose(far.linear(), far.translation() + Eigen::Vector3d(1.5, 0, 0));
  EXPECT_NE(problem(side).find("out of the"), std::string::npos) << problem(side);
  // Every sentence says what is wrong as a whole.
  EXPECT_NE(problem(side).find("not an OS container view"), std::string::npos);
}

TEST(OsLocalizeDispatch, OsContainerHasALocalizerAndTheOthersNot) {
  EXPECT_TRUE(has_localizer("bit_carousel"));
  EXPECT_TRUE(has_localizer("os_container"));
  EXPECT_FALSE(has_localizer("rga"));
}

// ---- sta-localize on rendered OS captures ---------------------------------------------

const fs::path& os_far() {
  static const fs::path dir = test::sim_os_capture("os_localize_far_seed3", "far", 3);
  return dir;
}

fs::path os_copy(const std::string& name, const std::function<void(json&, const fs::path&)>& edit) {
  return test::edited_copy_of(os_far(), "os_localize_" + name, edit);
}

TEST(StaLocalizeOs, FarCaptureIsLocalizedWithItsDiagnosticsAndOverlay) {
  ASSERT_TRUE(fs::exists(os_far() / "capture.json")) << "sta-sim did not produce an OS capture";
  const fs::path d = os_copy("e2e", [](json&, const fs::path&) {});
  const auto r = run("localize " + d.string() + " --overlay " + (d / "overlay.png").string());
  ASSERT_EQ(r.rc, 0) << r.out;
  const json res = read_json(d / "result.json");
  EXPECT_EQ(res["target"], "os_container");
  EXPECT_EQ(res["status"], "ok");
  ASSERT_TRUE(res.contains("T_cam_target"));
  ASSERT_TRUE(res.contains("covariance_6x6"));
  const auto e = pose_error(pose_from_json(res["T_cam_target"], "T_cam_target"), test::truth_pose(d));
  std::printf("OS far error %.5f mm %.5f deg\n", e.translation_m.norm() * 1000, rad2deg(e.rotation_rad.norm()));
  // Regression guard: this seeded capture measured 0.0062 mm (nearly all depth) / 0.0078 deg
  // with 30 slots matched (same figure every run; 0.00094 mm / 0.0079 deg with 24 slots before
  // the guided slot search: noise-level depth either way); the bounds are 2.5x that, so a
  // threefold loss fails. (The published far means, Table 2: 6.5 mm / 4.9 deg.)
  EXPECT_LT(e.translation_m.norm() * 1000, 0.0155) << e.translation_m.transpose();
  EXPECT_LT(rad2deg(e.rotation_rad.norm()), 0.020) << e.rotation_rad.transpose();
  const json& dg = res["diagnostics"];
  for (const char* k : {"features_detected", "slot_centres_measured", "inliers", "matched_slots", "unexplained_slots", "hypotheses",
                        "runner_up_cost_ratio", "reprojection_rms_px", "chi2_per_dof", "crb_sigma_rotvec_rad_t_m", "stages", "time_ms"})
    EXPECT_TRUE(dg.contains(k)) << k << " missing from " << dg.dump();
  EXPECT_GE(dg["inliers"].get<int>(), 6);
  EXPECT_EQ(dg["matched_slots"].size(), dg["inliers"].get<size_t>());
  EXPECT_GT(dg["runner_up_cost_ratio"].get<double>(), 1.0);
  // The sigma / CRB ratio the daemon publishes reads the CRB the dispatch wrote.
  const auto ratio = worst_sigma_over_crb(parse_result(res, "result.json"));
  ASSERT_TRUE(ratio);
  EXPECT_TRUE(std::isfinite(*ratio) && *ratio >= 0.99) << *ratio;
  // The overlay: the held tube's outline (magenta) and the reprojected model (red) drawn on it.
  const cv::Mat ov = cv::imread((d / "overlay.png").string(), cv::IMREAD_COLOR);
  ASSERT_FALSE(ov.empty());
  EXPECT_EQ(ov.cols, 2448);
  cv::Mat magenta, red;
  cv::inRange(ov, cv::Scalar(250, 0, 250), cv::Scalar(255, 5, 255), magenta);
  cv::inRange(ov, cv::Scalar(0, 0, 250), cv::Scalar(5, 5, 255), red);
  EXPECT_GT(cv::countNonZero(magenta), 200);
  EXPECT_GT(cv::countNonZero(red), 200);
}

TEST(StaLocalizeOs, WithoutSlotOrWithSlotOutOfRangeIsExit2AndWritesNothing) {
  ASSERT_TRUE(fs::exists(os_far() / "capture.json"));
  for (const auto& [name, edit] : std::vector<std::pair<std::string, std::function<void(json&, const fs::path&)>>>{
           {"no_slot", [](json& m, const fs::path&) { m.erase("slot"); }},
           {"slot_30", [](json& m, const fs::path&) { m["slot"] = 30; }},
           {"slot_negative", [](json& m, const fs::path&) { m["slot"] = -1; }},
           {"occupied_out_of_range", [](json& m, const fs::path&) { m["occupied_slots"] = {3, 31}; }}}) {
    const fs::path d = os_copy(name, edit);
    const auto r = run("localize " + d.string());
    EXPECT_EQ(r.rc, 2) << name << ": " << r.out;
    EXPECT_NE(r.out.find("slot"), std::string::npos) << name << ": " << r.out;
    EXPECT_FALSE(fs::exists(d / "result.json")) << name;
  }
}

// A prior that cannot be an OS view: failed with the reason, exit 1, no pose.
TEST(StaLocalizeOs, PriorThatIsNotAnOsViewFails) {
  ASSERT_TRUE(fs::exists(os_far() / "capture.json"));
  const fs::path d = os_copy("prior_3m", [](json& m, const fs::path&) { m["prior"]["T_cam_target"][2][3] = 3.0; });
  const auto r = run("localize " + d.string());
  EXPECT_EQ(r.rc, 1) << r.out;
  const json res = read_json(d / "result.json");
  EXPECT_EQ(res["status"], "failed");
  EXPECT_NE(res["error"].get<std::string>().find("not an OS container view"), std::string::npos) << res.dump();
  EXPECT_FALSE(res.contains("T_cam_target"));
}

// A prior 40 cm off (beyond the 15 cm bound, the face still in the frame): never a wrong ok.
TEST(StaLocalizeOs, PriorFarOutsideTheBoundIsNeverAWrongOk) {
  ASSERT_TRUE(fs::exists(os_far() / "capture.json"));
  const fs::path d = os_copy("prior_40cm", [](json& m, const fs::path&) {
    m["prior"]["T_cam_target"][0][3] = m["prior"]["T_cam_target"][0][3].get<double>() + 0.40;
  });
  const auto r = run("localize " + d.string());
  ASSERT_NE(r.rc, 2) << r.out;
  const json res = read_json(d / "result.json");
  if (res["status"] == "ok") {
    const auto e = pose_error(pose_from_json(res["T_cam_target"], "T_cam_target"), test::truth_pose(d));
    EXPECT_LT(e.translation_m.norm(), 0.002) << "ok with a wrong pose: " << res.dump();
    EXPECT_LT(rad2deg(e.rotation_rad.norm()), 0.5) << "ok with a wrong pose: " << res.dump();
  } else {
    EXPECT_EQ(r.rc, 1);
    EXPECT_FALSE(res["error"].get<std::string>().empty());
  }
}

// A Bit Carousel image with an OS manifest (a plausible prior, the wrong face): not ok.
TEST(StaLocalizeOs, BitCarouselImageCalledOsContainerIsNotOk) {
  const fs::path bc = test::sim_far_capture("localize_sim_far_seed7");
  ASSERT_TRUE(fs::exists(bc / "capture.json"));
  const fs::path d = test::scratch_dir("os_localize_bc_image");
  test::copy_capture_edited(bc, d, [](json& m, const fs::path&) {
    m["target"] = "os_container";
    m["slot"] = 3;
  });
  const auto r = run("localize " + d.string());
  EXPECT_EQ(r.rc, 1) << r.out;
  const json res = read_json(d / "result.json");
  EXPECT_NE(res["status"], "ok") << res.dump();
  EXPECT_FALSE(res["error"].get<std::string>().empty());
}

TEST(StaLocalizeOs, LocalizerNeverReadsTruth) {
  ASSERT_TRUE(fs::exists(os_far() / "capture.json"));
  const fs::path a = os_copy("no_truth", [](json& m, const fs::path&) { m.erase("truth"); });
  const fs::path b = os_copy("wrong_truth", [](json& m, const fs::path&) {
    m["truth"]["T_cam_target"][0][3] = 5.0;
    m["truth"]["occupied_slots"] = json::array();
  });
  ASSERT_EQ(run("localize " + a.string()).rc, 0);
  ASSERT_EQ(run("localize " + b.string()).rc, 0);
  EXPECT_EQ(read_json(a / "result.json")["T_cam_target"], read_json(b / "result.json")["T_cam_target"]);
}

}  // namespace
}  // namespace sta
