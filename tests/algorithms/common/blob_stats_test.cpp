#include "algorithms/common/blob_stats.hpp"

#include <gtest/gtest.h>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <tuple>
#include <vector>

namespace sta {
namespace {

// OpenCV's statistics of the same mask, in the same order (first pixel in raster order).
std::vector<BlobStats> opencv_blobs(const cv::Mat& mask) {
  cv::Mat labels, st, cent;
  const int n = cv::connectedComponentsWithStats(mask, labels, st, cent, 8, CV_32S);
  std::vector<std::pair<int, BlobStats>> first;  // raster index of the first pixel
  std::vector<int> first_pixel(static_cast<size_t>(n), -1);
  for (int y = 0; y < labels.rows; ++y)
    for (int x = 0; x < labels.cols; ++x) {
      const int l = labels.at<int>(y, x);
      if (l > 0 && first_pixel[static_cast<size_t>(l)] < 0) first_pixel[static_cast<size_t>(l)] = y * labels.cols + x;
    }
  for (int i = 1; i < n; ++i) {
    BlobStats b;
    b.area = st.at<int>(i, cv::CC_STAT_AREA);
    b.x = st.at<int>(i, cv::CC_STAT_LEFT);
    b.y = st.at<int>(i, cv::CC_STAT_TOP);
    b.width = st.at<int>(i, cv::CC_STAT_WIDTH);
    b.height = st.at<int>(i, cv::CC_STAT_HEIGHT);
    b.cx = cent.at<double>(i, 0);
    b.cy = cent.at<double>(i, 1);
    first.emplace_back(first_pixel[static_cast<size_t>(i)], b);
  }
  std::sort(first.begin(), first.end(), [](const auto& a, const auto& b) { return a.first < b.first; });
  std::vector<BlobStats> out;
  for (const auto& [k, b] : first) out.push_back(b);
  return out;
}

void expect_same(const cv::Mat& mask) {
  const std::vector<BlobStats> ours = connected_blobs(mask), ref = opencv_blobs(mask);
  ASSERT_EQ(ours.size(), ref.size());
  for (size_t i = 0; i < ours.size(); ++i) {
    SCOPED_TRACE(i);
    EXPECT_EQ(ours[i].area, ref[i].area);
    EXPECT_EQ(std::tie(ours[i].x, ours[i].y, ours[i].width, ours[i].height),
              std::tie(ref[i].x, ref[i].y, ref[i].width, ref[i].height));
    EXPECT_EQ(ours[i].cx, ref[i].cx);  // the same integer sums over the same count
    EXPECT_EQ(ours[i].cy, ref[i].cy);
  }
}

TEST(BlobStats, RandomMasksMatchOpenCv) {
  cv::RNG rng(7);
  for (int trial = 0; trial < 20; ++trial) {
    const int w = 1 + rng.uniform(0, 97), h = 1 + rng.uniform(0, 61);
    cv::Mat noise(h, w, CV_32F);
    rng.fill(noise, cv::RNG::UNIFORM, 0.0, 1.0);
    const double fill = 0.1 + 0.08 * (trial % 10);  // sparse speckle to nearly full
    cv::Mat mask = noise < fill;
    SCOPED_TRACE(trial);
    expect_same(mask);
  }
}

TEST(BlobStats, ShapesRoiAndEdgesMatchOpenCv) {
  cv::Mat big(300, 421, CV_8U, cv::Scalar(0));
  // Discs, rings, a U whose arms join only at the bottom, diagonal touching, image borders.
  cv::circle(big, {60, 60}, 25, cv::Scalar(255), cv::FILLED);
  cv::circle(big, {180, 80}, 40, cv::Scalar(255), 6);
  cv::rectangle(big, {250, 20}, {260, 120}, cv::Scalar(255), cv::FILLED);
  cv::rectangle(big, {300, 20}, {310, 120}, cv::Scalar(255), cv::FILLED);
  cv::rectangle(big, {250, 121}, {310, 130}, cv::Scalar(255), cv::FILLED);
  for (int k = 0; k < 30; ++k) big.at<uint8_t>(200 + k, 10 + k) = 255;  // 8-connected diagonal only
  cv::rectangle(big, {0, 0}, {420, 0}, cv::Scalar(255), cv::FILLED);
  cv::rectangle(big, {400, 250}, {420, 299}, cv::Scalar(255), cv::FILLED);
  expect_same(big);
  expect_same(big(cv::Rect(13, 7, 333, 250)));  // a view with its parent's step
  EXPECT_TRUE(connected_blobs(cv::Mat(5, 9, CV_8U, cv::Scalar(0))).empty());
  const auto full = connected_blobs(cv::Mat(5, 9, CV_8U, cv::Scalar(1)));
  ASSERT_EQ(full.size(), 1u);
  EXPECT_EQ(full[0].area, 45);
  EXPECT_DOUBLE_EQ(full[0].cx, 4.0);
  EXPECT_DOUBLE_EQ(full[0].cy, 2.0);
}

}  // namespace
}  // namespace sta
