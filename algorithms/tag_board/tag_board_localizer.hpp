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
  double min_decimated_tag_px = 35;   // the chosen decimation keeps the smallest expected tag at least this big (px)
  bool refine_edges = true;           // libapriltag's own edge refinement (before ours)
  int max_hamming = 1;                // bits corrected; more lets a wrong id through
  double min_decision_margin = 20.0;  // weaker decodes are rejected (counted)
  bool refine_on_radiance = true;     // the edge-line corner refinement on the linear radiance
  // Guided search: a layout tag that the first pass missed but that the tags found (else the
  // prior) put wholly in the image is sought again in its region, at a finer decimation that
  // keeps it about this big (px): a shadow edge or an occluder across its white cell breaks
  // the quad at the first pass's coarse one.
  bool search_missing = true;
  double search_decimated_tag_px = 100;
  // Pattern search: when no layout tag was found at all, the layout's cell patterns are
  // registered to the image's gradient orientation around the prior (the board turned over
  // +-rotation_range and scaled over 1 +- scale_range, every translation), and a tag is kept
  // only when its cells read back at that place spell its code (stages.hpp). Cast shadow edges
  // across every border and occluded corners left libapriltag nothing to find there.
  bool search_pattern = true;
  // The ICD gives the boards no prior error: 3 sigma of an assumed 3 deg / 2 cm (the Bit
  // Carousel's teach point, and the simulator's tag_board_prior_error default).
  double pattern_rotation_range_deg = 9.0;
  double pattern_rotation_step_deg = 2.25;
  double pattern_scale_range = 0.15;        // 3 sigma of 2 cm at the close viewpoint's ~0.37 m
  double pattern_scale_step = 0.05;
};

struct TagDetection {
  int id = -1;
  int hamming = 0;
  double decision_margin = 0.0;
  // Image pixels, OpenCV convention (pixel centres at integer coordinates: libapriltag's
  // half-pixel offset is removed once, in detect_tags), in tag_corners_target's order.
  std::array<Eigen::Vector2d, 4> corners_px{};
  std::array<double, 4> corner_sigma_px{};  // 1 sigma per axis of each corner: sqrt(trace / 2) of its covariance
  // Each refined corner's 2x2 covariance (undistorted px^2) from its two edge lines' fits: the
  // error lies mostly across the edges, less along them; zero when not refined (isotropic
  // corner_sigma_px). The pose weighs each corner by it (the correlation between corners that
  // share an edge is not carried).
  // (Spelled out: Eigen's default constructor leaves a matrix uninitialised, so `{}` did not
  // zero it, and an unrefined detection's garbage reached the pose as a covariance.)
  std::array<Eigen::Matrix2d, 4> corner_covariance_px{Eigen::Matrix2d::Zero(), Eigen::Matrix2d::Zero(),
                                                      Eigen::Matrix2d::Zero(), Eigen::Matrix2d::Zero()};
  bool refined = false;                     // corners from the radiance edge fit (else libapriltag's)
  std::string refine_failure;               // why the edge fit was not used (empty when refined or not tried)
  int tag_index = -1;                       // index into TagBoardModel::tags; -1 when not used
  bool found_by_search = false;             // by the guided search, not the first pass
  bool found_by_pattern = false;            // by the pattern search (its cells read back as its code)
  bool corners_from_cells = false;          // refined from its cell edges (a homography), its border not fitted
  // Tag consensus: this tag's corner RMS (px) under the single-tag pose hypothesis that won
  // (the one explaining most tags); -1 when not evaluated.
  double consensus_rms_px = -1.0;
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
  int found_by_search = 0;  // layout tags the guided search found (counted in raw and used)
  int found_by_pattern = 0;  // of those, by the pattern search
  double pattern_coarse_score = 0;  // the pattern search's best board alignment (mean cosine); 0 when not run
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
  // Added in quadrature to each corner's fitted sigma. 0.05 px: with 0.02 the corners' error
  // under their 2x2 covariance was 2.1 times its stated size on the development tag set (the fitted
  // sigmas alone are about 0.005 px against a median error of 0.046 px); 0.05 gave 0.98 there.
  double corner_sigma_floor_px = 0.05;
  // One tag alone: the two planar solutions closer in cost than this ratio -> alarm.
  double ambiguity_ratio_alarm = 4.0;
  // Tag consensus: a tag agrees with a single-tag pose hypothesis when its corners reproject
  // within max(consensus_min_px, consensus_edge_fraction x its black-square edge in px).
  double consensus_min_px = 3.0;
  double consensus_edge_fraction = 0.03;
  bool full_corner_covariance = true;  // false: isotropic corner sigmas (the old weighting; for comparison)
  // Pattern arbitration (BoardPatternScorer, stages.hpp): where the tags left out of the
  // consensus would outvote it (one refined tag against another) or one tag's planar flip is
  // ambiguous, the hypothesis whose pose puts the board's cell pattern on the image's edges
  // wins, when its score (mean cosine over the layout's tags) is at least arbitration_min_score
  // and arbitration_ratio times the best hypothesis that keeps other tags (or the flip's).
  bool pattern_arbitration = true;
  double arbitration_min_score = 0.2;
  double arbitration_ratio = 1.5;
};

struct Localization : PoseEstimate {
  std::vector<TagDetection> detections;  // every detection, used or not
  std::vector<int> used_tags;            // layout tag indices in the pose
  // The other planar (flip) minimum's cost over the chosen one's. 0 when there is no rival
  // minimum: the flipped starts refined into the chosen pose, which is what several tags (and
  // strong perspective on one tag) do; the ambiguity is then resolved, not measured.
  double ambiguity_cost_ratio = 0.0;
  // Pattern arbitration's scores (0 when it did not run): the winning hypothesis and its best
  // rival; for the planar flip, the lower-cost minimum's and the other's.
  double arbitration_score = 0.0, arbitration_rival_score = 0.0;
  std::array<double, 2> flip_scores{0.0, 0.0};
  DetectorStats detector;
  StageTrace trace;
  double detect_ms = 0, refine_ms = 0, pose_ms = 0;  // phase times from the trace
};

// The whole chain on one preprocessed image.
Localization localize(const cv::Mat& tonemapped, const cv::Mat& radiance, const cv::Mat& invalid, const CameraModel& cam,
                      const TagBoardModel& model, const Pose& prior_T_cam_target, const LocalizerOptions& opt);

}  // namespace sta::tag_board
