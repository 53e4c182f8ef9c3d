// The whole preprocessing of one stored or live bracket, with every per-camera table (flat
// field, remap) built once and every buffer reused:
//   frames (CV_16U DN) + exposures + camera model (+ flat frame)
//     -> radiance (CV_32F, electrons/s at the optical centre, flat-fielded)
//     -> flags (CV_8U PixelFlag: saturated everywhere / dark everywhere)
//     -> tonemapped (CV_32F 0..1 or CV_8U, what the detectors take; still distorted)
//     -> optionally the undistorted tonemapped image.
// Localization should detect on the DISTORTED tonemapped image and undistort the points
// (see docs/preprocessing.md for the measured comparison).
#pragma once

#include "algorithms/model/icd_types.hpp"
#include "algorithms/preprocess/flat_field.hpp"
#include "algorithms/preprocess/hdr_merge.hpp"
#include "algorithms/preprocess/sensor_model.hpp"
#include "algorithms/preprocess/tonemap.hpp"
#include "algorithms/preprocess/undistort.hpp"

#include <opencv2/core.hpp>

#include <optional>
#include <span>

namespace sta::preprocess {

struct PreprocessOptions {
  MergeOptions merge;
  TonemapOptions tonemap;
  int tonemap_depth = CV_32F;  // CV_32F (0..1) or CV_8U (0..255)
  bool undistort = false;      // also produce `undistorted` (the tonemapped image remapped)
};

struct PreprocessedImage {
  cv::Mat radiance;     // CV_32F e-/s
  cv::Mat flags;        // CV_8U PixelFlag
  cv::Mat tonemapped;   // CV_32F 0..1 or CV_8U
  cv::Mat undistorted;  // empty unless PreprocessOptions::undistort
  MergeStats merge;
  TonemapStats tonemap;
};

class Preprocessor {
 public:
  // flat_dn: optional raw flat-field frame; without it the ICD vignetting is used.
  explicit Preprocessor(const CameraModel& camera, const cv::Mat& flat_dn = cv::Mat(),
                        PreprocessOptions options = {});

  // Frames must have the camera's size. `out`'s buffers are reused across calls.
  void run(std::span<const cv::Mat> frames, std::span<const double> exposures_us, PreprocessedImage& out);

  [[nodiscard]] const CameraModel& camera() const { return camera_; }
  [[nodiscard]] const SensorModel& sensor() const { return sensor_; }
  [[nodiscard]] const FlatField& flat_field() const { return flat_; }
  [[nodiscard]] const Undistorter& undistorter() const;

 private:
  CameraModel camera_;
  SensorModel sensor_;
  PreprocessOptions options_;
  FlatField flat_;
  HdrMerger merger_;
  Tonemapper tonemapper_;
  LogRadiance log_;  // the merge pass's log radiance for the tonemap, reused across calls
  mutable std::optional<Undistorter> undistorter_;  // built on first use
};

}  // namespace sta::preprocess
