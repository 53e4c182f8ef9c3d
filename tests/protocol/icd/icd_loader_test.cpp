#include "protocol/icd/icd_loader.hpp"
#include "tests/test_support.hpp"

#include <gtest/gtest.h>

#include <fstream>
#include <regex>
#include <sstream>

namespace sta {
namespace {

namespace fs = std::filesystem;

std::string slurp(const fs::path& p) {
  std::ifstream in(p);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

// Copies the shipped ICD to a scratch folder and rewrites one file with `edit` applied.
fs::path mutated_icd(const std::string& name, const std::string& rel, const std::string& from, const std::string& to) {
  const fs::path dir = test::scratch_dir("icd-" + name);
  fs::copy(STA_TEST_ICD_DIR, dir, fs::copy_options::recursive);
  std::string text = slurp(dir / rel);
  const auto pos = text.find(from);
  EXPECT_NE(pos, std::string::npos) << "test setup: '" << from << "' not in " << rel;
  text.replace(pos, from.size(), to);
  std::ofstream(dir / rel) << text;
  return dir;
}

std::string load_error(const fs::path& dir) {
  try {
    load_icd(dir);
  } catch (const ConfigError& e) {
    return e.what();
  }
  return "";
}

TEST(IcdLoader, LoadsEveryFileOfTheShippedCopy) {
  const Icd& icd = test::icd();
  EXPECT_EQ(icd.camera.width, 2448);
  EXPECT_EQ(icd.camera.height, 2048);
  EXPECT_DOUBLE_EQ(icd.camera.fx, 2463.768);
  EXPECT_DOUBLE_EQ(icd.camera.k1, -0.081);
  EXPECT_DOUBLE_EQ(icd.camera.full_well_e, 10500);
  EXPECT_DOUBLE_EQ(icd.camera.exposure_max_us, 2000000);
  EXPECT_DOUBLE_EQ(icd.camera.sky_fraction, 0.02);
  EXPECT_DOUBLE_EQ(icd.hand_eye.T_flange_cam.translation().z(), -0.270);
  EXPECT_DOUBLE_EQ(icd.hand_eye.tools.at("grasped_tube_tip").T_flange_tool.translation().z(), 0.2);
  EXPECT_EQ(icd.viewpoints.targets.size(), 5u);
  EXPECT_DOUBLE_EQ(icd.viewpoints.targets.at("bit_carousel").named.at("close").distance_m, 0.03);
  EXPECT_DOUBLE_EQ(icd.viewpoints.targets.at("os_container").prior_error.at("far").rotation_deg, 15.0);
  EXPECT_DOUBLE_EQ(icd.viewpoints.targets.at("rga").prior_error.at("").rotation_deg, 20.0);
  EXPECT_EQ(icd.viewpoints.targets.at("rga").views_deg.size(), 3u);
  EXPECT_EQ(icd.bit_carousel.static_bolts.angles_deg.size(), 12u);
  EXPECT_EQ(icd.bit_carousel.dynamic_bolts.angles_deg.size(), 6u);
  EXPECT_EQ(icd.bit_carousel.glove_mark_offsets_m.size(), 5u);
  EXPECT_DOUBLE_EQ(icd.bit_carousel.materials.at("head").albedo, 0.80);
  EXPECT_EQ(icd.os_container.slot_count(), 30);
  EXPECT_EQ(icd.os_container.plates.size(), 2u);
  EXPECT_EQ(icd.os_container.distractor_bolts.angles_deg.size(), 12u);
  EXPECT_DOUBLE_EQ(icd.rga.glove_to_x_m, 0.095);
  EXPECT_EQ(icd.os_lid.tags.size(), 4u);
  EXPECT_EQ(icd.workbench.tags.at(2).id, 12);
  ASSERT_TRUE(icd.workbench.tube_rest_center_m.has_value());
}

TEST(IcdLoader, SlotCentresFollowTheDome) {
  const auto& os = test::icd().os_container;
  const Eigen::Vector3d s10 = os.slot_center(10);  // outer ring, 0 deg
  EXPECT_NEAR(s10.x(), 0.092, 1e-12);
  EXPECT_NEAR(s10.z(), -0.092 * 0.092 / 0.80 + 0.004, 1e-12);
  EXPECT_THROW(os.slot_center(30), std::out_of_range);
}

TEST(IcdLoader, ListOfNumbersErrorNamesFileAndKeyPath) {
  const auto dir = mutated_icd("angles", "targets/bit_carousel.yaml",
                               "angles_deg: [4, 31, 63", "angles_deg: [4, thirty-one, 63");
  EXPECT_EQ(load_error(dir).rfind("targets/bit_carousel.yaml: static_bolts.angles_deg: expected a list of numbers", 0), 0u)
      << load_error(dir);
}

TEST(IcdLoader, MissingKeyIsNamed) {
  const auto dir = mutated_icd("fx", "camera/sta_reference_camera.yaml", "  fx: 2463.768\n", "");
  EXPECT_EQ(load_error(dir), "camera/sta_reference_camera.yaml: intrinsics.fx: missing required key");
}

TEST(IcdLoader, NonOrthonormalRotationIsRejected) {
  const auto dir = mutated_icd("rot", "arm/hand_eye.yaml", "rotation: [[1, 0, 0], [0, 1, 0]", "rotation: [[1, 0.1, 0], [0, 1, 0]");
  EXPECT_NE(load_error(dir).find("arm/hand_eye.yaml: T_flange_cam.rotation: rotation is not orthonormal"), std::string::npos)
      << load_error(dir);
}

TEST(IcdLoader, MalformedYamlNamesFileAndLine) {
  const auto dir = mutated_icd("syntax", "targets/rga.yaml", "tube:  {radius_m", "tube:  {{radius_m");
  const std::string err = load_error(dir);
  EXPECT_NE(err.find("targets/rga.yaml: malformed YAML at line"), std::string::npos) << err;
}

TEST(IcdLoader, NegativeValueIsRejectedWithItsKey) {
  const auto dir = mutated_icd("negwell", "camera/sta_reference_camera.yaml", "full_well_e: 10500", "full_well_e: -5");
  EXPECT_EQ(load_error(dir), "camera/sta_reference_camera.yaml: sensor.full_well_e: expected a positive number, got -5");
}

TEST(IcdLoader, CalibrationUncertaintyIsLoaded) {
  const auto& u = test::icd().camera.calibration_sigma;
  EXPECT_DOUBLE_EQ(u.fx, 1.2);
  EXPECT_DOUBLE_EQ(u.fy, 1.2);
  EXPECT_DOUBLE_EQ(u.cx, 1.0);
  EXPECT_DOUBLE_EQ(u.cy, 1.0);
  EXPECT_DOUBLE_EQ(u.k1, 0.0008);
  EXPECT_DOUBLE_EQ(u.k2, 0.001);
  // One focal length: fx and fy fully correlated, the rest independent.
  const auto C = u.covariance();
  EXPECT_DOUBLE_EQ(C(0, 1), 1.2 * 1.2);
  EXPECT_DOUBLE_EQ(C(2, 2), 1.0);
  EXPECT_DOUBLE_EQ(C(2, 3), 0.0);
  EXPECT_DOUBLE_EQ(C(5, 5), 1e-6);
}

TEST(IcdLoader, AbsentCalibrationUncertaintyMeansExact) {
  const fs::path dir = test::scratch_dir("icd-nocalib");
  fs::copy(STA_TEST_ICD_DIR, dir, fs::copy_options::recursive);
  const fs::path cam = dir / "camera/sta_reference_camera.yaml";
  std::string text = slurp(cam);
  const auto a = text.find("calibration_uncertainty:"), b = text.find("optics:");
  ASSERT_NE(a, std::string::npos);
  ASSERT_NE(b, std::string::npos);
  text.erase(a, b - a);
  std::ofstream(cam) << text;
  const CameraModel c = load_camera_model(cam);
  EXPECT_FALSE(c.calibration_sigma.any());
  EXPECT_TRUE(c.calibration_sigma.covariance().isZero());
}

TEST(IcdLoader, BadCalibrationUncertaintyNamesFileAndKey) {
  const std::string rel = "camera/sta_reference_camera.yaml";
  EXPECT_EQ(load_error(mutated_icd("calib-neg", rel, "  cx: 1.0 ", "  cx: -1.0 ")),
            rel + ": calibration_uncertainty.cx: expected a non-negative number, got -1.0");
  EXPECT_EQ(load_error(mutated_icd("calib-nan", rel, "  k1: 0.0008", "  k1: small")),
            rel + ": calibration_uncertainty.k1: expected a number, got 'small'");
  EXPECT_EQ(load_error(mutated_icd("calib-missing", rel, "  k2: 0.001\n", "")),
            rel + ": calibration_uncertainty.k2: missing required key");
}

TEST(IcdLoader, UnknownToolInViewpointsIsRejected) {
  const auto dir = mutated_icd("tool", "arm/viewpoints.yaml", "tool: grasped_tube_tip", "tool: spoon");
  EXPECT_NE(load_error(dir).find("arm/viewpoints.yaml: os_container.tool"), std::string::npos) << load_error(dir);
}

TEST(IcdLoader, MissingFileIsNamed) {
  const fs::path dir = test::scratch_dir("icd-missing");
  fs::copy(STA_TEST_ICD_DIR, dir, fs::copy_options::recursive);
  fs::remove(dir / "targets/os_lid.yaml");
  EXPECT_NE(load_error(dir).find("targets/os_lid.yaml: cannot open file"), std::string::npos);
}

// Tag layouts (issue 14): every error names the layout file and the key of the offending tag.
// One edit of a shipped layout per row; an empty error means the edited layout must load.
struct TagLayoutEdit {
  const char* name;
  const char* file;
  const char* from;
  const char* to;
  const char* error;
};

constexpr TagLayoutEdit kTagLayoutEdits[] = {
    {"tagdup", "targets/os_lid.yaml", "{id: 2, center_m", "{id: 0, center_m",
     "targets/os_lid.yaml: tags[2].id: duplicate tag id 0 (also tags[0])"},
    {"tagsize", "targets/workbench.yaml", "0.050, 0.0], size_m: 0.040}", "0.050, 0.0], size_m: 0}",
     "targets/workbench.yaml: tags[0].size_m: expected a positive number, got 0"},
    {"tagsizeneg", "targets/os_lid.yaml", "-0.045, 0.0], size_m: 0.030}", "-0.045, 0.0], size_m: -0.03}",
     "targets/os_lid.yaml: tags[2].size_m: expected a positive number, got -0.03"},
    {"tagfam", "targets/os_lid.yaml", "family: tag36h11", "family: tag25h9",
     "targets/os_lid.yaml: family: unknown tag family 'tag25h9' (known: tag36h11)"},
    {"tagid", "targets/workbench.yaml", "{id: 13,", "{id: 587,",
     "targets/workbench.yaml: tags[3].id: tag id 587 is not in tag36h11 (0-586)"},
    // Tag 1 moved to 30 mm right of tag 0: the black squares are 30 mm, the printed squares
    // (white ring included) 37.5 mm, so they overlap by 7.5 mm.
    {"tagoverlap", "targets/os_lid.yaml", "[ 0.045,  0.045, 0.0]", "[-0.015,  0.045, 0.0]",
     "targets/os_lid.yaml: tags[1]: tag 1 overlaps tag 0 (tags[0]): their printed squares, white ring included, "
     "intersect"},
    // Touching rings are allowed: 37.5 mm apart.
    {"tagtouch", "targets/os_lid.yaml", "[ 0.045,  0.045, 0.0]", "[-0.0075,  0.045, 0.0]", ""},
};

TEST(IcdLoader, TagLayoutErrorsNameFileAndKey) {
  for (const auto& edit : kTagLayoutEdits) {
    SCOPED_TRACE(edit.name);
    EXPECT_EQ(load_error(mutated_icd(edit.name, edit.file, edit.from, edit.to)), edit.error);
  }
}

TEST(IcdLoader, EmptyTagListIsRejected) {
  const fs::path dir = test::scratch_dir("icd-tagempty");
  fs::copy(STA_TEST_ICD_DIR, dir, fs::copy_options::recursive);
  std::ofstream(dir / "targets/os_lid.yaml") << "name: os_lid\nfamily: tag36h11\ntags: []\nbackground: {albedo: 0.6}\n";
  EXPECT_EQ(load_error(dir), "targets/os_lid.yaml: tags: expected a non-empty list of tags");
}

}  // namespace
}  // namespace sta
