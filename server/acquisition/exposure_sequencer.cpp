#include "server/acquisition/exposure_sequencer.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>

namespace sta::acquisition {

namespace {
std::string us_text(double t) {
  char buf[48];
  std::snprintf(buf, sizeof buf, "%.6g us", t);
  return buf;
}
}  // namespace

std::vector<cv::Mat> AcquisitionResult::images() const {
  std::vector<cv::Mat> out;
  for (const auto& f : bracket) out.push_back(f.frame.image);
  return out;
}

std::vector<double> AcquisitionResult::exposures_us() const {
  std::vector<double> out;
  for (const auto& f : bracket) out.push_back(f.applied_us);
  return out;
}

ExposureSequencer::ExposureSequencer(Camera& camera, const CameraModel& model, AcquisitionOptions options)
    : camera_(camera),
      sensor_(preprocess::SensorModel::from_camera(model)),
      options_(options),
      stats_(sensor_, options.exposure.statistics) {
  if (options_.max_retakes < 0) throw AcquisitionError("acquisition option max_retakes must be >= 0");
}

AcquiredFrame ExposureSequencer::take(double planned_us, AcquisitionResult& result) {
  const double accepted = camera_.set_exposure_us(planned_us);
  const double tol = std::max(options_.rounding_tolerance_us, options_.rounding_tolerance_rel * planned_us);
  if (!(std::abs(accepted - planned_us) <= tol))
    throw AcquisitionError("camera accepted exposure " + us_text(accepted) + " for the planned " + us_text(planned_us) +
                           " (more than rounding: tolerance " + us_text(tol) + ")");
  AcquiredFrame af;
  af.planned_us = planned_us;
  for (int attempt = 0;; ++attempt) {
    Frame f = camera_.grab(options_.grab_timeout);
    ++result.frames_grabbed;
    // The frame must carry the exposure the camera accepted (a frame from before the change
    // carries the old one). Rounding is already inside `accepted`.
    const bool right = std::abs(f.exposure_us - accepted) <= 1e-6 * std::max(1.0, accepted);
    if (right) {
      if (f.image.type() != CV_16UC1)
        throw AcquisitionError("camera delivered " + std::string(to_string(f.format)) +
                               " frames: the exposure control needs 12/16-bit raw DN (mono12 or mono16)");
      af.applied_us = f.exposure_us;
      af.stats = stats_.compute(f.image, f.exposure_us);
      af.frame = std::move(f);
      af.retakes = attempt;
      return af;
    }
    ++result.frames_rejected;
    if (attempt >= options_.max_retakes)
      throw ExposureNotApplied("camera frame " + std::to_string(f.frame_id) + " reports exposure " +
                               us_text(f.exposure_us) + " instead of " + us_text(accepted) + " after " +
                               std::to_string(attempt + 1) + " tries");
  }
}

AcquisitionResult ExposureSequencer::acquire(const ProgressFn& progress) {
  AcquisitionResult result;
  const CameraInfo info = camera_.info();
  result.exposure_min_us = std::max(info.exposure_min_us, 0.0);
  result.exposure_max_us = info.exposure_max_us;
  if (!(result.exposure_min_us > 0 && result.exposure_max_us >= result.exposure_min_us))
    throw AcquisitionError("camera reports exposure limits " + us_text(info.exposure_min_us) + " .. " +
                           us_text(info.exposure_max_us));
  preprocess::ExposureController ctl(sensor_, result.exposure_min_us, result.exposure_max_us, options_.exposure);
  const double start = options_.start_exposure_us > 0 ? options_.start_exposure_us
                                                       : std::sqrt(result.exposure_min_us * result.exposure_max_us);
  ctl.start(start);

  // Search frames are kept until the search ends: t_highlight is one of them (the last,
  // unless the frame cap stopped the search) and opens the bracket.
  std::vector<AcquiredFrame> search;
  while (const auto planned = ctl.next_exposure()) {
    const preprocess::ExposurePhase phase = ctl.phase();
    AcquiredFrame af = take(*planned, result);
    ctl.feed(af.stats);
    if (progress) {
      AcquisitionProgress p;
      p.phase = phase;
      p.frame_number = result.frames_grabbed;
      p.planned_us = *planned;
      p.stats = &af.stats;
      p.message = std::string(preprocess::to_string(phase)) + " frame at " + us_text(af.applied_us) + ": " +
                  std::to_string(af.stats.saturated) + " saturated, " + std::to_string(af.stats.in_noise_floor) +
                  " in the noise floor of " + std::to_string(af.stats.pixels);
      progress(p);
    }
    if (phase == preprocess::ExposurePhase::highlight) {
      search.push_back(std::move(af));
      if (ctl.phase() != preprocess::ExposurePhase::highlight) {
        const double t_h = ctl.plan().t_highlight_us;
        const auto it = std::find_if(search.rbegin(), search.rend(), [&](const AcquiredFrame& s) {
          return s.applied_us == t_h;
        });
        if (it == search.rend()) throw AcquisitionError("internal: no search frame at t_highlight " + us_text(t_h));
        result.bracket.push_back(std::move(*it));
        search.clear();
      }
    } else {
      result.bracket.push_back(std::move(af));
    }
  }
  result.plan = ctl.plan();
  result.bracket.resize(std::min(result.bracket.size(), result.plan.bracket_us.size()));
  if (result.bracket.size() != result.plan.bracket_us.size())
    throw AcquisitionError("internal: bracket has " + std::to_string(result.bracket.size()) + " frames for a plan of " +
                           std::to_string(result.plan.bracket_us.size()));
  return result;
}

}  // namespace sta::acquisition
