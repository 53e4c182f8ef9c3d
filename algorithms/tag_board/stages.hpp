// The tag-board chain's stages (internal to sta_tag_board): find the tags with libapriltag,
// refine their corners on the radiance, and the pose. detect_tags is the first two; localize
// runs them as separate stages so that the trace times each.
#pragma once

#include "algorithms/tag_board/corner_refine.hpp"
#include "algorithms/tag_board/tag_board_localizer.hpp"

#include <array>
#include <optional>
#include <string>
#include <vector>

struct apriltag_family;
struct apriltag_detector;

namespace sta::tag_board::detail {

// libapriltag's tag36h11 detector, made once per localization and used by all its passes
// (the family's decode table takes about a millisecond to build). One caller at a time.
class AprilTagDetector {
 public:
  explicit AprilTagDetector(const DetectorOptions& opt);
  ~AprilTagDetector();
  AprilTagDetector(const AprilTagDetector&) = delete;
  AprilTagDetector& operator=(const AprilTagDetector&) = delete;
  // The detections in an 8-bit image at this decimation, corners moved to the OpenCV
  // convention (pixel centres at integers) and shifted by `offset` (a crop's place in the
  // frame); nothing classified yet.
  std::vector<TagDetection> detect(const cv::Mat& img8, int decimate, const cv::Point& offset = {});

 private:
  apriltag_family* family_;
  apriltag_detector* td_;
};

// What the prior says about each layout tag's image: the black square's edge in pixels and
// the blur sigma expected at its depth (defocus disc, diffraction, pixel box).
struct ExpectedTags {
  std::vector<double> edge_px;   // per layout tag; 0 when the prior puts it behind the camera
  std::vector<double> blur_px;   // per layout tag
  double edge_px_min = 0, edge_px_max = 0;
};
ExpectedTags expected_tags(const CameraModel& cam, const TagBoardModel& model, const Pose& prior_T_cam_target);

// The decimation libapriltag runs at: opt.decimate, or the largest that keeps the smallest
// expected tag at least opt.min_decimated_tag_px (1 when the prior shows no tag).
int choose_decimation(const ExpectedTags& e, const DetectorOptions& opt);

// Empty when the inputs can be used; else the sentence naming what is wrong.
std::string input_problem(const cv::Mat& tonemapped, const cv::Mat& radiance, const cv::Mat& invalid, const CameraModel& cam,
                          const TagBoardModel& model, const DetectorOptions& opt);

// libapriltag on the tonemapped image (a detector made and destroyed in the call), the
// half-pixel offset removed, and every detection classified (used / unknown id / duplicate /
// weak). Corners are libapriltag's with a nominal sigma; refined = false.
std::vector<TagDetection> find_tags(AprilTagDetector& detector, const cv::Mat& tonemapped, const CameraModel& cam,
                                    const TagBoardModel& model, const ExpectedTags& expected, const DetectorOptions& opt,
                                    DetectorStats& stats);

// Sorts detections against the layout (used / unknown id / duplicate / weak), counting in stats.
void classify_detections(std::vector<TagDetection>& dets, const TagBoardModel& model, const DetectorOptions& opt,
                         DetectorStats& stats);

// A tag a search found: appended as used (found_by_search, tag_index), counted in raw, used
// and found_by_search.
void append_found(std::vector<TagDetection>& dets, TagDetection t, int tag_index, DetectorStats& stats);

// The guided search (DetectorOptions::search_missing): every layout tag with no strong decode
// in `dets` that `guide` puts wholly in the image is sought in its region (the projected tag
// grown by margin_edges of its edge), on the tonemapped image and, where that finds nothing
// and a radiance is given, on the region's log radiance (log_radiance_8bit); a decode of that
// id is appended as used. Returns how many were found.
int search_missing_tags(AprilTagDetector& detector, std::vector<TagDetection>& dets, const cv::Mat& tonemapped,
                        const cv::Mat& radiance,
                        const CameraModel& cam,
                        const TagBoardModel& model, const Pose& guide, double margin_edges, const DetectorOptions& opt,
                        DetectorStats& stats);

// The pattern search (DetectorOptions::search_pattern, pattern_search.cpp), for a frame in
// which no layout tag was found: appends every layout tag whose cells, read back where the
// registered pattern puts them, spell its code (as used, found_by_pattern, libapriltag's
// corner sigma until refined). Returns how many.
int search_pattern_tags(std::vector<TagDetection>& dets, const cv::Mat& radiance, const CameraModel& cam,
                        const TagBoardModel& model, const Pose& prior, const DetectorOptions& opt, DetectorStats& stats);

// The pattern search where no used tag could be refined (none found, or every one's edges
// not fitted): its tags refined and appended; a used detection of the same id (libapriltag's,
// edges not fitted) is replaced (rejected, counted out of stats.used).
void add_pattern_tags(std::vector<TagDetection>& dets, const cv::Mat& radiance, const cv::Mat& invalid, const CameraModel& cam,
                      const TagBoardModel& model, const Pose& prior, const ExpectedTags& expected, const DetectorOptions& opt,
                      DetectorStats& stats);

// A tag's 10 x 10 texture (white ring, black ring, 6 x 6 data; row 0 toward +y): 1 white.
using TagCells = std::array<std::array<int, 10>, 10>;
// Log albedo per cell as read back, the white ring's mean at 0.
using CellAlbedo = std::array<std::array<double, 10>, 10>;
struct PatternRead {
  int data_errors = 0;  // of the 36 data cells: wrong or unsure (within a sixth of the contrast of the threshold)
  int ring_errors = 0;  // of the 28 black-ring cells
  double contrast = 0;  // white ring minus the black ring's median (log)
};
// Compares the cells read with a code: the threshold halfway between the white ring (0) and
// the black ring's median.
PatternRead read_tag_pattern(const TagCells& code, const CellAlbedo& albedo);
// The cells of tag `id` read where these corners (distorted px, tag_corners_target's order)
// put them (a homography on undistorted points); nullopt when they leave the image.
std::optional<PatternRead> read_pattern_at(const cv::Mat& radiance, const CameraModel& cam, int id,
                                           const std::array<Eigen::Vector2d, 4>& corners_px);
// What a pattern-search tag may miss and still count: tag36h11 codes are 11 bits apart, so a
// read within 3 of its code is at least 8 from every other.
inline constexpr int kMaxDataErrors = 3;
inline constexpr int kMaxRingErrors = 10;

// A tag's corners from its cell pattern (pattern_search.cpp), for a tag found by the pattern
// search whose border edges could not be fitted (a rod's shadow along an edge, a covered or
// saturated edge): every black-to-white cell edge of its 10 x 10 texture (the interior ones and
// the border) is measured across, sub-pixel, at three places, from the area of the linear
// radiance profile normalised between its own two levels (a shadow over a profile scales both;
// a profile crossed by a shadow edge or an occluder is left out), and one homography (the four
// corners, undistorted px) is fitted to them all, Huber-weighted. The corner covariance is the
// fit's (Gauss-Newton normal equations) scaled by its own residual scatter, each cell edge
// counted once (its three samples share its systematic error). corners_px: the registered
// corners (distorted px, tag_corners_target's order), a pixel or two off is fine.
struct CellEdgeFit {
  std::array<Eigen::Vector2d, 4> corners_px{};          // distorted px
  std::array<Eigen::Vector2d, 4> corners_undist_px{};   // undistorted px
  std::array<Eigen::Matrix2d, 4> corner_covariance{};   // undistorted px^2
  double residual_rms_px = 0;  // robust residual sigma of the edge samples
  int samples = 0, inliers = 0;
};
std::optional<CellEdgeFit> fit_tag_from_cells(const cv::Mat& radiance, const cv::Mat& invalid, const CameraModel& cam, int id,
                                              const std::array<Eigen::Vector2d, 4>& corners_px, std::string* why = nullptr);
inline constexpr double kCellFitMinCellPx = 5.0;    // a cell narrower than this has no plateau beside its edges
inline constexpr double kCellFitMinRatio = 2.0;     // board over ink on a profile: less is no ink-to-board step
inline constexpr int kCellFitMinSamples = 40;       // edge samples that agree (a tag has 100-200 cell edges)
inline constexpr double kCellFitMaxRmsPx = 0.35;    // the samples' residual sigma beyond which the fit is not a tag's

// The layout's cell patterns against the image at a pose: per layout tag, the mean cosine
// between its black-to-white cell edges (projected through the lens at that pose) and the
// log-radiance gradient's orientation, the pattern search's illumination-invariant criterion,
// best over shifts of the tag by up to a few pixels in x and y where the pose is rough (a
// single tag's IPPE pose puts its neighbours a pixel or two off at the far viewpoints). It
// tells apart pose
// hypotheses that the corners cannot: refined tags that disagree (an edge fitted to an
// occluder lying along it), pattern tags that disagree, the planar flip of one tag: a wrong
// hypothesis puts the other tags' cells tens of pixels off their edges. The log gradient of
// tags' region is computed at the first score (and again where a later pose reaches out of it).
class BoardPatternScorer {
 public:
  BoardPatternScorer(const cv::Mat& radiance, const CameraModel& cam, const TagBoardModel& model);
  // Per layout tag: its score at T, best over shifts of up to shift_px; 0 where its black
  // square leaves the image or the tag lies behind the camera (no support).
  std::vector<double> tag_scores(const Pose& T, int shift_px);
  // The mean of tag_scores over every layout tag.
  double score(const Pose& T, int shift_px);

 private:
  const cv::Mat& radiance_;
  const CameraModel& cam_;
  const TagBoardModel& model_;
  std::vector<TagCells> codes_;
  cv::Mat grad_;   // unit log-radiance gradient over roi_ (lazy: the tags' region at the poses scored so far)
  cv::Rect roi_;
};
// The shift allowed at single-tag hypotheses (px); refined minima (the planar flip) get none:
// there the rival's other tags may be only a few pixels off.
inline constexpr int kBoardPatternShiftPx = 3;

// A region of the linear radiance as 8 bits for the detector: its logarithm stretched over the
// region's range. A cast shadow divides the light by tens (the sky's share); in the log it is
// an offset, so the tag keeps its full ink-to-board contrast on both sides of a shadow edge,
// where the tonemapped image put the shaded board below the sunlit ink.
cv::Mat log_radiance_8bit(const cv::Mat& radiance, const cv::Rect& roi);

// The radiance edge fit on every used detection; a tag whose edges cannot be fitted keeps
// libapriltag's corners (refined = false).
void refine_detections(std::vector<TagDetection>& dets, const cv::Mat& radiance, const cv::Mat& invalid,
                       const CameraModel& cam, const TagBoardModel& model, const ExpectedTags& expected);

// libapriltag's corners: 1-sigma per axis assumed when the radiance fit is not used (its edge
// refinement on the tonemapped image: a few hundredths of a pixel on sharp tags, more when blurred).
inline constexpr double kDetectorCornerSigmaPx = 0.15;
// A tag whose edge fit failed for another reason than its size: something (an occluder, a
// shadow edge) sits on its edges, and libapriltag's corners were measured 0.5-8 px off on the
// development set (tag-dev os_lid, e.g. seeds 22, 34, 51): 1 px per axis, and the outlier test
// drops the worst of them.
inline constexpr double kSuspectCornerSigmaPx = 1.0;
// Such a tag's corners (its edge fit failed for another reason than its size).
inline bool corners_suspect(const TagDetection& d) { return !d.refined && d.corner_sigma_px[0] >= kSuspectCornerSigmaPx; }
// The margin of the guided search about a tag's predicted place, in tag edges: from the prior
// (its error: 2 cm on 30-40 mm tags) and from the tags found (a few px; the planar flip of one
// small tag, tens; from two tags or more there is no flip: a few px, and the region, which
// libapriltag scans at a fine decimation, is 0.4x the area).
inline constexpr double kSearchMarginPriorEdges = 1.0;
inline constexpr double kSearchMarginTagsEdges = 0.5;
inline constexpr double kSearchMarginTwoTagsEdges = 0.25;

}  // namespace sta::tag_board::detail
