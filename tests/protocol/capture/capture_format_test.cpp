#include "protocol/capture/capture_format.hpp"
#include "protocol/icd/icd_loader.hpp"
#include "tests/test_support.hpp"

#include <gtest/gtest.h>

#include <fstream>

namespace sta {
namespace {

using json = nlohmann::json;

json example_manifest() {
  return json::parse(R"({
    "format": "sta-capture/1", "target": "bit_carousel", "camera_file": "sta_reference_camera.yaml",
    "views": [{"T_base_flange": [[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]],
               "frames": [{"file": "v0_f0.png", "exposure_us": 312.5}, {"file": "v0_f1.png", "exposure_us": 1250.0}]}],
    "prior": {"T_cam_target": [[1,0,0,0],[0,-1,0,-0.05],[0,0,-1,0.795],[0,0,0,1]]},
    "truth": {"glove_offset_mm": [0.8, -1.9]}})");
}

std::string parse_error(const json& j) {
  try {
    parse_capture_manifest(j.dump(), "capture.json");
  } catch (const CaptureError& e) {
    return e.what();
  }
  return "";
}

TEST(CaptureFormat, ParsesTheIcdExample) {
  const CaptureManifest m = parse_capture_manifest(example_manifest().dump(), "capture.json");
  EXPECT_EQ(m.target, "bit_carousel");
  ASSERT_EQ(m.views.size(), 1u);
  EXPECT_EQ(m.views[0].frames.size(), 2u);
  EXPECT_DOUBLE_EQ(m.views[0].frames[1].exposure_us, 1250.0);
  ASSERT_TRUE(m.prior_T_cam_target);
  EXPECT_DOUBLE_EQ(m.prior_T_cam_target->translation().z(), 0.795);
  EXPECT_DOUBLE_EQ(m.truth["glove_offset_mm"][1].get<double>(), -1.9);
}

TEST(CaptureFormat, RoundTripsThroughJson) {
  const CaptureManifest m = parse_capture_manifest(example_manifest().dump(), "capture.json");
  const CaptureManifest again = parse_capture_manifest(capture_manifest_to_json(m).dump(), "capture.json");
  EXPECT_EQ(capture_manifest_to_json(again), capture_manifest_to_json(m));
}

TEST(CaptureFormat, RejectionsNameTheKey) {
  auto j = example_manifest();
  j["views"][0]["frames"][1]["exposure_us"] = 0;
  EXPECT_EQ(parse_error(j), "capture.json: views[0].frames[1].exposure_us: must be a number > 0");

  j = example_manifest();
  j["prior"]["T_cam_target"][0][1] = 0.1;
  EXPECT_EQ(parse_error(j), "capture.json: prior.T_cam_target: rotation block is not orthonormal to 1e-6");

  j = example_manifest();
  j["target"] = "moon_rock";
  EXPECT_EQ(parse_error(j), "capture.json: target: unknown target 'moon_rock'");

  j = example_manifest();
  j.erase("views");
  EXPECT_EQ(parse_error(j), "capture.json: views: missing required key");

  j = example_manifest();
  j["format"] = "sta-capture/2";
  EXPECT_EQ(parse_error(j), "capture.json: format: expected \"sta-capture/1\"");

  j = example_manifest();
  j["target"] = "os_container";
  EXPECT_EQ(parse_error(j), "capture.json: slot: missing required key (os_container captures name the slot served)");

  j = example_manifest();
  j["target"] = "rga";
  EXPECT_EQ(parse_error(j), "capture.json: views: rga takes two or more views");

  EXPECT_NE(parse_error(json("not an object")).find("expected a JSON object"), std::string::npos);

  // Found by fuzzing (tests/fuzz/corpus/capture_manifest/near_bad_truth_pose.json): the truth
  // pose's error named its key but not the file.
  j = example_manifest();
  j["truth"]["views"] = json::array({{{"T_cam_target", json::array({json::array({1, 0, 0})})}}});
  EXPECT_EQ(parse_error(j), "capture.json: truth.views[0].T_cam_target: expected a 4x4 matrix (4 rows of 4 numbers)");

  // Found by the fuzzer (tests/fuzz/corpus/capture_manifest/regress_number_overflow.json): a
  // number past the double range threw nlohmann's out_of_range.406, not a CaptureError.
  try {
    parse_capture_manifest(R"({"format": "sta-capture/1", "slot": 1e400})", "capture.json");
    ADD_FAILURE() << "accepted a number past the double range";
  } catch (const CaptureError& e) {
    EXPECT_NE(std::string(e.what()).find("capture.json: malformed JSON: [json.exception.out_of_range.406] number overflow"),
              std::string::npos)
        << e.what();
  }
}

TEST(CaptureFormat, ReadCaptureChecksFramesAndCamera) {
  const auto dir = test::scratch_dir("capture-read");
  std::filesystem::copy_file(std::filesystem::path(STA_TEST_ICD_DIR) / "camera/sta_reference_camera.yaml",
                             dir / "sta_reference_camera.yaml");
  write_file_atomic(dir / "capture.json", example_manifest().dump(2));
  try {
    read_capture(dir);
    FAIL() << "missing frames must be rejected";
  } catch (const CaptureError& e) {
    EXPECT_NE(std::string(e.what()).find("views[0].frames[0].file: frame file"), std::string::npos) << e.what();
  }
  std::ofstream(dir / "v0_f0.png") << "x";
  std::ofstream(dir / "v0_f1.png") << "x";
  const Capture c = read_capture(dir);
  EXPECT_EQ(c.camera.width, 2448);
  EXPECT_DOUBLE_EQ(c.camera.calibration_sigma.cx, 1.0);  // the capture's camera file states its uncertainty
}

// A capture depends on nothing outside its folder: every file it names (frames, flat field,
// camera file) is a relative path without `..`, and a symbolic link out of the folder is
// refused by read_capture (sta-localize once read /etc/passwd as a frame).
TEST(CaptureFormat, FilesOutsideTheCaptureFolderAreRejected) {
  const std::vector<std::pair<std::string, std::string>> bad_names = {
      {"/etc/passwd", "is an absolute path"}, {"../other/v0_f0.png", "leaves the capture folder"},
      {"sub/../../v0_f0.png", "leaves the capture folder"}, {"", "expected a file name"}};
  for (const auto& [name, why] : bad_names) {
    SCOPED_TRACE(name);
    auto j = example_manifest();
    j["views"][0]["frames"][1]["file"] = name;
    const std::string e = parse_error(j);
    EXPECT_NE(e.find("capture.json: views[0].frames[1].file: "), std::string::npos) << e;
    EXPECT_NE(e.find(why), std::string::npos) << e;
    j = example_manifest();
    j["flat_field_file"] = name;
    EXPECT_NE(parse_error(j).find("flat_field_file: "), std::string::npos);
    EXPECT_NE(parse_error(j).find(why), std::string::npos) << parse_error(j);
    j = example_manifest();
    j["camera_file"] = name;
    EXPECT_NE(parse_error(j).find("camera_file: "), std::string::npos);
    EXPECT_NE(parse_error(j).find(why), std::string::npos) << parse_error(j);
  }
  // A name inside the folder that is a link out of it.
  const auto dir = test::scratch_dir("capture-contained");
  std::filesystem::copy_file(std::filesystem::path(STA_TEST_ICD_DIR) / "camera/sta_reference_camera.yaml",
                             dir / "sta_reference_camera.yaml");
  std::ofstream(dir / "v0_f0.png") << "x";
  std::filesystem::create_symlink("/etc/passwd", dir / "v0_f1.png");
  write_file_atomic(dir / "capture.json", example_manifest().dump(2));
  try {
    read_capture(dir);
    FAIL() << "a frame that links out of the capture folder must be rejected";
  } catch (const CaptureError& e) {
    EXPECT_NE(std::string(e.what()).find("views[0].frames[1].file: 'v0_f1.png' resolves to '/etc/passwd', outside the capture folder"),
              std::string::npos)
        << e.what();
  }
  // A link that stays inside is fine, and so is a sub-folder.
  std::filesystem::remove(dir / "v0_f1.png");
  std::filesystem::create_directories(dir / "frames");
  std::ofstream(dir / "frames" / "f1.png") << "x";
  std::filesystem::create_symlink("frames/f1.png", dir / "v0_f1.png");
  EXPECT_NO_THROW(read_capture(dir));
}

// A camera that differs from the ICD's in every field the uncertainty touches.
CameraModel odd_camera() {
  CameraModel c = test::icd().camera;
  c.fx += 0.123456789012345;
  c.cx -= 0.7;
  c.calibration_sigma = {0.9, 1.1, 0.3, 0.45, 0.00017, 0.0021};
  return c;
}

void expect_same_camera(const CameraModel& a, const CameraModel& b) {
  EXPECT_EQ(camera_model_to_json(a), camera_model_to_json(b));
  EXPECT_EQ(a.fx, b.fx);
  EXPECT_EQ(a.cx, b.cx);
  EXPECT_EQ(a.calibration_sigma.fx, b.calibration_sigma.fx);
  EXPECT_EQ(a.calibration_sigma.fy, b.calibration_sigma.fy);
  EXPECT_EQ(a.calibration_sigma.cx, b.calibration_sigma.cx);
  EXPECT_EQ(a.calibration_sigma.cy, b.calibration_sigma.cy);
  EXPECT_EQ(a.calibration_sigma.k1, b.calibration_sigma.k1);
  EXPECT_EQ(a.calibration_sigma.k2, b.calibration_sigma.k2);
}

TEST(CaptureFormat, InlineCameraRoundTripsWithItsUncertainty) {
  CaptureManifest m = parse_capture_manifest(example_manifest().dump(), "capture.json");
  m.camera_file.reset();
  m.camera_inline = odd_camera();
  const json j = capture_manifest_to_json(m);
  ASSERT_TRUE(j.contains("camera"));
  EXPECT_FALSE(j.contains("camera_file"));
  const CaptureManifest again = parse_capture_manifest(j.dump(), "capture.json");
  ASSERT_TRUE(again.camera_inline);
  expect_same_camera(*again.camera_inline, *m.camera_inline);
}

TEST(CaptureFormat, WrittenCameraFileRoundTripsWithItsUncertainty) {
  const auto dir = test::scratch_dir("capture-camera-file");
  write_file_atomic(dir / "camera.yaml", camera_model_to_json(odd_camera()).dump(2));
  expect_same_camera(load_camera_model(dir / "camera.yaml"), odd_camera());
  // No stated uncertainty: no block written, zero read back.
  CameraModel exact = odd_camera();
  exact.calibration_sigma = {};
  EXPECT_FALSE(camera_model_to_json(exact).contains("calibration_uncertainty"));
  write_file_atomic(dir / "exact.yaml", camera_model_to_json(exact).dump(2));
  EXPECT_FALSE(load_camera_model(dir / "exact.yaml").calibration_sigma.any());
}

TEST(CaptureFormat, BadInlineCalibrationUncertaintyNamesTheKey) {
  auto j = example_manifest();
  j.erase("camera_file");
  j["camera"] = camera_model_to_json(odd_camera());
  j["camera"]["calibration_uncertainty"]["fy"] = -0.5;
  EXPECT_EQ(parse_error(j), "capture.json: camera: calibration_uncertainty.fy: expected a non-negative number, got -0.5");
  j["camera"]["calibration_uncertainty"]["fy"] = "big";
  EXPECT_EQ(parse_error(j), "capture.json: camera: calibration_uncertainty.fy: expected a number, got 'big'");
}

TEST(CaptureFormat, ResultJsonRoundTrip) {
  LocalizationResult r;
  r.target = "bit_carousel";
  r.status = "ok";
  r.T_cam_target = Pose::Identity();
  r.glove_offset_mm = Eigen::Vector2d(0.7, -1.8);
  r.covariance_6x6 = Eigen::Matrix<double, 6, 6>::Identity() * 1e-8;
  r.diagnostics["inliers"] = 16;
  const json j = result_to_json(r);
  EXPECT_EQ(j["format"], "sta-result/1");
  EXPECT_FALSE(j.contains("error"));
  const LocalizationResult back = parse_result(j, "result.json");
  EXPECT_EQ(back.status, "ok");
  EXPECT_DOUBLE_EQ(back.glove_offset_mm->y(), -1.8);
  EXPECT_DOUBLE_EQ((*back.covariance_6x6)(5, 5), 1e-8);
}

TEST(CaptureFormat, AtomicWriteLeavesNoTemporaryFile) {
  const auto dir = test::scratch_dir("atomic");
  write_file_atomic(dir / "a.json", "{\"v\":1}");
  write_file_atomic(dir / "a.json", "{\"v\":2}");
  int files = 0;
  for (const auto& e : std::filesystem::directory_iterator(dir)) {
    (void)e;
    ++files;
  }
  EXPECT_EQ(files, 1);
  std::ifstream in(dir / "a.json");
  std::string s;
  in >> s;
  EXPECT_EQ(s, "{\"v\":2}");
}

}  // namespace
}  // namespace sta
