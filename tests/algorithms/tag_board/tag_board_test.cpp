#include "algorithms/geometry/viewpoint.hpp"
#include "algorithms/tag_board/corner_refine.hpp"
#include "algorithms/tag_board/stages.hpp"
#include "algorithms/tag_board/tag_board_localizer.hpp"
#include "tests/algorithms/tag_board/synthetic_tags.hpp"
#include "tests/test_support.hpp"

#include <gtest/gtest.h>

#include <opencv2/imgproc.hpp>

#include <cmath>
#include <cstring>
#include <new>

namespace sta {
namespace {

using tag_board::DetectorOptions;
using tag_board::LocalizerOptions;

const Icd& icd() { return test::icd(); }

// A camera with no calibration uncertainty: the tests compare the pose with the truth of an
// exact camera, so the measurement covariance is what they check.
CameraModel exact_camera() {
  CameraModel c = icd().camera;
  c.calibration_sigma = {};
  return c;
}

// The board seen face-on (target z toward the camera, y up in the image) at depth z, offset.
Pose face_on(double z, const Eigen::Vector3d& tilt_rotvec = Eigen::Vector3d::Zero(), double x = 0.0, double y = 0.0) {
  Eigen::Matrix3d R = Eigen::Vector3d(1, -1, -1).asDiagonal();
  R = pose_from_rotvec(tilt_rotvec, Eigen::Vector3d::Zero()).linear() * R;
  return make_pose(R, Eigen::Vector3d(x, y, z));
}

// A test scene: the exact camera, a layout at pose T, rendering options with this blur and noise.
struct TagScene {
  CameraModel cam;
  const TagBoardModel& m;
  Pose T;
  test::SynthTagsOptions so;
};
TagScene tag_scene(const TagBoardModel& m, const Pose& T, double blur_px, double noise = test::SynthTagsOptions{}.noise) {
  test::SynthTagsOptions so;
  so.blur_sigma_px = blur_px;
  so.noise = noise;
  return TagScene{exact_camera(), m, T, so};
}
// The os_lid face-on at 0.40 m, turned by rotvec, with the close view's blur (1.2 px): the
// scene of the refinement, search and voting tests.
TagScene lid_scene(const Eigen::Vector3d& rotvec, double noise = test::SynthTagsOptions{}.noise) {
  return tag_scene(icd().os_lid, face_on(0.40, rotvec), 1.2, noise);
}

double corner_rms_px(const tag_board::Localization& L, const CameraModel& cam, const TagBoardModel& m, const Pose& T) {
  double ss = 0;
  int n = 0;
  for (const auto& d : L.detections) {
    if (d.tag_index < 0) continue;
    const auto truth = test::true_corners_px(cam, m.tags[static_cast<size_t>(d.tag_index)], T);
    for (size_t k = 0; k < 4; ++k) ss += (d.corners_px[k] - truth[k]).squaredNorm(), ++n;
  }
  return n ? std::sqrt(ss / n) : 1e9;
}

// libapriltag's own tag image, upscaled by an exact integer factor: the black square's corners
// sit at known half-integer pixels (a cell of k pixels starting at pixel i spans i-0.5..i+k-0.5
// with pixel centres at integers).
TEST(TagBoardDetect, CornersAreInTheOpenCvPixelConventionAndTheLayoutOrder) {
  const int k = 24, ox = 300, oy = 200;
  apriltag_family_t* fam = tag36h11_create();
  image_u8_t* img = apriltag_to_image(fam, 0);
  const cv::Mat tag(img->height, img->width, CV_8U, img->buf, static_cast<size_t>(img->stride));
  cv::Mat big;
  cv::resize(tag, big, cv::Size(), k, k, cv::INTER_NEAREST);
  const int cells = img->width;
  std::free(img->buf);
  std::free(img);
  tag36h11_destroy(fam);
  CameraModel cam;
  cam.width = 1000;
  cam.height = 800;
  cam.fx = cam.fy = 1000;
  cam.cx = ox + cells * k / 2.0 - 0.5;
  cam.cy = oy + cells * k / 2.0 - 0.5;
  cv::Mat canvas(cam.height, cam.width, CV_8U, cv::Scalar(255));
  big.copyTo(canvas(cv::Rect(ox, oy, big.cols, big.rows)));
  TagBoardModel m;
  m.name = "one";
  m.family = "tag36h11";
  m.tags = {{0, Eigen::Vector3d::Zero(), 0.04}};
  // Depth so that the 0.04 m black square spans 8 cells of k pixels.
  const Pose T = face_on(1000 * 0.04 / (8.0 * k));
  DetectorOptions opt;
  opt.refine_on_radiance = false;
  // At full resolution and without libapriltag's own edge refinement (which moves sharp
  // corners by about 0.1 px), its quad corners are exact on this image.
  opt.decimate = 1;
  opt.refine_edges = false;
  tag_board::DetectorStats st;
  const auto dets = tag_board::detect_tags(canvas, cv::Mat(), cv::Mat(), cam, m, T, opt, &st);
  ASSERT_EQ(dets.size(), 1u);
  ASSERT_EQ(dets[0].tag_index, 0);
  // Bottom-left, bottom-right, top-right, top-left of the black square (cells 1..8).
  const double lo = k - 0.5, hi = 9 * k - 0.5;
  const Eigen::Vector2d want[4] = {{ox + lo, oy + hi}, {ox + hi, oy + hi}, {ox + hi, oy + lo}, {ox + lo, oy + lo}};
  const auto projected = test::true_corners_px(cam, m.tags[0], T);
  for (size_t c = 0; c < 4; ++c) {
    EXPECT_LT((dets[0].corners_px[c] - want[c]).norm(), 0.05) << "corner " << c << " at " << dets[0].corners_px[c].transpose();
    EXPECT_LT((projected[c] - want[c]).norm(), 1e-9) << "tag_corners_target order, corner " << c;
  }
}

TEST(TagBoardRefine, EdgeLinesBeatTheDetectorCornersOnBlurredTags) {
  const auto [cam, m, T, so] = tag_scene(icd().os_lid, face_on(0.42, Eigen::Vector3d(0.35, -0.25, 0.1), 0.01, -0.005), 2.5, 0.006);
  const auto im = test::render_tags(cam, test::layout_tags(m), T, so);
  LocalizerOptions lo;
  lo.detector.refine_on_radiance = false;
  const auto raw = tag_board::localize(im.tonemapped, im.radiance, cv::Mat(), cam, m, T, lo);
  const auto ref = tag_board::localize(im.tonemapped, im.radiance, cv::Mat(), cam, m, T, LocalizerOptions{});
  ASSERT_EQ(raw.detector.used, 4);
  ASSERT_EQ(ref.detector.used, 4);
  for (const auto& d : ref.detections) EXPECT_TRUE(d.refined) << d.id;
  const double e_raw = corner_rms_px(raw, cam, m, T), e_ref = corner_rms_px(ref, cam, m, T);
  EXPECT_LT(e_ref, 0.05) << "libapriltag " << e_raw;
  EXPECT_LT(e_ref, 0.5 * e_raw);
  // The stated corner sigmas are of the size of the errors.
  double s = 0;
  for (const auto& d : ref.detections)
    for (const double v : d.corner_sigma_px) s += v / 16;
  EXPECT_GT(s, 0.2 * e_ref);
  EXPECT_LT(s, 5.0 * e_ref);
}

// The lens distortion bends the edges: the fit must straighten them (and the corners then sit
// where the distorting camera puts them) off-axis, where it bends them most.
TEST(TagBoardRefine, CornersOfADistortedOffAxisTagAreUnbiased) {
  const auto [cam, m, T, so] = tag_scene(icd().workbench, face_on(0.40, Eigen::Vector3d(0.1, 0.2, 0), 0.05, 0.04), 1.2, 0.002);
  const auto im = test::render_tags(cam, test::layout_tags(m), T, so);
  const auto L = tag_board::localize(im.tonemapped, im.radiance, cv::Mat(), cam, m, T, LocalizerOptions{});
  ASSERT_GE(L.detector.used, 3);
  EXPECT_LT(corner_rms_px(L, cam, m, T), 0.03);
}

// Seen 65 deg off its normal a tag is foreshortened 2.4x: across its long edges the black ring
// is far narrower than a cell along them, and a band sized from the edge's own length reached
// into the data cells (corners 0.4-0.6 px off on the steep set, half of its views alarmed).
TEST(TagBoardRefine, CornersOfASteeplySeenTagStayOnTheEdges) {
  const auto [cam, m, T, so] = tag_scene(icd().os_lid, face_on(0.30, Eigen::Vector3d(1.13, 0.0, 0.1)), 1.0, 0.002);
  const auto im = test::render_tags(cam, test::layout_tags(m), T, so);
  const auto L = tag_board::localize(im.tonemapped, im.radiance, cv::Mat(), cam, m, T, LocalizerOptions{});
  ASSERT_GE(L.detector.used, 3);
  for (const auto& d : L.detections) EXPECT_TRUE(d.tag_index < 0 || d.refined) << "tag " << d.id << ": " << d.refine_failure;
  EXPECT_LT(corner_rms_px(L, cam, m, T), 0.05);
  EXPECT_EQ(L.status, "ok") << L.error;
}

TEST(TagBoardLocalize, OneTwoAndFourTagsGiveOneConsistentPose) {
  auto [cam, m, T, so] = tag_scene(icd().os_lid, face_on(0.40, Eigen::Vector3d(0.3, 0.2, 0.05), 0.005, 0.003), 1.5);
  std::vector<tag_board::Localization> Ls;
  for (const std::vector<int>& which : std::vector<std::vector<int>>{{0, 1, 2, 3}, {0, 2}, {1}}) {
    so.seed = static_cast<unsigned>(which.size());
    const auto im = test::render_tags(cam, test::layout_tags(m, which), T, so);
    auto L = tag_board::localize(im.tonemapped, im.radiance, cv::Mat(), cam, m, T, LocalizerOptions{});
    ASSERT_TRUE(L.T_cam_target) << L.error;
    EXPECT_EQ(L.used_tags, which);
    const auto err = pose_error(*L.T_cam_target, T);
    Eigen::Matrix<double, 6, 1> e;
    e << err.rotation_rad, err.translation_m;
    const double chi2 = e.dot(L.covariance.ldlt().solve(e));
    EXPECT_LT(chi2, 30.0) << which.size() << " tags: error " << e.transpose();
    EXPECT_LT(err.translation_m.norm(), which.size() == 1 ? 1e-3 : 2e-4) << which.size();
    Ls.push_back(std::move(L));
  }
  EXPECT_EQ(Ls[0].status, "ok") << Ls[0].error;
  EXPECT_EQ(Ls[1].status, "ok") << Ls[1].error;
  // More tags, a tighter pose.
  EXPECT_LT(Ls[0].covariance(5, 5), Ls[1].covariance(5, 5));
  EXPECT_LT(Ls[1].covariance.trace(), Ls[2].covariance.trace());
  // Four tags leave no rival planar minimum (0), or one far worse: never the 1e6 sentinel.
  EXPECT_TRUE(Ls[0].ambiguity_cost_ratio == 0.0 || (Ls[0].ambiguity_cost_ratio > 4.0 && Ls[0].ambiguity_cost_ratio < 1e5))
      << Ls[0].ambiguity_cost_ratio;
}

// One small tag seen face-on from far, on the line of sight: its two planar solutions (tilted
// either way about the line of sight) fit its corners almost alike, or merge into one minimum.
// Over noise draws: a distinct rival within the alarm ratio is an alarm naming the planar
// ambiguity; an ok pose (the rival far worse, or merged: a minimum as wide as both) must have
// a covariance that covers its error. Which of the two a draw gives turns on a few hundredths
// of a pixel (the band placement of the edge fit moved seed 1 from the one to the other).
TEST(TagBoardLocalize, OneSmallFaceOnTagIsAnAmbiguityAlarmOrHonest) {
  int alarms = 0;
  for (const unsigned seed : {1u, 2u, 3u}) {
    // Tag 2 near the optical axis, 3.4 deg tilt.
    auto [cam, m, T, so] = tag_scene(icd().os_lid, face_on(0.67, Eigen::Vector3d(0.06, 0.0, 0.0), -0.045, -0.045), 2.5, 0.04);
    so.seed = seed;
    const auto im = test::render_tags(cam, test::layout_tags(m, {2}), T, so);
    const auto L = tag_board::localize(im.tonemapped, im.radiance, cv::Mat(), cam, m, T, LocalizerOptions{});
    ASSERT_TRUE(L.T_cam_target) << L.error;
    EXPECT_EQ(L.used_tags, std::vector<int>{2});
    if (L.status == "alarm") {
      ++alarms;
      EXPECT_GT(L.ambiguity_cost_ratio, 0.0) << "seed " << seed;
      EXPECT_LT(L.ambiguity_cost_ratio, LocalizerOptions{}.ambiguity_ratio_alarm) << "seed " << seed;
      EXPECT_NE(L.error.find("planar"), std::string::npos) << L.error;
      continue;
    }
    EXPECT_EQ(L.status, "ok") << L.error;
    EXPECT_TRUE(L.ambiguity_cost_ratio == 0.0 || L.ambiguity_cost_ratio >= LocalizerOptions{}.ambiguity_ratio_alarm)
        << "seed " << seed << ": ratio " << L.ambiguity_cost_ratio;
    const auto err = pose_error(*L.T_cam_target, T);
    Eigen::Matrix<double, 6, 1> e;
    e << err.rotation_rad, err.translation_m;
    EXPECT_LT(e.dot(L.covariance.ldlt().solve(e)), 16.8) << "seed " << seed << ": error " << e.transpose();  // chi2(6) p = 0.01
  }
  EXPECT_GE(alarms, 1);
}

TEST(TagBoardLocalize, WrongAndDuplicateIdsAreIgnoredAndCounted) {
  const CameraModel cam = exact_camera();
  const TagBoardModel& m = icd().os_lid;
  const Pose T = face_on(0.40, Eigen::Vector3d(0.2, -0.2, 0));
  auto tags = test::layout_tags(m, {0, 2, 3});
  tags.push_back({1, Eigen::Vector3d(0.0, 0.0, 0.0), 0.03});     // id 1 twice ...
  tags.push_back({1, Eigen::Vector3d(0.045, 0.045, 0.0), 0.03});  // ... both copies dropped
  tags.push_back({10, Eigen::Vector3d(0.0, 0.09, 0.0), 0.03});   // the workbench's tag
  tags.push_back({200, Eigen::Vector3d(0.0, -0.09, 0.0), 0.03}); // a stray
  const auto im = test::render_tags(cam, tags, T, test::SynthTagsOptions{});
  const auto L = tag_board::localize(im.tonemapped, im.radiance, cv::Mat(), cam, m, T, LocalizerOptions{});
  EXPECT_EQ(L.detector.raw, 7);
  EXPECT_EQ(L.detector.unknown_id, 2);
  EXPECT_EQ(L.detector.duplicate_id, 2);
  EXPECT_EQ(L.detector.used, 3);
  EXPECT_EQ(L.used_tags, (std::vector<int>{0, 2, 3}));
  EXPECT_EQ(L.status, "ok") << L.error;
  ASSERT_TRUE(L.T_cam_target);
  EXPECT_LT(pose_error(*L.T_cam_target, T).translation_m.norm(), 2e-4);
}

// A tag whose id decodes as a layout id but sits elsewhere (a misprint, a misdecode): its
// corners disagree with the rest and it is dropped before the joint fit.
TEST(TagBoardLocalize, ATagAtTheWrongPlaceIsDroppedNotFitted) {
  const CameraModel cam = exact_camera();
  const TagBoardModel& m = icd().os_lid;
  const Pose T = face_on(0.40, Eigen::Vector3d(-0.2, 0.25, 0));
  auto tags = test::layout_tags(m, {0, 1, 2});
  tags.push_back({3, Eigen::Vector3d(0.0, 0.0, 0.0), 0.03});  // id 3 at the centre, not at (-45, -45) mm
  const auto im = test::render_tags(cam, tags, T, test::SynthTagsOptions{});
  const auto L = tag_board::localize(im.tonemapped, im.radiance, cv::Mat(), cam, m, T, LocalizerOptions{});
  EXPECT_EQ(L.used_tags, (std::vector<int>{0, 1, 2}));
  EXPECT_EQ(L.status, "ok") << L.error;
  ASSERT_TRUE(L.T_cam_target);
  EXPECT_LT(pose_error(*L.T_cam_target, T).translation_m.norm(), 2e-4);
  bool flagged = false;
  for (const auto& d : L.detections) flagged |= d.id == 3 && d.rejected.find("disagree") != std::string::npos;
  EXPECT_TRUE(flagged);
}

TEST(TagBoardLocalize, NoTagIsFailed) {
  const CameraModel cam = exact_camera();
  const auto im = test::render_tags(cam, {}, face_on(0.4), test::SynthTagsOptions{});
  const auto L = tag_board::localize(im.tonemapped, im.radiance, cv::Mat(), cam, icd().os_lid, face_on(0.4), LocalizerOptions{});
  EXPECT_EQ(L.status, "failed");
  EXPECT_EQ(L.error, "no layout tag detected");
  EXPECT_FALSE(L.T_cam_target);
  // The other layout's tags alone are no layout tag either.
  const auto wb = test::render_tags(cam, test::layout_tags(icd().workbench), face_on(0.5), test::SynthTagsOptions{});
  const auto W = tag_board::localize(wb.tonemapped, wb.radiance, cv::Mat(), cam, icd().os_lid, face_on(0.5), LocalizerOptions{});
  EXPECT_EQ(W.status, "failed");
  EXPECT_EQ(W.detector.unknown_id, 4);
}

// Saturated pixels carry no edge position: masked, the fit uses the rest of the edge.
TEST(TagBoardRefine, InvalidPixelsAreLeftOut) {
  const CameraModel cam = exact_camera();
  const TagBoardModel& m = icd().os_lid;
  const Pose T = face_on(0.40, Eigen::Vector3d(0.15, 0.1, 0));
  auto im = test::render_tags(cam, test::layout_tags(m), T, test::SynthTagsOptions{});
  const auto clean = tag_board::localize(im.tonemapped, im.radiance, cv::Mat(), cam, m, T, LocalizerOptions{});
  // A glint clipped to a plateau across part of tag 0's left edge.
  const auto c = test::true_corners_px(cam, m.tags[0], T);
  const Eigen::Vector2d mid = (c[0] + c[3]) / 2;
  cv::Mat invalid(im.radiance.size(), CV_8U, cv::Scalar(0));
  cv::circle(invalid, cv::Point(static_cast<int>(mid.x()), static_cast<int>(mid.y())), 25, cv::Scalar(255), -1);
  im.radiance.setTo(2.0f, invalid);
  const auto masked = tag_board::localize(im.tonemapped, im.radiance, invalid, cam, m, T, LocalizerOptions{});
  const auto unmasked = tag_board::localize(im.tonemapped, im.radiance, cv::Mat(), cam, m, T, LocalizerOptions{});
  ASSERT_TRUE(masked.T_cam_target);
  for (const auto& d : masked.detections) EXPECT_TRUE(d.refined) << d.id << ": " << d.refine_failure;
  // As good as without the glint (the mask costs only the hidden pixels).
  EXPECT_LT(corner_rms_px(masked, cam, m, T), 1.2 * corner_rms_px(clean, cam, m, T) + 0.005);
  EXPECT_LT(corner_rms_px(masked, cam, m, T), corner_rms_px(unmasked, cam, m, T));
}

// A cast shadow across a tag (sun 20x brighter than the shade, a soft penumbra): the levels
// step along the edges where the shadow edge crosses them, which the affine-levels model
// cannot follow; the segmented robust refit keeps the edge lines (tag-dev, e.g. workbench far
// seeds 3, 28).
TEST(TagBoardRefine, ACastShadowAcrossATagLeavesItsCornersOnTheEdges) {
  // Turned about the view axis: an edge along a pixel row shows a bias of its own (0.2 px).
  const auto [cam, m, T, so] = lid_scene(Eigen::Vector3d(0.1, -0.15, 0.12), 0.002);
  auto im = test::render_tags(cam, test::layout_tags(m), T, so);
  // The shadow line through tag 0's centre at 30 deg off its edges; the shade keeps 5 %.
  const auto c = test::true_corners_px(cam, m.tags[0], T);
  const Eigen::Vector2d mid = (c[0] + c[1] + c[2] + c[3]) / 4;
  const Eigen::Vector2d nrm(std::cos(0.52), std::sin(0.52));
  cv::Mat light(im.radiance.size(), CV_32F);
  for (int y = 0; y < light.rows; ++y)
    for (int x = 0; x < light.cols; ++x) {
      const double d = nrm.dot(Eigen::Vector2d(x, y) - mid);
      light.at<float>(y, x) = static_cast<float>(0.05 + 0.95 * 0.5 * std::erfc(d / (2.0 * std::sqrt(2.0))));
    }
  cv::multiply(im.radiance, light, im.radiance);
  const auto L = tag_board::localize(im.tonemapped, im.radiance, cv::Mat(), cam, m, T, LocalizerOptions{});
  ASSERT_TRUE(L.T_cam_target) << L.error;
  EXPECT_EQ(L.status, "ok") << L.error;
  for (const auto& d : L.detections) {
    if (d.id != 0) continue;
    ASSERT_TRUE(d.refined) << d.refine_failure;
    for (size_t k = 0; k < 4; ++k) EXPECT_LT((d.corners_px[k] - c[k]).norm(), 0.1) << "corner " << k;
  }
}

// An occluder over a tag's corner (a bright plate): the detector's quad bends toward it, the
// bands placed from it miss the edges near the corner, and the hidden corner must come from
// the visible parts of its two edges: success when every corner is within max_error_px.
::testing::AssertionResult occluded_corner_refines(double detector_off_cells, double max_error_px) {
  const auto [cam, m, T, so] = lid_scene(Eigen::Vector3d(-0.1, 0.1, 0), 0.002);
  auto im = test::render_tags(cam, test::layout_tags(m, {0}), T, so);
  const auto truth = test::true_corners_px(cam, m.tags[0], T);
  const double cell = (truth[1] - truth[0]).norm() / 8;
  cv::circle(im.radiance, cv::Point(static_cast<int>(truth[2].x()), static_cast<int>(truth[2].y())),
             static_cast<int>(1.2 * cell), cv::Scalar(0.8), -1, cv::LINE_AA);
  auto det = truth;
  det[2] += detector_off_cells * cell * (truth[2] - truth[0]).normalized();
  std::string why;
  const auto r = tag_board::detail::refine_tag_corners(im.radiance, cv::Mat(), cam, det, 8, 1.2,
                                                        tag_board::detail::CornerRefineOptions{}, &why);
  if (!r) return ::testing::AssertionFailure() << "not refined: " << why;
  for (size_t k = 0; k < 4; ++k)
    if ((r->corners_px[k] - truth[k]).norm() >= max_error_px)
      return ::testing::AssertionFailure() << "corner " << k << " off by " << (r->corners_px[k] - truth[k]).norm() << " px";
  return ::testing::AssertionSuccess();
}

// Half a cell off: up to 9 px on tag-dev.
TEST(TagBoardRefine, AnOccludedCornerComesFromTheVisiblePartsOfItsEdges) { EXPECT_TRUE(occluded_corner_refines(0.5, 0.15)); }

// More than a cell off (20 px on tag-dev os_lid close seed 48): the bands lie askew on the two
// edges at that corner, the segmented fit must follow the line anywhere inside the band (not
// only within half of it) and converge.
TEST(TagBoardRefine, ACornerACellOffIsRecoveredFromAskewBands) { EXPECT_TRUE(occluded_corner_refines(1.2, 0.15)); }

// A tag the tonemapped image does not show as a tag (here: left out of it; on tag-dev a cast
// shadow put the shaded board below the sunlit ink) is sought again on the log radiance of
// its region, where a shadow is only an offset.
TEST(TagBoardDetect, TheGuidedSearchLooksAtTheLogRadiance) {
  const auto [cam, m, T, so] = lid_scene(Eigen::Vector3d(0.1, 0.15, 0.05));
  const auto all = test::render_tags(cam, test::layout_tags(m), T, so);
  const auto three = test::render_tags(cam, test::layout_tags(m, {0, 1, 2}), T, so);
  const auto L = tag_board::localize(three.tonemapped, all.radiance, cv::Mat(), cam, m, T, LocalizerOptions{});
  EXPECT_EQ(L.status, "ok") << L.error;
  EXPECT_EQ(L.used_tags, (std::vector<int>{0, 1, 2, 3}));
  EXPECT_EQ(L.detector.found_by_search, 1);
}

// A tag whose edges cannot be fitted (here: its edges hidden from the radiance, and the
// detector's image of it 4 px off) keeps libapriltag's corners, which were 0.5-20 px off on
// tag-dev: with refined tags beside it, it votes on the planar flip but is not fitted (it
// pulled the refined tags' residuals to 8-20 times their noise: workbench close seed 43).
TEST(TagBoardLocalize, ATagWhoseEdgesCannotBeFittedOnlyVotes) {
  const auto [cam, m, T, so] = lid_scene(Eigen::Vector3d(0.15, 0.1, 0));
  const auto im = test::render_tags(cam, test::layout_tags(m), T, so);
  auto shifted = test::layout_tags(m);
  shifted[3].center_m.x() += 4.0 * 0.40 / cam.fx;  // 4 px
  const auto moved = test::render_tags(cam, shifted, T, so);
  cv::Mat invalid(im.radiance.size(), CV_8U, cv::Scalar(0));
  std::vector<cv::Point> quad;
  const auto c3 = test::true_corners_px(cam, m.tags[3], T);
  for (const auto& p : c3) quad.emplace_back(static_cast<int>(p.x()), static_cast<int>(p.y()));
  cv::fillConvexPoly(invalid, quad, cv::Scalar(255));
  cv::dilate(invalid, invalid, cv::Mat::ones(41, 41, CV_8U));
  const auto L = tag_board::localize(moved.tonemapped, im.radiance, invalid, cam, m, T, LocalizerOptions{});
  ASSERT_TRUE(L.T_cam_target) << L.error;
  EXPECT_EQ(L.status, "ok") << L.error;
  EXPECT_EQ(L.used_tags, (std::vector<int>{0, 1, 2}));
  bool voted = false;
  for (const auto& d : L.detections) voted |= d.id == 3 && d.rejected.find("could not be fitted") != std::string::npos;
  EXPECT_TRUE(voted);
  EXPECT_LT(pose_error(*L.T_cam_target, T).translation_m.norm(), 5e-5);
}

// The stated covariance against the scatter of the errors over noise draws: whitened squared
// pose errors average their 6 dof (a covariance too small by 2x in sigma would give 24). The
// corner floor is off: it stands for what the edge model leaves out on real renders, and these
// synthetic tags have only the noise.
TEST(TagBoardLocalize, CovarianceMatchesTheErrorsOverNoiseDraws) {
  LocalizerOptions opt;
  opt.corner_sigma_floor_px = 0.0;
  auto [cam, m, T, so] = tag_scene(icd().workbench, face_on(0.45, Eigen::Vector3d(0.25, -0.15, 0.3), 0.004, -0.006), 1.8, 0.015);
  double sum = 0;
  const int runs = 8;
  int n = 0;
  for (int r = 0; r < runs; ++r) {
    so.seed = 100 + static_cast<unsigned>(r);
    const auto im = test::render_tags(cam, test::layout_tags(m), T, so);
    const auto L = tag_board::localize(im.tonemapped, im.radiance, cv::Mat(), cam, m, T, opt);
    ASSERT_TRUE(L.T_cam_target) << L.error;
    const auto err = pose_error(*L.T_cam_target, T);
    Eigen::Matrix<double, 6, 1> e;
    e << err.rotation_rad, err.translation_m;
    sum += e.dot(L.covariance_measurement.ldlt().solve(e));
    ++n;
  }
  const double mean = sum / n;
  std::printf("mean whitened squared pose error over %d draws: %.2f (6 expected)\n", n, mean);
  EXPECT_GT(mean, 6.0 / 3.0);
  EXPECT_LT(mean, 6.0 * 3.0);
}

TEST(TagBoardLocalize, BadInputIsFailedWithTheReason) {
  const CameraModel cam = exact_camera();
  const TagBoardModel& m = icd().os_lid;
  const Pose T = face_on(0.4);
  const cv::Mat rad(cam.height, cam.width, CV_32F, cv::Scalar(0.5));
  const cv::Mat tm(cam.height, cam.width, CV_8U, cv::Scalar(100));
  auto run = [&](const cv::Mat& a, const cv::Mat& b, const cv::Mat& inv, const TagBoardModel& mm) {
    return tag_board::localize(a, b, inv, cam, mm, T, LocalizerOptions{});
  };
  EXPECT_EQ(run(cv::Mat(), rad, {}, m).error, "the tonemapped image is empty");
  EXPECT_NE(run(cv::Mat(10, 10, CV_8U), rad, {}, m).error.find("camera model is 2448x2048"), std::string::npos);
  EXPECT_NE(run(cv::Mat(cam.height, cam.width, CV_16U), rad, {}, m).error.find("CV_8U or CV_32F"), std::string::npos);
  EXPECT_NE(run(tm, cv::Mat(), {}, m).error.find("radiance image is empty"), std::string::npos);
  EXPECT_NE(run(tm, rad, cv::Mat(3, 3, CV_8U), m).error.find("invalid-pixel mask"), std::string::npos);
  TagBoardModel bad = m;
  bad.family = "tag25h9";
  EXPECT_NE(run(tm, rad, {}, bad).error.find("'tag25h9' is not supported"), std::string::npos);
  bad = m;
  bad.tags[1].size_m = 0;
  EXPECT_NE(run(tm, rad, {}, bad).error.find("tag 1 has a non-positive size"), std::string::npos);
  EXPECT_EQ(run(tm, rad, {}, m).status, "failed");
  LocalizerOptions bad_pattern;
  bad_pattern.detector.pattern_scale_step = 0;
  EXPECT_EQ(tag_board::localize(tm, rad, {}, cam, m, T, bad_pattern).error, "pattern_scale_step must be positive");
  bad_pattern = LocalizerOptions{};
  bad_pattern.detector.pattern_rotation_range_deg = -1;
  EXPECT_EQ(tag_board::localize(tm, rad, {}, cam, m, T, bad_pattern).error, "pattern_rotation_range_deg must be 0..45");
  EXPECT_THROW(tag_board::detect_tags(cv::Mat(), rad, {}, cam, m, T, DetectorOptions{}), std::invalid_argument);
}

// An unrefined detection carries no 2x2 corner covariance (zero: the isotropic sigma counts),
// whatever the memory it is made in held: Eigen leaves a default-constructed matrix as it
// finds it, and that garbage once reached the pose ("covariance_px is not positive definite",
// now and then, in EdgeLinesBeatTheDetectorCornersOnBlurredTags).
TEST(TagBoardDetect, ADetectionStartsWithNoCornerCovariance) {
  alignas(tag_board::TagDetection) unsigned char buf[sizeof(tag_board::TagDetection)];
  std::memset(buf, 0xff, sizeof buf);
  auto* d = new (buf) tag_board::TagDetection;
  for (const auto& C : d->corner_covariance_px) EXPECT_TRUE(C.isZero(0.0)) << C;
  d->~TagDetection();
}

TEST(TagBoardDetect, DecimationFollowsTheExpectedTagSize) {
  const CameraModel cam = exact_camera();
  const TagBoardModel& m = icd().os_lid;
  tag_board::DetectorStats near_s, far_s;
  const cv::Mat blank(cam.height, cam.width, CV_8U, cv::Scalar(200));
  DetectorOptions opt;
  opt.refine_on_radiance = false;
  tag_board::detect_tags(blank, {}, {}, cam, m, face_on(0.30), opt, &near_s);
  tag_board::detect_tags(blank, {}, {}, cam, m, face_on(0.90), opt, &far_s);
  EXPECT_NEAR(near_s.expected_tag_px_min, cam.fx * 0.03 / 0.30, 0.02 * cam.fx * 0.03 / 0.30);  // + distortion
  EXPECT_GT(near_s.decimate, far_s.decimate);
  EXPECT_GE(far_s.decimate, 1);
  EXPECT_GE(far_s.expected_tag_px_min / far_s.decimate, opt.min_decimated_tag_px - 1e-9);
}

// --- The pattern search (tag-dev os_lid far seed 21, close seed 48: no layout tag found) ---

// A deep cast shadow (the shade keeps 3 %: below the sunlit ink) across every tag of the board,
// its line at 35 deg through the board's centre, 2 px penumbra.
void cast_shadow(cv::Mat& radiance, const Eigen::Vector2d& through, double angle_rad) {
  const Eigen::Vector2d nrm(std::cos(angle_rad), std::sin(angle_rad));
  for (int y = 0; y < radiance.rows; ++y) {
    float* r = radiance.ptr<float>(y);
    for (int x = 0; x < radiance.cols; ++x) {
      const double d = nrm.dot(Eigen::Vector2d(x, y) - through);
      r[x] *= static_cast<float>(0.03 + 0.97 * 0.5 * std::erfc(d / (2.0 * std::sqrt(2.0))));
    }
  }
}

// The prior 12 mm and 2.5 deg off the truth (the simulated prior's sigma is 20 mm, 3 deg).
Pose off_prior(const Pose& T) { return pose_from_rotvec(Eigen::Vector3d(0.02, -0.03, 0.025), Eigen::Vector3d(0.008, -0.006, 0.006)) * T; }

// Nothing for libapriltag (its image blank, the guided search off: on tag-dev no variant of
// it found a layout tag), a cast shadow across every tag and an occluder over one corner: the
// layout's patterns, registered around a prior that is centimetres off, find the tags, their
// cells read as their codes, and the pose is the truth's. Without the pattern search: failed.
TEST(TagBoardPattern, TagsLibapriltagCannotFindAreFoundFromTheirCodesAroundThePrior) {
  const auto [cam, m, T, so] = lid_scene(Eigen::Vector3d(0.1, -0.12, 0.06), 0.004);
  auto im = test::render_tags(cam, test::layout_tags(m), T, so);
  const Eigen::Vector2d mid = test::true_corners_px(cam, m.tags[0], T)[2] * 0.5 + test::true_corners_px(cam, m.tags[2], T)[0] * 0.5;
  cast_shadow(im.radiance, mid, 0.61);
  const auto c1 = test::true_corners_px(cam, m.tags[1], T);
  cv::circle(im.radiance, cv::Point(static_cast<int>(c1[2].x()), static_cast<int>(c1[2].y())), 30, cv::Scalar(0.3), -1, cv::LINE_AA);
  const cv::Mat blank(cam.height, cam.width, CV_8U, cv::Scalar(200));
  LocalizerOptions opt;
  opt.detector.search_missing = false;
  const Pose prior = off_prior(T);
  ASSERT_GT(pose_error(prior, T).translation_m.norm(), 0.01);
  const auto L = tag_board::localize(blank, im.radiance, cv::Mat(), cam, m, prior, opt);
  ASSERT_TRUE(L.T_cam_target) << L.error;
  EXPECT_EQ(L.status, "ok") << L.error;
  EXPECT_GE(L.detector.found_by_pattern, 3);
  for (const auto& d : L.detections) EXPECT_TRUE(d.found_by_pattern) << d.id;
  EXPECT_LT(pose_error(*L.T_cam_target, T).translation_m.norm(), 1e-4);
  EXPECT_LT(pose_error(*L.T_cam_target, T).rotation_rad.norm(), 2e-4);
  opt.detector.search_pattern = false;
  const auto off = tag_board::localize(blank, im.radiance, cv::Mat(), cam, m, prior, opt);
  EXPECT_EQ(off.status, "failed");
}

// Tags of other ids at the layout's places (and the other layout's board): the registration
// finds squares, but no cell pattern reads as a layout code, so nothing is used and the
// capture is failed, never a pose.
TEST(TagBoardPattern, OtherCodesAtTheLayoutsPlacesAreNeverUsed) {
  const auto [cam, m, T, so] = lid_scene(Eigen::Vector3d(0.1, -0.12, 0.06), 0.004);
  auto tags = test::layout_tags(m);
  for (auto& t : tags) t.id += 20;
  auto im = test::render_tags(cam, tags, T, so);
  const cv::Mat blank(cam.height, cam.width, CV_8U, cv::Scalar(200));
  LocalizerOptions opt;
  opt.detector.search_missing = false;
  const auto L = tag_board::localize(blank, im.radiance, cv::Mat(), cam, m, off_prior(T), opt);
  EXPECT_EQ(L.status, "failed");
  EXPECT_FALSE(L.T_cam_target);
  EXPECT_EQ(L.detector.found_by_pattern, 0);
}

// The read under a shadow line: the cells' log levels are the code's, a shadow half-plane
// 3.5 log units deep (deeper than the ink) across them; the two-level shading model reads the
// code with no error, and another code with many.
TEST(TagBoardPattern, TheCellReadFollowsAShadowLineAndTellsCodesApart) {
  apriltag_family_t* fam = tag36h11_create();
  auto cells = [&](int id) {
    tag_board::detail::TagCells c{};
    image_u8_t* img = apriltag_to_image(fam, static_cast<uint32_t>(id));
    for (int y = 0; y < 10; ++y)
      for (int x = 0; x < 10; ++x) c[static_cast<size_t>(y)][static_cast<size_t>(x)] = img->buf[y * img->stride + x] > 127;
    std::free(img->buf);
    std::free(img);
    return c;
  };
  const auto code = cells(2), other = cells(3);
  tag36h11_destroy(fam);
  tag_board::detail::CellAlbedo v{};
  for (int r = 0; r < 10; ++r)
    for (int c = 0; c < 10; ++c)
      v[static_cast<size_t>(r)][static_cast<size_t>(c)] = (code[static_cast<size_t>(r)][static_cast<size_t>(c)] ? 0.0 : -2.9) +
                                                          (0.8 * c + 0.6 * r > 6.1 ? -3.5 : 0.0) + 0.03 * std::sin(7.0 * r + 3.0 * c);
  const auto good = tag_board::detail::read_tag_pattern(code, v);
  EXPECT_EQ(good.data_errors, 0);
  EXPECT_EQ(good.ring_errors, 0);
  EXPECT_NEAR(good.contrast, 2.9, 0.1);
  const auto bad = tag_board::detail::read_tag_pattern(other, v);
  EXPECT_GT(bad.data_errors, tag_board::detail::kMaxDataErrors + 4);
}

// A refined quad is read once more: at the true corners the tag reads as its code; a cell off
// (an edge fit locked onto a cell edge) it does not.
TEST(TagBoardPattern, ARefinedQuadIsCheckedAgainstTheCode) {
  const auto [cam, m, T, so] = lid_scene(Eigen::Vector3d(0.1, -0.12, 0.06), 0.004);
  const auto im = test::render_tags(cam, test::layout_tags(m), T, so);
  auto c = test::true_corners_px(cam, m.tags[1], T);
  const auto at_truth = tag_board::detail::read_pattern_at(im.radiance, cam, m.tags[1].id, c);
  ASSERT_TRUE(at_truth);
  EXPECT_EQ(at_truth->data_errors, 0);
  const Eigen::Vector2d cell = (c[1] - c[0]) / 8;
  for (auto& p : c) p += cell;
  const auto shifted = tag_board::detail::read_pattern_at(im.radiance, cam, m.tags[1].id, c);
  ASSERT_TRUE(shifted);
  EXPECT_GT(shifted->data_errors, tag_board::detail::kMaxDataErrors);
}

// A tag the pattern search found whose border edges cannot be fitted (tag-dev6c os_lid close
// 6318, 6347, tag-held5 5094: a rod's shadow along one edge, a covered or saturated edge):
// here every tag's left border edge is saturated (invalid) and a rod's dark shadow lies along
// its top border edge. Its corners come from its cell edges (one homography fitted to every
// black-to-white cell edge): within 0.1 px of the truth, the covariance honest, and the pose
// ok and the truth's. Without the cell-edge fit the tags keep the pattern's registered corners
// and the pose is an alarm ("no corner of the pose could be refined").
TEST(TagBoardPattern, ATagWhoseBorderCannotBeFittedTakesItsCornersFromItsCells) {
  const auto [cam, m, T, so] = lid_scene(Eigen::Vector3d(0.1, -0.12, 0.06), 0.004);
  auto im = test::render_tags(cam, test::layout_tags(m), T, so);
  cv::Mat invalid(im.radiance.size(), CV_8U, cv::Scalar(0));
  for (const auto& t : m.tags) {
    const auto c = test::true_corners_px(cam, t, T);
    const double cell = (c[1] - c[0]).norm() / 8;
    // corner 3 -> 0 is the left edge, 2 -> 3 the top one (tag_corners_target's order, face-on)
    auto strip = [&](const Eigen::Vector2d& a, const Eigen::Vector2d& b, double half_cells, double shift_cells) {
      const Eigen::Vector2d along = (b - a).normalized(), out = Eigen::Vector2d(-along.y(), along.x());
      std::vector<cv::Point> q;
      const Eigen::Vector2d lo = out * (shift_cells - half_cells) * cell, hi = out * (shift_cells + half_cells) * cell;
      const std::array<Eigen::Vector2d, 4> ps = {Eigen::Vector2d(a - along * cell + lo), Eigen::Vector2d(b + along * cell + lo),
                                                 Eigen::Vector2d(b + along * cell + hi), Eigen::Vector2d(a - along * cell + hi)};
      for (const auto& p : ps) q.emplace_back(static_cast<int>(std::lround(p.x())), static_cast<int>(std::lround(p.y())));
      return q;
    };
    cv::fillConvexPoly(invalid, strip(c[3], c[0], 0.75, 0.0), cv::Scalar(255));
    cv::Mat shade(im.radiance.size(), CV_8U, cv::Scalar(0));
    cv::fillConvexPoly(shade, strip(c[2], c[3], 0.35, 0.0), cv::Scalar(255));
    im.radiance.setTo(cv::Scalar(0.01), shade);
  }
  const cv::Mat blank(cam.height, cam.width, CV_8U, cv::Scalar(200));
  LocalizerOptions opt;
  opt.detector.search_missing = false;
  const Pose prior = off_prior(T);
  const auto L = tag_board::localize(blank, im.radiance, invalid, cam, m, prior, opt);
  ASSERT_TRUE(L.T_cam_target) << L.error;
  EXPECT_EQ(L.status, "ok") << L.error;
  double d2 = 0;
  int n = 0;
  for (const auto& d : L.detections) {
    if (d.tag_index < 0) continue;
    EXPECT_TRUE(d.found_by_pattern) << d.id;
    EXPECT_TRUE(d.corners_from_cells) << d.id << ": " << d.refine_failure;
    const auto truth = test::true_corners_px(cam, m.tags[static_cast<size_t>(d.tag_index)], T);
    for (size_t k = 0; k < 4; ++k) {
      const Eigen::Vector2d e = undistort_pixel(cam, d.corners_px[k]) -
                                undistort_pixel(cam, truth[k]);
      EXPECT_LT(e.norm(), 0.1) << "tag " << d.id << " corner " << k;
      d2 += e.dot(d.corner_covariance_px[k].ldlt().solve(e)), n += 2;
    }
  }
  ASSERT_GE(n, 24);
  // Whitened squared corner errors per dof: about 1 when the covariance is honest (the
  // homography's corners are correlated, so this is a loose check: under 3, and not a
  // covariance 10x too large in variance either).
  EXPECT_LT(d2 / n, 3.0);
  EXPECT_GT(d2 / n, 0.1);
  EXPECT_LT(pose_error(*L.T_cam_target, T).translation_m.norm(), 5e-5);
  EXPECT_LT(pose_error(*L.T_cam_target, T).rotation_rad.norm(), 1e-4);
}

// Two refined tags that disagree, one against one: tag 1 at its place and id 0 drawn at the
// board's centre, not at its place; the detector's image shows only those two (the guided
// search off); the radiance also holds tags 2 and 3 at their places when others_in_view.
struct DisagreeingPair {
  tag_board::Localization L;
  Pose truth;
};
DisagreeingPair disagreeing_pair(bool others_in_view, bool arbitration) {
  const auto [cam, m, T, so] = lid_scene(Eigen::Vector3d(0.1, -0.12, 0.06));
  auto seen = test::layout_tags(m, {1});
  seen.push_back({0, Eigen::Vector3d(0.0, 0.0, 0.0), 0.03});
  auto in_radiance = seen;
  if (others_in_view)
    for (const auto& t : test::layout_tags(m, {2, 3})) in_radiance.push_back(t);
  const auto det = test::render_tags(cam, seen, T, so);
  const auto im = test::render_tags(cam, in_radiance, T, so);
  LocalizerOptions opt;
  opt.detector.search_missing = false;
  opt.pattern_arbitration = arbitration;
  return {tag_board::localize(det.tonemapped, im.radiance, cv::Mat(), cam, m, T, opt), T};
}

// (tag-dev6 os_lid close 6069: a rod lying along tag 0's left edge, which the edge fit
// followed, 14 px off at a corner.) The corners cannot say which tag is right, and it was an
// alarm. The board's cell pattern can: at tag 1's pose the other layout tags' cells (in view,
// unfound) sit on their edges; at tag 0's they do not.
TEST(TagBoardArbitration, TheBoardPatternPicksTheRightOfTwoDisagreeingTags) {
  const auto [L, T] = disagreeing_pair(true, true);
  ASSERT_TRUE(L.T_cam_target) << L.error;
  EXPECT_EQ(L.status, "ok") << L.error;
  EXPECT_EQ(L.used_tags, std::vector<int>{1});
  EXPECT_GE(L.arbitration_score, LocalizerOptions{}.arbitration_ratio * L.arbitration_rival_score);
  bool outvoted = false;
  for (const auto& d : L.detections) outvoted |= d.id == 0 && d.rejected.find("cell pattern") != std::string::npos;
  EXPECT_TRUE(outvoted);
  EXPECT_LT(pose_error(*L.T_cam_target, T).translation_m.norm(), 2e-4);
  // Without the board's pattern the corners alone cannot decide.
  const auto A = disagreeing_pair(true, false).L;
  EXPECT_EQ(A.status, "alarm");
  EXPECT_NE(A.error.find("disagree"), std::string::npos) << A.error;
}

// With nothing else in view neither hypothesis puts other cells on edges, the scores are
// alike, and it stays the alarm: the pattern decides only where it shows a difference.
TEST(TagBoardArbitration, WithoutOtherTagsInViewTwoDisagreeingTagsStayAnAlarm) {
  const auto L = disagreeing_pair(false, true).L;
  EXPECT_EQ(L.status, "alarm") << L.error;
  EXPECT_NE(L.error.find("disagree"), std::string::npos) << L.error;
}

// One small face-on tag found (the scene of OneSmallFaceOnTagIsAnAmbiguityAlarmOrHonest), the
// other layout tags in the radiance but not found: the planar flip puts their cells tens of
// pixels off, so the board's pattern resolves the ambiguity that was an alarm, and the pose
// is the truth's within its covariance.
TEST(TagBoardArbitration, TheBoardPatternResolvesOneTagsPlanarFlip) {
  int alarms_without = 0;
  for (const unsigned seed : {1u, 2u, 3u}) {
    auto [cam, m, T, so] = tag_scene(icd().os_lid, face_on(0.67, Eigen::Vector3d(0.06, 0.0, 0.0), -0.045, -0.045), 2.5, 0.04);
    so.seed = seed;
    const auto im = test::render_tags(cam, test::layout_tags(m), T, so);
    const auto det = test::render_tags(cam, test::layout_tags(m, {2}), T, so);
    LocalizerOptions opt;
    opt.detector.search_missing = false;
    const auto L = tag_board::localize(det.tonemapped, im.radiance, cv::Mat(), cam, m, T, opt);
    ASSERT_TRUE(L.T_cam_target) << L.error;
    EXPECT_EQ(L.used_tags, std::vector<int>{2});
    EXPECT_EQ(L.status, "ok") << "seed " << seed << ": " << L.error << " (flip scores " << L.flip_scores[0] << ", " << L.flip_scores[1] << ")";
    const auto err = pose_error(*L.T_cam_target, T);
    Eigen::Matrix<double, 6, 1> e;
    e << err.rotation_rad, err.translation_m;
    EXPECT_LT(e.dot(L.covariance.ldlt().solve(e)), 16.8) << "seed " << seed << ": error " << e.transpose();  // chi2(6) p = 0.01
    opt.pattern_arbitration = false;
    alarms_without += tag_board::localize(det.tonemapped, im.radiance, cv::Mat(), cam, m, T, opt).status == "alarm" ? 1 : 0;
  }
  EXPECT_GE(alarms_without, 1);
}

}  // namespace
}  // namespace sta
