// The tag boards (os_lid, workbench) through localize_capture and sta-localize: the dispatch,
// the layout corners in the image, the tag diagnostics and the overlay, and the contract
// (exit 0 ok / 1 failed or alarm / 2 unreadable): a capture with no layout tag is `failed`
// with an error saying what was seen instead; another layout's tags are ignored and counted.
#include "algorithms/geometry/pose.hpp"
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
#include <set>
#include <stdexcept>

namespace sta {
namespace {

namespace fs = std::filesystem;
using json = nlohmann::json;

using test::read_json;
using test::run;

// ---- in process ---------------------------------------------------------------------

TEST(TagLocalizeDispatch, TagBoardsHaveALocalizerAndTheirLayout) {
  for (const std::string t : {"os_lid", "workbench"}) {
    EXPECT_TRUE(has_localizer(t)) << t;
    EXPECT_TRUE(is_tag_board(t)) << t;
    EXPECT_EQ(tag_board_model(test::icd(), t).name, t);
  }
  for (const std::string t : {"bit_carousel", "os_container", "rga"}) EXPECT_FALSE(is_tag_board(t)) << t;
  EXPECT_THROW(tag_board_model(test::icd(), "os_container"), std::invalid_argument);
}

TEST(TagLocalizeDispatch, LayoutCornersInTheImageAreTheTagsSquare) {
  // A pinhole camera (no distortion) facing the lid at 0.4 m: each tag's corners centre on
  // its centre's projection, its edges f * size / z long; behind the camera there are none.
  CameraModel cam = test::icd().camera;
  cam.k1 = cam.k2 = cam.k3 = cam.p1 = cam.p2 = 0.0;
  const Pose T = make_pose(Eigen::AngleAxisd(M_PI, Eigen::Vector3d::UnitX()).toRotationMatrix(), Eigen::Vector3d(0.01, -0.02, 0.4));
  for (const TagMarker& tag : test::icd().os_lid.tags) {
    const auto q = tag_corners_image(cam, tag, T);
    ASSERT_TRUE(q) << tag.id;
    const Eigen::Vector3d c = T * tag.center_m;
    const Eigen::Vector2d centre(cam.cx + cam.fx * c.x() / c.z(), cam.cy + cam.fy * c.y() / c.z());
    EXPECT_LT((0.25 * ((*q)[0] + (*q)[1] + (*q)[2] + (*q)[3]) - centre).norm(), 1e-9) << tag.id;
    for (size_t k = 0; k < 4; ++k) EXPECT_NEAR(((*q)[k] - (*q)[(k + 1) % 4]).norm(), cam.fx * tag.size_m / 0.4, 1e-6) << tag.id;
  }
  const Pose behind = make_pose(Eigen::Matrix3d::Identity(), Eigen::Vector3d(0, 0, -0.4));
  EXPECT_FALSE(tag_corners_image(cam, test::icd().os_lid.tags[0], behind));
}

// ---- sta-localize on rendered tag captures --------------------------------------------

using test::lid_close;

fs::path lid_copy(const std::string& name, const std::function<void(json&, const fs::path&)>& edit) {
  return test::edited_copy_of(lid_close(), "tag_localize_" + name, edit);
}

TEST(StaLocalizeTag, LidCloseIsLocalizedWithTagDiagnosticsAndOverlay) {
  ASSERT_TRUE(fs::exists(lid_close() / "capture.json")) << "sta-sim did not produce an os_lid capture";
  const fs::path d = lid_copy("e2e", [](json&, const fs::path&) {});
  const auto r = run("localize " + d.string() + " --overlay " + (d / "overlay.png").string());
  ASSERT_EQ(r.rc, 0) << r.out;
  const json res = read_json(d / "result.json");
  EXPECT_EQ(res["target"], "os_lid");
  EXPECT_EQ(res["status"], "ok");
  ASSERT_TRUE(res.contains("T_cam_target"));
  ASSERT_TRUE(res.contains("covariance_6x6"));
  const auto e = pose_error(pose_from_json(res["T_cam_target"], "T_cam_target"), test::truth_pose(d));
  std::printf("os_lid close error %.5f mm %.5f deg\n", e.translation_m.norm() * 1000, rad2deg(e.rotation_rad.norm()));
  // The goal at close (a mean over a dataset, here one capture): 0.1 mm, 0.05 deg.
  EXPECT_LT(e.translation_m.norm() * 1000, 0.1) << e.translation_m.transpose();
  EXPECT_LT(rad2deg(e.rotation_rad.norm()), 0.05) << e.rotation_rad.transpose();
  const json& dg = res["diagnostics"];
  for (const char* k : {"tags_detected", "tags_used", "used_tag_ids", "tags_ignored", "decimation", "expected_tag_px",
                        "ambiguity_cost_ratio", "tags", "stages", "time_ms", "reprojection_rms_px", "crb_sigma_rotvec_rad_t_m"})
    EXPECT_TRUE(dg.contains(k)) << k << " missing from " << dg.dump();
  EXPECT_EQ(dg["tags_used"], 4);
  EXPECT_EQ(dg["used_tag_ids"].get<std::set<int>>(), (std::set<int>{0, 1, 2, 3}));
  EXPECT_GE(dg["decimation"].get<int>(), 1);
  for (const char* k : {"unknown_id", "duplicate_id", "weak"}) EXPECT_EQ(dg["tags_ignored"][k], 0) << k;
  for (const char* k : {"load", "preprocess", "detect", "refine", "pose"}) EXPECT_TRUE(dg["time_ms"].contains(k)) << k;
  // Every used tag: four corners within a pixel of the truth's projection, a positive sigma each.
  const Pose truth = test::truth_pose(d);
  int used = 0;
  for (const json& t : dg["tags"]) {
    if (!t["used"].get<bool>()) continue;
    ++used;
    const TagMarker* tag = nullptr;
    for (const auto& m : test::icd().os_lid.tags)
      if (m.id == t["id"].get<int>()) tag = &m;
    ASSERT_NE(tag, nullptr) << t.dump();
    const auto q = tag_corners_image(test::icd().camera, *tag, truth);
    ASSERT_TRUE(q);
    for (size_t k = 0; k < 4; ++k) {
      const Eigen::Vector2d p(t["corners_px"][k][0].get<double>(), t["corners_px"][k][1].get<double>());
      EXPECT_LT((p - (*q)[k]).norm(), 1.0) << "tag " << tag->id << " corner " << k;
      EXPECT_GT(t["corner_sigma_px"][k].get<double>(), 0.0);
    }
  }
  EXPECT_EQ(used, 4);
  const auto ratio = worst_sigma_over_crb(parse_result(res, "result.json"));
  ASSERT_TRUE(ratio);
  EXPECT_TRUE(std::isfinite(*ratio) && *ratio >= 0.99) << *ratio;
  // The overlay: detections (green) and the layout reprojected for the estimate (red).
  const cv::Mat ov = cv::imread((d / "overlay.png").string(), cv::IMREAD_COLOR);
  ASSERT_FALSE(ov.empty());
  EXPECT_EQ(ov.cols, 2448);
  EXPECT_EQ(ov.rows, 2048);
  cv::Mat green, red;
  cv::inRange(ov, cv::Scalar(0, 250, 0), cv::Scalar(5, 255, 5), green);
  cv::inRange(ov, cv::Scalar(0, 0, 250), cv::Scalar(5, 5, 255), red);
  EXPECT_GT(cv::countNonZero(green), 400);
  EXPECT_GT(cv::countNonZero(red), 400);
}

TEST(StaLocalizeTag, LidTagsSeenAsTheWorkbenchAreIgnoredAndCountedAndItFails) {
  ASSERT_TRUE(fs::exists(lid_close() / "capture.json"));
  // The lid's ids 0-3 are not in the workbench layout (10-13): every tag is another layout's.
  const fs::path d = lid_copy("as_workbench", [](json& m, const fs::path&) {
    m["target"] = "workbench";
    m.erase("truth");
  });
  const auto r = run("localize " + d.string());
  EXPECT_EQ(r.rc, 1) << r.out;
  const json res = read_json(d / "result.json");
  EXPECT_EQ(res["status"], "failed");
  EXPECT_FALSE(res.contains("T_cam_target"));
  const std::string err = res["error"];
  EXPECT_NE(err.find("workbench"), std::string::npos) << err;
  EXPECT_EQ(res["diagnostics"]["tags_used"], 0);
  EXPECT_EQ(res["diagnostics"]["tags_ignored"]["unknown_id"], 4) << res["diagnostics"].dump();
  for (const json& t : res["diagnostics"]["tags"]) {
    EXPECT_FALSE(t["used"].get<bool>());
    EXPECT_FALSE(t.value("ignored", std::string()).empty()) << t.dump();
  }
}

TEST(StaLocalizeTag, CaptureWithoutATagFailsSayingSo) {
  // A Bit Carousel frame labelled os_lid: no tag anywhere.
  const fs::path bc = test::sim_far_capture("localize_sim_far_seed7");
  ASSERT_TRUE(fs::exists(bc / "capture.json"));
  const fs::path d = test::edited_copy_of(bc, "tag_localize_no_tag", [](json& m, const fs::path&) {
    m["target"] = "os_lid";
    m.erase("truth");
  });
  const auto r = run("localize " + d.string() + " --overlay " + (d / "overlay.png").string());
  EXPECT_EQ(r.rc, 1) << r.out;
  const json res = read_json(d / "result.json");
  EXPECT_EQ(res["status"], "failed");
  EXPECT_FALSE(res.contains("T_cam_target"));
  const std::string err = res["error"];
  EXPECT_NE(err.find("os_lid"), std::string::npos) << err;
  EXPECT_NE(err.find("tag"), std::string::npos) << err;
  EXPECT_EQ(res["diagnostics"]["tags_used"], 0);
  EXPECT_TRUE(fs::exists(d / "overlay.png"));  // the operator sees the frame and the reason
}

TEST(StaLocalizeTag, MissingFrameIsExit2AndWritesNothing) {
  ASSERT_TRUE(fs::exists(lid_close() / "capture.json"));
  const fs::path d = lid_copy("missing_frame", [](json&, const fs::path& dir) { fs::remove(dir / "v0_f0.png"); });
  const auto r = run("localize " + d.string());
  EXPECT_EQ(r.rc, 2) << r.out;
  EXPECT_NE(r.out.find("v0_f0.png"), std::string::npos) << r.out;
  EXPECT_FALSE(fs::exists(d / "result.json"));
}

}  // namespace
}  // namespace sta
