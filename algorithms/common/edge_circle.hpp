// Sub-pixel centre of a blob's circular boundary (bolt socket, bolt head, glove mark) from
// its edges: the gradient maximum along rays from a rough centre, then an ellipse fit.
// Thresholded-blob centroids are biased by blur, noise and partial shading; the edge of a
// blurred step sits at its gradient maximum on a linear-radiance image whatever the blur.
#pragma once

#include "algorithms/common/conic_fit.hpp"
#include "algorithms/model/icd_types.hpp"

#include <opencv2/core.hpp>

#include <optional>
#include <vector>

namespace sta {

struct EdgeCircleOptions {
  double r_min_px = 2.0;   // search band along each ray, from the current centre
  double r_max_px = 10.0;
  int polarity = +1;       // +1: dark inside, bright outside; -1: bright inside
  int rays = 48;
  double step_px = 0.25;
  int iterations = 2;      // re-cast the rays from the fitted centre
  int min_edge_points = 12;
  // A ray whose strongest edge is weaker than this fraction of the median ray's is shaded,
  // occluded or crosses another object: it is left out.
  double weak_edge_fraction = 0.5;
  // Then fit a blurred-step image model to the pixels of the band (blurred_edge_fit.hpp):
  // removes the ray method's pixel-locking bias and gives the centre's covariance. The band
  // reaches inside the edge by `model_band_inside` and outside by `model_band_outside` times
  // the fitted semi-minor axis.
  bool model_fit = true;
  double model_band_inside = 0.5;
  double model_band_outside = 0.5;
  // Pixels further from the edge than a few blur widths tell nothing about it (only the
  // shading): the caller caps the band there (pixels) to keep the fit cheap on big circles.
  double model_band_max_px = 1e9;
};

struct EdgeCircle {
  Ellipse2 ellipse;                      // in image (distorted) pixels
  Eigen::Matrix2d center_covariance = Eigen::Matrix2d::Zero();  // of ellipse.center
  std::optional<Ellipse2> undistorted;   // fitted on the undistorted edge points (undistorted pixels)
  std::vector<Eigen::Vector2d> edge_points;
  double edge_strength = 0.0;            // median gradient maximum (image units per pixel)
};

// `image` is CV_32F (linear radiance). `invalid` (CV_8U, non-zero = unusable) may be empty.
// With `camera`, the edge (points on the final ellipse) is also undistorted and fitted again
// (an exact conic under the pinhole model).
std::optional<EdgeCircle> refine_edge_circle(const cv::Mat& image, const cv::Mat& invalid, const Eigen::Vector2d& rough,
                                             const EdgeCircleOptions& opt, const CameraModel* camera);

// The blurred-step model fit alone (opt.model_* options), started from a ray fit made
// elsewhere, e.g. on another rendering of the same pixels. nullopt when the pixels do not
// show a clean step.
std::optional<EdgeCircle> refine_edge_circle_model(const cv::Mat& image, const cv::Mat& invalid, const EdgeCircle& ray_fit,
                                                   const EdgeCircleOptions& opt, const CameraModel* camera);

// A circle of known size looked for where a pose predicts it (a feature the detector missed,
// e.g. under a cast shadow's edge): the ray fit on the log radiance of a local crop (where a
// rim's step is the same on both sides of a shadow edge; in linear radiance the shaded part's
// edges are many times weaker and the ray fit drops them), then the blurred-step fit on the
// radiance itself. `ray_fit` is nullopt when no rim lies within max_offset_px of `predicted`;
// `model_fit` is nullopt when the step fit cannot measure it (one light does not cover the
// whole rim): the circle is seen but its centre is not to be trusted for a pose.
struct GuidedCircleSearch {
  Eigen::Vector2d predicted = Eigen::Vector2d::Zero();  // distorted pixels
  double r_min_px = 0, r_max_px = 0;  // search band of the rim's radius
  double crop_half_px = 0;            // half size of the crop the ray fit runs on
  double max_offset_px = 0;           // farthest the found centre may lie from `predicted`
  double blur_px = 1.0;               // the optics' edge spread
  double rim_radius_px = 0;           // the expected radius (number of rays)
  int polarity = +1;
};
struct GuidedCircle {
  std::optional<EdgeCircle> ray_fit;
  std::optional<EdgeCircle> model_fit;
};
GuidedCircle guided_edge_circle(const cv::Mat& radiance, const cv::Mat& invalid, const CameraModel& cam,
                                const GuidedCircleSearch& s);

// Bilinear sample of a CV_32F image; nullopt outside the image.
std::optional<float> sample_bilinear(const cv::Mat& image, double x, double y);

namespace detail {
// The ray fit's sampling, for its test: at p_s = c + radius[s] * dir (per component),
// prof[s] = sample_bilinear(image, p_s) or 0 outside the image, and unusable[s + 1] the number
// of samples 0 .. s outside the image or on a non-zero `invalid` pixel (the nearest, halves
// away from zero; outside the mask counts as invalid); unusable[0] = 0.
void sample_ray(const cv::Mat& image, const cv::Mat& invalid, const Eigen::Vector2d& c, const Eigen::Vector2d& dir,
                const std::vector<double>& radius, std::vector<float>& prof, std::vector<int>& unusable);
}  // namespace detail

}  // namespace sta
