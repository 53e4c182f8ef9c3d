#include "algorithms/preprocess/exposure_control.hpp"

#include <algorithm>
#include <cmath>

namespace sta::preprocess {

namespace {
bool same_exposure(double a, double b) { return std::abs(a - b) <= 1e-6 * std::max(a, b); }
std::string us_text(double t) {
  char buf[48];
  std::snprintf(buf, sizeof buf, "%.6g us", t);
  return buf;
}
}  // namespace

const char* to_string(ExposurePhase phase) {
  switch (phase) {
    case ExposurePhase::highlight: return "highlight";
    case ExposurePhase::bracket: return "bracket";
    case ExposurePhase::done: return "done";
  }
  return "?";
}

ExposureController::ExposureController(const SensorModel& sensor, double exposure_min_us, double exposure_max_us,
                                       ExposureControlOptions options)
    : sensor_(sensor), min_us_(exposure_min_us), max_us_(exposure_max_us), options_(options) {
  if (!(min_us_ > 0 && max_us_ >= min_us_ && std::isfinite(max_us_)))
    throw PreprocessError("exposure limits " + us_text(min_us_) + " .. " + us_text(max_us_) +
                          " are invalid: need 0 < min <= max");
  if (!(options_.step > 1)) throw PreprocessError("exposure option step must be > 1");
  if (options_.max_bracket_frames < 1) throw PreprocessError("exposure option max_bracket_frames must be >= 1");
  if (!(options_.highlight_accept_low > 0 && options_.highlight_accept_low <= options_.highlight_target &&
        options_.highlight_target < 1))
    throw PreprocessError("exposure options need 0 < highlight_accept_low <= highlight_target < 1");
  // Validates the statistics options as well.
  (void)FrameStatisticsCalculator(sensor_, options_.statistics);
}

double ExposureController::clamp_exposure(double t) const { return std::clamp(t, min_us_, max_us_); }

double ExposureController::measurable_window_ratio() const {
  const double top = sensor_.saturation_dn() - sensor_.black_dn;
  return top / sensor_.signal_for_snr_dn(options_.measurable_snr);
}

int ExposureController::highlight_frame_bound() const {
  const double l0 = std::log(max_us_ / min_us_);
  const double w = std::log(measurable_window_ratio());
  const int bisections = l0 > w ? static_cast<int>(std::ceil(std::log2(l0 / w))) : 0;
  return 1 + bisections + 2 + 2;
}

void ExposureController::start(double start_us) {
  plan_ = ExposurePlan{};
  phase_ = ExposurePhase::highlight;
  lo_ = min_us_;
  hi_ = max_us_;
  lo_tested_ = hi_tested_ = false;
  bracket_next_ = 0;
  next_us_ = clamp_exposure(std::isfinite(start_us) && start_us > 0 ? start_us : min_us_);
}

std::optional<double> ExposureController::next_exposure() const {
  if (phase_ == ExposurePhase::done) return std::nullopt;
  return next_us_;
}

void ExposureController::feed(const FrameStatistics& stats) {
  if (phase_ == ExposurePhase::done) throw PreprocessError("exposure control: frame fed after the plan was complete");
  if (!(stats.exposure_us > 0)) throw PreprocessError("exposure control: frame statistics without an exposure");
  plan_.frames.push_back(stats);
  if (phase_ == ExposurePhase::highlight)
    feed_highlight(stats);
  else
    feed_bracket(stats);
}

void ExposureController::feed_highlight(const FrameStatistics& s) {
  ++plan_.highlight_frames;
  const double t = s.exposure_us;
  const double clip_signal = sensor_.clip_dn - sensor_.offset_dn(t);
  const bool too_bright = s.saturated_fraction() > options_.statistics.highlight_clip_fraction;
  const bool too_dark = !too_bright && s.highlight_signal_dn < sensor_.signal_for_snr_dn(options_.measurable_snr, t);
  const bool at_min = t <= min_us_ * (1 + 1e-9), at_max = t >= max_us_ * (1 - 1e-9);

  if (plan_.highlight_frames > highlight_frame_bound() + 2) {
    // A camera that does not behave linearly: stop with the longest unclipped frame seen
    // (or the shortest frame when all clipped).
    const FrameStatistics* best = nullptr;
    for (const auto& f : plan_.frames) {
      const bool unclipped = f.saturated_fraction() <= options_.statistics.highlight_clip_fraction;
      if (unclipped && (!best || f.exposure_us > best->exposure_us)) best = &f;
    }
    if (!best)
      best = &*std::min_element(plan_.frames.begin(), plan_.frames.end(),
                                [](const auto& a, const auto& b) { return a.exposure_us < b.exposure_us; });
    const FrameStatistics chosen = *best;
    finish_highlight(chosen.exposure_us, false,
                     "highlight search stopped at the frame cap; using the longest unclipped exposure");
    plan_bracket(chosen);
    return;
  }

  if (too_bright) {
    hi_ = std::min(hi_, t);
    hi_tested_ = true;
    if (at_min) {
      plan_.highlight_limit_hit = true;
      finish_highlight(t, true, "highlights clip even at the shortest exposure " + us_text(t));
      plan_bracket(s);
      return;
    }
  } else if (too_dark) {
    lo_ = std::max(lo_, t);
    lo_tested_ = true;
    if (at_max) {
      plan_.dark_limit_hit = true;
      finish_highlight(t, true, "highlights stay below target even at the longest exposure " + us_text(t));
      plan_bracket(s);
      return;
    }
  } else {
    // Measurable: accept, or predict from linearity.
    if (s.highlight_signal_dn >= options_.highlight_accept_low * clip_signal) {
      finish_highlight(t, true, "");
      plan_bracket(s);
      return;
    }
    const double predicted = clamp_exposure(t * options_.highlight_target * clip_signal / s.highlight_signal_dn);
    lo_ = std::max(lo_, t);
    lo_tested_ = true;
    if (same_exposure(predicted, t)) {  // wants more than the longest exposure
      plan_.dark_limit_hit = true;
      finish_highlight(t, true, "highlights stay below target even at the longest exposure " + us_text(t));
      plan_bracket(s);
      return;
    }
    // Never return to an exposure already known to clip.
    next_us_ = hi_tested_ && predicted >= hi_ ? std::sqrt(t * hi_) : predicted;
    return;
  }
  // Not measurable: bisect, or test an untested limit once the interval is narrow enough.
  const double ratio = hi_ / lo_;
  if (ratio <= measurable_window_ratio() && !lo_tested_)
    next_us_ = lo_;
  else if (ratio <= measurable_window_ratio() && !hi_tested_)
    next_us_ = hi_;
  else
    next_us_ = std::sqrt(lo_ * hi_);
}

void ExposureController::finish_highlight(double t, bool converged, const std::string& note) {
  plan_.t_highlight_us = t;
  plan_.highlight_converged = converged;
  if (!note.empty()) plan_.notes.push_back(note);
}

bool ExposureController::shadow_ok(const FrameStatistics& s) const {
  return s.noise_floor_fraction() <= options_.statistics.shadow_fraction;
}

double ExposureController::shadow_target_us(const FrameStatistics& s) const {
  const double t = s.exposure_us;
  const double floor_dn = sensor_.signal_for_snr_dn(options_.statistics.shadow_snr, t);
  // Below ~3 sigma of read noise the quantile is unmeasurable: treat it as 3 sigma, which
  // makes the estimate a lower bound (the check after the planned frames extends it).
  const double measurable = sensor_.signal_for_snr_dn(3.0, t);
  return t * floor_dn / std::max(s.shadow_signal_dn, measurable);
}

void ExposureController::plan_bracket(const FrameStatistics& s) {
  // `s` is the frame at t_highlight: it is the bracket's first frame.
  plan_.bracket_us.assign(1, plan_.t_highlight_us);
  bracket_next_ = 1;
  if (shadow_ok(s)) {
    plan_.t_shadow_us = plan_.t_highlight_us;
    plan_.t_shadow_estimate_us = plan_.t_highlight_us;
  } else {
    plan_.t_shadow_estimate_us = shadow_target_us(s);
    double t = plan_.t_highlight_us;
    while (t < plan_.t_shadow_estimate_us * (1 - 1e-9) && t < max_us_ &&
           static_cast<int>(plan_.bracket_us.size()) < options_.max_bracket_frames) {
      t = clamp_exposure(t * options_.step);
      plan_.bracket_us.push_back(t);
    }
    plan_.t_shadow_us = plan_.bracket_us.back();
    if (plan_.t_shadow_us < plan_.t_shadow_estimate_us * (1 - 1e-9)) {
      plan_.shadow_limit_hit = true;
      plan_.notes.push_back("shadows need " + us_text(plan_.t_shadow_estimate_us) + " but the bracket stops at " +
                            us_text(plan_.t_shadow_us) + " (exposure limit or frame cap)");
    }
  }
  if (bracket_next_ >= plan_.bracket_us.size()) {
    phase_ = ExposurePhase::done;
  } else {
    phase_ = ExposurePhase::bracket;
    next_us_ = plan_.bracket_us[bracket_next_];
  }
}

void ExposureController::feed_bracket(const FrameStatistics& s) {
  ++bracket_next_;
  const bool last_planned = bracket_next_ >= plan_.bracket_us.size();
  const bool ok = shadow_ok(s);
  if (ok && !last_planned) {  // shadows already exposed: the rest of the plan is not needed
    plan_.bracket_us.resize(bracket_next_);
    plan_.t_shadow_us = plan_.bracket_us.back();
    plan_.notes.push_back("shadows exposed at " + us_text(s.exposure_us) + ", bracket shortened");
    phase_ = ExposurePhase::done;
    return;
  }
  if (!last_planned) {
    next_us_ = plan_.bracket_us[bracket_next_];
    return;
  }
  if (!ok && plan_.bracket_us.size() > 1) {
    // The estimate was a lower bound: extend while the limits allow.
    const double t = plan_.bracket_us.back();
    if (t < max_us_ * (1 - 1e-9) && static_cast<int>(plan_.bracket_us.size()) < options_.max_bracket_frames) {
      const double next = clamp_exposure(t * options_.step);
      plan_.bracket_us.push_back(next);
      plan_.t_shadow_us = next;
      plan_.t_shadow_estimate_us = std::max(plan_.t_shadow_estimate_us, shadow_target_us(s));
      plan_.bracket_extended = true;
      next_us_ = next;
      return;
    }
    if (!plan_.shadow_limit_hit) {
      plan_.shadow_limit_hit = true;
      plan_.notes.push_back("shadows still in the noise floor at " + us_text(t) + " (exposure limit or frame cap)");
    }
  }
  phase_ = ExposurePhase::done;
}

}  // namespace sta::preprocess
