#include "algorithms/common/edge_circle.hpp"

#include "algorithms/common/blurred_edge_fit.hpp"
#include "algorithms/common/cpu_dispatch.hpp"
#include "algorithms/common/median.hpp"
#include "algorithms/geometry/camera_projection.hpp"

#include <algorithm>
#include <cmath>
#include <numbers>

#if STA_SIMD_X86
#include <immintrin.h>
#endif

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

// One ray's samples at c + radius[s] * dir, s < n: prof[s] the bilinear sample (0 outside the
// image), unusable[s + 1] the running count of samples outside the image or, with a mask,
// invalid (unusable[0] stays 0).
template <bool kMask>
STA_SIMD_INLINE void cast_ray_body(const FloatView& im, const MaskView* mask, double cx, double cy, double dx, double dy,
                                   const double* radius, int s, int n, float* prof, int* unusable) {
  int bad = unusable[s];
  for (; s < n; ++s) {
    // c + t * dir, component by component (as the Eigen expression computes it).
    const double t = radius[s];
    const double px = cx + t * dx, py = cy + t * dy;
    float v = 0.0F;
    const bool inside = sample_at(im, px, py, v);
    bad += !(inside && !(kMask && mask->invalid_at(px, py)));
    unusable[s + 1] = bad;
    prof[s] = v;
  }
}

#if STA_SIMD_X86
// Without a mask, four samples at a time: the same double ray points, bounds and truncations,
// the same float interpolation (no FMA in this target), the four corners gathered. An image
// too large for 32-bit float offsets takes the scalar loop.
STA_TARGET_AVX2 void cast_ray_avx2(const FloatView& im, double cx, double cy, double dx, double dy, const double* radius,
                                   int n, float* prof, int* unusable) {
  const auto* base = reinterpret_cast<const float*>(im.data);
  const int row = static_cast<int>(im.step / sizeof(float));
  int s = 0;
  unusable[0] = 0;
  // (At least 2 x 2 pixels: a lane outside reads pixel (0, 0) and its right and lower neighbours.)
  if (im.x_end >= 1.0 && im.y_end >= 1.0 && (im.y_end + 1.0) * static_cast<double>(im.step) < 1073741824.0 &&
      im.step % sizeof(float) == 0) {
    const __m256d vcx = _mm256_set1_pd(cx), vcy = _mm256_set1_pd(cy), vdx = _mm256_set1_pd(dx), vdy = _mm256_set1_pd(dy);
    const __m256d zero = _mm256_setzero_pd(), xe = _mm256_set1_pd(im.x_end), ye = _mm256_set1_pd(im.y_end);
    const __m128 one = _mm_set1_ps(1.0F);
    const __m128i vrow = _mm_set1_epi32(row), vone = _mm_set1_epi32(1);
    const __m256i low_halves = _mm256_setr_epi32(0, 2, 4, 6, 0, 2, 4, 6);
    int bad = 0;
    for (; s + 4 <= n; s += 4) {
      const __m256d t = _mm256_loadu_pd(radius + s);
      const __m256d px = _mm256_add_pd(vcx, _mm256_mul_pd(t, vdx)), py = _mm256_add_pd(vcy, _mm256_mul_pd(t, vdy));
      const __m256d in = _mm256_and_pd(_mm256_and_pd(_mm256_cmp_pd(px, zero, _CMP_GE_OQ), _mm256_cmp_pd(py, zero, _CMP_GE_OQ)),
                                       _mm256_and_pd(_mm256_cmp_pd(px, xe, _CMP_LT_OQ), _mm256_cmp_pd(py, ye, _CMP_LT_OQ)));
      const int inside = _mm256_movemask_pd(in);
      // Lanes outside read pixel (0, 0) and are zeroed after.
      const __m256d sx = _mm256_and_pd(px, in), sy = _mm256_and_pd(py, in);
      const __m128i x0 = _mm256_cvttpd_epi32(sx), y0 = _mm256_cvttpd_epi32(sy);
      const __m128 fx = _mm256_cvtpd_ps(_mm256_sub_pd(sx, _mm256_cvtepi32_pd(x0)));
      const __m128 fy = _mm256_cvtpd_ps(_mm256_sub_pd(sy, _mm256_cvtepi32_pd(y0)));
      const __m128i i00 = _mm_add_epi32(_mm_mullo_epi32(y0, vrow), x0);
      const __m128i i10 = _mm_add_epi32(i00, vrow);
      const __m128 v00 = _mm_i32gather_ps(base, i00, 4), v01 = _mm_i32gather_ps(base, _mm_add_epi32(i00, vone), 4);
      const __m128 v10 = _mm_i32gather_ps(base, i10, 4), v11 = _mm_i32gather_ps(base, _mm_add_epi32(i10, vone), 4);
      const __m128 gx = _mm_sub_ps(one, fx), gy = _mm_sub_ps(one, fy);
      const __m128 top = _mm_add_ps(_mm_mul_ps(gx, v00), _mm_mul_ps(fx, v01));
      const __m128 bottom = _mm_add_ps(_mm_mul_ps(gx, v10), _mm_mul_ps(fx, v11));
      const __m128 v = _mm_add_ps(_mm_mul_ps(gy, top), _mm_mul_ps(fy, bottom));
      const __m128 in4 = _mm_castsi128_ps(_mm256_castsi256_si128(_mm256_permutevar8x32_epi32(_mm256_castpd_si256(in), low_halves)));
      _mm_storeu_ps(prof + s, _mm_and_ps(v, in4));  // 0 outside, as the scalar loop leaves it
      for (int l = 0; l < 4; ++l) {
        bad += !((inside >> l) & 1);
        unusable[s + l + 1] = bad;
      }
    }
  }
  cast_ray_body<false>(im, nullptr, cx, cy, dx, dy, radius, s, n, prof, unusable);
}
#endif

void cast_ray(const FloatView& im, const MaskView* mask, double cx, double cy, double dx, double dy, const double* radius,
              int n, float* prof, int* unusable) {
  unusable[0] = 0;
  if (mask) return cast_ray_body<true>(im, mask, cx, cy, dx, dy, radius, 0, n, prof, unusable);
#if STA_SIMD_X86
  if (simd::avx2_available()) return cast_ray_avx2(im, cx, cy, dx, dy, radius, n, prof, unusable);
#endif
  cast_ray_body<false>(im, nullptr, cx, cy, dx, dy, radius, 0, n, prof, unusable);
}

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

namespace detail {
void sample_ray(const cv::Mat& image, const cv::Mat& invalid, const Eigen::Vector2d& c, const Eigen::Vector2d& dir,
                const std::vector<double>& radius, std::vector<float>& prof, std::vector<int>& unusable) {
  CV_Assert(image.type() == CV_32F && (invalid.empty() || invalid.type() == CV_8U));
  const int n = static_cast<int>(radius.size());
  prof.assign(radius.size(), 0.0F);
  unusable.assign(radius.size() + 1, 0);
  const FloatView im(image);
  const MaskView mask(invalid.empty() ? image : invalid);
  cast_ray(im, invalid.empty() ? nullptr : &mask, c.x(), c.y(), dir.x(), dir.y(), radius.data(), n, prof.data(), unusable.data());
}
}  // namespace detail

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
  // The derivative's divisor 2 * step: when it is a power of two (0.5 for the default step),
  // x / h and x * (1 / h) are the same rounding of the same exact number, and the
  // multiplication saves a division per sample.
  const double h = 2.0 * opt.step_px, inv_h = 1.0 / h;
  int h_exp = 0;
  const bool h_pow2 = std::isfinite(h) && std::frexp(h, &h_exp) == 0.5 && std::isnormal(inv_h);
  for (int iter = 0; iter < opt.iterations; ++iter) {
    std::vector<Eigen::Vector2d> pts;
    std::vector<double> strength;
    const double cx = c.x(), cy = c.y();
    // The samples' nearest pixels lie in the box of c +- (the farthest radius + 1): when the
    // mask has none set there (most bolts), the rays need not look at it.
    bool check_mask = has_invalid;
    if (has_invalid) {
      const double reach = std::max(std::abs(radius.front()), std::abs(radius.back())) + 1.0;
      if (cx - reach >= 0 && cy - reach >= 0 && cx + reach <= invalid.cols - 1 && cy + reach <= invalid.rows - 1) {
        const int bx0 = static_cast<int>(std::floor(cx - reach)), by0 = static_cast<int>(std::floor(cy - reach));
        const int bx1 = static_cast<int>(std::ceil(cx + reach)), by1 = static_cast<int>(std::ceil(cy + reach));
        check_mask = cv::countNonZero(invalid(cv::Rect(bx0, by0, bx1 - bx0 + 1, by1 - by0 + 1))) > 0;
      }
    }
    for (int k = 0; k < opt.rays; ++k) {
      const double a = 2.0 * std::numbers::pi * (k + 0.5) / opt.rays;
      const Eigen::Vector2d dir(std::cos(a), std::sin(a));
      cast_ray(im, check_mask ? &mask : nullptr, cx, cy, dir.x(), dir.y(), radius.data(), n_samples, prof.data(),
               unusable.data());
      // The derivative where its stencil and the parabola's neighbours are all measured: a
      // saturated core or a glint takes part of a ray, not the whole of it.
      auto deriv = [&](int s) {
        const float diff = opt.polarity * (prof[static_cast<size_t>(s + 1)] - prof[static_cast<size_t>(s - 1)]);
        return h_pow2 ? diff * inv_h : diff / h;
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
