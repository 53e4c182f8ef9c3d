#include "algorithms/tag_board/corner_refine.hpp"

#include "algorithms/common/median.hpp"
#include "algorithms/geometry/camera_projection.hpp"

#include <Eigen/Dense>

#include <algorithm>
#include <cmath>
#include <vector>

namespace sta::tag_board::detail {

namespace {

// Distorted pixel <-> undistorted pixel about one tag. Exact inversion per band pixel would
// dominate the fit's time; the map is smooth, so two fixed-point steps from the local linear
// inverse at the tag centre converge to far below the edge noise (the step's contraction is
// the change of the Jacobian across the tag: a few 1e-3).
class LocalUndistort {
 public:
  LocalUndistort(const CameraModel& cam, const Eigen::Vector2d& center_px) : cam_(cam) {
    u0_ = undistort_pixel(cam, center_px);
    x0_ = distort(u0_);
    const double h = 1.0;
    Eigen::Matrix2d J;
    J.col(0) = (distort(u0_ + Eigen::Vector2d(h, 0)) - distort(u0_ - Eigen::Vector2d(h, 0))) / (2 * h);
    J.col(1) = (distort(u0_ + Eigen::Vector2d(0, h)) - distort(u0_ - Eigen::Vector2d(0, h))) / (2 * h);
    Jinv_ = J.inverse();
  }
  [[nodiscard]] Eigen::Vector2d distort(const Eigen::Vector2d& u) const {
    const Eigen::Vector2d n((u.x() - cam_.cx) / cam_.fx, (u.y() - cam_.cy) / cam_.fy);
    return normalized_to_pixel(cam_, distort_normalized(cam_, n));
  }
  [[nodiscard]] Eigen::Vector2d undistort(const Eigen::Vector2d& x) const {
    Eigen::Vector2d u = u0_ + Jinv_ * (x - x0_);
    for (int i = 0; i < 2; ++i) u += Jinv_ * (x - distort(u));
    return u;
  }

 private:
  const CameraModel& cam_;
  Eigen::Vector2d u0_, x0_;
  Eigen::Matrix2d Jinv_;
};

struct BandPixel {
  Eigen::Vector2d u;  // undistorted pixel
  double t;           // along the edge, -1..1 over the band
  double value;
};

inline double normal_cdf(double z) { return 0.5 * std::erfc(-z * M_SQRT1_2); }
inline double normal_pdf(double z) { return 0.3989422804014327 * std::exp(-0.5 * z * z); }

// Pixels of the band |d| <= w, t in [a, b] about the line through p0 with direction e
// (undistorted px), read from the distorted image.
std::vector<BandPixel> band_pixels(const cv::Mat& radiance, const cv::Mat& invalid, const LocalUndistort& U,
                                   const Eigen::Vector2d& p0, const Eigen::Vector2d& e, const Eigen::Vector2d& n, double a,
                                   double b, double w) {
  // The band's outline in distorted pixels (a convex quad to first order), scanned row by row.
  std::array<Eigen::Vector2d, 4> q = {U.distort(p0 + a * e - w * n), U.distort(p0 + b * e - w * n),
                                      U.distort(p0 + b * e + w * n), U.distort(p0 + a * e + w * n)};
  double ymin = q[0].y(), ymax = q[0].y();
  for (const auto& v : q) ymin = std::min(ymin, v.y()), ymax = std::max(ymax, v.y());
  const int y0 = std::max(0, static_cast<int>(std::floor(ymin)) - 2);
  const int y1 = std::min(radiance.rows - 1, static_cast<int>(std::ceil(ymax)) + 2);
  const double mid = (a + b) / 2, half = (b - a) / 2;
  std::vector<BandPixel> out;
  for (int y = y0; y <= y1; ++y) {
    double xmin = 1e300, xmax = -1e300;
    for (int k = 0; k < 4; ++k) {
      const Eigen::Vector2d& s = q[static_cast<size_t>(k)];
      const Eigen::Vector2d& r = q[static_cast<size_t>((k + 1) % 4)];
      const double lo = std::min(s.y(), r.y()) - 2, hi = std::max(s.y(), r.y()) + 2;
      if (y < lo || y > hi) continue;
      const double dy = r.y() - s.y();
      const double f = std::abs(dy) < 1e-9 ? 0.5 : std::clamp((y - s.y()) / dy, 0.0, 1.0);
      const double x = s.x() + f * (r.x() - s.x());
      xmin = std::min({xmin, x, std::abs(dy) < 1e-9 ? std::min(s.x(), r.x()) : x});
      xmax = std::max({xmax, x, std::abs(dy) < 1e-9 ? std::max(s.x(), r.x()) : x});
    }
    if (xmin > xmax) continue;
    const int x0 = std::max(0, static_cast<int>(std::floor(xmin)) - 2);
    const int x1 = std::min(radiance.cols - 1, static_cast<int>(std::ceil(xmax)) + 2);
    const float* row = radiance.ptr<float>(y);
    const unsigned char* bad = invalid.empty() ? nullptr : invalid.ptr<unsigned char>(y);
    for (int x = x0; x <= x1; ++x) {
      if (bad && bad[x]) continue;
      const double v = row[x];
      if (!std::isfinite(v)) continue;
      const Eigen::Vector2d u = U.undistort(Eigen::Vector2d(x, y));
      const Eigen::Vector2d r = u - p0;
      const double d = n.dot(r), t = e.dot(r);
      if (std::abs(d) > w || t < a || t > b) continue;
      out.push_back({u, (t - mid) / half, v});
    }
  }
  return out;
}

// The blurred-step line fit of one edge (see the header). m0: a point on the initial line,
// n0 its outward normal.
std::optional<EdgeLineFit> fit_edge(std::vector<BandPixel> px, const Eigen::Vector2d& m0, const Eigen::Vector2d& n0, double w,
                                    double blur_guess, const CornerRefineOptions& opt, std::string* why) {
  auto fail = [&](const std::string& s) -> std::optional<EdgeLineFit> {
    if (why) *why = s;
    return std::nullopt;
  };
  if (static_cast<int>(px.size()) < 40) return fail("too few valid pixels along an edge");
  if (static_cast<int>(px.size()) > opt.max_pixels_per_edge) {
    // An even subset (every k-th in scan order covers the band uniformly).
    const double step = static_cast<double>(px.size()) / opt.max_pixels_per_edge;
    std::vector<BandPixel> sub;
    for (int i = 0; i < opt.max_pixels_per_edge; ++i) sub.push_back(px[static_cast<size_t>(i * step)]);
    px.swap(sub);
  }
  // Initial levels from the two halves of the band.
  double in_sum = 0, out_sum = 0;
  int n_in = 0, n_out = 0;
  for (const auto& p : px) {
    const double d = n0.dot(p.u - m0);
    if (d < -w / 2) in_sum += p.value, ++n_in;
    if (d > w / 2) out_sum += p.value, ++n_out;
  }
  if (n_in < 5 || n_out < 5) return fail("the band misses one side of an edge");
  const double black = in_sum / n_in, white = out_sum / n_out;
  if (!(white > black)) return fail("an edge is not dark inside, bright outside");

  const Eigen::Vector2d e0(-n0.y(), n0.x());
  const double phi0 = std::atan2(n0.y(), n0.x());
  // x = (dphi, r, a0, a1, b0, b1, log s); d = n(phi) . (u - m0) - r.
  Eigen::Matrix<double, 7, 1> x;
  x << 0, 0, black, 0, white - black, 0, std::log(std::clamp(blur_guess, 0.4, w / 3));
  const int N = static_cast<int>(px.size());
  Eigen::VectorXd res(N), wts = Eigen::VectorXd::Ones(N);
  Eigen::Matrix<double, Eigen::Dynamic, 7> J(N, 7);
  double sigma = 0;
  auto evaluate = [&](const Eigen::Matrix<double, 7, 1>& p, bool jac) {
    const double phi = phi0 + p(0), s = std::exp(p(6));
    const Eigen::Vector2d n(std::cos(phi), std::sin(phi)), e(-std::sin(phi), std::cos(phi));
    for (int i = 0; i < N; ++i) {
      const BandPixel& q = px[static_cast<size_t>(i)];
      const Eigen::Vector2d r = q.u - m0;
      const double z = (n.dot(r) - p(1)) / s;
      const double Phi = normal_cdf(z);
      const double B = p(4) + p(5) * q.t;
      res(i) = p(2) + p(3) * q.t + B * Phi - q.value;
      if (!jac) continue;
      const double g = B * normal_pdf(z) / s;  // dI/dd
      J(i, 0) = g * e.dot(r);
      J(i, 1) = -g;
      J(i, 2) = 1;
      J(i, 3) = q.t;
      J(i, 4) = Phi;
      J(i, 5) = q.t * Phi;
      J(i, 6) = -g * s * z;
    }
  };
  auto robust_sigma = [&]() {
    std::vector<double> a(static_cast<size_t>(N));
    for (int i = 0; i < N; ++i) a[static_cast<size_t>(i)] = std::abs(res(i));
    return 1.4826 * median(a) + 1e-12;
  };
  double lambda = 1e-3;
  evaluate(x, true);
  sigma = robust_sigma();
  auto weighted_cost = [&](const Eigen::VectorXd& r) {
    double c = 0;
    for (int i = 0; i < N; ++i) {
      const double a = std::abs(r(i)) / sigma, k = opt.huber_k;
      c += a <= k ? a * a : 2 * k * a - k * k;
    }
    return c;
  };
  bool converged = false;
  for (int it = 0; it < opt.max_iterations; ++it) {
    for (int i = 0; i < N; ++i) {
      const double a = std::abs(res(i)) / sigma;
      wts(i) = a <= opt.huber_k ? 1.0 : opt.huber_k / a;
    }
    const Eigen::Matrix<double, 7, 7> H = J.transpose() * wts.asDiagonal() * J;
    const Eigen::Matrix<double, 7, 1> g = J.transpose() * (wts.array() * res.array()).matrix();
    const double c0 = weighted_cost(res);
    bool stepped = false;
    for (int tries = 0; tries < 8 && !stepped; ++tries) {
      Eigen::Matrix<double, 7, 7> Hd = H;
      Hd.diagonal() *= 1 + lambda;
      const Eigen::Matrix<double, 7, 1> dx = -Hd.ldlt().solve(g);
      Eigen::Matrix<double, 7, 1> xn = x + dx;
      xn(6) = std::clamp(xn(6), std::log(0.3), std::log(w / 2));
      Eigen::VectorXd saved = res;
      evaluate(xn, false);
      if (weighted_cost(res) <= c0) {
        const bool small = std::abs(dx(1)) < 1e-4 && std::abs(dx(0)) < 1e-6;  // 1e-4 px over the edge
        x = xn;
        lambda = std::max(1e-7, lambda / 4);
        stepped = true;
        converged = small;
      } else {
        res = saved;
        lambda *= 8;
      }
    }
    evaluate(x, true);
    sigma = robust_sigma();
    if (!stepped || converged) {
      converged = true;
      break;
    }
  }
  if (!converged) return fail("an edge fit did not converge");
  for (int i = 0; i < N; ++i) {
    const double a = std::abs(res(i)) / sigma;
    wts(i) = a <= opt.huber_k ? 1.0 : opt.huber_k / a;
  }
  const Eigen::Matrix<double, 7, 7> H = J.transpose() * wts.asDiagonal() * J;
  Eigen::FullPivLU<Eigen::Matrix<double, 7, 7>> lu(H);
  if (!lu.isInvertible()) return fail("an edge fit is degenerate");
  const Eigen::Matrix<double, 7, 7> C = sigma * sigma * lu.inverse();
  EdgeLineFit f;
  const double phi = phi0 + x(0);
  f.normal = Eigen::Vector2d(std::cos(phi), std::sin(phi));
  f.rho = f.normal.dot(m0) + x(1);
  // (phi, rho) = (phi0 + dphi, n(phi) . m0 + r): d rho / d dphi = e(phi) . m0.
  Eigen::Matrix2d A;
  A << 1, 0, Eigen::Vector2d(-std::sin(phi), std::cos(phi)).dot(m0), 1;
  f.covariance = A * C.topLeftCorner<2, 2>() * A.transpose();
  f.blur_sigma_px = std::exp(x(6));
  f.noise_rms = sigma;
  f.contrast = x(4);
  f.pixels = N;
  (void)e0;
  if (!(f.contrast > opt.min_contrast_snr * sigma)) return fail("an edge's step is lost in the noise");
  if (std::abs(x(1)) > w / 2) return fail("an edge fit wandered off the detected edge");
  return f;
}

Eigen::Vector2d intersect(double phi1, double rho1, double phi2, double rho2) {
  Eigen::Matrix2d M;
  M << std::cos(phi1), std::sin(phi1), std::cos(phi2), std::sin(phi2);
  return M.inverse() * Eigen::Vector2d(rho1, rho2);
}

}  // namespace

std::optional<RefinedCorners> refine_tag_corners(const cv::Mat& radiance, const cv::Mat& invalid, const CameraModel& cam,
                                                 const std::array<Eigen::Vector2d, 4>& corners_px, int cells_across,
                                                 double blur_guess_px, const CornerRefineOptions& opt, std::string* why) {
  if (radiance.empty() || radiance.type() != CV_32FC1) {
    if (why) *why = "no CV_32F radiance image";
    return std::nullopt;
  }
  Eigen::Vector2d c = Eigen::Vector2d::Zero();
  for (const auto& p : corners_px) c += p / 4;
  const LocalUndistort U(cam, c);
  std::array<Eigen::Vector2d, 4> u;
  Eigen::Vector2d uc = Eigen::Vector2d::Zero();
  for (size_t k = 0; k < 4; ++k) {
    u[k] = undistort_pixel(cam, corners_px[k]);
    uc += u[k] / 4;
  }
  RefinedCorners out;
  for (size_t k = 0; k < 4; ++k) {
    const Eigen::Vector2d& a = u[k];
    const Eigen::Vector2d& b = u[(k + 1) % 4];
    const double L = (b - a).norm();
    if (L < 4.0 * cells_across / 2) {
      if (why) *why = "the tag is too small for the edge fit";
      return std::nullopt;
    }
    const double cell = L / cells_across;
    const Eigen::Vector2d e = (b - a) / L;
    Eigen::Vector2d n(-e.y(), e.x());
    if (n.dot((a + b) / 2 - uc) < 0) n = -n;
    const double w = opt.band_cells * cell;
    const double margin = opt.end_margin_cells * cell;
    const auto px = band_pixels(radiance, invalid, U, a, e, n, margin, L - margin, w);
    const auto f = fit_edge(px, (a + b) / 2, n, w, blur_guess_px, opt, why);
    if (!f) return std::nullopt;
    out.edges[k] = *f;
  }
  // Corner k is where edge k-1 (from corner k-1) meets edge k.
  for (size_t k = 0; k < 4; ++k) {
    const EdgeLineFit& l1 = out.edges[(k + 3) % 4];
    const EdgeLineFit& l2 = out.edges[k];
    const double p1 = std::atan2(l1.normal.y(), l1.normal.x()), p2 = std::atan2(l2.normal.y(), l2.normal.x());
    if (std::abs(std::sin(p2 - p1)) < 0.2) {
      if (why) *why = "two adjacent edges are nearly parallel";
      return std::nullopt;
    }
    const Eigen::Vector2d x = intersect(p1, l1.rho, p2, l2.rho);
    // Covariance through the intersection's Jacobian in (phi1, rho1, phi2, rho2).
    Eigen::Matrix<double, 2, 4> Jx;
    const double h[4] = {1e-7, 1e-4, 1e-7, 1e-4};
    for (int i = 0; i < 4; ++i) {
      double v[4] = {p1, l1.rho, p2, l2.rho}, m[4] = {p1, l1.rho, p2, l2.rho};
      v[i] += h[i];
      m[i] -= h[i];
      Jx.col(i) = (intersect(v[0], v[1], v[2], v[3]) - intersect(m[0], m[1], m[2], m[3])) / (2 * h[i]);
    }
    Eigen::Matrix4d C = Eigen::Matrix4d::Zero();
    C.topLeftCorner<2, 2>() = l1.covariance;
    C.bottomRightCorner<2, 2>() = l2.covariance;
    out.corner_covariance[k] = Jx * C * Jx.transpose();
    out.corners_undist_px[k] = x;
    out.corners_px[k] = U.distort(x);
    if ((x - u[k]).norm() > 0.25 * (u[(k + 1) % 4] - u[k]).norm() / cells_across) {
      if (why) *why = "a refined corner moved more than a quarter cell from the detector's";
      return std::nullopt;
    }
  }
  return out;
}

}  // namespace sta::tag_board::detail
