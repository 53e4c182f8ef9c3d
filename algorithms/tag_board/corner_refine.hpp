// Sub-pixel corners of one AprilTag from its black square's four outer edges, fitted on the
// linear radiance. Internal to sta_tag_board (detect_tags calls it; its tests use it).
//
// Each edge is a straight line only after undistortion, so every pixel of a band about the
// edge is taken to undistorted pixel coordinates and the pixel values themselves are fitted
// with a blurred step across the line (no profile interpolation, which locks edges toward the
// pixel grid):   I(x) = A(t) + B(t) Phi((n . u(x) - rho) / s)
// u(x) the undistorted pixel, t the position along the edge (A, B affine in t: a shadow or
// vignetting across the tag does not tilt the line), s the blur (defocus + the pixel box),
// Phi the normal CDF. A symmetric point spread (a defocus disc is not Gaussian) leaves the
// step's midpoint where the fit puts it. The corners are the intersections of adjacent lines;
// their covariance follows from the two lines' fit covariances.
#pragma once

#include "algorithms/model/icd_types.hpp"

#include <opencv2/core.hpp>

#include <Eigen/Core>

#include <array>
#include <optional>
#include <string>

namespace sta::tag_board::detail {

struct EdgeLineFit {
  Eigen::Vector2d normal = Eigen::Vector2d::UnitX();  // unit, pointing from the black square out (undistorted px)
  double rho = 0.0;                                   // normal . u = rho on the edge
  Eigen::Matrix2d covariance = Eigen::Matrix2d::Zero();  // of (angle of the normal, rho)
  double blur_sigma_px = 0.0;
  double noise_rms = 0.0;  // robust residual sigma, radiance units
  double contrast = 0.0;   // B: white minus black
  int pixels = 0;
};

struct CornerRefineOptions {
  double band_cells = 0.6;      // half-width of the band across the edge, in tag cells (the black ring is one cell)
  double end_margin_cells = 1;  // the band stops this far from each corner (the other edge's blur)
  int max_pixels_per_edge = 700;  // an even subset beyond this (its covariance is the subset's: honest)
  int max_iterations = 30;
  double huber_k = 2.5;
  double min_contrast_snr = 8.0;  // step over noise below this: the edge is not measured
};

struct RefinedCorners {
  std::array<Eigen::Vector2d, 4> corners_px{};          // distorted pixels (OpenCV convention)
  std::array<Eigen::Vector2d, 4> corners_undist_px{};   // undistorted pixels, same intrinsics
  std::array<Eigen::Matrix2d, 4> corner_covariance{};   // undistorted px^2
  std::array<EdgeLineFit, 4> edges{};                   // edge k joins corner k and k+1
};

// corners_px: the detector's corners (OpenCV convention, distorted pixels) in
// tag_corners_target's order; cells_across: the black square's edge in cells (8 for
// tag36h11); blur_guess_px: the expected blur sigma. nullopt (with `why`) when an edge cannot
// be fitted (too few valid pixels, no contrast, no convergence, lines not forming a quad).
std::optional<RefinedCorners> refine_tag_corners(const cv::Mat& radiance, const cv::Mat& invalid, const CameraModel& cam,
                                                 const std::array<Eigen::Vector2d, 4>& corners_px, int cells_across,
                                                 double blur_guess_px, const CornerRefineOptions& opt,
                                                 std::string* why = nullptr);

}  // namespace sta::tag_board::detail
