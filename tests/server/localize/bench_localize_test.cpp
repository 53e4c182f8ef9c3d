// sta bench-localize on a tag-board capture: both detectors in the same run (ours, detection
// to pose, and OpenCV's ArUco on the same frame), with their corner error against the truth.
// Figures are printed, never timed against a bound here (speed is the benchmark's business).
#include "tests/server/localize/sta_cli.hpp"
#include "tests/test_support.hpp"

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include <cmath>
#include <string>

namespace sta {
namespace {

namespace fs = std::filesystem;
using json = nlohmann::json;

TEST(StaBenchLocalizeTag, PrintsOursAndArucoOnTheSameFrame) {
  const fs::path d = test::sim_tag_capture("tag_os_lid_close_seed1", "os_lid", "close", 1);
  ASSERT_TRUE(fs::exists(d / "capture.json")) << "sta-sim did not produce an os_lid capture";
  // Exit 1 says the localization was not ok (tag_localize_test judges that); the figures stand.
  const auto r = test::run("bench-localize --repeat 1 --threads 1 --json " + d.string());
  ASSERT_TRUE(r.rc == 0 || r.rc == 1) << r.out;
  const json j = json::parse(r.out.substr(r.out.find('{')));
  ASSERT_EQ(j["captures"].size(), 1u);
  const json& c = j["captures"][0];
  EXPECT_EQ(c["target"], "os_lid");
  EXPECT_TRUE(c["one_thread"].contains("status"));
  ASSERT_TRUE(c.contains("aruco_comparison")) << c.dump();
  const json& a = c["aruco_comparison"];
  EXPECT_GT(a["ours_detection_to_pose_ms"].get<double>(), 0.0);
  EXPECT_GT(a["aruco_detect_ms"].get<double>(), 0.0);
  EXPECT_EQ(a["ours_tags_used"], 4);
  EXPECT_EQ(a["aruco_layout_tags"], 4) << "cv::aruco decodes the same tag36h11 ids";
  EXPECT_EQ(a["aruco_other_ids"], 0);
  // Both detectors' corners near the truth (matched by position for ArUco: were they matched
  // by index its rotated order would put them a tag's edge away, ~100 px).
  for (const char* k : {"ours_corner_error", "aruco_corner_error"}) {
    SCOPED_TRACE(k);
    EXPECT_EQ(a[k]["corners"], 16);
    EXPECT_LT(a[k]["rms_px"].get<double>(), 1.0);
  }
  // The table: both detectors side by side.
  const auto t = test::run("bench-localize --repeat 1 --threads 1 " + d.string());
  ASSERT_TRUE(t.rc == 0 || t.rc == 1) << t.out;
  EXPECT_NE(t.out.find("ArUco"), std::string::npos) << t.out;
  EXPECT_NE(t.out.find("| " + d.string() + " | os_lid |"), std::string::npos) << t.out;
}

TEST(StaBenchLocalizeTag, RgaCaptureIsExit2NamingTheTarget) {
  const fs::path bc = test::sim_far_capture("localize_sim_far_seed7");
  ASSERT_TRUE(fs::exists(bc / "capture.json"));
  const fs::path d = test::edited_copy_of(bc, "bench_localize_rga", [](json& m, const fs::path&) {
    m["target"] = "rga";
    m["views"].push_back(m["views"][0]);
    m["prior"] = {{"T_base_target", m["prior"]["T_cam_target"]}};
  });
  const auto r = test::run("bench-localize --repeat 1 " + d.string());
  EXPECT_EQ(r.rc, 2) << r.out;
  EXPECT_NE(r.out.find("not rga"), std::string::npos) << r.out;
}

}  // namespace
}  // namespace sta
