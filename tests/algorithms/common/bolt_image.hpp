// A synthetic bolt for the edge-circle tests: a dark socket (radius rs) in a bright head
// (radius R) on a face, 8x8 supersampled, squashed to `axis_ratio` along y, lit by light
// that falls off linearly across x, Gaussian blur and noise (albedos as the ICD's bolt).
#pragma once

#include <Eigen/Core>
#include <opencv2/imgproc.hpp>

#include <cmath>
#include <random>

namespace sta::test {

struct BoltImageSpec {
  int size = 96;
  double socket_r = 7.3, head_r = 16.0;
  double axis_ratio = 1.0;
  double blur = 0.0;         // Gaussian sigma, px
  double noise = 0.0;        // Gaussian sigma, image units (head = 800)
  double light_slope = 0.0;  // relative change of light per pixel along x
  unsigned seed = 1;
};

inline cv::Mat bolt_image(const Eigen::Vector2d& c, const BoltImageSpec& s) {
  cv::Mat img(s.size, s.size, CV_32F);
  constexpr int ss = 8;
  for (int y = 0; y < img.rows; ++y)
    for (int x = 0; x < img.cols; ++x) {
      double acc = 0;
      for (int sy = 0; sy < ss; ++sy)
        for (int sx = 0; sx < ss; ++sx) {
          const double dx = x - 0.5 + (sx + 0.5) / ss - c.x(), dy = (y - 0.5 + (sy + 0.5) / ss - c.y()) / s.axis_ratio;
          const double r = std::hypot(dx, dy);
          acc += r < s.socket_r ? 0.04 : (r < s.head_r ? 0.8 : 0.22);
        }
      img.at<float>(y, x) = static_cast<float>(1000.0 * (1.0 + s.light_slope * (x - c.x())) * acc / (ss * ss));
    }
  if (s.blur > 0) cv::GaussianBlur(img, img, cv::Size(0, 0), s.blur);
  if (s.noise > 0) {  // normal_distribution needs a positive sigma
    std::mt19937 rng(s.seed);
    std::normal_distribution<float> n(0.0F, static_cast<float>(s.noise));
    for (int y = 0; y < img.rows; ++y)
      for (int x = 0; x < img.cols; ++x) img.at<float>(y, x) += n(rng);
  }
  return img;
}

}  // namespace sta::test
