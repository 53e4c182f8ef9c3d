// Status rules every target's localizer applies to its pose (sta-result/1 status): the answer
// is "ok" only when enough features agree with the model to the precision the optics allow
// and the pose is where the prior could put it. Target-specific rules (the Bit Carousel's
// glove, say) add to the verdict afterwards with `alarm`.
#pragma once

#include "algorithms/geometry/pose.hpp"

#include <string>

namespace sta {

enum class LocalizationStatus { kOk, kAlarm, kFailed };
std::string to_string(LocalizationStatus s);  // "ok", "alarm", "failed" (sta-result/1)

// A status and the one sentence that says why it is not ok. The first failing rule names the
// error: `alarm` lowers an ok verdict and leaves a worse one as it is.
struct StatusVerdict {
  LocalizationStatus status = LocalizationStatus::kOk;
  std::string reason;
  void alarm(std::string why);
};

struct PoseEvidence {
  int support = 0;      // features the pose rests on
  double rms_px = 0.0;  // their (unweighted) reprojection RMS
  PoseError from_prior; // the estimate against the prior
};

struct PoseStatusRules {
  std::string features = "features";  // what the features are called in the sentence ("static bolts")
  int min_support = 5;
  double max_rms_px = 0.0;  // the optics' edge spread: a fit worse than that is not the model
  double prior_sigma_translation_m = 0.0, prior_sigma_rotation_rad = 0.0;
};

// In this order: alarm with fewer than `min_support` features, with an RMS above
// `max_rms_px`, with the pose further from the prior than six prior sigmas per axis (the norm
// of the error over 6 sqrt(3) sigmas, translation or rotation).
StatusVerdict pose_status(const PoseEvidence& e, const PoseStatusRules& rules);

}  // namespace sta
