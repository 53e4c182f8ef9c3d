// OS lid and workbench localization from AprilTag markers (issue 14): libapriltag tag36h11
// detection on the tonemapped image, each tag's corners refined on the linear radiance (its
// four edges fitted as lines, corners at their intersections) with per-corner sigmas, one
// joint pose from every corner of every layout tag (SQPnP start, refinement with the lens
// distortion: circle_pnp with point features), the two-fold planar ambiguity, covariance with
// the calibration's share and the Cramer-Rao bound, and the shared status rules.
// Pure: a preprocessed image, the ICD models and the prior in; estimates out.
#pragma once

#include "algorithms/common/circle_pnp.hpp"
#include "algorithms/common/pose_estimate.hpp"
#include "algorithms/common/stage_trace.hpp"
#include "algorithms/model/icd_types.hpp"

#include <opencv2/core.hpp>

#include <array>
#include <string>
#include <vector>

namespace sta::tag_board {

// The four corners of a layout tag's black square in the target frame, in the order the
// detections' corners_px use (one home for the localizer, the simulator's truth and the tests).
std::array<Eigen::Vector3d, 4> tag_corners_target(const TagMarker& tag);

struct DetectorOptions {
  int decimate = 0;                   // 0: chosen from the expected tag size in pixels (prior)
  double min_decimated_tag_px = 60;   // the chosen decimation keeps the smallest expected tag at least this big
  bool refine_edges = true;           // libapriltag's own edge refinement (before ours)
  int max_hamming = 1;                // bits corrected; more lets a wrong id through
  double min_decision_margin = 20.0;  // weaker decodes are rejected (counted)
  bool refine_on_radiance = true;     // the edge-line corner refinement on the linear radiance
};

struct TagDetection {
  int id = -1;
  int hamming = 0;
  double decision_margin = 0.0;
  // Image pixels, OpenCV convention (pixel centres at integer coordinates: libapriltag's
  // half-pixel offset is removed once, in detect_tags), in tag_corners_target's order.
  std::array<Eigen::Vector2d, 4> corners_px{};
  std::array<double, 4> corner_sigma_px{};  // 1 sigma per axis of each corner
  bool refined = false;                     // corners from the radiance edge fit (else libapriltag's)
  std::string refine_failure;               // why the edge fit was not used (empty when refined or not tried)
  int tag_index = -1;                       // index into TagBoardModel::tags; -1 when not used
  std::string rejected;                     // why it is not used (empty when used)
};

struct DetectorStats {
  int decimate = 0;
  double expected_tag_px_min = 0, expected_tag_px_max = 0;  // black-square edge, from the prior
  int raw = 0;           // libapriltag detections
  int used = 0;          // layout tags kept
  int unknown_id = 0;    // not in this layout (another layout's tag, a stray)
  int duplicate_id = 0;  // one id seen twice: every copy is dropped
  int weak = 0;          // below min_decision_margin
};

// Detects the layout's tags. tonemapped: CV_8U or CV_32F in [0, 1]; radiance: CV_32F linear;
// invalid (CV_8U, non-zero = unusable, e.g. saturated) may be empty. Every detection is
// returned (diagnostics); the used ones have tag_index >= 0 and rejected empty.
std::vector<TagDetection> detect_tags(const cv::Mat& tonemapped, const cv::Mat& radiance, const cv::Mat& invalid,
                                      const CameraModel& cam, const TagBoardModel& model, const Pose& prior_T_cam_target,
                                      const DetectorOptions& opt, DetectorStats* stats = nullptr);

struct LocalizerOptions {
  DetectorOptions detector;
  CirclePnpOptions pnp;                 // corners are point features (radius 0)
  double corner_sigma_floor_px = 0.02;  // added in quadrature to each corner's fitted sigma
  // One tag alone: the two planar solutions closer in cost than this ratio -> alarm.
  double ambiguity_ratio_alarm = 4.0;
};

struct Localization : PoseEstimate {
  std::vector<TagDetection> detections;  // every detection, used or not
  std::vector<int> used_tags;            // layout tag indices in the pose
  // The other planar (flip) solution's cost over the chosen one's; 0 when not computed.
  double ambiguity_cost_ratio = 0.0;
  DetectorStats detector;
  StageTrace trace;
  double detect_ms = 0, refine_ms = 0, pose_ms = 0;  // phase times from the trace
};

// The whole chain on one preprocessed image.
Localization localize(const cv::Mat& tonemapped, const cv::Mat& radiance, const cv::Mat& invalid, const CameraModel& cam,
                      const TagBoardModel& model, const Pose& prior_T_cam_target, const LocalizerOptions& opt);

}  // namespace sta::tag_board
