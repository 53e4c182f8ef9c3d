#include "algorithms/common/edge_circle.hpp"

#include "algorithms/common/blurred_edge_fit.hpp"
#include "algorithms/common/median.hpp"
#include "algorithms/geometry/camera_projection.hpp"

#include <algorithm>
#include <cmath>
#include <numbers>

namespace sta {

namespace {

// A CV_32F image's pixels and the bounds of its bilinear samples, read once per fit: the ray
// casting asks for every sample of every ray, and cv::Mat's accessors were half its time.
struct FloatView {
  const unsigned char* data;
  size_t step;               // bytes per row
  double x_end, y_end;       // cols - 1, rows - 1: a sample needs its right and lower neighbours
  explicit FloatView(const cv::Mat& m)
      : data(m.data), step(m.step[0]), x_end(m.cols - 1), y_end(m.rows - 1) {}
};

// sample_bilinear's arithmetic, inlined: false outside the image.
inline bool sample_at(const FloatView& im, double x, double y, float& v) {
  if (!(x >= 0.0 && y >= 0.0 && x < im.x_end && y < im.y_end)) return false;
  const int x0 = static_cast<int>(x), y0 = static_cast<int>(y);
  const float fx = static_cast<float>(x - x0), fy = static_cast<float>(y - y0);
  const float* r0 = reinterpret_cast<const float*>(im.data + static_cast<size_t>(y0) * im.step) + x0;
  const float* r1 = reinterpret_cast<const float*>(im.data + static_cast<size_t>(y0 + 1) * im.step) + x0;
  v = (1 - fy) * ((1 - fx) * r0[0] + fx * r0[1]) + fy * ((1 - fx) * r1[0] + fx * r1[1]);
  return true;
}

}  // namespace

std::optional<float> sample_bilinear(const cv::Mat& image, double x, double y) {
  float v = 0.0F;
  if (!sample_at(FloatView(image), x, y, v)) return std::nullopt;
  return v;
}

namespace {

// std::lround (halves away from zero) without the libm call, exact for |v| < 2^31: the
// truncation's remainder v - t is exact, so it decides the rounding as lround does. The ray
// sampling asks for every sample of every ray.
inline int round_half_away(double v) {
  const int t = static_cast<int>(v);
  const double r = v - t;
  return t + (r >= 0.5) - (r <= -0.5);
}

// The invalid mask's pixel nearest (x, y); outside the mask counts as invalid.
struct MaskView {
  const unsigned char* data;
  size_t step;
  int cols, rows;
  explicit MaskView(const cv::Mat& m) : data(m.data), step(m.step[0]), cols(m.cols), rows(m.rows) {}
  [[nodiscard]] bool invalid_at(double x, double y) const {
    const int xi = round_half_away(x), yi = round_half_away(y);
    if (xi < 0 || yi < 0 || xi >= cols || yi >= rows) return true;
    return data[static_cast<size_t>(yi) * step + static_cast<size_t>(xi)] != 0;
  }
};

// Ellipse fit with one round of residual-based outlier rejection (3 robust sigmas). Points
// closer than kMinRejectPx are never outliers: a noiseless edge must not lose its points.
constexpr double kMinRejectPx = 0.05;

std::optional<Ellipse2> robust_ellipse(std::vector<Eigen::Vector2d>& pts, int min_points) {
  if (static_cast<int>(pts.size()) < min_points) return std::nullopt;
  auto e = fit_ellipse(pts);
  if (!e) return std::nullopt;
  std::vector<double> d;
  for (const auto& p : pts) d.push_back(ellipse_distance(*e, p));
  const double sigma = 1.4826 * median(d);
  std::vector<Eigen::Vector2d> kept;
  for (size_t i = 0; i < pts.size(); ++i)
    if (d[i] <= std::max(3.0 * sigma, kMinRejectPx)) kept.push_back(pts[i]);
  if (kept.size() != pts.size() && static_cast<int>(kept.size()) >= min_points) {
    pts = std::move(kept);
    e = fit_ellipse(pts);
  }
  return e;
}

}  // namespace

namespace {

// The edge undistorted and fitted again: an exact conic under the pinhole model.
void attach_undistorted(EdgeCircle& e, const CameraModel& camera) {
  std::vector<Eigen::Vector2d> und;
  und.reserve(e.edge_points.size());
  for (const auto& p : e.edge_points) und.push_back(undistort_pixel(camera, p));
  e.undistorted = fit_ellipse(und);
}

}  // namespace

std::optional<EdgeCircle> refine_edge_circle(const cv::Mat& image, const cv::Mat& invalid, const Eigen::Vector2d& rough,
                                             const EdgeCircleOptions& opt, const CameraModel* camera) {
  CV_Assert(image.type() == CV_32F);
  Eigen::Vector2d c = rough;
  std::optional<EdgeCircle> out;
  const int n_samples = static_cast<int>((opt.r_max_px - opt.r_min_px) / opt.step_px) + 1;
  if (n_samples < 5) return std::nullopt;
  std::vector<float> prof(static_cast<size_t>(n_samples));
  // unusable[s + 1]: how many of samples 0 .. s are not measured (outside the image or
  // invalid), so that a window's count is one difference.
  std::vector<int> unusable(static_cast<size_t>(n_samples) + 1);
  const bool has_invalid = !invalid.empty();
  const FloatView im(image);
  const MaskView mask(has_invalid ? invalid : image);  // read only when has_invalid
  // The samples' distances along a ray, as the ray formula forms them.
  std::vector<double> radius(static_cast<size_t>(n_samples));
  for (int s = 0; s < n_samples; ++s) radius[static_cast<size_t>(s)] = opt.r_min_px + s * opt.step_px;
  for (int iter = 0; iter < opt.iterations; ++iter) {
    std::vector<Eigen::Vector2d> pts;
    std::vector<double> strength;
    const double cx = c.x(), cy = c.y();
    for (int k = 0; k < opt.rays; ++k) {
      const double a = 2.0 * std::numbers::pi * (k + 0.5) / opt.rays;
      const Eigen::Vector2d dir(std::cos(a), std::sin(a));
      const double dx = dir.x(), dy = dir.y();
      int bad = 0;
      for (int s = 0; s < n_samples; ++s) {
        // c + t * dir, component by component (as the Eigen expression computes it).
        const double t = radius[static_cast<size_t>(s)];
        const double px = cx + t * dx, py = cy + t * dy;
        float v = 0.0F;
        const bool inside = sample_at(im, px, py, v);
        bad += !(inside && !(has_invalid && mask.invalid_at(px, py)));
        unusable[static_cast<size_t>(s) + 1] = bad;
        prof[static_cast<size_t>(s)] = v;
      }
      // The derivative where its stencil and the parabola's neighbours are all measured: a
      // saturated core or a glint takes part of a ray, not the whole of it.
      auto deriv = [&](int s) {
        return opt.polarity * (prof[static_cast<size_t>(s + 1)] - prof[static_cast<size_t>(s - 1)]) / (2.0 * opt.step_px);
      };
      auto measured = [&](int s) {  // samples s - 2 .. s + 2
        return unusable[static_cast<size_t>(s) + 3] == unusable[static_cast<size_t>(s) - 2];
      };
      int best = -1;
      double best_d = 0.0;
      for (int s = 2; s + 2 < n_samples; ++s) {
        if (!measured(s)) continue;
        const double d = deriv(s);
        if (d > best_d) {
          best_d = d;
          best = s;
        }
      }
      if (best < 0) continue;
      const double dm = deriv(best - 1), d0 = deriv(best), dp = deriv(best + 1);
      // A true maximum, not the rim of the measured part (a clipped edge keeps rising into
      // the saturated core: that ray says nothing about where the edge is).
      if (!(dm < d0 && dp <= d0)) continue;
      const double den = dm - 2 * d0 + dp;
      const double off = den < 0 ? std::clamp(0.5 * (dm - dp) / den, -0.5, 0.5) : 0.0;
      pts.push_back(c + (opt.r_min_px + (best + off) * opt.step_px) * dir);
      strength.push_back(best_d);
    }
    if (static_cast<int>(pts.size()) < opt.min_edge_points) return std::nullopt;
    const double med = median(strength);
    std::vector<Eigen::Vector2d> strong;
    for (size_t i = 0; i < pts.size(); ++i)
      if (strength[i] >= opt.weak_edge_fraction * med) strong.push_back(pts[i]);
    const auto e = robust_ellipse(strong, opt.min_edge_points);
    if (!e) return std::nullopt;
    // A fit that wandered out of the search band found some other edge.
    if ((e->center - rough).norm() > opt.r_max_px || e->semi_minor < opt.r_min_px || e->semi_major > opt.r_max_px)
      return std::nullopt;
    out = EdgeCircle{*e, Eigen::Matrix2d::Identity() * (e->center_sigma * e->center_sigma), std::nullopt, strong, med};
    c = e->center;
  }
  if (!out) return std::nullopt;
  if (!opt.model_fit) {
    if (camera) attach_undistorted(*out, *camera);
    return out;
  }
  return refine_edge_circle_model(image, invalid, *out, opt, camera);
}

std::optional<EdgeCircle> refine_edge_circle_model(const cv::Mat& image, const cv::Mat& invalid, const EdgeCircle& ray_fit,
                                                   const EdgeCircleOptions& opt, const CameraModel* camera) {
  BlurredEdgeFitOptions mo;
  mo.polarity = opt.polarity;
  mo.band_inside_px = std::min(opt.model_band_max_px, opt.model_band_inside * ray_fit.ellipse.semi_minor);
  mo.band_outside_px = std::min(opt.model_band_max_px, opt.model_band_outside * ray_fit.ellipse.semi_minor);
  const auto m = fit_blurred_ellipse(image, invalid, ray_fit.ellipse, mo);
  if (!m) return std::nullopt;  // the pixels do not show a clean step of this polarity
  EdgeCircle out = ray_fit;
  out.ellipse = m->ellipse;
  out.ellipse.rms_residual = ray_fit.ellipse.rms_residual;  // the ray fit's geometric scatter: shape checks use it
  out.center_covariance = m->center_covariance;
  out.edge_points.clear();
  const double ca = std::cos(m->ellipse.angle_rad), sa = std::sin(m->ellipse.angle_rad);
  for (int k = 0; k < opt.rays; ++k) {
    const double a = 2.0 * std::numbers::pi * k / opt.rays;
    const Eigen::Vector2d q(m->ellipse.semi_major * std::cos(a), m->ellipse.semi_minor * std::sin(a));
    out.edge_points.push_back(m->ellipse.center + Eigen::Vector2d(ca * q.x() - sa * q.y(), sa * q.x() + ca * q.y()));
  }
  if (camera) attach_undistorted(out, *camera);
  return out;
}

GuidedCircle guided_edge_circle(const cv::Mat& radiance, const cv::Mat& invalid, const CameraModel& cam,
                                const GuidedCircleSearch& s) {
  GuidedCircle g;
  EdgeCircleOptions eo;
  eo.r_min_px = s.r_min_px;
  eo.r_max_px = s.r_max_px;
  eo.polarity = s.polarity;
  eo.rays = std::clamp(static_cast<int>(std::lround(2.0 * std::numbers::pi * s.rim_radius_px)), 24, 64);
  eo.model_band_max_px = 3.0 * s.blur_px + 2.0;
  const Eigen::Vector2d& q = s.predicted;
  const int half = static_cast<int>(std::ceil(s.crop_half_px));
  const cv::Rect roi = cv::Rect(static_cast<int>(std::lround(q.x())) - half, static_cast<int>(std::lround(q.y())) - half,
                                2 * half + 1, 2 * half + 1) & cv::Rect(0, 0, radiance.cols, radiance.rows);
  if (roi.width < 3 || roi.height < 3) return g;
  cv::Mat logi;
  cv::max(radiance(roi), 1e-6, logi);
  cv::log(logi, logi);
  const Eigen::Vector2d o(roi.x, roi.y);
  EdgeCircleOptions rays = eo;
  rays.model_fit = false;
  auto found = refine_edge_circle(logi, invalid.empty() ? invalid : invalid(roi), q - o, rays, nullptr);
  if (!found || (found->ellipse.center + o - q).norm() > s.max_offset_px) return g;
  found->ellipse.center += o;
  for (auto& e : found->edge_points) e += o;
  g.model_fit = refine_edge_circle_model(radiance, invalid, *found, eo, &cam);
  if (g.model_fit && !g.model_fit->undistorted) g.model_fit.reset();
  g.ray_fit = std::move(found);
  return g;
}

}  // namespace sta
