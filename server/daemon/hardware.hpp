// What the daemon drives and calls, assembled from the configuration by make_hardware()
// (server/daemon/backends.cpp): the camera and arm behind their interfaces, the acquisition
// and localization pipelines, and - in simulation only - the simulator's ground truth.
#pragma once

#include "drivers/arm/arm.hpp"
#include "drivers/camera/camera.hpp"
#include "protocol/capture/capture_format.hpp"
#include "server/daemon/archive.hpp"
#include "server/daemon/config.hpp"
#include "server/localize/localize_capture.hpp"

#include <nlohmann/json.hpp>

#include <atomic>
#include <functional>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <vector>

namespace sta::daemon {

// Thrown by pipeline steps that noticed an abort request.
class Aborted : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

using ProgressFn = std::function<void(const std::string& stage, double fraction, const std::string& message)>;

struct AcquisitionRequest {
  const AcquisitionConfig* config = nullptr;
  const std::atomic<bool>* abort = nullptr;
  ProgressFn progress;
};

// An auto-exposed HDR bracket of the current scene.
using BracketFn = std::function<std::vector<FrameToArchive>(Camera&, const AcquisitionRequest&)>;

struct LocalizationTiming {
  double preprocessing_ms = 0.0;
  double tables_ms = 0.0;  // of preprocessing: per-camera tables built (0 when cached)
  double localization_ms = 0.0;
  double overlay_ms = 0.0;
};
// Localizes one capture from view 0's images (the same code as sta-localize runs on the
// archived folder: `capture` is what read_capture will read back, `images` what its PNG files
// hold) and draws the operator overlay (empty when the target has none).
using LocalizeFn =
    std::function<LocalizationResult(const Capture&, const CaptureImages&, LocalizationTiming&, cv::Mat& overlay)>;

struct Hardware {
  std::unique_ptr<Camera> camera;
  std::unique_ptr<Arm> arm;
  CameraModel camera_model;            // the model of the frames the camera delivers
  std::optional<cv::Mat> flat_field;   // archived with every capture when configured
  HandEye hand_eye;
  BracketFn bracket;
  std::map<std::string, LocalizeFn> localizers;  // by target
  // Simulation only: the true T_base_target and scene parameters of a target, marked as truth.
  std::function<std::optional<nlohmann::json>(const std::string& target)> truth;
  // Simulation only: where the flange really is (the pose the camera renders from), so that
  // the error against truth is the localizer's, not the arm telemetry's noise.
  std::function<Pose()> true_T_base_flange;
  // Releases simulator resources after the camera and arm are gone (in that order).
  std::vector<std::function<void()>> teardown;

  Hardware() = default;
  Hardware(Hardware&&) = default;
  Hardware& operator=(Hardware&&) = default;
  ~Hardware();
};

// Builds the configured backends. Throws ConfigError (naming the key) for a backend that
// is not available in this build, and the drivers' errors when a device cannot be opened.
Hardware make_hardware(const DaemonConfig& config, const Icd& icd);

}  // namespace sta::daemon
