// Bit Carousel localization (issue 5): bolt detection, ring-model RANSAC, Kuhn-Munkres
// assignment, PnP on the static outer ring, glove refinement, pose uncertainty.
// Pure: a preprocessed image, the ICD models and the prior in; estimates out.
#pragma once

#include "algorithms/common/circle_pnp.hpp"
#include "algorithms/common/stage_trace.hpp"
#include "algorithms/model/icd_types.hpp"

#include <opencv2/core.hpp>

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

namespace sta::bit_carousel {

// The prior's 1-sigma uncertainty per axis (arm/viewpoints.yaml prior_error).
struct PriorUncertainty {
  double translation_m = 0.020;
  double rotation_rad = 0.0524;  // 3 deg
};

// Apparent bolt size in the image implied by the prior and its uncertainty (radii in
// full-resolution pixels; "head" is the equivalent radius sqrt(A/pi) of the bright annulus).
struct ExpectedBoltSize {
  double socket_nominal = 0, socket_min = 0, socket_max = 0;
  double head_nominal = 0;   // outer radius of the head
  double annulus_min = 0, annulus_max = 0;
  double blur_px = 0;        // defocus blur-circle diameter combined with the diffraction PSF
  double min_axis_ratio = 1; // smallest minor/major ratio a bolt can show (foreshortening)
};
ExpectedBoltSize expected_bolt_size(const CameraModel& cam, const BitCarouselModel& model, const Pose& prior,
                                    const PriorUncertainty& sigma);

struct BoltDetection {
  Eigen::Vector2d rough_px = Eigen::Vector2d::Zero();  // blob centroid (full-resolution pixels)
  Eigen::Vector2d center_px = Eigen::Vector2d::Zero();  // socket ellipse centre, image pixels
  Eigen::Vector2d center_undist_px = Eigen::Vector2d::Zero();  // from the undistorted edge points
  double sigma_px = 0.0;          // 1-sigma per axis of center_px; infinite: found, centre not measured
  double socket_radius_px = 0.0;  // from the dark blob's area
  double annulus_radius_px = 0.0; // equivalent radius of the bright blob
};

struct DetectorStats {
  int pyramid_level = 0;
  cv::Rect region;  // the image region searched (full-resolution pixels)
  int dark_blobs = 0, bright_blobs = 0, pairs = 0, refined = 0;
};

// Where the bolts can be for a prior off by up to three sigmas (image pixels, clipped).
cv::Rect bolt_search_region(const CameraModel& cam, const BitCarouselModel& model, const Pose& prior,
                            const PriorUncertainty& sigma, const ExpectedBoltSize& size);

// Concentric dark-in-bright circles of bolt size. `radiance` is the linear CV_32F image
// (distorted, as the camera saw it); `invalid` (CV_8U, non-zero = unusable) may be empty;
// `region` (empty: the whole image) bounds the search.
std::vector<BoltDetection> detect_bolts(const cv::Mat& radiance, const cv::Mat& invalid, const CameraModel& cam,
                                        const BitCarouselModel& model, const ExpectedBoltSize& size,
                                        DetectorStats* stats = nullptr, const cv::Rect& region = cv::Rect());

struct LocalizerOptions {
  PriorUncertainty prior_sigma;
  CirclePnpOptions pnp;  // variant: centre model and distortion handling
  int ransac_max_iterations = 2000;
  std::uint64_t seed = 5;  // RANSAC is deterministic for a given input and seed
  // Fewer matched static bolts than this: alarm (< 4: failed). Five coplanar bolts leave four
  // redundant measurements for the chi-square check; the close viewpoint sees only part of the ring.
  int min_static_ok = 5;
  // Added in quadrature to each centre's noise sigma: what the noise-only covariance of the
  // edge fit cannot see (defocus PSF not Gaussian, decal and rim-height assumptions, the
  // calibration's own sub-pixel error). Without it the pose sigmas of sharp close-range
  // bolts fell to a few thousandths of a pixel's worth and a 0.0003 deg roll error read as
  // a 5-sigma confident wrong answer.
  double feature_sigma_floor_px = 0.01;
};

struct GloveMarkMatch {
  int mark = -1;
  Eigen::Vector2d predicted_px = Eigen::Vector2d::Zero();  // nominal glove, estimated pose
  Eigen::Vector2d detected_px = Eigen::Vector2d::Zero();
  double sigma_px = 0.0;  // 1-sigma of the detected centre (the edge fit's own)
};

// The pose fields (PoseEstimate) come from the static bolts; the rest is the glove and diagnostics.
struct Localization : PoseEstimate {
  std::optional<Eigen::Vector2d> glove_offset_mm;
  // The marks' own scatter, plus the pose's measurement covariance and the calibration
  // uncertainty carried through the offset (the offset is measured relative to the pose).
  Eigen::Matrix2d glove_covariance_mm2 = Eigen::Matrix2d::Zero();
  Eigen::Matrix2d glove_covariance_calibration_mm2 = Eigen::Matrix2d::Zero();  // the calibration part of it
  // Diagnostics and overlay material.
  std::vector<BoltDetection> detections;
  std::vector<std::pair<int, int>> static_matches;   // (model bolt index, detection index)
  std::vector<std::pair<int, int>> dynamic_matches;
  std::vector<Eigen::Vector2d> ring_model_px;        // instantiated 2D ring model (static, then dynamic)
  std::vector<GloveMarkMatch> glove_marks;
  double hub_rotation_deg = 0.0;                     // estimated modulo the hub's bolt spacing
  int ransac_iterations = 0;
  int guided_detections = 0;  // static bolts found only by the search where the pose put them
  DetectorStats detector;
  ExpectedBoltSize expected;
  StageTrace trace;  // every stage that ran, its time, and the one that ended the chain
  // Phase times from the trace: detect; ring model + assign; pose through hub; glove + status.
  double detect_ms = 0, match_ms = 0, pose_ms = 0, glove_ms = 0;
};

// The whole chain on one preprocessed image (the stages: stages.hpp).
Localization localize(const cv::Mat& radiance, const cv::Mat& invalid, const CameraModel& cam,
                      const BitCarouselModel& model, const Pose& prior_T_cam_target, const LocalizerOptions& opt);

}  // namespace sta::bit_carousel
