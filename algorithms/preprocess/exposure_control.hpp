// Exposure control as a pure state machine: it proposes an exposure, is fed the statistics
// of the frame taken at it, and ends with a plan. No camera, no clock.
//
// 1. Highlight search for t_highlight: at most `highlight_clip_fraction` of the pixels
//    clip, and the 1 - clip_fraction quantile sits near `highlight_target` of the clip
//    signal. A frame is "measurable" when that quantile lies between the SNR-16 signal and
//    saturation (a window of width R_w ~ 40x in exposure); then the sensor's linearity
//    predicts t_highlight in one step. Otherwise the frame only says "too bright" or "too
//    dark" and the search bisects [lo, hi] geometrically, jumping to an untested exposure
//    limit once hi/lo <= R_w. Frame bound (docs/preprocessing.md):
//      N <= 1 + ceil(log2(ln(t_max/t_min) / ln R_w)) + 2 + 2
//    (start, bisections, limit jump + one midpoint, prediction + one correction).
// 2. Shadow check on the t_highlight frame: when more than `shadow_fraction` of the pixels
//    have signal SNR < shadow_snr (the noise floor, from the ICD read noise, gain, black
//    level), t_shadow = t_highlight * floor / (shadow quantile signal) (a lower bound when
//    that quantile is lost in the read noise), and the bracket runs from t_highlight up to
//    t_shadow in x`step` (x4 = +2 EV) steps, both ends included, inside the limits. After
//    the planned frames the longest one is checked again and the bracket is extended by
//    further steps while the check fails and the limits allow.
#pragma once

#include "algorithms/preprocess/frame_statistics.hpp"
#include "algorithms/preprocess/sensor_model.hpp"

#include <optional>
#include <string>
#include <vector>

namespace sta::preprocess {

struct ExposureControlOptions {
  StatisticsOptions statistics;
  double highlight_target = 0.8;       // of the clip signal, for the highlight quantile
  double highlight_accept_low = 0.6;   // accepted without another frame from here up to saturation
  double measurable_snr = 16.0;        // highlight quantile below this SNR: "too dark" to predict from
  double step = 4.0;                   // bracket ratio (+2 EV)
  int max_bracket_frames = 8;
};

enum class ExposurePhase { highlight, bracket, done };
const char* to_string(ExposurePhase phase);

struct ExposurePlan {
  double t_highlight_us = 0.0;
  double t_shadow_us = 0.0;              // the last (longest) bracket exposure
  double t_shadow_estimate_us = 0.0;     // what the shadow check asked for (may exceed the limit)
  std::vector<double> bracket_us;        // t_highlight first, x step upwards
  bool highlight_converged = false;      // false only when the frame cap stopped the search
  bool highlight_limit_hit = false;      // even the shortest exposure clips more than allowed
  bool dark_limit_hit = false;           // even the longest exposure leaves the highlights below target
  bool shadow_limit_hit = false;         // t_shadow was clipped by the exposure limit or frame cap
  bool bracket_extended = false;         // the shadow check asked for more frames after the plan
  int highlight_frames = 0;              // frames the highlight search took
  std::vector<FrameStatistics> frames;   // every frame fed, in order
  std::vector<std::string> notes;        // limit hits and decisions, for the operator
};

class ExposureController {
 public:
  ExposureController(const SensorModel& sensor, double exposure_min_us, double exposure_max_us,
                     ExposureControlOptions options = {});

  // Starts a new search from `start_us` (clamped to the limits).
  void start(double start_us);
  [[nodiscard]] ExposurePhase phase() const { return phase_; }
  // The exposure to take next; nullopt when the plan is complete.
  [[nodiscard]] std::optional<double> next_exposure() const;
  // Statistics of the frame taken for next_exposure() (exposure_us = the applied exposure).
  void feed(const FrameStatistics& stats);
  [[nodiscard]] const ExposurePlan& plan() const { return plan_; }

  // The highlight search's frame bound for these limits (see the header comment).
  [[nodiscard]] int highlight_frame_bound() const;
  [[nodiscard]] const ExposureControlOptions& options() const { return options_; }
  // Exposure ratio over which a frame's highlight quantile is measurable (R_w).
  [[nodiscard]] double measurable_window_ratio() const;

 private:
  void feed_highlight(const FrameStatistics& s);
  void feed_bracket(const FrameStatistics& s);
  void finish_highlight(double t, bool converged, const std::string& note);
  void plan_bracket(const FrameStatistics& s);
  [[nodiscard]] bool shadow_ok(const FrameStatistics& s) const;
  [[nodiscard]] double shadow_target_us(const FrameStatistics& s) const;
  [[nodiscard]] double clamp_exposure(double t) const;

  SensorModel sensor_;
  double min_us_, max_us_;
  ExposureControlOptions options_;
  ExposurePhase phase_ = ExposurePhase::done;
  ExposurePlan plan_;
  double next_us_ = 0.0;
  double lo_ = 0.0, hi_ = 0.0;  // t_highlight lies in [lo, hi]
  bool lo_tested_ = false, hi_tested_ = false;
  size_t bracket_next_ = 0;  // index into plan_.bracket_us of the next frame to take
};

}  // namespace sta::preprocess
