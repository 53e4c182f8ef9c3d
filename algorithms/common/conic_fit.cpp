#include "algorithms/common/conic_fit.hpp"

#include <Eigen/Dense>

#include <algorithm>
#include <cmath>
#include <random>

namespace sta {

std::optional<Circle2> circle_from_3_points(const Eigen::Vector2d& a, const Eigen::Vector2d& b,
                                            const Eigen::Vector2d& c) {
  const Eigen::Vector2d ab = b - a, ac = c - a;
  const double d = 2.0 * (ab.x() * ac.y() - ab.y() * ac.x());
  const double scale = ab.squaredNorm() * ac.squaredNorm();
  if (std::abs(d) * std::abs(d) < 1e-18 * scale || scale == 0.0) return std::nullopt;
  const double b2 = ab.squaredNorm(), c2 = ac.squaredNorm();
  const Eigen::Vector2d off((ac.y() * b2 - ab.y() * c2) / d, (ab.x() * c2 - ac.x() * b2) / d);
  return Circle2{a + off, off.norm()};
}

std::optional<Circle2> fit_circle(std::span<const Eigen::Vector2d> pts) {
  const auto n = static_cast<Eigen::Index>(pts.size());
  if (n < 3) return std::nullopt;
  // Kasa: x^2 + y^2 + D x + E y + F = 0, solved around the centroid for conditioning.
  Eigen::Vector2d mean = Eigen::Vector2d::Zero();
  for (const auto& p : pts) mean += p;
  mean /= static_cast<double>(n);
  Eigen::MatrixXd A(n, 3);
  Eigen::VectorXd rhs(n);
  for (Eigen::Index i = 0; i < n; ++i) {
    const Eigen::Vector2d q = pts[static_cast<size_t>(i)] - mean;
    A.row(i) << q.x(), q.y(), 1.0;
    rhs(i) = -q.squaredNorm();
  }
  const Eigen::Vector3d s = A.colPivHouseholderQr().solve(rhs);
  if (!s.allFinite()) return std::nullopt;
  Circle2 c;
  c.center = mean + Eigen::Vector2d(-s(0) / 2, -s(1) / 2);
  const double r2 = s(0) * s(0) / 4 + s(1) * s(1) / 4 - s(2);
  if (!(r2 > 0)) return std::nullopt;
  c.radius = std::sqrt(r2);
  // Gauss-Newton on geometric distances: Kasa is biased toward small radii on short arcs.
  for (int it = 0; it < 20; ++it) {
    Eigen::MatrixXd J(n, 3);
    Eigen::VectorXd r(n);
    for (Eigen::Index i = 0; i < n; ++i) {
      const Eigen::Vector2d d = pts[static_cast<size_t>(i)] - c.center;
      const double dn = std::max(d.norm(), 1e-12);
      r(i) = dn - c.radius;
      J.row(i) << -d.x() / dn, -d.y() / dn, -1.0;
    }
    const Eigen::Vector3d step = (J.transpose() * J).ldlt().solve(-J.transpose() * r);
    if (!step.allFinite()) break;
    c.center += step.head<2>();
    c.radius += step(2);
    if (step.norm() < 1e-12 * std::max(1.0, c.radius)) break;
  }
  if (!(c.radius > 0) || !c.center.allFinite()) return std::nullopt;
  return c;
}

std::optional<RansacCircleResult> ransac_circle(std::span<const Eigen::Vector2d> pts, const RansacCircleOptions& opt) {
  const int n = static_cast<int>(pts.size());
  if (n < 3) return std::nullopt;
  std::mt19937_64 rng(opt.seed);
  std::uniform_int_distribution<int> pick(0, n - 1);
  std::vector<int> best;
  double best_cost = 0.0;
  for (int it = 0; it < opt.max_iterations; ++it) {
    const int i = pick(rng), j = pick(rng), k = pick(rng);
    if (i == j || j == k || i == k) continue;
    const auto c = circle_from_3_points(pts[static_cast<size_t>(i)], pts[static_cast<size_t>(j)], pts[static_cast<size_t>(k)]);
    if (!c || c->radius < opt.min_radius || c->radius > opt.max_radius) continue;
    std::vector<int> in;
    double cost = 0.0;  // MSAC: truncated squared distances break ties between equal counts
    for (int q = 0; q < n; ++q) {
      const double d = std::abs((pts[static_cast<size_t>(q)] - c->center).norm() - c->radius);
      if (d < opt.inlier_threshold) {
        in.push_back(q);
        cost += d * d;
      } else {
        cost += opt.inlier_threshold * opt.inlier_threshold;
      }
    }
    if (best.empty() || cost < best_cost) {
      best = std::move(in);
      best_cost = cost;
    }
  }
  if (static_cast<int>(best.size()) < std::max(3, opt.min_inliers)) return std::nullopt;
  std::vector<Eigen::Vector2d> sel;
  for (int q : best) sel.push_back(pts[static_cast<size_t>(q)]);
  const auto refit = fit_circle(sel);
  if (!refit) return std::nullopt;
  RansacCircleResult out{*refit, {}};
  for (int q = 0; q < n; ++q)
    if (std::abs((pts[static_cast<size_t>(q)] - refit->center).norm() - refit->radius) < opt.inlier_threshold)
      out.inliers.push_back(q);
  return out;
}

namespace {

// Conic coefficients (a b c d e f) of a x^2 + b xy + c y^2 + d x + e y + f = 0 from an Ellipse2.
Eigen::Matrix<double, 6, 1> conic_of(const Ellipse2& e) {
  const double ca = std::cos(e.angle_rad), sa = std::sin(e.angle_rad);
  const double A2 = e.semi_major * e.semi_major, B2 = e.semi_minor * e.semi_minor;
  const double a = ca * ca / A2 + sa * sa / B2;
  const double b = 2 * ca * sa * (1 / A2 - 1 / B2);
  const double c = sa * sa / A2 + ca * ca / B2;
  const double x0 = e.center.x(), y0 = e.center.y();
  Eigen::Matrix<double, 6, 1> k;
  k << a, b, c, -2 * a * x0 - b * y0, -b * x0 - 2 * c * y0, a * x0 * x0 + b * x0 * y0 + c * y0 * y0 - 1.0;
  return k;
}

double sampson(const Eigen::Matrix<double, 6, 1>& k, const Eigen::Vector2d& p) {
  const double x = p.x(), y = p.y();
  const double f = k(0) * x * x + k(1) * x * y + k(2) * y * y + k(3) * x + k(4) * y + k(5);
  const double gx = 2 * k(0) * x + k(1) * y + k(3);
  const double gy = k(1) * x + 2 * k(2) * y + k(4);
  const double g = std::sqrt(gx * gx + gy * gy);
  return g > 0 ? f / g : 0.0;
}

}  // namespace

double ellipse_distance(const Ellipse2& e, const Eigen::Vector2d& p) { return std::abs(sampson(conic_of(e), p)); }

std::optional<Ellipse2> fit_ellipse(std::span<const Eigen::Vector2d> pts) {
  const auto n = static_cast<Eigen::Index>(pts.size());
  if (n < 6) return std::nullopt;
  // Centre and scale the points: the design matrix is badly conditioned in pixel units.
  Eigen::Vector2d mean = Eigen::Vector2d::Zero();
  for (const auto& p : pts) mean += p;
  mean /= static_cast<double>(n);
  double scale = 0.0;
  for (const auto& p : pts) scale += (p - mean).norm();
  scale = scale / static_cast<double>(n);
  if (!(scale > 0)) return std::nullopt;
  Eigen::MatrixXd D1(n, 3), D2(n, 3);
  for (Eigen::Index i = 0; i < n; ++i) {
    const Eigen::Vector2d q = (pts[static_cast<size_t>(i)] - mean) / scale;
    D1.row(i) << q.x() * q.x(), q.x() * q.y(), q.y() * q.y();
    D2.row(i) << q.x(), q.y(), 1.0;
  }
  const Eigen::Matrix3d S1 = D1.transpose() * D1, S2 = D1.transpose() * D2, S3 = D2.transpose() * D2;
  const Eigen::FullPivLU<Eigen::Matrix3d> lu3(S3);
  if (!lu3.isInvertible()) return std::nullopt;
  const Eigen::Matrix3d T = -lu3.solve(S2.transpose());
  const Eigen::Matrix3d M0 = S1 + S2 * T;
  Eigen::Matrix3d M;  // C1^-1 * M0 with C1 = [[0,0,2],[0,-1,0],[2,0,0]]
  M.row(0) = M0.row(2) / 2.0;
  M.row(1) = -M0.row(1);
  M.row(2) = M0.row(0) / 2.0;
  Eigen::EigenSolver<Eigen::Matrix3d> es(M);
  if (es.info() != Eigen::Success) return std::nullopt;
  int best = -1;
  for (int k = 0; k < 3; ++k) {
    const Eigen::Vector3d v = es.eigenvectors().col(k).real();
    if (4 * v(0) * v(2) - v(1) * v(1) > 0) best = k;
  }
  if (best < 0) return std::nullopt;
  const Eigen::Vector3d a1 = es.eigenvectors().col(best).real();
  const Eigen::Vector3d a2 = T * a1;
  // Conic in scaled coordinates -> ellipse parameters.
  const double A = a1(0), B = a1(1), C = a1(2), Dd = a2(0), E = a2(1), F = a2(2);
  const double den = B * B - 4 * A * C;
  if (!(den < 0)) return std::nullopt;
  const double xc = (2 * C * Dd - B * E) / den, yc = (2 * A * E - B * Dd) / den;
  // Value of the conic at the centre fixes the axis lengths.
  const double fc = A * xc * xc + B * xc * yc + C * yc * yc + Dd * xc + E * yc + F;
  Eigen::Matrix2d Q;
  Q << A, B / 2, B / 2, C;
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d> qs(Q);
  const Eigen::Vector2d lam = qs.eigenvalues();
  if (!(-fc / lam(0) > 0) || !(-fc / lam(1) > 0)) return std::nullopt;
  const double ax0 = std::sqrt(-fc / lam(0)), ax1 = std::sqrt(-fc / lam(1));  // lam(0) <= lam(1): ax0 major
  Ellipse2 e;
  e.center = mean + scale * Eigen::Vector2d(xc, yc);
  e.semi_major = scale * std::max(ax0, ax1);
  e.semi_minor = scale * std::min(ax0, ax1);
  const Eigen::Vector2d major_dir = ax0 >= ax1 ? qs.eigenvectors().col(0) : qs.eigenvectors().col(1);
  e.angle_rad = std::atan2(major_dir.y(), major_dir.x());
  if (!e.center.allFinite() || !(e.semi_minor > 0)) return std::nullopt;
  const auto k = conic_of(e);
  double ss = 0.0;
  for (const auto& p : pts) ss += sampson(k, p) * sampson(k, p);
  const double dof = static_cast<double>(std::max<Eigen::Index>(n - 5, 1));
  e.rms_residual = std::sqrt(ss / dof);
  e.center_sigma = e.rms_residual * std::sqrt(2.0 / static_cast<double>(n));
  return e;
}

}  // namespace sta
