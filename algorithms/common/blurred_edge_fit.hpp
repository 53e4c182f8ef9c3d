// Sub-pixel ellipse of a blurred circular step edge (a bolt socket rim, a glove mark) by a
// least-squares fit of an image model to the pixels themselves.
//
// Why not the gradient maxima along rays: a profile read through bilinear interpolation
// locks edge positions toward the pixel grid, which leaves the centre of a blurred 7 px
// circle about 0.1 px off. Fitting the pixel values directly uses every pixel of the band
// with its own noise, has no interpolation in it, and gives the centre's covariance (the
// Cramer-Rao bound of the fit) from the same normal equations.
//
// Model, per pixel x of an annular band about the edge:
//   I(x) = A(x) + B(x) * Phi(d(x) / s)
// d = signed distance to the ellipse (first order: (rho - 1) / |grad rho|, rho^2 = q^T Q q,
// q = x - c), s = the edge's blur (Gaussian sigma: optics and the pixel's own box), Phi the
// normal CDF, A and B affine in x so that light falling off across a bolt does not pull
// the centre. Huber-weighted Gauss-Newton (Levenberg damping) on all twelve parameters.
#pragma once

#include "algorithms/common/conic_fit.hpp"

#include <opencv2/core.hpp>

#include <Eigen/Core>

#include <optional>
#include <vector>

namespace sta {

struct BlurredEdgeFitOptions {
  // Pixels whose signed distance to the initial ellipse lies in [-inside, outside] take
  // part: keep the band clear of the next edge (e.g. a bolt head's outer rim).
  double band_inside_px = 2.0;
  double band_outside_px = 4.0;
  int polarity = +1;           // +1: dark inside, bright outside; -1: bright inside
  int max_iterations = 15;
  double huber_k = 2.0;        // residuals beyond k robust sigmas are down-weighted
  // A big circle's band holds thousands of pixels while a few hundred already put its centre
  // far below a hundredth of a pixel: beyond this many, an even subset is used (the reported
  // covariance is that of the subset, so it stays honest).
  int max_pixels = 800;
};

struct BlurredEdgeFit {
  Ellipse2 ellipse;                                       // the edge, image pixels
  Eigen::Matrix2d center_covariance = Eigen::Matrix2d::Zero();
  double blur_sigma_px = 0.0;
  double noise_rms = 0.0;  // robust residual sigma (image units)
  double contrast = 0.0;   // B at the centre: step height (image units, sign = polarity)
  int pixels = 0;
  int iterations = 0;
};

// `image` CV_32F; `invalid` CV_8U (non-zero = unusable, e.g. saturated) or empty. nullopt
// when too few pixels are usable, the fit does not converge, the step has the wrong
// polarity or is not 5 sigmas out of the noise, or the result is not an ellipse.
std::optional<BlurredEdgeFit> fit_blurred_ellipse(const cv::Mat& image, const cv::Mat& invalid, const Ellipse2& initial,
                                                  const BlurredEdgeFitOptions& opt);

namespace detail {
// The fit's own standard normal CDF and density (plain arithmetic that vectorises), for its test.
void normal_cdf_pdf(const double* u, int n, double* Phi, double* phi);
// The fit's normal equations, for their test: N (12 x 12, row-major, symmetric) = J^T W J
// and g (12, or nullptr) = J^T W r, with J column-major (n x 12) and W = diag(w). Each entry
// is the sum over i of (w[i] J[c][i]) X[i] in four partial sums, lane l over the i = l mod
// 4 in increasing i, then (lane 0 + lane 1) + (lane 2 + lane 3), on every ISA path.
void weighted_normal_equations(const double* J, const double* w, const double* r, int n, double* N, double* g);
// The fit's band: the usable pixels (not invalid, finite) whose signed distance to `initial`
// d = (rho - 1) rho / |Q q| (rho^2 = q^T Q q, q = x - centre; |Q q| at least 1e-12) lies in
// [-band_inside_px, band_outside_px], in scan order.
std::vector<cv::Point> blurred_edge_band(const cv::Mat& image, const cv::Mat& invalid, const Ellipse2& initial,
                                         const BlurredEdgeFitOptions& opt);
}  // namespace detail

}  // namespace sta
