#include "algorithms/preprocess/undistort.hpp"
#include "algorithms/geometry/camera_projection.hpp"
#include "tests/algorithms/preprocess/disc_targets.hpp"
#include "tests/algorithms/preprocess/synthetic_sensor.hpp"
#include "tests/test_support.hpp"

#include "algorithms/preprocess/sensor_model.hpp"

#include <gtest/gtest.h>
#include <opencv2/calib3d.hpp>
#include <opencv2/core/utility.hpp>
#include <opencv2/imgproc.hpp>

#include <cmath>

namespace sta::preprocess {
namespace {

TEST(Undistort, RemapTableInvertsTheDistortionModel) {
  const CameraModel cam = test::icd().camera;
  const Undistorter u(cam);
  // An image whose value is its own x (or y) coordinate: remapped, each undistorted pixel
  // holds the distorted position it was sampled from.
  cv::Mat gx(cam.height, cam.width, CV_32F), gy(cam.height, cam.width, CV_32F);
  for (int y = 0; y < cam.height; ++y)
    for (int x = 0; x < cam.width; ++x) {
      gx.at<float>(y, x) = static_cast<float>(x);
      gy.at<float>(y, x) = static_cast<float>(y);
    }
  cv::Mat rx, ry;
  u.apply(gx, rx);
  u.apply(gy, ry);
  double worst = 0;
  for (int y = 40; y < cam.height - 40; y += 97)
    for (int x = 40; x < cam.width - 40; x += 101) {
      const Eigen::Vector2d n((x - cam.cx) / cam.fx, (y - cam.cy) / cam.fy);
      const Eigen::Vector2d d = normalized_to_pixel(cam, distort_normalized(cam, n));
      if (d.x() < 1 || d.y() < 1 || d.x() > cam.width - 2 || d.y() > cam.height - 2) continue;
      worst = std::max(worst, std::hypot(rx.at<float>(y, x) - d.x(), ry.at<float>(y, x) - d.y()));
    }
  EXPECT_LT(worst, 0.025);  // fixed-point maps: 1/32 px positions, so up to sqrt(2)/64 px
  EXPECT_THROW(u.apply(cv::Mat(10, 10, CV_32F), rx), PreprocessError);
}

// cv::remap of `in` with OpenCV's own fixed-point undistortion table for `cam`.
cv::Mat opencv_remap(const CameraModel& cam, const cv::Mat& in) {
  const cv::Matx33d K(cam.fx, 0, cam.cx, 0, cam.fy, cam.cy, 0, 0, 1);
  const cv::Vec<double, 5> dist(cam.k1, cam.k2, cam.p1, cam.p2, cam.k3);
  cv::Mat mx, my, mxy, mfrac, out;
  cv::initUndistortRectifyMap(K, dist, cv::noArray(), K, in.size(), CV_32FC1, mx, my);
  cv::convertMaps(mx, my, mxy, mfrac, CV_16SC2);
  cv::remap(in, out, mxy, mfrac, cv::INTER_LINEAR, cv::BORDER_CONSTANT);
  return out;
}

// The 8-bit remap (our AVX2 gather loop on a CPU that has it, cv::remap otherwise) gives
// cv::remap's output bit for bit, borders included, at one thread and at two.
TEST(Undistort, EightBitRemapEqualsOpenCvBitForBit) {
  const CameraModel cam = test::icd().camera;
  const Undistorter u(cam);
  cv::Mat in(cam.height, cam.width, CV_8U);
  cv::theRNG().state = 17;
  cv::randu(in, 0, 256);
  const cv::Mat expected = opencv_remap(cam, in);
  const int threads = cv::getNumThreads();
  for (const int n : {1, 2}) {
    cv::setNumThreads(n);
    cv::Mat out;
    u.apply(in, out);
    EXPECT_EQ(cv::countNonZero(out != expected), 0) << n << " threads";
  }
  cv::setNumThreads(threads);
}

// The compact table's every kind of block (window, window with the next row pair, border,
// raw) gives cv::remap's bits; a strong pincushion (k1 = 1: the corners sample outside the
// image, and the sources of 8 corner outputs span more than the 16-byte window) makes border
// and raw blocks occur besides the ICD's two kinds.
TEST(Undistort, EveryBlockKindEqualsOpenCvBitForBit) {
  CameraModel strong = test::icd().camera;
  strong.k1 = 1.0;
  strong.k2 = strong.k3 = 0.0;
  for (const CameraModel& cam : {test::icd().camera, strong}) {
    const Undistorter u(cam);
    const Undistorter::BlockCounts c = u.block_counts();
    EXPECT_GT(c.window, 0);
    EXPECT_GT(c.window_rows, 0);
    if (cam.k1 == 1.0) {  // the ICD's barrel distortion samples inside the image everywhere
      EXPECT_GT(c.border, 0);
      EXPECT_GT(c.raw, 0);
    }
    cv::Mat in(cam.height, cam.width, CV_8U);
    cv::theRNG().state = 23;
    cv::randu(in, 0, 256);
    cv::Mat out;
    u.apply(in, out);
    EXPECT_EQ(cv::countNonZero(out != opencv_remap(cam, in)), 0) << "k1 " << cam.k1;
  }
}

// The pair table's window offsets assume a continuous image: a view into a wider image
// (rows with a larger step) is copied first and gives the same bits as cv::remap.
TEST(Undistort, ViewIntoAWiderImageEqualsOpenCvBitForBit) {
  const CameraModel cam = test::icd().camera;
  const Undistorter u(cam);
  cv::Mat wide(cam.height, cam.width + 40, CV_8U);
  cv::theRNG().state = 29;
  cv::randu(wide, 0, 256);
  const cv::Mat view = wide(cv::Rect(24, 0, cam.width, cam.height));
  ASSERT_FALSE(view.isContinuous());
  cv::Mat out;
  u.apply(view, out);
  EXPECT_EQ(cv::countNonZero(out != opencv_remap(cam, view.clone())), 0);
}

// Which input is more accurate for localization: circle centres from the distorted image
// (centre or edge points undistorted afterwards) or from the remapped, undistorted image?
// Discs are exact circles in the ideal (undistorted) plane, imaged through the ICD
// distortion with antialiasing and the optics blur.
TEST(Undistort, PointUndistortionBeatsImageRemapForCircleCentres) {
  const CameraModel cam = test::icd().camera;
  const Undistorter u(cam);
  cv::Mat img(cam.height, cam.width, CV_32F, cv::Scalar(0.1));
  const auto to_ideal = [&](cv::Point2d p) {
    const Eigen::Vector2d q = undistort_pixel(cam, Eigen::Vector2d(p.x, p.y));
    return cv::Point2d(q.x(), q.y());
  };
  const auto to_distorted = [&](cv::Point2d p) {
    const Eigen::Vector2d n((p.x - cam.cx) / cam.fx, (p.y - cam.cy) / cam.fy);
    const Eigen::Vector2d d = normalized_to_pixel(cam, distort_normalized(cam, n));
    return cv::Point2d(d.x(), d.y());
  };
  const double radius = 16.0;
  std::vector<cv::Point2d> truth;
  for (double fy : {0.08, 0.5, 0.92})
    for (double fx : {0.06, 0.3, 0.5, 0.7, 0.94}) truth.emplace_back(fx * cam.width + 0.37, fy * cam.height + 0.21);
  for (const auto& c : truth) test::add_disc(img, c, radius, 0.8, to_ideal, 6, 5.0, to_distorted(c));
  cv::GaussianBlur(img, img, cv::Size(0, 0), 1.0);
  cv::Mat undist;
  u.apply(img, undist);

  double se_centre = 0, se_points = 0, se_remap = 0, worst_centre = 0, worst_points = 0, worst_remap = 0;
  for (const auto& c : truth) {
    const cv::Point2d cd = to_distorted(c);
    const auto pts = test::edge_points(img, cd, radius);
    // (a) ellipse centre in the distorted image, then that one point undistorted.
    const cv::Point2d a = to_ideal(test::fit_centre(pts));
    // (b) every edge point undistorted, then the ellipse fitted in the ideal plane.
    std::vector<cv::Point2f> ideal;
    for (const auto& p : pts) {
      const cv::Point2d q = to_ideal(cv::Point2d(p.x, p.y));
      ideal.emplace_back(static_cast<float>(q.x), static_cast<float>(q.y));
    }
    const cv::Point2d b = test::fit_centre(ideal);
    // (c) the remapped image.
    const cv::Point2d r = test::edge_centre(undist, c, radius);
    const double ea = cv::norm(a - c), eb = cv::norm(b - c), er = cv::norm(r - c);
    se_centre += ea * ea;
    se_points += eb * eb;
    se_remap += er * er;
    worst_centre = std::max(worst_centre, ea);
    worst_points = std::max(worst_points, eb);
    worst_remap = std::max(worst_remap, er);
  }
  const double n = static_cast<double>(truth.size());
  const double rms_a = std::sqrt(se_centre / n), rms_b = std::sqrt(se_points / n), rms_c = std::sqrt(se_remap / n);
  std::printf("[figure] circle centre error, r=16 px, 15 positions over the field, blur 1 px:\n"
              "[figure]   distorted image, centre undistorted      rms %.4f px  max %.4f px\n"
              "[figure]   distorted image, edge points undistorted rms %.4f px  max %.4f px\n"
              "[figure]   remapped (undistorted) image             rms %.4f px  max %.4f px\n",
              rms_a, worst_centre, rms_b, worst_points, rms_c, worst_remap);
  // Regression guard: measured rms 0.0055 px (deterministic); bound 2.5x, so a threefold loss fails.
  EXPECT_LT(rms_b, 0.014);
  EXPECT_LE(rms_b, rms_c);
}

}  // namespace
}  // namespace sta::preprocess
