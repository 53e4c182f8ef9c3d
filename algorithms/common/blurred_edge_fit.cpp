#include "algorithms/common/blurred_edge_fit.hpp"

#include <Eigen/Dense>

#include <algorithm>
#include <cmath>
#include <numbers>
#include <vector>

namespace sta {

namespace {

// Parameters: ellipse (cx, cy, q11, q12, q22), log blur, A (3), B (3).
constexpr int kP = 12;
using Vec = Eigen::Matrix<double, kP, 1>;
using Mat = Eigen::Matrix<double, kP, kP>;

struct Pixel {
  double x, y, value, nx, ny;  // nx, ny: position relative to the initial centre / radius
};

double huber_cost(double r, double k) {
  const double a = std::abs(r);
  return a <= k ? 0.5 * r * r : k * (a - 0.5 * k);
}

double robust_sigma(std::vector<double> absr) {
  if (absr.empty()) return 0.0;
  const auto mid = absr.begin() + static_cast<std::ptrdiff_t>(absr.size() / 2);
  std::nth_element(absr.begin(), mid, absr.end());
  return 1.4826 * *mid;
}

struct Model {
  double value;
  Vec jac;
};

// s = exp(p[5]), the blur sigma: the same for every pixel, so the caller takes it once.
// The signed distance d and its derivatives in (cx, cy, q11, q12, q22) by hand (automatic
// differentiation carried five-wide jets through every product of the chain):
//   q = (x - cx, y - cy), g = Q q, rho^2 = q.g, G = |g|, d = (rho - 1) rho / G,
//   d(rho^2) = (-2 gx, -2 gy, qx^2, 2 qx qy, qy^2), dg = (-q11, -q12, qx, qy, 0 | -q12, -q22, 0, qx, qy),
//   dd = ((2 rho - 1) d(rho) - d dG) / G with d(rho) = d(rho^2) / (2 rho), dG = (gx dgx + gy dgy) / G.
Model evaluate(const Vec& p, double s, const Pixel& px) {
  const double q11 = p[2], q12 = p[3], q22 = p[4];
  const double qx = px.x - p[0], qy = px.y - p[1];
  const double gx = q11 * qx + q12 * qy, gy = q12 * qx + q22 * qy;
  const double rho = std::sqrt(qx * gx + qy * gy);
  const double G = std::sqrt(gx * gx + gy * gy);
  const double d = (rho - 1.0) * rho / G;
  const double u = d / s;
  const double Phi = 0.5 * std::erfc(-u / std::numbers::sqrt2);
  const double phi = std::exp(-0.5 * u * u) / std::sqrt(2.0 * std::numbers::pi);
  const double A = p[6] + p[7] * px.nx + p[8] * px.ny, B = p[9] + p[10] * px.nx + p[11] * px.ny;
  Model m;
  m.value = A + B * Phi;
  const double dM_du = B * phi;
  const double drho2[5] = {-2.0 * gx, -2.0 * gy, qx * qx, 2.0 * qx * qy, qy * qy};
  const double dgx[5] = {-q11, -q12, qx, qy, 0.0}, dgy[5] = {-q12, -q22, 0.0, qx, qy};
  const double a = (2.0 * rho - 1.0) / (2.0 * rho), inv_G = 1.0 / G;
  for (int i = 0; i < 5; ++i) {
    const double dG = (gx * dgx[i] + gy * dgy[i]) * inv_G;
    const double dd = (a * drho2[i] - d * dG) * inv_G;
    m.jac[i] = dM_du * dd / s;
  }
  m.jac[5] = -dM_du * u;
  m.jac[6] = 1.0;
  m.jac[7] = px.nx;
  m.jac[8] = px.ny;
  m.jac[9] = Phi;
  m.jac[10] = Phi * px.nx;
  m.jac[11] = Phi * px.ny;
  return m;
}

}  // namespace

std::optional<BlurredEdgeFit> fit_blurred_ellipse(const cv::Mat& image, const cv::Mat& invalid, const Ellipse2& initial,
                                                  const BlurredEdgeFitOptions& opt) {
  CV_Assert(image.type() == CV_32F);
  if (!(initial.semi_major > 0 && initial.semi_minor > 0) || !(opt.band_inside_px > 0 && opt.band_outside_px > 0)) return std::nullopt;
  const double r0 = std::sqrt(initial.semi_major * initial.semi_minor);
  // Initial shape matrix: rho^2 = q^T Q q, Q = R diag(1/a^2, 1/b^2) R^T.
  const double ca = std::cos(initial.angle_rad), sa = std::sin(initial.angle_rad);
  const double ia = 1.0 / (initial.semi_major * initial.semi_major), ib = 1.0 / (initial.semi_minor * initial.semi_minor);
  Vec p = Vec::Zero();
  p[0] = initial.center.x();
  p[1] = initial.center.y();
  p[2] = ca * ca * ia + sa * sa * ib;
  p[3] = ca * sa * (ia - ib);
  p[4] = sa * sa * ia + ca * ca * ib;
  p[5] = 0.0;  // blur sigma 1 px to start

  // The band, chosen once with the initial ellipse so that the objective stays fixed.
  std::vector<Pixel> px;
  const double reach = initial.semi_major + opt.band_outside_px + 1.0;
  const int x0 = std::max(0, static_cast<int>(std::floor(initial.center.x() - reach)));
  const int x1 = std::min(image.cols - 1, static_cast<int>(std::ceil(initial.center.x() + reach)));
  const int y0 = std::max(0, static_cast<int>(std::floor(initial.center.y() - reach)));
  const int y1 = std::min(image.rows - 1, static_cast<int>(std::ceil(initial.center.y() + reach)));
  for (int y = y0; y <= y1; ++y) {
    const float* row = image.ptr<float>(y);
    const unsigned char* bad = invalid.empty() ? nullptr : invalid.ptr<unsigned char>(y);
    for (int x = x0; x <= x1; ++x) {
      if (bad && bad[x]) continue;
      const double qx = x - p[0], qy = y - p[1];
      const double gx = p[2] * qx + p[3] * qy, gy = p[3] * qx + p[4] * qy;
      const double rho = std::sqrt(qx * gx + qy * gy);
      const double d = (rho - 1.0) * rho / std::max(1e-12, std::hypot(gx, gy));
      if (d < -opt.band_inside_px || d > opt.band_outside_px || !std::isfinite(row[x])) continue;
      px.push_back({static_cast<double>(x), static_cast<double>(y), row[x], qx / r0, qy / r0});
    }
  }
  if (px.size() < 4 * kP) return std::nullopt;
  if (opt.max_pixels > 0 && px.size() > static_cast<size_t>(opt.max_pixels)) {
    // Every k-th pixel in scan order of the band: an even spread over it.
    const double stride = static_cast<double>(px.size()) / opt.max_pixels;
    std::vector<Pixel> subset;
    subset.reserve(static_cast<size_t>(opt.max_pixels));
    for (int i = 0; i < opt.max_pixels; ++i) subset.push_back(px[static_cast<size_t>(i * stride)]);
    px = std::move(subset);
  }

  // A and B by linear least squares for the initial edge.
  {
    Eigen::Matrix<double, 6, 6> N = Eigen::Matrix<double, 6, 6>::Zero();
    Eigen::Matrix<double, 6, 1> b = Eigen::Matrix<double, 6, 1>::Zero();
    const double blur = std::exp(p[5]);
    for (const auto& q : px) {
      const Model m = evaluate(p, blur, q);
      const Eigen::Matrix<double, 6, 1> j = m.jac.tail<6>();
      N += j * j.transpose();
      b += j * q.value;
    }
    p.tail<6>() = N.ldlt().solve(b);
    if (!p.allFinite()) return std::nullopt;
  }

  // One pass gives the residuals and the Jacobian rows: a trial point that is accepted
  // already holds the Jacobian of the next iteration.
  struct Eval {
    std::vector<double> r;
    Eigen::Matrix<double, Eigen::Dynamic, kP, Eigen::RowMajor> J;  // one row per pixel, contiguous
  };
  auto evaluate_all = [&](const Vec& params, Eval& e) {
    e.r.resize(px.size());
    e.J.resize(static_cast<Eigen::Index>(px.size()), kP);
    const double blur = std::exp(params[5]);
    for (size_t i = 0; i < px.size(); ++i) {
      const Model m = evaluate(params, blur, px[i]);
      e.r[i] = px[i].value - m.value;
      e.J.row(static_cast<Eigen::Index>(i)) = m.jac.transpose();
    }
  };
  auto scale_of = [&](const std::vector<double>& r) {
    std::vector<double> a(r.size());
    for (size_t i = 0; i < r.size(); ++i) a[i] = std::abs(r[i]);
    return std::max(robust_sigma(std::move(a)), 1e-12);
  };
  auto cost_of = [&](const std::vector<double>& r, double k) {
    double c = 0;
    for (const double v : r) c += huber_cost(v, k);
    return c;
  };
  // J^T W J and J^T W r as matrix products over all pixels (blocked, vectorised), not one
  // rank-one update per pixel.
  Eigen::Matrix<double, Eigen::Dynamic, kP, Eigen::RowMajor> WJ;
  Eigen::VectorXd r_vec;
  auto normal_matrix = [&](const Eval& e, double k, Mat& N, Vec* g) {
    const auto n = static_cast<Eigen::Index>(px.size());
    WJ.resize(n, kP);
    r_vec.resize(n);
    for (Eigen::Index i = 0; i < n; ++i) {
      const double r = e.r[static_cast<size_t>(i)];
      const double w = std::abs(r) <= k ? 1.0 : k / std::abs(r);
      WJ.row(i) = w * e.J.row(i);
      r_vec[i] = r;
    }
    N.noalias() = e.J.transpose() * WJ;
    if (g) g->noalias() = WJ.transpose() * r_vec;
  };

  BlurredEdgeFit out;
  Eval cur, trial_eval;
  evaluate_all(p, cur);
  double sigma = scale_of(cur.r);
  double lambda = 1e-3;
  Mat JtWJ = Mat::Zero();
  int it = 0;
  // Two rounds: the noise scale of the Huber weights is re-measured once the edge sits
  // where the pixels put it (the first scale includes the initial misplacement).
  for (int round = 0; round < 2; ++round) {
    const double k = opt.huber_k * sigma;
    double cost = cost_of(cur.r, k);
    for (int inner = 0; inner < opt.max_iterations; ++inner, ++it) {
      Vec JtWr;
      normal_matrix(cur, k, JtWJ, &JtWr);
      bool accepted = false;
      Vec step = Vec::Zero();
      for (int tries = 0; tries < 8 && !accepted; ++tries) {
        Mat A = JtWJ;
        A.diagonal() *= 1.0 + lambda;
        step = A.ldlt().solve(JtWr);
        if (!step.allFinite()) return std::nullopt;
        const Vec trial = p + step;
        evaluate_all(trial, trial_eval);
        const double ct = cost_of(trial_eval.r, k);
        if (ct <= cost) {
          p = trial;
          std::swap(cur, trial_eval);
          cost = ct;
          lambda = std::max(1e-7, lambda * 0.3);
          accepted = true;
        } else {
          lambda *= 10.0;
        }
      }
      if (!accepted || step.head<2>().norm() < 1e-3) break;  // a thousandth of a pixel
    }
    sigma = scale_of(cur.r);
  }

  // Validity: the step has the expected polarity, the shape is an ellipse near the start.
  const double contrast = p[9];
  const Eigen::Matrix2d Q = (Eigen::Matrix2d() << p[2], p[3], p[3], p[4]).finished();
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d> es(Q);
  if (opt.polarity * contrast <= 0 || es.eigenvalues()[0] <= 0) return std::nullopt;
  const Eigen::Vector2d c(p[0], p[1]);
  if ((c - initial.center).norm() > opt.band_inside_px) return std::nullopt;
  const double s = std::exp(p[5]);
  if (!(s > 0.05 && s < opt.band_inside_px + opt.band_outside_px)) return std::nullopt;

  // Covariance of all parameters with the final weights and noise scale; the centre block.
  normal_matrix(cur, opt.huber_k * sigma, JtWJ, nullptr);
  const Mat cov = JtWJ.ldlt().solve(Mat::Identity()) * (sigma * sigma);
  if (!cov.allFinite()) return std::nullopt;

  out.ellipse.center = c;
  // Smallest eigenvalue of Q belongs to the major axis.
  out.ellipse.semi_major = 1.0 / std::sqrt(es.eigenvalues()[0]);
  out.ellipse.semi_minor = 1.0 / std::sqrt(es.eigenvalues()[1]);
  const Eigen::Vector2d major = es.eigenvectors().col(0);
  out.ellipse.angle_rad = std::atan2(major.y(), major.x());
  out.center_covariance = cov.topLeftCorner<2, 2>();
  out.ellipse.center_sigma = std::sqrt(0.5 * out.center_covariance.trace());
  out.blur_sigma_px = s;
  out.noise_rms = sigma;
  out.contrast = contrast;
  out.pixels = static_cast<int>(px.size());
  out.iterations = it;
  return out;
}

}  // namespace sta
