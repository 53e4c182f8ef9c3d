#include "algorithms/common/edge_circle.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <limits>
#include <random>
#include <vector>

namespace sta {
namespace {

// The ray fit's sampling (four samples at a time on AVX2, one at a time on the baseline path;
// ctest runs this case on both) against its definition: sample_bilinear at c + t * dir, 0
// outside the image, and the running count of samples outside the image or on an invalid
// pixel (nearest, halves away from zero). Bit for bit, on rays that cross every border of a
// whole image and of a region of interest (rows longer than its width), with and without a
// mask, from centres on and between pixels, ray counts that do and do not fill the last four.
TEST(EdgeCircle, RaySamplesAreTheBilinearSamplesOfTheirPoints) {
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  cv::Mat big(90, 110, CV_32F);
  cv::randu(big, -50.0, 900.0);
  big.at<float>(40, 40) = std::numeric_limits<float>::infinity();
  cv::Mat mask_big(big.size(), CV_8U, cv::Scalar(0));
  cv::randu(mask_big, 0, 12);
  mask_big.setTo(0, mask_big > 1);  // one pixel in twelve invalid
  int samples = 0, outside = 0, invalid_seen = 0;
  for (int t = 0; t < 400; ++t) {
    const bool roi = t % 3 == 0;
    const cv::Mat image = roi ? big(cv::Rect(17, 9, 61, 47)) : big;
    const cv::Mat invalid = t % 2 ? (roi ? mask_big(cv::Rect(17, 9, 61, 47)) : mask_big) : cv::Mat();
    const Eigen::Vector2d c = t % 5 == 0 ? Eigen::Vector2d(std::round(u(rng) * image.cols), std::round(u(rng) * image.rows))
                                         : Eigen::Vector2d(-5.0 + (image.cols + 10.0) * u(rng), -5.0 + (image.rows + 10.0) * u(rng));
    const double a = 6.283185307179586 * u(rng);
    const Eigen::Vector2d dir(std::cos(a), std::sin(a));
    std::vector<double> radius;
    const int n = 1 + static_cast<int>(u(rng) * 150.0);
    const double r0 = 40.0 * u(rng) - 5.0, step = 0.25;
    for (int s = 0; s < n; ++s) radius.push_back(r0 + s * step);
    std::vector<float> prof;
    std::vector<int> unusable;
    detail::sample_ray(image, invalid, c, dir, radius, prof, unusable);
    ASSERT_EQ(prof.size(), radius.size());
    ASSERT_EQ(unusable.size(), radius.size() + 1);
    EXPECT_EQ(unusable[0], 0);
    int bad = 0;
    for (int s = 0; s < n; ++s) {
      const double px = c.x() + radius[static_cast<size_t>(s)] * dir.x(), py = c.y() + radius[static_cast<size_t>(s)] * dir.y();
      const auto v = sample_bilinear(image, px, py);
      const float want = v ? *v : 0.0F;
      bool usable = v.has_value();
      if (usable && !invalid.empty()) {
        const long xi = std::lround(px), yi = std::lround(py);
        usable = xi >= 0 && yi >= 0 && xi < invalid.cols && yi < invalid.rows &&
                 invalid.at<unsigned char>(static_cast<int>(yi), static_cast<int>(xi)) == 0;
        invalid_seen += v.has_value() && !usable;
      }
      bad += !usable;
      outside += !v.has_value();
      ++samples;
      ASSERT_EQ(std::memcmp(&prof[static_cast<size_t>(s)], &want, sizeof want), 0) << "case " << t << " sample " << s;
      ASSERT_EQ(unusable[static_cast<size_t>(s) + 1], bad) << "case " << t << " sample " << s;
    }
  }
  // The rays did cross borders and invalid pixels, and mostly sampled the image.
  EXPECT_GT(outside, samples / 20);
  EXPECT_LT(outside, samples / 2);
  EXPECT_GT(invalid_seen, samples / 50);  // half the cases have a mask
}

}  // namespace
}  // namespace sta
