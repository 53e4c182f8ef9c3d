// "Localize a capture": frames -> preprocessing -> the target's localizer -> sta-result/1.
// The very code the daemon runs after an acquisition, the offline `sta-localize` and
// `sta-eval`. Targets whose localizer has not landed answer `failed` and say so.
#pragma once

#include "algorithms/bit_carousel/bit_carousel_localizer.hpp"
#include "algorithms/preprocess/preprocessor.hpp"
#include "protocol/capture/capture_format.hpp"

#include <opencv2/core.hpp>

#include <filesystem>
#include <optional>
#include <vector>

namespace sta {

struct LocalizeOptions {
  bit_carousel::LocalizerOptions bit_carousel;
};

// The localizer options the ICD implies (the prior's uncertainty from arm/viewpoints.yaml).
LocalizeOptions localize_options_from_icd(const Icd& icd);

struct PreprocessedCapture {
  preprocess::PreprocessedImage image;  // view 0
  cv::Mat invalid;                      // CV_8U, non-zero where no frame measured the pixel
  double load_ms = 0, preprocess_ms = 0;
};

// Capture folders (holding capture.json) at or below `root`, sorted: a dataset. Throws
// CaptureError naming `root` when it is not a folder or holds no capture.
std::vector<std::filesystem::path> find_capture_dirs(const std::filesystem::path& root);

// Decodes view 0's frames (and the flat field) and preprocesses them. Throws CaptureError
// naming the file when a frame cannot be decoded or does not fit the camera model.
PreprocessedCapture preprocess_capture(const Capture& capture);

struct LocalizeDetail {
  std::optional<bit_carousel::Localization> bit_carousel;
  double localize_ms = 0;
};

// Dispatches to the target's localizer. Never reads the capture's truth.
LocalizationResult localize_preprocessed(const Capture& capture, const Icd& icd, const PreprocessedCapture& pre,
                                         const LocalizeOptions& opt, LocalizeDetail* detail = nullptr);

// Both steps.
LocalizationResult localize_capture(const Capture& capture, const Icd& icd, const LocalizeOptions& opt,
                                    LocalizeDetail* detail = nullptr, PreprocessedCapture* pre_out = nullptr);

// Operator overlay (BGR, 8 bit): detections, the instantiated ring model and its matches,
// the reprojected static ring for the estimated pose, the glove marks.
cv::Mat bit_carousel_overlay(const PreprocessedCapture& pre, const CameraModel& cam, const BitCarouselModel& model,
                             const bit_carousel::Localization& loc);

}  // namespace sta
