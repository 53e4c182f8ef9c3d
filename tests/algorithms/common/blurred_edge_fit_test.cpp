#include "algorithms/common/blurred_edge_fit.hpp"
#include "algorithms/common/edge_circle.hpp"
#include "tests/algorithms/common/bolt_image.hpp"

#include <gtest/gtest.h>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <limits>
#include <random>
#include <vector>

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

// The fit's vectorisable normal CDF and density against the library's erfc and exp, over
// the distances the band holds (|u| up to 40 blur sigmas), relative to the value (the CDF
// near 0 relative to itself, where the fit reads its small values).
TEST(BlurredEdgeFit, NormalCdfAndDensityMatchTheLibraryFunctions) {
  std::vector<double> u;
  for (int i = -400000; i <= 400000; ++i) u.push_back(i * 1e-4);
  for (const double v : {-38.5, -37.0, 37.0, 38.5, 1e-300, -1e-300, 0.0}) u.push_back(v);
  std::vector<double> Phi(u.size()), phi(u.size());
  detail::normal_cdf_pdf(u.data(), static_cast<int>(u.size()), Phi.data(), phi.data());
  double worst_Phi = 0, worst_phi = 0;
  for (size_t i = 0; i < u.size(); ++i) {
    const double P = 0.5 * std::erfc(-u[i] / std::sqrt(2.0));
    const double p = std::exp(-0.5 * u[i] * u[i]) / std::sqrt(2.0 * 3.14159265358979323846);
    if (std::abs(u[i]) < 8.0 * std::sqrt(2.0)) {  // beyond, both are below 1e-29 of the step
      worst_Phi = std::max(worst_Phi, std::abs(Phi[i] - P) / P);
      worst_phi = std::max(worst_phi, std::abs(phi[i] - p) / p);
    } else {
      EXPECT_NEAR(Phi[i], P, 1e-28) << u[i];
      EXPECT_NEAR(phi[i], p, 1e-28) << u[i];
    }
  }
  std::printf("[figure] normal CDF / density, worst relative error vs erfc / exp: %.2e / %.2e\n", worst_Phi, worst_phi);
  // The argument u^2 / 2 is formed as (|u| / sqrt 2)^2 here: its rounding alone moves
  // exp(-u^2 / 2) by up to u^2 / 2 ulps of 1 (1e-13 at |u| = 11): measured 1.9e-14 / 2.2e-14.
  EXPECT_LT(worst_Phi, 5e-14);
  EXPECT_LT(worst_phi, 5e-14);
}

// The tiled normal equations against the plain definition: each entry one dot product of
// (w J_c) with J_d (or r), in four partial sums over i mod 4, added pairwise. Bit for bit,
// for pixel counts that do and do not fill the last group of four, with and without g; the
// ctest variants run this on the baseline and the AVX2 paths as well.
TEST(BlurredEdgeFit, NormalEquationsAreTheDotProductsBitForBit) {
  constexpr int kP = 12;
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> u(-3.0, 3.0), wd(0.1, 1.0);
  for (const int n : {1, 3, 4, 5, 48, 797, 800}) {
    std::vector<double> J(static_cast<size_t>(n) * kP), w(static_cast<size_t>(n)), r(static_cast<size_t>(n));
    for (auto& v : J) v = u(rng) * std::pow(10.0, u(rng));  // columns of very different scales, as the fit's
    for (auto& v : w) v = std::bernoulli_distribution(0.8)(rng) ? 1.0 : wd(rng);
    for (auto& v : r) v = u(rng);
    auto dot = [&](const double* x, int c) {
      double acc[4] = {0, 0, 0, 0};
      int i = 0;
      for (; i + 4 <= n; i += 4)
        for (int l = 0; l < 4; ++l) acc[l] += (w[static_cast<size_t>(i + l)] * J[static_cast<size_t>(c * n + i + l)]) * x[i + l];
      for (int l = 0; i < n; ++i, ++l) acc[l] += (w[static_cast<size_t>(i)] * J[static_cast<size_t>(c * n + i)]) * x[i];
      return (acc[0] + acc[1]) + (acc[2] + acc[3]);
    };
    std::vector<double> N(kP * kP, -1.0), g(kP, -1.0), N2(kP * kP, -1.0);
    detail::weighted_normal_equations(J.data(), w.data(), r.data(), n, N.data(), g.data());
    detail::weighted_normal_equations(J.data(), w.data(), r.data(), n, N2.data(), nullptr);
    for (int c = 0; c < kP; ++c) {
      const double gc = dot(r.data(), c);
      EXPECT_EQ(std::memcmp(&g[static_cast<size_t>(c)], &gc, sizeof gc), 0) << "n " << n << " g " << c;
      for (int d = c; d < kP; ++d) {
        const double v = dot(J.data() + static_cast<size_t>(d) * static_cast<size_t>(n), c);
        for (const auto* M : {&N, &N2}) {
          EXPECT_EQ(std::memcmp(&(*M)[static_cast<size_t>(c * kP + d)], &v, sizeof v), 0) << "n " << n << " N " << c << "," << d;
          EXPECT_EQ(std::memcmp(&(*M)[static_cast<size_t>(d * kP + c)], &v, sizeof v), 0) << "n " << n << " N " << d << "," << c;
        }
      }
    }
  }
}

// The band by the shortcut (the distance bounded by the shape's eigenvalues) against the
// exact test on every pixel: the same pixels, for round and oblique ellipses at any angle,
// thin and wide bands, centres on a pixel (rho = 0 there) and between pixels, with an
// invalid mask and a non-finite pixel.
TEST(BlurredEdgeFit, BandIsThatOfTheExactDistanceTest) {
  std::mt19937 rng(9);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  cv::Mat img(120, 130, CV_32F, cv::Scalar(1.0F));
  img.at<float>(60, 70) = std::numeric_limits<float>::quiet_NaN();
  cv::Mat invalid(img.size(), CV_8U, cv::Scalar(0));
  cv::rectangle(invalid, cv::Rect(20, 30, 9, 5), cv::Scalar(255), cv::FILLED);
  int cases = 0;
  for (int t = 0; t < 200; ++t) {
    Ellipse2 e;
    e.center = t % 4 == 0 ? Eigen::Vector2d(65.0, 60.0) : Eigen::Vector2d(40.0 + 50.0 * u(rng), 35.0 + 50.0 * u(rng));
    e.semi_major = 2.0 + 30.0 * u(rng);
    e.semi_minor = e.semi_major * (t % 5 == 0 ? 1.0 : 0.15 + 0.85 * u(rng));
    e.angle_rad = 6.3 * u(rng);
    BlurredEdgeFitOptions o;
    o.band_inside_px = 0.2 + 6.0 * u(rng);
    o.band_outside_px = 0.2 + 6.0 * u(rng);
    const cv::Mat& bad = t % 2 ? invalid : cv::Mat();
    const std::vector<cv::Point> band = detail::blurred_edge_band(img, bad, e, o);
    // The exact test, written out, over the same box (the semi-major axis and the outer band
    // around the centre).
    const double reach = e.semi_major + o.band_outside_px + 1.0;
    const int x0 = std::max(0, static_cast<int>(std::floor(e.center.x() - reach)));
    const int x1 = std::min(img.cols - 1, static_cast<int>(std::ceil(e.center.x() + reach)));
    const int y0 = std::max(0, static_cast<int>(std::floor(e.center.y() - reach)));
    const int y1 = std::min(img.rows - 1, static_cast<int>(std::ceil(e.center.y() + reach)));
    const double ca = std::cos(e.angle_rad), sa = std::sin(e.angle_rad);
    const double ia = 1.0 / (e.semi_major * e.semi_major), ib = 1.0 / (e.semi_minor * e.semi_minor);
    const double q11 = ca * ca * ia + sa * sa * ib, q12 = ca * sa * (ia - ib), q22 = sa * sa * ia + ca * ca * ib;
    std::vector<cv::Point> exact;
    for (int y = y0; y <= y1; ++y)
      for (int x = x0; x <= x1; ++x) {
        if (!bad.empty() && bad.at<unsigned char>(y, x)) continue;
        const double qx = x - e.center.x(), qy = y - e.center.y();
        const double gx = q11 * qx + q12 * qy, gy = q12 * qx + q22 * qy;
        const double rho = std::sqrt(qx * gx + qy * gy);
        const double d = (rho - 1.0) * rho / std::max(1e-12, std::hypot(gx, gy));
        if (d < -o.band_inside_px || d > o.band_outside_px || !std::isfinite(img.at<float>(y, x))) continue;
        exact.emplace_back(x, y);
      }
    ASSERT_EQ(band, exact) << "case " << t;
    cases += !exact.empty();
  }
  EXPECT_EQ(cases, 200);
}

}  // namespace
}  // namespace sta
