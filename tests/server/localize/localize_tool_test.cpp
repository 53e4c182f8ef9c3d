// sta-localize end to end (a simulated capture through the sta binary) and its contract
// for bad captures: exit 2, a message naming the file or key, nothing written. And
// sta-contrast, the preprocessing's feature-contrast figures, on the same capture.
#include "algorithms/geometry/pose.hpp"
#include "protocol/capture/capture_format.hpp"
#include "tests/server/localize/sta_cli.hpp"
#include "tests/test_support.hpp"

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>

#include <sys/wait.h>

#include <cstdio>
#include <fstream>
#include <functional>
#include <sstream>

namespace sta {
namespace {

namespace fs = std::filesystem;
using json = nlohmann::json;

using test::read_json;
using test::run;

// One simulated far capture shared by the tests (rendered once).
const fs::path& sim_capture() {
  static const fs::path dir = test::sim_far_capture("localize_sim_far_seed7");
  return dir;
}

// A copy of the simulated capture with its manifest edited by `edit`.
fs::path edited_copy(const std::string& name, const std::function<void(json&, const fs::path&)>& edit) {
  return test::edited_copy_of(sim_capture(), "localize_" + name, edit);
}

TEST(StaLocalize, SimulatedFarCaptureWithinErrorBounds) {
  ASSERT_TRUE(fs::exists(sim_capture() / "capture.json")) << "sta-sim did not produce a capture";
  const fs::path d = edited_copy("e2e", [](json&, const fs::path&) {});
  const auto r = run("localize " + d.string() + " --overlay " + (d / "overlay.png").string());
  ASSERT_EQ(r.rc, 0) << r.out;
  const json res = read_json(d / "result.json");
  EXPECT_EQ(res["status"], "ok");
  EXPECT_NE(r.out.find("\"sta-result/1\""), std::string::npos);  // printed on stdout too
  const json truth = read_json(d / "capture.json")["truth"];
  const auto e = pose_error(pose_from_json(res["T_cam_target"], "T_cam_target"), pose_from_json(truth["T_cam_target"], "truth"));
  std::printf("error %.5f mm %.5f deg\n", e.translation_m.norm() * 1000, rad2deg(e.rotation_rad.norm()));
  // Regression guard: this seeded capture measured 0.00244 mm / 0.0109 deg (same figure every
  // run); the bounds are 2.5x that, so a threefold loss fails. (The published far-viewpoint
  // means, 0.83 mm / 0.414 deg, are 300x and 40x looser.)
  EXPECT_LT(e.translation_m.norm() * 1000, 0.0061) << e.translation_m.transpose();
  EXPECT_LT(rad2deg(e.rotation_rad.norm()), 0.027) << e.rotation_rad.transpose();
  ASSERT_TRUE(res.contains("glove_offset_mm"));
  EXPECT_TRUE(res.contains("covariance_6x6"));
  EXPECT_FALSE(cv::imread((d / "overlay.png").string()).empty());
}

// The glove offset from the simulated far capture, against its truth.
TEST(StaLocalize, SimulatedFarCaptureGloveOffset) {
  const fs::path d = edited_copy("glove", [](json&, const fs::path&) {});
  const auto r = run("localize " + d.string());
  ASSERT_EQ(r.rc, 0) << r.out;
  const json res = read_json(d / "result.json");
  const json truth = read_json(d / "capture.json")["truth"];
  ASSERT_TRUE(res.contains("glove_offset_mm"));
  std::printf("glove error %.4f %.4f mm\n", res["glove_offset_mm"][0].get<double>() - truth["glove_offset_mm"][0].get<double>(),
              res["glove_offset_mm"][1].get<double>() - truth["glove_offset_mm"][1].get<double>());
  // The acceptance bound is 0.3 mm mean at the close viewpoint; far is the hardest view. As a
  // regression guard: measured 0.0080 / 0.0012 mm on this seeded capture, bound 2.5x the worse.
  EXPECT_NEAR(res["glove_offset_mm"][0].get<double>(), truth["glove_offset_mm"][0].get<double>(), 0.020);
  EXPECT_NEAR(res["glove_offset_mm"][1].get<double>(), truth["glove_offset_mm"][1].get<double>(), 0.020);
  EXPECT_EQ(res["diagnostics"]["glove_marks_matched"].get<int>(), 5);
}

TEST(StaLocalize, MissingFrameFileIsExit2AndWritesNothing) {
  ASSERT_TRUE(fs::exists(sim_capture() / "capture.json"));
  std::string frame;
  const fs::path d = edited_copy("missing_frame", [&](json& m, const fs::path& dir) {
    frame = m["views"][0]["frames"][0]["file"].get<std::string>();
    fs::remove(dir / frame);
  });
  const auto r = run("localize " + d.string());
  EXPECT_EQ(r.rc, 2) << r.out;
  EXPECT_NE(r.out.find(frame), std::string::npos) << r.out;
  EXPECT_FALSE(fs::exists(d / "result.json"));
}

TEST(StaLocalize, UndecodableFrameIsExit2AndWritesNothing) {
  ASSERT_TRUE(fs::exists(sim_capture() / "capture.json"));
  std::string frame;
  const fs::path d = edited_copy("garbage_frame", [&](json& m, const fs::path& dir) {
    frame = m["views"][0]["frames"][0]["file"].get<std::string>();
    std::ofstream(dir / frame, std::ios::trunc) << "not a png";
  });
  const auto r = run("localize " + d.string() + " --out " + (d / "elsewhere.json").string());
  EXPECT_EQ(r.rc, 2) << r.out;
  EXPECT_NE(r.out.find(frame), std::string::npos) << r.out;
  EXPECT_FALSE(fs::exists(d / "result.json"));
  EXPECT_FALSE(fs::exists(d / "elsewhere.json"));
}

// A frame named outside the capture folder is never read: exit 2, the key named.
TEST(StaLocalize, FrameOutsideTheCaptureFolderIsExit2AndWritesNothing) {
  ASSERT_TRUE(fs::exists(sim_capture() / "capture.json"));
  for (const std::string name : {"/etc/passwd", "../localize_sim_far_seed7/v0_f0.png"}) {
    SCOPED_TRACE(name);
    const fs::path d = edited_copy("escape_frame", [&](json& m, const fs::path&) { m["views"][0]["frames"][0]["file"] = name; });
    const auto r = run("localize " + d.string());
    EXPECT_EQ(r.rc, 2) << r.out;
    EXPECT_NE(r.out.find("views[0].frames[0].file: '" + name + "'"), std::string::npos) << r.out;
    EXPECT_FALSE(fs::exists(d / "result.json"));
  }
}

// A result that cannot be written is exit 2 (like an unreadable capture), not 1 (the
// localization failed): a script must not take a full disk for a bad capture.
TEST(StaLocalize, OutThatCannotBeWrittenIsExit2) {
  ASSERT_TRUE(fs::exists(sim_capture() / "capture.json"));
  const fs::path d = edited_copy("bad_out", [](json&, const fs::path&) {});
  const auto r = run("localize " + d.string() + " --out " + (d / "no-such-folder" / "result.json").string());
  EXPECT_EQ(r.rc, 2) << r.out;
  EXPECT_NE(r.out.find("no-such-folder"), std::string::npos) << r.out;
}

TEST(StaLocalize, UnknownTargetIsExit2AndWritesNothing) {
  ASSERT_TRUE(fs::exists(sim_capture() / "capture.json"));
  const fs::path d = edited_copy("bad_target", [](json& m, const fs::path&) { m["target"] = "bit_carrousel"; });
  const auto r = run("localize " + d.string());
  EXPECT_EQ(r.rc, 2) << r.out;
  EXPECT_NE(r.out.find("target"), std::string::npos) << r.out;
  EXPECT_FALSE(fs::exists(d / "result.json"));
}

TEST(StaLocalize, NonOrthonormalPriorIsExit2AndWritesNothing) {
  ASSERT_TRUE(fs::exists(sim_capture() / "capture.json"));
  const fs::path d = edited_copy("bad_prior", [](json& m, const fs::path&) { m["prior"]["T_cam_target"][0][0] = 1.01; });
  const auto r = run("localize " + d.string());
  EXPECT_EQ(r.rc, 2) << r.out;
  EXPECT_NE(r.out.find("prior.T_cam_target"), std::string::npos) << r.out;
  EXPECT_FALSE(fs::exists(d / "result.json"));
}

TEST(StaLocalize, TargetWithoutALocalizerYetFailsHonestly) {
  ASSERT_TRUE(fs::exists(sim_capture() / "capture.json"));
  // rga is the one target without a localizer (two views or more, its prior a base pose).
  const fs::path d = edited_copy("other_target", [](json& m, const fs::path&) {
    m["target"] = "rga";
    m["views"].push_back(m["views"][0]);
    m["prior"] = {{"T_base_target", m["prior"]["T_cam_target"]}};
    m.erase("truth");
  });
  const auto r = run("localize " + d.string());
  EXPECT_EQ(r.rc, 1) << r.out;
  const json res = read_json(d / "result.json");
  EXPECT_EQ(res["status"], "failed");
  EXPECT_NE(res["error"].get<std::string>().find("not implemented for target rga"), std::string::npos);
  EXPECT_FALSE(res.contains("T_cam_target"));
}

TEST(StaLocalize, LocalizerNeverReadsTruth) {
  ASSERT_TRUE(fs::exists(sim_capture() / "capture.json"));
  // Same capture with the truth removed and with a wrong truth: identical answers.
  const fs::path a = edited_copy("no_truth", [](json& m, const fs::path&) { m.erase("truth"); });
  const fs::path b = edited_copy("wrong_truth", [](json& m, const fs::path&) { m["truth"]["T_cam_target"][0][3] = 5.0; });
  ASSERT_EQ(run("localize " + a.string()).rc, 0);
  ASSERT_EQ(run("localize " + b.string()).rc, 0);
  EXPECT_EQ(read_json(a / "result.json")["T_cam_target"], read_json(b / "result.json")["T_cam_target"]);
}

TEST(StaLocalize, UnreadableCaptureFolder) {
  const fs::path d = test::scratch_dir("localize_empty");
  const auto r = run("localize " + d.string());
  EXPECT_EQ(r.rc, 2) << r.out;
  EXPECT_NE(r.out.find("capture.json"), std::string::npos) << r.out;
  EXPECT_FALSE(fs::exists(d / "result.json"));
}

// sta-contrast over a one-capture dataset: every bolt wholly in view is measured, with the
// strong socket contrast a sunlit far view has, and a capture without truth is named.
TEST(StaContrast, MeasuresEveryBoltInViewOfASimulatedCapture) {
  const fs::path ds = test::scratch_dir("contrast_dataset");
  fs::copy(sim_capture(), ds / "far", fs::copy_options::recursive);
  fs::remove(ds / "far" / "result.json");
  const fs::path out = ds / "report";
  const auto r = run("contrast " + ds.string() + " --out " + out.string());
  ASSERT_EQ(r.rc, 0) << r.out;
  const json j = read_json(out / "contrast.json");
  int sockets = 0, shown = 0;
  for (const auto& f : j["features"]) {
    if (f["rim"] != "socket rim") continue;
    ++sockets;
    shown += f["shown"].get<bool>();
    EXPECT_GT(f["median_cnr"].get<double>(), 20.0) << f.dump();
  }
  EXPECT_GE(sockets, 12);  // the static ring at least
  EXPECT_EQ(shown, sockets);
  EXPECT_TRUE(fs::exists(out / "contrast.md"));
}

TEST(StaContrast, CaptureWithoutTruthIsNamedAndExit1) {
  const fs::path d = edited_copy("contrast_no_truth", [](json& m, const fs::path&) { m.erase("truth"); });
  const auto r = run("contrast " + d.string() + " --out " + (d / "report").string());
  EXPECT_EQ(r.rc, 1) << r.out;
  EXPECT_NE(r.out.find("no truth.T_cam_target"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find(d.filename().string()), std::string::npos) << r.out;
}

TEST(StaContrast, NotAFolderIsExit2) {
  const auto r = run("contrast /nonexistent/dataset");
  EXPECT_EQ(r.rc, 2) << r.out;
  EXPECT_NE(r.out.find("/nonexistent/dataset"), std::string::npos) << r.out;
}

}  // namespace
}  // namespace sta
