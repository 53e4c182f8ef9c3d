// Runs the pure exposure control (algorithms/preprocess/exposure_control.hpp) against a live
// sta::Camera: sets each exposure, grabs, verifies that the frame was taken at the exposure
// the camera accepted (stale frames from before the change are discarded and retaken), feeds
// the frame statistics, and returns the bracket frames with the plan and every limit hit.
// The daemon publishes the progress callback's reports.
#pragma once

#include "algorithms/model/icd_types.hpp"
#include "algorithms/preprocess/exposure_control.hpp"
#include "drivers/camera/camera.hpp"

#include <chrono>
#include <functional>
#include <stdexcept>
#include <string>
#include <vector>

namespace sta::acquisition {

class AcquisitionError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// The camera acknowledged an exposure but its frames say they were taken at another (after
// every retake): "exposure not applied: ...".
class ExposureNotApplied : public AcquisitionError {
 public:
  explicit ExposureNotApplied(const std::string& what) : AcquisitionError("exposure not applied: " + what) {}
};

struct AcquisitionOptions {
  preprocess::ExposureControlOptions exposure;
  double start_exposure_us = 0.0;  // 0: the geometric middle of the exposure range
  std::chrono::milliseconds grab_timeout{10000};
  int max_retakes = 3;             // per frame, for frames not taken at the requested exposure
  // What the camera may round a requested exposure by (the larger of the two).
  double rounding_tolerance_us = 1.0;
  double rounding_tolerance_rel = 0.005;
};

struct AcquiredFrame {
  Frame frame;                          // CV_16U raw DN
  preprocess::FrameStatistics stats;
  double planned_us = 0.0;              // what the plan asked for
  double applied_us = 0.0;              // what the camera reported for this frame
  int retakes = 0;                      // frames discarded before this one
};

struct AcquisitionProgress {
  preprocess::ExposurePhase phase;
  int frame_number = 0;                 // 1-based, all frames taken so far
  double planned_us = 0.0;
  const preprocess::FrameStatistics* stats = nullptr;
  std::string message;
};

struct AcquisitionResult {
  preprocess::ExposurePlan plan;
  std::vector<AcquiredFrame> bracket;   // in plan order (t_highlight first, then x4 steps)
  int frames_grabbed = 0;               // every frame, search and retakes included
  int frames_rejected = 0;              // taken at the wrong exposure and retaken
  double exposure_min_us = 0.0, exposure_max_us = 0.0;  // limits used (camera within ICD)

  [[nodiscard]] std::vector<cv::Mat> images() const;
  [[nodiscard]] std::vector<double> exposures_us() const;
};

class ExposureSequencer {
 public:
  using ProgressFn = std::function<void(const AcquisitionProgress&)>;

  ExposureSequencer(Camera& camera, const CameraModel& model, AcquisitionOptions options = {});

  // Throws ExposureNotApplied (frames at another exposure than the accepted one after
  // max_retakes), AcquisitionError (wrong pixel format, an exposure rounded beyond tolerance)
  // or CameraError from the device.
  AcquisitionResult acquire(const ProgressFn& progress = {});

 private:
  AcquiredFrame take(double planned_us, AcquisitionResult& result);

  Camera& camera_;
  preprocess::SensorModel sensor_;
  AcquisitionOptions options_;
  preprocess::FrameStatisticsCalculator stats_;
};

}  // namespace sta::acquisition
