// Contrast of a circular rim (a bolt socket, an OS slot's hole) in a preprocessed image, at
// a known pose: the figure that says whether the tonemapped image still shows the feature,
// independently of any detector.
//
// The rim is a circle on a plane of the target (centre, normal, radius, camera frame). Every
// pixel whose ray meets that plane in the inner band [inner_from, r - margin] or the outer
// band [r + margin, outer_to] is taken, raw (no interpolation, so its noise stays its own),
// and binned into angular sectors. Per sector: the step (outer mean - inner mean, in image
// units) and its ratio to the pixel noise. The margin keeps the blurred edge itself out of
// both bands. A rim is "clear" in a sector when the step has the expected sign and is at
// least `min_cnr` noise sigmas: what an edge detector needs to find it there.
#pragma once

#include "algorithms/model/icd_types.hpp"

#include <opencv2/core.hpp>

#include <Eigen/Core>

#include <optional>
#include <vector>

namespace sta::preprocess {

struct RimSpec {
  Eigen::Vector3d center_cam = Eigen::Vector3d::Zero();
  Eigen::Vector3d normal_cam = Eigen::Vector3d::UnitZ();
  double radius_m = 0.0;
  double inner_from_m = 0.0;  // the inner band starts here (e.g. past a tube cap inside the hole)
  double outer_to_m = 0.0;    // the outer band ends here (e.g. the chamfer's or head's outer rim)
  int polarity = +1;          // +1: darker inside
};

struct RimContrastOptions {
  int sectors = 16;
  double margin_px = 0.0;     // kept clear on both sides of the rim (image pixels); caller: ~1.5 blur widths
  double min_cnr = 5.0;
  int min_pixels_per_band = 6;  // per sector; a sector with fewer is "unmeasured"
};

struct RimContrast {
  double radius_px = 0.0;          // apparent radius (mean distance of the rim's projection to its centre)
  double noise_sigma = 0.0;        // robust per-pixel noise (image units), from both bands' residuals
  std::vector<double> step;        // per sector, polarity applied (positive = the expected sign); NaN unmeasured
  std::vector<double> cnr;         // step / noise_sigma; NaN unmeasured
  int sectors_measured = 0, sectors_clear = 0;
  double median_step = 0.0, min_cnr = 0.0, median_cnr = 0.0;
  double saturated_fraction = 0.0; // of the band pixels flagged in `invalid`
};

// `image` CV_32F (e.g. the tonemapped image, 0..1) or CV_8U; `invalid` CV_8U or empty.
// nullopt when the rim is not wholly in the frame, faces away, or its bands are empty at
// this scale (margin wider than the band).
std::optional<RimContrast> measure_rim_contrast(const cv::Mat& image, const cv::Mat& invalid, const CameraModel& cam,
                                                const RimSpec& rim, const RimContrastOptions& opt);

}  // namespace sta::preprocess
