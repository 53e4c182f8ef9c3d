#include "algorithms/tag_board/corner_refine.hpp"

#include "algorithms/common/blurred_edge_fit.hpp"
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
  [[nodiscard]] Eigen::Vector2d linear_undistort(const Eigen::Vector2d& x) const { return u0_ + Jinv_ * (x - x0_); }
  [[nodiscard]] Eigen::Vector2d undistort(const Eigen::Vector2d& x) const {
    Eigen::Vector2d u = linear_undistort(x);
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


// Pixels of the band |d| <= w, t in [a, b] about the line through p0 with direction e
// (undistorted px), read from the distorted image; at most max_pixels of them, evenly spread.
std::vector<BandPixel> band_pixels(const cv::Mat& radiance, const cv::Mat& invalid, const LocalUndistort& U,
                                   const Eigen::Vector2d& p0, const Eigen::Vector2d& e, const Eigen::Vector2d& n, double a,
                                   double b, double w, int max_pixels) {
  // The band's outline in distorted pixels (a convex quad to first order), scanned row by row.
  std::array<Eigen::Vector2d, 4> q = {U.distort(p0 + a * e - w * n), U.distort(p0 + b * e - w * n),
                                      U.distort(p0 + b * e + w * n), U.distort(p0 + a * e + w * n)};
  double ymin = q[0].y(), ymax = q[0].y();
  for (const auto& v : q) ymin = std::min(ymin, v.y()), ymax = std::max(ymax, v.y());
  const int y0 = std::max(0, static_cast<int>(std::floor(ymin)) - 2);
  const int y1 = std::min(radiance.rows - 1, static_cast<int>(std::ceil(ymax)) + 2);
  // Membership first on the tag's linear map (good to a fraction of a pixel here; a margin
  // absorbs it), the exact undistortion only for the pixels kept.
  struct Candidate {
    int x, y;
    float v;
  };
  std::vector<Candidate> cand;
  const double pad = 1.0;
  for (int y = y0; y <= y1; ++y) {
    double xmin = 1e300, xmax = -1e300;
    for (int k = 0; k < 4; ++k) {
      const Eigen::Vector2d& s = q[static_cast<size_t>(k)];
      const Eigen::Vector2d& r = q[static_cast<size_t>((k + 1) % 4)];
      if (y < std::min(s.y(), r.y()) - 2 || y > std::max(s.y(), r.y()) + 2) continue;
      const double dy = r.y() - s.y();
      if (std::abs(dy) < 1e-9) {
        xmin = std::min({xmin, s.x(), r.x()});
        xmax = std::max({xmax, s.x(), r.x()});
        continue;
      }
      const double x = s.x() + std::clamp((y - s.y()) / dy, 0.0, 1.0) * (r.x() - s.x());
      xmin = std::min(xmin, x);
      xmax = std::max(xmax, x);
    }
    if (xmin > xmax) continue;
    const int x0 = std::max(0, static_cast<int>(std::floor(xmin)) - 2);
    const int x1 = std::min(radiance.cols - 1, static_cast<int>(std::ceil(xmax)) + 2);
    const float* row = radiance.ptr<float>(y);
    const unsigned char* bad = invalid.empty() ? nullptr : invalid.ptr<unsigned char>(y);
    for (int x = x0; x <= x1; ++x) {
      if (bad && bad[x]) continue;
      if (!std::isfinite(row[x])) continue;
      const Eigen::Vector2d r = U.linear_undistort(Eigen::Vector2d(x, y)) - p0;
      const double d = n.dot(r), t = e.dot(r);
      if (std::abs(d) > w + pad || t < a - pad || t > b + pad) continue;
      cand.push_back({x, y, row[x]});
    }
  }
  // An even subset: a fixed irrational stride through the scan order, so that the subset does
  // not alias with the edge's slope across rows.
  std::vector<size_t> pick;
  const size_t M = cand.size();
  const size_t want = std::min(M, static_cast<size_t>(std::max(1, max_pixels)) * 11 / 10);
  if (want == M) {
    for (size_t i = 0; i < M; ++i) pick.push_back(i);
  } else {
    const double step = static_cast<double>(M) / static_cast<double>(want);
    for (size_t i = 0; i < want; ++i) pick.push_back(std::min(M - 1, static_cast<size_t>((static_cast<double>(i) + 0.5) * step)));
  }
  const double mid = (a + b) / 2, half = (b - a) / 2;
  std::vector<BandPixel> out;
  out.reserve(pick.size());
  for (const size_t i : pick) {
    const Eigen::Vector2d u = U.undistort(Eigen::Vector2d(cand[i].x, cand[i].y));
    const Eigen::Vector2d r = u - p0;
    const double d = n.dot(r), t = e.dot(r);
    if (std::abs(d) > w || t < a || t > b) continue;
    out.push_back({u, (t - mid) / half, cand[i].v});
    if (static_cast<int>(out.size()) >= max_pixels) break;
  }
  return out;
}

// The blurred-step line fit of one edge (see the header). m0: a point on the initial line,
// n0 its outward normal.
std::optional<EdgeLineFit> fit_edge(const std::vector<BandPixel>& px, const Eigen::Vector2d& m0, const Eigen::Vector2d& n0, double w,
                                    double blur_guess, const CornerRefineOptions& opt, std::string* why) {
  auto fail = [&](const std::string& s) -> std::optional<EdgeLineFit> {
    if (why) *why = s;
    return std::nullopt;
  };
  if (static_cast<int>(px.size()) < 40) return fail("too few valid pixels along an edge");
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
  Eigen::VectorXd res(N), wts = Eigen::VectorXd::Ones(N), zv(N), Phiv(N), phiv(N);
  Eigen::Matrix<double, Eigen::Dynamic, 7> J(N, 7);
  double sigma = 0;
  auto evaluate = [&](const Eigen::Matrix<double, 7, 1>& p, bool jac) {
    const double phi = phi0 + p(0), s = std::exp(p(6));
    const Eigen::Vector2d n(std::cos(phi), std::sin(phi)), e(-std::sin(phi), std::cos(phi));
    for (int i = 0; i < N; ++i) zv(i) = (n.dot(px[static_cast<size_t>(i)].u - m0) - p(1)) / s;
    ::sta::detail::normal_cdf_pdf(zv.data(), N, Phiv.data(), phiv.data());
    for (int i = 0; i < N; ++i) {
      const BandPixel& q = px[static_cast<size_t>(i)];
      const Eigen::Vector2d r = q.u - m0;
      const double z = zv(i), Phi = Phiv(i);
      const double B = p(4) + p(5) * q.t;
      res(i) = p(2) + p(3) * q.t + B * Phi - q.value;
      if (!jac) continue;
      const double g = B * phiv(i) / s;  // dI/dd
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
  // Scaled to unit diagonal first: the angle's column is ~100x the levels' (its lever is the
  // edge's half-length), which a plain pivot threshold mistakes for rank loss.
  const Eigen::Matrix<double, 7, 1> dg = H.diagonal();
  if (!(dg.minCoeff() > 0)) return fail("an edge fit is degenerate");
  const Eigen::Matrix<double, 7, 1> sc = dg.cwiseSqrt().cwiseInverse();
  Eigen::FullPivLU<Eigen::Matrix<double, 7, 7>> lu(sc.asDiagonal() * H * sc.asDiagonal());
  if (!lu.isInvertible()) return fail("an edge fit is degenerate");
  const Eigen::Matrix<double, 7, 7> C = sigma * sigma * (sc.asDiagonal() * lu.inverse() * sc.asDiagonal());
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
    const auto px = band_pixels(radiance, invalid, U, a, e, n, margin, L - margin, w, opt.max_pixels_per_edge);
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
