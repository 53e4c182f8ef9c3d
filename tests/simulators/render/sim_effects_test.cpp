// sta-sim effects (bench departures from the ICD): each measured against what it claims.
#include "algorithms/geometry/pose.hpp"
#include "protocol/capture/capture_format.hpp"
#include "simulators/render/effects.hpp"
#include "simulators/capture/capture_writer.hpp"
#include "tests/simulators/render/sim_test_context.hpp"

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>

#include <cmath>
#include <fstream>
#include <numbers>

namespace sta::sim {
namespace {

namespace fs = std::filesystem;
using json = nlohmann::json;

std::string bytes(const fs::path& file) {
  std::ifstream in(file, std::ios::binary);
  return {std::istreambuf_iterator<char>(in), {}};
}

// A fast noise-free capture of the small camera with the irradiance written.
CaptureRequest fast_request(const std::string& viewpoint, uint64_t seed) {
  CaptureRequest req;
  req.target = "bit_carousel";
  req.viewpoint = viewpoint;
  req.seed = seed;
  req.threads = 2;
  req.supersample = 2;
  req.noise = false;
  req.blur = false;
  req.flat = false;
  req.write_irradiance = true;
  req.exposures_us = {1000};
  req.sun_azimuth_deg = 20;
  req.sun_elevation_deg = 35;
  return req;
}

cv::Mat irradiance(const fs::path& dir) {
  return cv::imread((dir / "v0_irradiance.tiff").string(), cv::IMREAD_UNCHANGED);
}

// Mean |a - b| / mean a over the interior (away from a border of `margin` px).
double relative_l1(const cv::Mat& a, const cv::Mat& b, int margin = 8) {
  const cv::Rect in(margin, margin, a.cols - 2 * margin, a.rows - 2 * margin);
  return cv::norm(a(in), b(in), cv::NORM_L1) / cv::norm(a(in), cv::NORM_L1);
}

TEST(SimEffects, EffectListsParseAndUnknownNamesAreNamed) {
  EXPECT_FALSE(render::parse_effects("").any());
  const auto e = render::parse_effects("calibration, dust");
  EXPECT_TRUE(e.calibration && e.dust);
  EXPECT_FALSE(e.hand_eye || e.smudge || e.scratches || e.specular || e.indirect);
  EXPECT_EQ(render::parse_effects("all").names().size(), 7u);
  try {
    render::parse_effects("calibration,dusty");
    ADD_FAILURE();
  } catch (const std::invalid_argument& x) {
    EXPECT_NE(std::string(x.what()).find("'dusty'"), std::string::npos) << x.what();
  }
}

TEST(SimEffects, WithoutEffectsTheCaptureIsTheEffectFreeOneByteForByte) {
  // The default request and one with an explicitly empty effect list write the same bytes,
  // and no truth.effects; with an effect on, the frames differ (so this check can fail).
  const CaptureRequest plain = fast_request("far", 11);
  CaptureRequest none = plain;
  none.effects = render::parse_effects("");
  CaptureRequest calib = plain;
  calib.calibration_delta = render::IntrinsicsDelta{0, 0, 1.0, 0, 0, 0};
  const fs::path a = test::scratch_dir("sim_fx_plain") / "cap", b = test::scratch_dir("sim_fx_none") / "cap",
                 c = test::scratch_dir("sim_fx_calib") / "cap";
  write_capture(small_context(), plain, a);
  write_capture(small_context(), none, b);
  write_capture(small_context(), calib, c);
  for (const std::string f : {"capture.json", "v0_f0.png", "v0_irradiance.tiff"}) EXPECT_TRUE(bytes(a / f) == bytes(b / f)) << f;
  EXPECT_FALSE(read_capture(a).manifest.truth.contains("effects"));
  EXPECT_FALSE(bytes(a / "v0_f0.png") == bytes(c / "v0_f0.png"));
}

TEST(SimEffects, CalibrationRendersThroughTheRenderCameraAndWritesTheNominalOne) {
  // A principal point 3 px to the right moves the whole image (distortion, vignetting and
  // all) 3 px to the right: the render uses the render camera; the capture's camera file
  // is the nominal one.
  const fs::path a = test::scratch_dir("sim_fx_cx0") / "cap", b = test::scratch_dir("sim_fx_cx3") / "cap";
  CaptureRequest req = fast_request("far", 12);
  write_capture(small_context(), req, a);
  req.calibration_delta = render::IntrinsicsDelta{0, 0, 3.0, 0, 0, 0};
  write_capture(small_context(), req, b);
  const cv::Mat ia = irradiance(a), ib = irradiance(b);
  const cv::Rect left(0, 0, ia.cols - 3, ia.rows), right(3, 0, ia.cols - 3, ia.rows);
  const double shifted = relative_l1(ia(left), ib(right)), unshifted = relative_l1(ia, ib);
  std::printf("cx +3 px: relative L1 shifted by 3 px %.2e, unshifted %.2e\n", shifted, unshifted);
  EXPECT_LT(shifted, 0.02 * unshifted);
  EXPECT_GT(unshifted, 0.05);
  EXPECT_TRUE(bytes(b / "sta_reference_camera.yaml") == bytes(small_context().camera_file));
  const Capture cap = read_capture(b);
  EXPECT_DOUBLE_EQ(cap.camera.cx, small_context().icd.camera.cx);  // what a localizer reads
  const json& c = cap.manifest.truth["effects"]["calibration"];
  EXPECT_DOUBLE_EQ(c["render_camera"]["cx"].get<double>(), small_context().icd.camera.cx + 3.0);
  EXPECT_DOUBLE_EQ(c["written_camera"]["cx"].get<double>(), small_context().icd.camera.cx);
  EXPECT_DOUBLE_EQ(c["delta"]["cx"].get<double>(), 3.0);
}

TEST(SimEffects, CalibrationResidualIsDrawnFromTheIcdSigmas) {
  const render::CalibrationSigma s{1.2, 1.2, 1.0, 1.0, 0.0008, 0.001};
  constexpr int N = 4000;
  double v[6] = {}, fxfy = 0;
  for (int k = 0; k < N; ++k) {
    const auto d = render::draw_calibration_residual(s, 2.0, static_cast<uint64_t>(k));
    const double x[6] = {d.fx, d.fy, d.cx, d.cy, d.k1, d.k2};
    for (int i = 0; i < 6; ++i) v[i] += x[i] * x[i] / N;
    fxfy += std::abs(d.fx - d.fy);
  }
  const double want[6] = {2.4, 2.4, 2.0, 2.0, 0.0016, 0.002};  // scale 2
  for (int i = 0; i < 6; ++i) EXPECT_NEAR(std::sqrt(v[i]), want[i], 0.05 * want[i]) << i;
  EXPECT_EQ(fxfy, 0.0);  // one focal length
  // Same seed, same residual.
  EXPECT_EQ(render::draw_calibration_residual(s, 1.0, 9).cx, render::draw_calibration_residual(s, 1.0, 9).cx);
}

// The sigmas come from the ICD camera model as the loader reads it (protocol/icd tests cover
// the parsing); without them the drawn effect is refused by name.
TEST(SimEffects, CalibrationEffectWithoutIcdSigmasIsRefusedByName) {
  // Without sigmas the drawn effect is refused by name, and nothing is written.
  SimContext ctx = small_context();
  ctx.calibration_sigma.reset();
  CaptureRequest req = fast_request("far", 3);
  req.effects.calibration = true;
  const fs::path out = test::scratch_dir("sim_fx_nosigma") / "cap";
  try {
    write_capture(ctx, req, out);
    ADD_FAILURE();
  } catch (const SimInputError& e) {
    EXPECT_NE(std::string(e.what()).find("calibration_uncertainty"), std::string::npos) << e.what();
  }
  EXPECT_FALSE(fs::exists(out));
}

TEST(SimEffects, HandEyeErrorPutsTheCameraWhereTheTrueMountingDoes) {
  // With the error the frames are rendered from T_base_flange * T_flange_cam_true: the same
  // image as an explicit pose at the truth's T_cam_target; the prior is centred where the
  // ICD hand-eye puts the camera.
  const fs::path a = test::scratch_dir("sim_fx_he") / "cap", b = test::scratch_dir("sim_fx_he_pose") / "cap",
                 c = test::scratch_dir("sim_fx_he_off") / "cap";
  CaptureRequest req = fast_request("close", 21);
  req.effects.hand_eye = true;
  write_capture(small_context(), req, a);
  const Capture cap = read_capture(a);
  const json& t = cap.manifest.truth;
  const json& he = t["effects"]["hand_eye"];
  const Pose T_fc_true = pose_from_json(he["T_flange_cam_true"], "true");
  const Pose T_fc_icd = small_context().icd.hand_eye.T_flange_cam;
  const Pose T_bt = pose_from_json(t["T_base_target"], "T_base_target");
  const Pose T_ct = pose_from_json(t["T_cam_target"], "T_cam_target");
  ASSERT_TRUE(cap.manifest.views[0].T_base_flange.has_value());
  const Pose T_bf = *cap.manifest.views[0].T_base_flange;
  EXPECT_LT(((T_bf * T_fc_true * T_ct).matrix() - T_bt.matrix()).cwiseAbs().maxCoeff(), 1e-9);
  const Pose believed = (T_bf * T_fc_icd).inverse() * T_bt;
  const Pose recorded = pose_from_json(he["T_cam_target_believed"], "believed");
  EXPECT_LT((believed.matrix() - recorded.matrix()).cwiseAbs().maxCoeff(), 1e-12);
  const Eigen::Vector3d err_mm(he["error_translation_mm"][0].get<double>(), he["error_translation_mm"][1].get<double>(),
                               he["error_translation_mm"][2].get<double>());
  EXPECT_GT(err_mm.norm(), 0.05);  // a real error was drawn
  EXPECT_NEAR((T_fc_icd.inverse() * T_fc_true).translation().norm() * 1e3, err_mm.norm(), 1e-9);

  CaptureRequest pose_req = fast_request("", 21);
  pose_req.T_cam_target = T_ct;
  write_capture(small_context(), pose_req, b);
  write_capture(small_context(), fast_request("close", 21), c);
  const double same = relative_l1(irradiance(a), irradiance(b)), off = relative_l1(irradiance(a), irradiance(c));
  std::printf("hand-eye: relative L1 against the true pose %.2e, against the ICD mounting %.2e\n", same, off);
  EXPECT_LT(same, 0.1 * off);
  EXPECT_GT(off, 1e-3);
}

TEST(SimEffects, ASmudgeHaloOverTheVoidDoesNotStretchTheBracket) {
  // The halo spreads light over the simulator's black background too; the oracle must keep
  // planning the scene's shadows, not that glow (it once added two frames up to 1.7 s).
  for (uint64_t seed : {1, 2, 3}) {
    CaptureRequest req = fast_request("far", seed);
    req.exposures_us.clear();
    req.write_irradiance = false;
    const fs::path a = test::scratch_dir("sim_fx_bracket_plain") / "cap", b = test::scratch_dir("sim_fx_bracket_smudge") / "cap";
    const auto plain = write_capture(small_context(), req, a);
    req.effects.smudge = true;
    const auto smudged = write_capture(small_context(), req, b);
    const auto& p = plain.exposures_us[0];
    const auto& s = smudged.exposures_us[0];
    EXPECT_LE(s.size(), p.size() + 1) << "seed " << seed;
    EXPECT_NEAR(s.back() / p.back(), 1.0, 0.5) << "seed " << seed;
  }
}

TEST(SimEffects, HandEyeErrorHasTheStatedBenchSize) {
  const render::HandEyeSigma s;
  constexpr int N = 4000;
  Eigen::Vector3d vt = Eigen::Vector3d::Zero(), vr = Eigen::Vector3d::Zero();
  for (int k = 0; k < N; ++k) {
    const Pose e = render::draw_hand_eye_error(s, static_cast<uint64_t>(k));
    vt += e.translation().cwiseAbs2() / N;
    vr += rotvec(e.linear()).cwiseAbs2() / N;
  }
  for (int i = 0; i < 3; ++i) {
    EXPECT_NEAR(std::sqrt(vt[i]), 0.0005, 0.05 * 0.0005);
    EXPECT_NEAR(std::sqrt(vr[i]) * 180 / std::numbers::pi, 0.05, 0.05 * 0.05);
  }
}

}  // namespace
}  // namespace sta::sim
