// Flat-field correction map: the inverse of each pixel's relative response (vignetting and,
// when the flat frame is clean enough, PRNU), normalised to 1 at the optical centre so that
// corrected radiance reads as "what a centre pixel would collect". Built once per camera,
// applied inside the HDR merge pass (one multiply per pixel).
#pragma once

#include "algorithms/model/icd_types.hpp"
#include "algorithms/preprocess/sensor_model.hpp"

#include <opencv2/core.hpp>

#include <string>

namespace sta::preprocess {

struct FlatField {
  cv::Mat inverse_response;  // CV_32F, camera size: multiply black-removed signal by this
  std::string source;        // "vignetting model" or "flat frame (smooth)" / "flat frame (per pixel)"
  bool per_pixel = false;    // true: PRNU corrected pixel by pixel from the flat frame
  // Flat frame only: relative high-frequency scatter of the flat around its smooth shape,
  // and the part of it attributed to the flat's own noise (scatter^2 - prnu^2).
  double flat_scatter_rms = 0.0;
  double flat_noise_rms = 0.0;
};

// From the ICD's calibrated vignetting V(r) = 1 + a1 r^2 + a2 r^4.
FlatField flat_field_from_vignetting(const CameraModel& camera);

// From a flat-field frame of a uniform target (CV_16UC1 raw DN, camera size). The smooth
// shape is a degree-4 2-D polynomial fitted to the frame's block means (it holds the ICD
// vignetting model exactly, decentred or not); the per-pixel map is
// used instead only when the flat's own noise is below the ICD's PRNU (otherwise dividing
// by it would add more noise than the PRNU it removes). Throws PreprocessError naming
// `what` when the frame has the wrong size or type, or is clipped or black in places.
FlatField flat_field_from_frame(const cv::Mat& flat_dn, const CameraModel& camera,
                                const std::string& what = "flat-field frame");

}  // namespace sta::preprocess
