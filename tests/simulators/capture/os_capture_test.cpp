// OS captures: the served slot, the occupancy modes, the prior error drawn up to its bound
// and recorded in the truth, the held tube in the truth; bad OS options rejected.
#include "algorithms/geometry/pose.hpp"
#include "algorithms/os_container/arm_roll.hpp"
#include "protocol/capture/capture_format.hpp"
#include "protocol/icd/yaml_reader.hpp"
#include "simulators/capture/capture_writer.hpp"
#include "tests/simulators/render/sim_test_context.hpp"
#include "tests/test_support.hpp"

#include <gtest/gtest.h>

#include <fstream>
#include <numbers>

namespace sta::sim {
namespace {

namespace fs = std::filesystem;

CaptureRequest os_request(const std::string& viewpoint, uint64_t seed) { return quick_request("os_container", viewpoint, seed); }

CaptureManifest write(const CaptureRequest& req, const std::string& name) { return write_small(req, "os_capture_" + name); }

std::vector<int> all_but(int slot) {
  std::vector<int> v;
  for (int i = 0; i < 30; ++i)
    if (i != slot) v.push_back(i);
  return v;
}

// The prior error recomputed from the manifest, in the ICD convention.
void expect_recorded_error_is_the_prior_minus_truth(const CaptureManifest& m) {
  const Pose truth = pose_from_json(m.truth["T_cam_target"], "truth");
  const Pose& prior = *m.prior_T_cam_target;
  const Eigen::Vector3d w = rotvec(prior.linear() * truth.linear().transpose()) * (180.0 / std::numbers::pi);
  const Eigen::Vector3d t = prior.translation() - truth.translation();
  const auto& e = m.truth["prior_error"];
  for (int k = 0; k < 3; ++k) {
    EXPECT_NEAR(e["rotation_deg"][k].get<double>(), w[k], 1e-9);
    EXPECT_NEAR(e["translation_m"][k].get<double>(), t[k], 1e-12);
  }
  EXPECT_NEAR(e["rotation_norm_deg"].get<double>(), w.norm(), 1e-9);
  EXPECT_NEAR(e["translation_norm_m"].get<double>(), t.norm(), 1e-12);
}

TEST(OsCapture, PriorErrorIsDrawnWithinTheStageBoundAndRecorded) {
  // Far: the ICD bound (arm/viewpoints.yaml); intermediate and close: the sim config's.
  const std::map<std::string, std::pair<double, double>> bounds = {
      {"far", {0.150, 15.0}}, {"intermediate", {0.013, 9.7}}, {"close", {0.0025, 3.3}}};
  for (const auto& [vp, b] : bounds) {
    const CaptureManifest m = write(os_request(vp, 11), "prior_" + vp);
    const auto& e = m.truth["prior_error"];
    EXPECT_DOUBLE_EQ(e["bound"]["translation_m"].get<double>(), b.first) << vp;
    EXPECT_DOUBLE_EQ(e["bound"]["rotation_deg"].get<double>(), b.second) << vp;
    EXPECT_LE(e["translation_norm_m"].get<double>(), b.first + 1e-12) << vp;
    EXPECT_LE(e["rotation_norm_deg"].get<double>(), b.second + 1e-9) << vp;
    EXPECT_GT(e["translation_norm_m"].get<double>(), 0.0) << vp;
    expect_recorded_error_is_the_prior_minus_truth(m);
    EXPECT_FALSE(m.truth.contains("prior_sigma")) << "OS priors are bounded magnitudes, not sigmas";
  }
}

TEST(OsCapture, ExactPriorErrorSitsAtTheGivenBound) {
  CaptureRequest req = os_request("far", 12);
  req.prior_bound_translation_m = 0.20;
  req.prior_bound_rotation_deg = 20.0;
  req.prior_error_exact = true;
  const CaptureManifest m = write(req, "exact");
  const auto& e = m.truth["prior_error"];
  EXPECT_NEAR(e["translation_norm_m"].get<double>(), 0.20, 1e-12);
  EXPECT_NEAR(e["rotation_norm_deg"].get<double>(), 20.0, 1e-9);
  EXPECT_DOUBLE_EQ(e["bound"]["translation_m"].get<double>(), 0.20);
  expect_recorded_error_is_the_prior_minus_truth(m);
  // A zero bound gives the true pose as the prior.
  req.prior_bound_translation_m = 0.0;
  req.prior_bound_rotation_deg = 0.0;
  const CaptureManifest z = write(req, "zero");
  EXPECT_TRUE(z.prior_T_cam_target->isApprox(pose_from_json(z.truth["T_cam_target"], "truth"), 1e-12));
}

TEST(OsCapture, OccupancyModesAndTheServedSlot) {
  CaptureRequest req = os_request("far", 5);
  req.slot = 17;
  req.occupancy = {Occupancy::Mode::all, {}};
  CaptureManifest m = write(req, "all");
  EXPECT_EQ(*m.slot, 17);
  EXPECT_EQ(m.truth["slot"].get<int>(), 17);
  EXPECT_EQ(*m.occupied_slots, all_but(17));
  EXPECT_EQ(m.truth["occupied_slots"].get<std::vector<int>>(), all_but(17));
  EXPECT_EQ(m.truth["occupancy"], "all");

  req.occupancy = {Occupancy::Mode::none, {}};
  m = write(req, "none");
  EXPECT_TRUE(m.occupied_slots->empty());

  req.slot.reset();  // drawn among the empty slots
  req.occupancy = parse_occupancy("29,3,7", 30);
  m = write(req, "list");
  EXPECT_EQ(*m.occupied_slots, (std::vector<int>{3, 7, 29}));
  EXPECT_TRUE(*m.slot != 3 && *m.slot != 7 && *m.slot != 29);
  EXPECT_EQ(m.truth["slot"].get<int>(), *m.slot);

  req.occupancy = {};  // random: about half, never the served slot
  int full = 0;
  for (uint64_t seed = 1; seed <= 4; ++seed) {
    req.seed = seed;
    m = write(req, "random" + std::to_string(seed));
    const auto& occ = *m.occupied_slots;
    EXPECT_EQ(std::count(occ.begin(), occ.end(), *m.slot), 0);
    EXPECT_EQ(m.truth["slot"].get<int>(), *m.slot);
    full += static_cast<int>(occ.size());
  }
  EXPECT_GT(full, 4 * 8);
  EXPECT_LT(full, 4 * 22);
}

TEST(OsCapture, TheHeldTubeIsInTheTruthAndCanBeSwitchedOff) {
  const CaptureManifest m = write(os_request("close", 2), "tube_on");
  const auto& t = m.truth["held_tube"];
  ASSERT_TRUE(t["rendered"].get<bool>());
  const Icd& icd = small_context().icd;
  const Eigen::Vector3d to = icd.hand_eye.T_flange_cam.inverse() * icd.hand_eye.grasped_tube_axis_to;
  for (int k = 0; k < 3; ++k) EXPECT_NEAR(t["axis_to_cam_m"][k].get<double>(), to[k], 1e-12);
  EXPECT_DOUBLE_EQ(t["radius_m"].get<double>(), icd.hand_eye.grasped_tube_radius_m);

  SimContext off = small_context();
  off.config.held_tube = false;
  const fs::path dir = test::scratch_dir("os_capture_tube_off") / "cap";
  write_capture(off, os_request("close", 2), dir);
  const CaptureManifest n = read_capture(dir).manifest;
  EXPECT_FALSE(n.truth["held_tube"]["rendered"].get<bool>());
}

TEST(OsCapture, TheViewpointRollIsTheIcdRollPlusTheChosenArmRollOrTheGivenOne) {
  const Icd& icd = small_context().icd;
  CaptureRequest req = os_request("far", 8);
  req.slot = 15;  // a top slot: the camera goes upside down
  const CaptureManifest m = write(req, "roll_chosen");
  const double chosen = os_container::choose_arm_roll(icd, 15).roll_deg;
  EXPECT_DOUBLE_EQ(m.truth["arm_roll_deg"].get<double>(), chosen);
  EXPECT_DOUBLE_EQ(m.truth["roll_deg"].get<double>(), icd.viewpoints.targets.at("os_container").named.at("far").roll_deg + chosen);
  req.roll_deg = 0.0;
  const CaptureManifest z = write(req, "roll_zero");
  EXPECT_DOUBLE_EQ(z.truth["roll_deg"].get<double>(), 0.0);
  EXPECT_EQ(z.truth["roll_source"], "--roll-deg");
  EXPECT_FALSE(z.truth.contains("arm_roll_deg"));
  // The camera turned by the roll difference about its optical axis (the arm's positioning
  // error adds a few hundredths of a degree).
  const Pose a = pose_from_json(m.truth["T_cam_target"], "truth"), b = pose_from_json(z.truth["T_cam_target"], "truth");
  const Eigen::Matrix3d R = a.linear() * b.linear().transpose();
  const double about_z = std::atan2(R(1, 0), R(0, 0)) * 180.0 / std::numbers::pi;
  EXPECT_NEAR(std::abs(std::remainder(std::abs(about_z) - std::abs(chosen), 360.0)), 0.0, 0.5) << about_z << " vs " << chosen;
}

TEST(OsCapture, BadOsOptionsAreRejectedNamingTheOption) {
  CaptureRequest req = os_request("far", 1);
  req.slot = 30;
  expect_rejected(small_context(), req, "out of range", "os_slot");
  req.slot = 4;
  req.occupancy = parse_occupancy("1,4", 30);
  expect_rejected(small_context(), req, "served slot", "os_served_listed");
  req.occupancy = {};
  req.prior_bound_translation_m = -0.01;
  expect_rejected(small_context(), req, "--prior-bound-translation-m", "os_neg_t");
  req.prior_bound_translation_m.reset();
  req.prior_bound_rotation_deg = -1;
  expect_rejected(small_context(), req, "--prior-bound-rotation-deg", "os_neg_r");
  CaptureRequest bc = os_request("far", 1);
  bc.target = "bit_carousel";
  bc.occupancy = {Occupancy::Mode::all, {}};
  expect_rejected(small_context(), bc, "--occupancy", "os_bc_occupancy");
  bc.occupancy = {};
  bc.roll_deg = 90;
  expect_rejected(small_context(), bc, "--roll-deg", "os_bc_roll");
  bc.roll_deg.reset();
  bc.prior_error_exact = true;
  expect_rejected(small_context(), bc, "os_container only", "os_bc_exact");
  for (const std::string bad : {"", "3,x", "30", "-1", "2,2", "1,,2", "all,3"}) {
    try {
      parse_occupancy(bad, 30);
      ADD_FAILURE() << "accepted '" << bad << "'";
    } catch (const SimInputError& e) {
      EXPECT_NE(std::string(e.what()).find("--occupancy"), std::string::npos) << e.what();
    }
  }
}

TEST(OsCapture, SimConfigBoundsAreReadAndBadKeysNamed) {
  const fs::path dir = test::scratch_dir("os_capture_config");
  std::ofstream(dir / "ok.yaml") << "os_prior_error: {intermediate: {translation_m: 0.02, rotation_deg: 5}}\n"
                                    "held_tube: {enabled: false}\n";
  const SimConfig c = load_sim_config(dir / "ok.yaml");
  EXPECT_DOUBLE_EQ(c.os_prior_bound.at("intermediate").translation_m, 0.02);
  EXPECT_DOUBLE_EQ(c.os_prior_bound.at("close").rotation_deg, 3.3);  // default kept
  EXPECT_FALSE(c.held_tube);
  const SimConfig shipped = load_sim_config(fs::path(STA_SOURCE_DIR) / "config" / "sim" / "sim.yaml");
  EXPECT_DOUBLE_EQ(shipped.os_prior_bound.at("intermediate").translation_m, 0.013);
  EXPECT_DOUBLE_EQ(shipped.os_prior_bound.at("close").translation_m, 0.0025);
  EXPECT_TRUE(shipped.held_tube);
  const std::map<std::string, std::string> bad = {
      {"os_prior_error: {far: {translation_m: 0.1, rotation_deg: 5}}\n", "far"},
      {"os_prior_error: {close: {translation_m: -0.1, rotation_deg: 5}}\n", "os_prior_error.close.translation_m"},
      {"os_prior_error: {close: {translation_m: 0.1, rotation: 5}}\n", "rotation"},
      {"held_tube: {enabled: maybe}\n", "held_tube.enabled"},
      {"held_tube_typo: {enabled: true}\n", "held_tube_typo"}};
  for (const auto& [text, key] : bad) {
    std::ofstream(dir / "bad.yaml") << text;
    try {
      load_sim_config(dir / "bad.yaml");
      ADD_FAILURE() << text;
    } catch (const ConfigError& e) {
      EXPECT_NE(std::string(e.what()).find(key), std::string::npos) << e.what();
    }
  }
}

}  // namespace
}  // namespace sta::sim
