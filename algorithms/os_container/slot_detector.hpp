// OS container slot detection (issue 13), the published method then refined:
//   EDCircles (cv::ximgproc::EdgeDrawing::detectEllipses) on the tonemapped image finds the
//   circles of slot holes, boss chamfers, tube caps and cores, distractor bolts and plate
//   corners; DBSCAN (common/dbscan.hpp) groups them by centre; per cluster the circle of
//   greatest radius is the slot's boss (published); then the centre is refined on the edges of
//   the linear radiance (common/edge_circle.hpp) on the feature circle the content shows.
// Pure: images and the ICD model in, detections out.
#pragma once

#include "algorithms/common/conic_fit.hpp"
#include "algorithms/model/icd_types.hpp"

#include <opencv2/core.hpp>

#include <limits>
#include <optional>
#include <vector>

namespace sta::os_container {

// The prior's error bound as magnitudes (arm/viewpoints.yaml prior_error, far: 15 cm, 15 deg):
// the localizer must survive any error up to it.
struct PriorBound {
  double translation_m = 0.150;
  double rotation_rad = 0.2618;  // 15 deg
};

// Apparent sizes (full-resolution pixels) implied by the prior and its bound.
struct ExpectedSlotSize {
  double boss_nominal_px = 0, boss_min_px = 0, boss_max_px = 0;  // chamfer (boss) radius
  double hole_nominal_px = 0;
  double cap_nominal_px = 0;
  double blur_px = 0;         // defocus blur-circle diameter combined with the diffraction PSF
  double min_axis_ratio = 1;  // smallest minor/major ratio a slot can show (foreshortening)
};
ExpectedSlotSize expected_slot_size(const CameraModel& cam, const OsContainerModel& model, const Pose& prior,
                                    const PriorBound& bound);

enum class SlotContent { kUnknown, kEmpty, kTube };

struct SlotDetection {
  // The hole rim's centre, found from the cluster's circles (the largest first, as published;
  // a smaller one when the largest is a boss merged with its cast shadow), and that circle's
  // radius.
  Eigen::Vector2d rough_px = Eigen::Vector2d::Zero();
  double radius_px = 0.0;
  int cluster_size = 0;                                // EDCircles circles in the cluster
  SlotContent content = SlotContent::kUnknown;         // dark hole, or bright cap with a dark core
  // The refined centre of the circle that `content` names (empty or unknown: the hole rim on
  // the boss top; tube: the dark core on the cap, protrusion_m above it: the cap's own rim is
  // widened on one side by the tube's wall at any tilt), image pixels and undistorted pixels,
  // and its 1-sigma per axis (infinite: not refined, rough only). feature_radius_m and
  // feature_height_m say which circle it is.
  Eigen::Vector2d center_px = Eigen::Vector2d::Zero();
  Eigen::Vector2d center_undist_px = Eigen::Vector2d::Zero();
  double feature_radius_m = 0.0;  // radius of that circle on the target
  double feature_height_m = 0.0;  // its plane above the boss top (0 or the tube protrusion)
  double sigma_px = std::numeric_limits<double>::infinity();
};

struct DetectorOptions {
  double dbscan_eps_boss = 0.5;  // DBSCAN radius as a fraction of the expected boss radius
  bool refine = true;            // edge refinement on the radiance
};

struct DetectorStats {
  int pyramid_level = 0;  // EDCircles ran on this level (0 = full resolution)
  int circles = 0;        // EDCircles circles of any size
  int clusters = 0;
  int candidates = 0;     // clusters whose largest circle has a boss's size
  int refined = 0;
  double edges_ms = 0, cluster_ms = 0, refine_ms = 0;
};

// Does an edge fit agree with the edge the pixels show? Rays along the fitted ellipse's normals
// look for the strongest step of the named polarity in the log radiance within a few blur
// widths of it: in log a rim's step is the same on both sides of a cast shadow's edge, where
// in linear radiance its shaded part is many times weaker than the shadow's own edge (which
// the blurred-step fit, affine in its shading, then follows). The step found per ray must be a
// real one (a factor `min_step_ratio` across it). Their offsets from the fitted ellipse,
// least squares in a common offset and a centre shift (offset_i = c0 + n_i . shift), say where
// the edge's centre lies relative to the fit and how well the fit is known.
struct EdgeAgreement {
  int rays = 0;       // rays on usable pixels
  int with_edge = 0;  // of those, rays that found a real step of the polarity in the window
  Eigen::Vector2d shift_px = Eigen::Vector2d::Zero();  // the rays' edge centre minus the fit's
  double radius_offset_px = 0.0;                       // their common offset (outwards)
  double shift_sigma_px = std::numeric_limits<double>::infinity();  // per axis, from the residuals
  double residual_rms_px = std::numeric_limits<double>::quiet_NaN();
};
EdgeAgreement edge_agreement(const cv::Mat& radiance, const cv::Mat& invalid, const Ellipse2& fit, double blur_px,
                             int polarity = +1, int rays = 64, double min_step_ratio = 2.0);

// What a refined feature may claim given its edge fit (ellipse, centre sigma): nullopt when the
// fitted ellipse is not an edge on most of its length (not the named circle: a shadow's
// outline, a neighbour). A shift beyond what the rays' noise and their sampling bias explain
// means the fit was pulled (by a shadow edge across its band): by less than half a pixel the
// sigma covers the shift; by more the centre follows the rays' edge (re-cast about it until
// it stays) and its sigma is theirs, bias included.
struct AgreedCenter {
  Eigen::Vector2d shift_px = Eigen::Vector2d::Zero();  // to add to the fit's centre
  double sigma_px = 0.0;
};
std::optional<AgreedCenter> agreed_center(const cv::Mat& radiance, const cv::Mat& invalid, const Ellipse2& fit,
                                          double fit_sigma_px, double blur_px, int polarity = +1);

// `tonemapped`: CV_32F 0..1 or CV_8U, distorted, as preprocessing gives it; `radiance`:
// CV_32F linear; `invalid` (CV_8U, non-zero = unusable, e.g. the held tube's mask) may be empty.
std::vector<SlotDetection> detect_slots(const cv::Mat& tonemapped, const cv::Mat& radiance, const cv::Mat& invalid,
                                        const CameraModel& cam, const OsContainerModel& model,
                                        const ExpectedSlotSize& size, const DetectorOptions& opt = {},
                                        DetectorStats* stats = nullptr);

}  // namespace sta::os_container
