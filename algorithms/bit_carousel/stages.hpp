// The stages of the Bit Carousel localizer, each a pure function with a typed result, in the
// order `localize()` runs them (docs/bit-carousel.md, "Pipeline"):
//
//   detect         expected_bolt_size + detect_bolts (bit_carousel_localizer.hpp)
//   ring model     predict_ring: the 2D ring model from the prior and its tolerances
//   assign         assign_detections: RANSAC instance of the model (ransac_ring), hub
//                  rotation, Kuhn-Munkres between model points and detections
//   pose           fit_pose: circle PnP on the matched static bolts
//   re-associate   reassociate: matches redone with the exact projection of the pose
//   guided search  guided_search + adopt_guided_finds: missed bolts looked for where the
//                  pose puts them
//   outlier test   reject_outlier_bolts (the generic test: common/pose_outliers.hpp)
//   hub            hub_rotation_deg: the hub's rotation in the target frame
//   glove          refine_glove: the glove offset from its marks
//   status         carousel_status: the shared pose rules (common/pose_status.hpp) + glove
//
// A stage that can end the chain says why in its `stop` (common/stage_trace.hpp).
#pragma once

#include "algorithms/bit_carousel/bit_carousel_localizer.hpp"
#include "algorithms/common/conic_fit.hpp"
#include "algorithms/common/pose_status.hpp"
#include "algorithms/common/stage_trace.hpp"

#include <optional>
#include <utility>
#include <vector>

namespace sta::bit_carousel {

std::vector<Eigen::Vector2d> project_all(const CameraModel& cam, const Pose& T, const std::vector<Eigen::Vector3d>& pts);
std::vector<Eigen::Vector2d> detection_centers(const std::vector<BoltDetection>& detections);

// ---- ring model ----------------------------------------------------------------------

// The published 2D ring model: the prior projections of the bolt centres in polar
// coordinates about the least-squares circle through the static ones, radii normalised by
// that circle's radius. An instance is a circle (centre, radius) and a rotation.
struct RingModel {
  Eigen::Vector2d c0 = Eigen::Vector2d::Zero();
  double R0 = 0.0;
  std::vector<double> rho, phi;          // static bolts
  std::vector<double> rho_dyn, phi_dyn;  // hub bolts at the nominal hub rotation
  [[nodiscard]] Eigen::Vector2d point(double rho_i, double phi_i, const Circle2& c, double dphi) const {
    return c.center + c.radius * rho_i * Eigen::Vector2d(std::cos(phi_i + dphi), std::sin(phi_i + dphi));
  }
};

// nullopt when the static points give no circle.
std::optional<RingModel> build_ring_model(const std::vector<Eigen::Vector2d>& stat, const std::vector<Eigen::Vector2d>& dyn);

// The model and the bounds of its instances, all from the prior and its uncertainty.
struct RingPrediction : StageVerdict {
  RingModel ring;
  // Inlier threshold: the model's own shape error with the prior off by 3 sigmas, plus half
  // a socket radius, never more than 0.45 of the closest model-point spacing.
  double tau = 0.0;
  double r_lo = 0.0, r_hi = 0.0;  // instance radius range (the prior's depth range)
  double dphi_max = 0.0;          // instance rotation bound (3 sigma of roll + tau)
  int expected_visible = 0;       // static bolts the prior puts in the frame, at least 4
};
RingPrediction predict_ring(const CameraModel& cam, const BitCarouselModel& model, const Pose& prior,
                            const PriorUncertainty& sigma, const ExpectedBoltSize& expected);

// ---- assign --------------------------------------------------------------------------

struct RansacResult {
  Circle2 circle;
  double dphi = 0.0;
  int inliers = 0;
  double mean_error = 0.0;
  int iterations = 0;
};

// RANSAC over the detection centres: three detections define a circle, the irregular bolt
// angles fix the rotation, the instance is scored by its truncated squared errors (MSAC),
// then refitted on its inliers. Deterministic for a given input and `opt.seed`.
std::optional<RansacResult> ransac_ring(const RingPrediction& pred, const std::vector<Eigen::Vector2d>& det,
                                        const LocalizerOptions& opt);

struct RingAssignment : StageVerdict {
  int ransac_iterations = 0;  // 0 unless an instance explained 4 detections or more
  RansacResult instance;
  double hub_dphi_image = 0.0;              // hub turn against the nominal, image angle
  std::vector<Eigen::Vector2d> model_px;    // the instance's points: static, then hub
  std::vector<int> static_detection;        // per static bolt: detection index, -1 unmatched
  std::vector<std::pair<int, int>> dynamic_matches;  // (hub bolt, detection)
};
// Fewer than 4 detections or no instance explaining 4: stop.
RingAssignment assign_detections(const RingPrediction& pred, const std::vector<Eigen::Vector2d>& det,
                                 const LocalizerOptions& opt);

// ---- pose, re-associate, guided search, outlier test -------------------------------

// The static bolts' matches and the pose they give.
struct PoseFit : StageVerdict {
  std::vector<int> static_detection;    // per static bolt: detection index, -1 unmatched
  std::vector<CircleFeature> features;  // of the matched bolts, in bolt order
  std::optional<CirclePnpSolution> solution;
  [[nodiscard]] int matched() const;
};

// The PnP features of the matched static bolts, in bolt order.
std::vector<CircleFeature> bolt_features(const BitCarouselModel& model, const std::vector<BoltDetection>& detections,
                                         const std::vector<int>& static_detection, double sigma_floor_px);

// Circle PnP (global start, then refinement) on the matched static bolts; fewer than 4
// matches or no convergence: stop.
PoseFit fit_pose(const CameraModel& cam, const BitCarouselModel& model, const Pose& prior,
                 const std::vector<BoltDetection>& detections, std::vector<int> static_detection,
                 const LocalizerOptions& opt);

// Where pose T puts a static bolt's socket centre (`bolt_center`, target frame), in distorted
// pixels (where the detections are), by the exact projection.
Eigen::Vector2d predicted_socket(const CameraModel& cam, const BitCarouselModel& model, const Pose& T,
                                 const Eigen::Vector3d& bolt_center);

// Matches redone with the exact projection of the pose (gate: half a socket radius; a
// detection further off is some other object), then a refit. The fit is kept as it was
// when fewer than 4 bolts match or the refit fails.
PoseFit reassociate(PoseFit fit, const CameraModel& cam, const BitCarouselModel& model,
                    const std::vector<BoltDetection>& detections, const ExpectedBoltSize& expected,
                    const LocalizerOptions& opt);

struct GuidedFind {
  int bolt = -1;  // static bolt index
  BoltDetection detection;
  // The blurred-step fit measured its centre: the pose may use it. Otherwise found by the
  // ray fit only (sigma_px infinite), kept as a detection for the diagnostics.
  bool measured = false;
};
// Static bolts in the frame without a detection, looked for where pose T puts them.
std::vector<GuidedFind> guided_search(const cv::Mat& radiance, const cv::Mat& invalid, const CameraModel& cam,
                                      const BitCarouselModel& model, const Pose& T,
                                      const std::vector<int>& static_detection, const ExpectedBoltSize& expected);
// Appends every find to `detections`, matches the measured ones and refits; when the refit
// fails the fit stays as it was (the finds stay detections, unmatched).
PoseFit adopt_guided_finds(PoseFit fit, const std::vector<GuidedFind>& finds, std::vector<BoltDetection>& detections,
                           const CameraModel& cam, const BitCarouselModel& model, const LocalizerOptions& opt);

// The generic chi-square outlier test on the static bolts, down to `opt.min_static_ok`.
PoseFit reject_outlier_bolts(PoseFit fit, const CameraModel& cam, const LocalizerOptions& opt);

// ---- hub, glove, status ----------------------------------------------------------

// The hub's rotation in the target frame, modulo its bolt spacing, from the matched hub
// bolts' rays cut with the hub-bolt plane (0 without matches).
double hub_rotation_deg(const CameraModel& cam, const BitCarouselModel& model, const Pose& T,
                        const std::vector<std::pair<int, int>>& dynamic_matches, const std::vector<BoltDetection>& detections);

// Glove: bright mark circles on the glove face near their reprojection for the pose.
struct GloveResult {
  std::optional<Eigen::Vector2d> offset_m;  // measured centre - nominal, target x/y
  Eigen::Matrix2d cov_m2 = Eigen::Matrix2d::Zero();
  Eigen::Matrix2d cov_calibration_m2 = Eigen::Matrix2d::Zero();
  std::vector<GloveMarkMatch> marks;
  std::string problem;  // why there is no offset
};
GloveResult refine_glove(const cv::Mat& radiance, const cv::Mat& invalid, const CameraModel& cam,
                         const BitCarouselModel& model, const CirclePnpSolution& pose, const ExpectedBoltSize& bolt_size);

// The shared pose rules on the static bolts, then the glove's: not found, or beyond 1.5x
// its mechanical tolerance.
StatusVerdict carousel_status(const CirclePnpSolution& pose, int static_matched, const Pose& prior,
                              const GloveResult& glove, const BitCarouselModel& model, const ExpectedBoltSize& expected,
                              const LocalizerOptions& opt);

}  // namespace sta::bit_carousel
