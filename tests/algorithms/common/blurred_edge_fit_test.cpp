#include "algorithms/common/blurred_edge_fit.hpp"
#include "algorithms/common/edge_circle.hpp"
#include "tests/algorithms/common/bolt_image.hpp"

#include <gtest/gtest.h>
#include <opencv2/imgproc.hpp>

#include <cmath>
#include <random>

namespace sta {
namespace {

struct Scatter {
  double rms_error = 0, mean_sigma = 0;
  int fits = 0;
};

Scatter monte_carlo(double axis_ratio, double blur, double noise, double light_slope) {
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> u(-0.5, 0.5);
  Scatter s;
  double se = 0;
  for (int t = 0; t < 30; ++t) {
    const Eigen::Vector2d c(48 + u(rng), 47 + u(rng));
    test::BoltImageSpec spec;
    spec.axis_ratio = axis_ratio;
    spec.blur = blur;
    spec.noise = noise;
    spec.light_slope = light_slope;
    spec.seed = static_cast<unsigned>(t);
    const cv::Mat img = test::bolt_image(c, spec);
    EdgeCircleOptions o;
    o.r_min_px = 3.5;
    o.r_max_px = 11.5;
    o.model_fit = false;
    const auto rays = refine_edge_circle(img, cv::Mat(), c + Eigen::Vector2d(1.0, -0.8), o, nullptr);
    if (!rays) continue;
    BlurredEdgeFitOptions mo;
    mo.band_inside_px = 0.5 * rays->ellipse.semi_minor;
    mo.band_outside_px = 0.5 * rays->ellipse.semi_minor;
    const auto f = fit_blurred_ellipse(img, cv::Mat(), rays->ellipse, mo);
    if (!f) continue;
    se += (f->ellipse.center - c).squaredNorm() / 2.0;  // per axis
    s.mean_sigma += f->ellipse.center_sigma;
    ++s.fits;
  }
  s.rms_error = std::sqrt(se / std::max(1, s.fits));
  s.mean_sigma /= std::max(1, s.fits);
  return s;
}

TEST(BlurredEdgeFit, NoiseFreeBlurredSocketCentreWithinTwoHundredthsOfAPixel) {
  for (const double blur : {0.0, 1.3, 2.5}) {
    const Scatter s = monte_carlo(1.0, blur, 0.0, 0.0);
    EXPECT_EQ(s.fits, 30) << "blur " << blur;
    EXPECT_LT(s.rms_error, 0.02) << "blur " << blur;
  }
}

TEST(BlurredEdgeFit, ObliqueAndUnevenlyLitSocket) {
  // Foreshortened to 0.7 and lit 20 % more on one side than the other across the bolt.
  const Scatter s = monte_carlo(0.7, 1.3, 0.0, 0.006);
  EXPECT_EQ(s.fits, 30);
  EXPECT_LT(s.rms_error, 0.03);
}

TEST(BlurredEdgeFit, ReportedSigmaMatchesTheScatterUnderNoise) {
  // SNR of the socket rim about 75: the reported centre sigma must describe the scatter.
  const Scatter s = monte_carlo(1.0, 1.3, 10.0, 0.0);
  EXPECT_EQ(s.fits, 30);
  EXPECT_GT(s.rms_error / s.mean_sigma, 0.6);
  EXPECT_LT(s.rms_error / s.mean_sigma, 1.6);
}

TEST(BlurredEdgeFit, WrongPolarityAndEmptyBandAreRejected) {
  const Eigen::Vector2d c(48.2, 47.6);
  test::BoltImageSpec spec;
  spec.blur = 1.3;
  const cv::Mat img = test::bolt_image(c, spec);
  Ellipse2 e;
  e.center = c;
  e.semi_major = e.semi_minor = 7.3;
  BlurredEdgeFitOptions mo;
  mo.band_inside_px = mo.band_outside_px = 3.5;
  mo.polarity = -1;  // a bright disc was asked for: this is a dark one
  EXPECT_FALSE(fit_blurred_ellipse(img, cv::Mat(), e, mo));
  mo.polarity = +1;
  EXPECT_TRUE(fit_blurred_ellipse(img, cv::Mat(), e, mo));
  const cv::Mat all_invalid = cv::Mat::ones(img.size(), CV_8U);
  EXPECT_FALSE(fit_blurred_ellipse(img, all_invalid, e, mo));
}

}  // namespace
}  // namespace sta
