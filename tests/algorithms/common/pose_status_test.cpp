#include "algorithms/common/pose_status.hpp"

#include <gtest/gtest.h>

#include <cmath>

namespace sta {
namespace {

PoseStatusRules rules() {
  PoseStatusRules r;
  r.features = "slots";
  r.min_support = 5;
  r.max_rms_px = 1.5;
  r.prior_sigma_translation_m = 0.02;
  r.prior_sigma_rotation_rad = 0.05;
  return r;
}

PoseEvidence good() {
  PoseEvidence e;
  e.support = 8;
  e.rms_px = 0.2;
  e.from_prior.translation_m = Eigen::Vector3d(0.01, 0.0, 0.0);
  e.from_prior.rotation_rad = Eigen::Vector3d(0.0, 0.02, 0.0);
  return e;
}

TEST(PoseStatus, OkWhenEveryRuleHolds) {
  const auto v = pose_status(good(), rules());
  EXPECT_EQ(v.status, LocalizationStatus::kOk);
  EXPECT_TRUE(v.reason.empty());
  EXPECT_EQ(to_string(v.status), "ok");
}

TEST(PoseStatus, EachRuleAlarmsWithItsSentence) {
  auto e = good();
  e.support = 4;
  EXPECT_EQ(pose_status(e, rules()).reason, "only 4 slots support the pose (5 are needed for a trusted answer)");
  e = good();
  e.rms_px = 2.0;
  const auto v = pose_status(e, rules());
  EXPECT_EQ(v.status, LocalizationStatus::kAlarm);
  EXPECT_EQ(v.reason, "the slots fit the pose with 2.000000 px RMS, more than the 1.500000 px edge spread of the optics");
  // Six sigmas per axis on all three axes is the limit of the norm: just inside, just outside.
  e = good();
  e.from_prior.translation_m = Eigen::Vector3d::Constant(0.999 * 6.0 * 0.02);
  EXPECT_EQ(pose_status(e, rules()).status, LocalizationStatus::kOk);
  e.from_prior.translation_m = Eigen::Vector3d::Constant(1.001 * 6.0 * 0.02);
  EXPECT_EQ(pose_status(e, rules()).reason, "the pose is further from the prior than six prior sigmas per axis");
  e = good();
  e.from_prior.rotation_rad = Eigen::Vector3d(0.0, 0.0, 1.001 * 6.0 * std::sqrt(3.0) * 0.05);
  EXPECT_EQ(pose_status(e, rules()).status, LocalizationStatus::kAlarm);
}

TEST(PoseStatus, TheFirstFailingRuleNamesTheError) {
  auto e = good();
  e.support = 3;
  e.rms_px = 9.0;
  EXPECT_NE(pose_status(e, rules()).reason.find("only 3 slots"), std::string::npos);
  StatusVerdict v;
  v.alarm("first");
  v.alarm("second");
  EXPECT_EQ(v.reason, "first");
  StatusVerdict failed{LocalizationStatus::kFailed, "no pose"};
  failed.alarm("later");
  EXPECT_EQ(failed.status, LocalizationStatus::kFailed);
  EXPECT_EQ(failed.reason, "no pose");
}

}  // namespace
}  // namespace sta
