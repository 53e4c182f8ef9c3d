// Least-squares circle and ellipse fits and a deterministic RANSAC circle fit. Pure.
#pragma once

#include <Eigen/Core>

#include <cstdint>
#include <optional>
#include <span>
#include <vector>

namespace sta {

struct Circle2 {
  Eigen::Vector2d center = Eigen::Vector2d::Zero();
  double radius = 0.0;
};

// Circle through three points; nullopt when they are (nearly) collinear.
std::optional<Circle2> circle_from_3_points(const Eigen::Vector2d& a, const Eigen::Vector2d& b,
                                            const Eigen::Vector2d& c);

// Geometric least-squares circle: algebraic (Kasa) start, then Gauss-Newton on the
// point-to-circle distances. nullopt with fewer than 3 points or a degenerate set.
std::optional<Circle2> fit_circle(std::span<const Eigen::Vector2d> pts);

struct RansacCircleOptions {
  double inlier_threshold = 1.0;  // |distance to the circle| for an inlier
  int max_iterations = 500;
  int min_inliers = 3;
  double min_radius = 0.0, max_radius = 1e300;  // hypotheses outside are skipped
  std::uint64_t seed = 1;  // same input + same seed = same answer
};

struct RansacCircleResult {
  Circle2 circle;
  std::vector<int> inliers;  // indices into the input
};

// RANSAC on minimal 3-point samples, refit on the inliers of the best hypothesis.
std::optional<RansacCircleResult> ransac_circle(std::span<const Eigen::Vector2d> pts, const RansacCircleOptions& opt);

// Ellipse as a conic: centre, semi-axes, orientation of the major axis.
struct Ellipse2 {
  Eigen::Vector2d center = Eigen::Vector2d::Zero();
  double semi_major = 0.0, semi_minor = 0.0;
  double angle_rad = 0.0;
  double rms_residual = 0.0;  // approximate geometric (Sampson) distance RMS of the fit points
  // Centre variance per axis implied by the residuals of N points spread around the
  // curve: rms^2 * 2 / N (the Cramer-Rao bound of a uniformly sampled circle's centre).
  double center_sigma = 0.0;
};

// Direct least-squares ellipse fit (Fitzgibbon, in the numerically stable form of Halir and
// Flusser). nullopt with fewer than 6 points or when the best conic is not an ellipse.
std::optional<Ellipse2> fit_ellipse(std::span<const Eigen::Vector2d> pts);

// Sampson distance of a point to the conic of `e` (first-order geometric distance).
double ellipse_distance(const Ellipse2& e, const Eigen::Vector2d& p);

}  // namespace sta
