#include "algorithms/common/pose_status.hpp"

#include <cmath>

namespace sta {

std::string to_string(LocalizationStatus s) {
  switch (s) {
    case LocalizationStatus::kOk: return "ok";
    case LocalizationStatus::kAlarm: return "alarm";
    case LocalizationStatus::kFailed: return "failed";
  }
  return "failed";
}

void StatusVerdict::alarm(std::string why) {
  if (status != LocalizationStatus::kOk) return;
  status = LocalizationStatus::kAlarm;
  reason = std::move(why);
}

StatusVerdict pose_status(const PoseEvidence& e, const PoseStatusRules& rules) {
  StatusVerdict v;
  const double dev_t = e.from_prior.translation_m.norm() / rules.prior_sigma_translation_m;
  const double dev_r = e.from_prior.rotation_rad.norm() / rules.prior_sigma_rotation_rad;
  if (e.support < rules.min_support) {
    v.alarm("only " + std::to_string(e.support) + " " + rules.features + " support the pose (" +
            std::to_string(rules.min_support) + " are needed for a trusted answer)");
  } else if (e.rms_px > rules.max_rms_px) {
    v.alarm("the " + rules.features + " fit the pose with " + std::to_string(e.rms_px) + " px RMS, more than the " +
            std::to_string(rules.max_rms_px) + " px edge spread of the optics");
  } else if (dev_t > 6.0 * std::sqrt(3.0) || dev_r > 6.0 * std::sqrt(3.0)) {
    v.alarm("the pose is further from the prior than six prior sigmas per axis");
  }
  return v;
}

}  // namespace sta
