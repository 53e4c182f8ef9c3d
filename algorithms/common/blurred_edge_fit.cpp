#include "algorithms/common/blurred_edge_fit.hpp"

#include "algorithms/common/cpu_dispatch.hpp"

#include <Eigen/Dense>

#include <algorithm>
#include <bit>
#include <cmath>
#include <cstdint>
#include <numbers>
#include <vector>

namespace sta {

namespace {

// Parameters: ellipse (cx, cy, q11, q12, q22), log blur, A (3), B (3).
constexpr int kP = 12;
// The least significance of the fitted step (contrast over its sigma), as sta contrast's 5.
constexpr double kMinContrastSigmas = 5.0;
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

// The normal CDF and density by plain arithmetic, so that the per-pixel loop vectorises (a
// call to erfc and exp per pixel was a third of the fit). exp: Cephes' exp (argument
// reduction by ln 2 in two parts, a (2, 3) Pade form, 2^n put into the exponent bits).
// erfc: Cephes' ndtr rationals (x T(x^2) / U(x^2) below 1, exp(-x^2) P(x) / Q(x) above,
// this exp(-x^2) being the density's own); every branch is a select. Both within a few
// 1e-15 of the library functions (tested).
// (A select on a double compare: without -ftrapping-math, set for this file, it becomes a blend.)
STA_SIMD_INLINE double select(bool c, double a, double b) { return c ? a : b; }

// exp(-z) for z >= 0 (0 beyond the normal range).
STA_SIMD_INLINE double exp_neg(double z) {
  const double x = std::max(-z, -708.0);
  constexpr double kShift = 6755399441055744.0;  // 1.5 * 2^52: adding it rounds to an integer
  const double t = x * 1.4426950408889634073599 + kShift;
  const double n = t - kShift;
  double r = x - n * 6.93145751953125E-1;
  r = r - n * 1.42860682030941723212E-6;
  const double rr = r * r;
  const double px = r * ((1.26177193074810590878E-4 * rr + 3.02994407707441961300E-2) * rr + 9.99999999999999999910E-1);
  const double qx = ((3.00198505138664455042E-6 * rr + 2.52448340349684104192E-3) * rr + 2.27265548208155028766E-1) * rr +
                    2.00000000000000000009E0;
  const double e = 1.0 + 2.0 * (px / (qx - px));
  // t's low mantissa bits hold n (two's complement): 2^n = (n + 1023) << 52.
  const double scale = std::bit_cast<double>((std::bit_cast<uint64_t>(t) + 1023u) << 52);
  return select(z <= 708.0, e * scale, 0.0);
}

// Phi(u) and phi(u) of the standard normal.
STA_SIMD_INLINE void normal_cdf_pdf(double u, double& Phi, double& phi) {
  const double a = std::abs(u) * (1.0 / std::numbers::sqrt2);  // erfc's argument, |u| / sqrt 2
  const double z = a * a;
  const double ex = exp_neg(z);
  phi = ex * (1.0 / std::sqrt(2.0 * std::numbers::pi));
  const double t = (((9.60497373987051638749E0 * z + 9.00260197203842689217E1) * z + 2.23200534594684319226E3) * z +
                    7.00332514112805075473E3) * z + 5.55923013010394962768E4;
  const double uu = ((((z + 3.35617141647503099647E1) * z + 5.21357949780152679795E2) * z + 4.59432382970980127987E3) * z +
                     2.26290000613890934246E4) * z + 4.92673942608635921086E4;
  const double p = (((((((2.46196981473530512524E-10 * a + 5.64189564831068821977E-1) * a + 7.46321056442269912687E0) * a +
                        4.86371970985681366614E1) * a + 1.96520832956077098242E2) * a + 5.26445194995477358631E2) * a +
                      9.34528527171957607540E2) * a + 1.02755188689515710272E3) * a + 5.57535335369399327526E2;
  const double q = (((((((a + 1.32281951154744992508E1) * a + 8.67072140885989742329E1) * a + 3.54937778887819891062E2) * a +
                        9.75708501743205489753E2) * a + 1.82390916687909736289E3) * a + 2.24633760818710981792E3) * a +
                      1.65666309194161350182E3) * a + 5.57535340817727675546E2;
  const double erfc_a = select(a < 1.0, 1.0 - a * t / uu, ex * p / q);
  Phi = select(u >= 0.0, 1.0 - 0.5 * erfc_a, 0.5 * erfc_a);
}

// The band's pixels, one array per quantity (nx, ny: position relative to the initial
// centre / radius).
struct Band {
  std::vector<double> x, y, value, nx, ny;
  [[nodiscard]] size_t size() const { return x.size(); }
};

// Model value and Jacobian of pixels [0, n): J column-major (n x kP), r = value - model.
// s = exp(p[5]), the blur sigma. The signed distance d and its derivatives in
// (cx, cy, q11, q12, q22) by hand:
//   q = (x - cx, y - cy), g = Q q, rho^2 = q.g, G = |g|, d = (rho - 1) rho / G,
//   d(rho^2) = (-2 gx, -2 gy, qx^2, 2 qx qy, qy^2), dg = (-q11, -q12, qx, qy, 0 | -q12, -q22, 0, qx, qy),
//   dd = ((2 rho - 1) d(rho) - d dG) / G with d(rho) = d(rho^2) / (2 rho), dG = (gx dgx + gy dgy) / G.
// The same body is compiled for the x86-64 baseline and for AVX2 (no FMA: the same bits).
STA_SIMD_INLINE void evaluate_body(const double* p, double s, const double* X, const double* Y, const double* V,
                                   const double* NX, const double* NY, int n, double* r, double* J) {
  const double cx = p[0], cy = p[1], q11 = p[2], q12 = p[3], q22 = p[4];
  const double a0 = p[6], a1 = p[7], a2 = p[8], b0 = p[9], b1 = p[10], b2 = p[11];
  double* j0 = J;
  double* j1 = J + n;
  double* j2 = J + 2 * n;
  double* j3 = J + 3 * n;
  double* j4 = J + 4 * n;
  double* j5 = J + 5 * n;
  double* j6 = J + 6 * n;
  double* j7 = J + 7 * n;
  double* j8 = J + 8 * n;
  double* j9 = J + 9 * n;
  double* j10 = J + 10 * n;
  double* j11 = J + 11 * n;
  // The inputs, r and the twelve columns are distinct arrays: too many pairs for GCC to
  // check at run time, so it is told.
#pragma GCC ivdep
  for (int i = 0; i < n; ++i) {
    const double qx = X[i] - cx, qy = Y[i] - cy;
    const double gx = q11 * qx + q12 * qy, gy = q12 * qx + q22 * qy;
    const double rho = std::sqrt(qx * gx + qy * gy);
    const double G = std::sqrt(gx * gx + gy * gy);
    const double d = (rho - 1.0) * rho / G;
    const double u = d / s;
    double Phi, phi;
    normal_cdf_pdf(u, Phi, phi);
    const double nx = NX[i], ny = NY[i];
    const double A = a0 + a1 * nx + a2 * ny, B = b0 + b1 * nx + b2 * ny;
    r[i] = V[i] - (A + B * Phi);
    const double dM_du = B * phi;
    const double a = (2.0 * rho - 1.0) / (2.0 * rho), inv_G = 1.0 / G;
    const double k = dM_du / s;
    j0[i] = k * ((a * (-2.0 * gx) - d * ((gx * -q11 + gy * -q12) * inv_G)) * inv_G);
    j1[i] = k * ((a * (-2.0 * gy) - d * ((gx * -q12 + gy * -q22) * inv_G)) * inv_G);
    j2[i] = k * ((a * (qx * qx) - d * ((gx * qx) * inv_G)) * inv_G);
    j3[i] = k * ((a * (2.0 * qx * qy) - d * ((gx * qy + gy * qx) * inv_G)) * inv_G);
    j4[i] = k * ((a * (qy * qy) - d * ((gy * qy) * inv_G)) * inv_G);
    j5[i] = -dM_du * u;
    j6[i] = 1.0;
    j7[i] = nx;
    j8[i] = ny;
    j9[i] = Phi;
    j10[i] = Phi * nx;
    j11[i] = Phi * ny;
  }
}
void evaluate_sse2(const double* p, double s, const double* X, const double* Y, const double* V, const double* NX,
                   const double* NY, int n, double* r, double* J) {
  evaluate_body(p, s, X, Y, V, NX, NY, n, r, J);
}
STA_TARGET_AVX2 void evaluate_avx2(const double* p, double s, const double* X, const double* Y, const double* V,
                                   const double* NX, const double* NY, int n, double* r, double* J) {
  evaluate_body(p, s, X, Y, V, NX, NY, n, r, J);
}

// N = J^T W J (upper triangle, mirrored) and g = J^T W r for column-major J (n x kP), with
// WJ (n x kP) as work space. Each entry is a sum over i of WJ[c][i] * X[i] (X a column of J,
// or r) in four interleaved partial sums, lane l taking the i = l mod 4, added pairwise at
// the end: a fixed order, the same bits on every ISA. The entries are made in tiles of two
// rows c by up to four columns, so that one pass over the pixels loads each column once for
// eight products (one dot product at a time loaded two numbers for each product; that was
// a fifth of the localization's instructions). Four doubles in a GCC vector are the four
// partial sums: the baseline build splits them into two SSE2 halves, AVX2 takes one register.
// (Loaded by memcpy in place: a function returning V4 would change the baseline ABI, -Wpsabi.)
using V4 = double __attribute__((vector_size(32)));

// Rows c, c + 1 (a0, a1) against columns b[0 .. ND): out[row * 4 + j].
template <int ND>
STA_SIMD_INLINE void normal_tile(const double* a0, const double* a1, const double* const* b, int n, double* out) {
  V4 s0[ND], s1[ND];
  for (int j = 0; j < ND; ++j) s0[j] = s1[j] = V4{0.0, 0.0, 0.0, 0.0};
  int i = 0;
  for (; i + 4 <= n; i += 4) {
    V4 x0, x1;
    __builtin_memcpy(&x0, a0 + i, sizeof x0);
    __builtin_memcpy(&x1, a1 + i, sizeof x1);
    for (int j = 0; j < ND; ++j) {
      V4 y;
      __builtin_memcpy(&y, b[j] + i, sizeof y);
      s0[j] += x0 * y;
      s1[j] += x1 * y;
    }
  }
  for (int l = 0; i < n; ++i, ++l)
    for (int j = 0; j < ND; ++j) {
      s0[j][l] += a0[i] * b[j][i];
      s1[j][l] += a1[i] * b[j][i];
    }
  for (int j = 0; j < ND; ++j) {
    out[j] = (s0[j][0] + s0[j][1]) + (s0[j][2] + s0[j][3]);
    out[4 + j] = (s1[j][0] + s1[j][1]) + (s1[j][2] + s1[j][3]);
  }
}

STA_SIMD_INLINE void normal_body(const double* J, const double* w, const double* r, int n, double* WJ, double* N,
                                 double* g) {
  for (int c = 0; c < kP; ++c)
    for (int i = 0; i < n; ++i) WJ[c * n + i] = w[i] * J[c * n + i];
  const double* col[kP + 1];
  for (int d = 0; d < kP; ++d) col[d] = J + d * n;
  col[kP] = r;  // g's column
  const int d_end = g ? kP + 1 : kP;
  static_assert(kP % 2 == 0);
  for (int c = 0; c < kP; c += 2) {
    for (int d0 = c; d0 < d_end; d0 += 4) {
      const int nd = std::min(4, d_end - d0);
      double out[8];
      const double* a0 = WJ + c * n;
      switch (nd) {
        case 4: normal_tile<4>(a0, a0 + n, col + d0, n, out); break;
        case 3: normal_tile<3>(a0, a0 + n, col + d0, n, out); break;
        case 2: normal_tile<2>(a0, a0 + n, col + d0, n, out); break;
        default: normal_tile<1>(a0, a0 + n, col + d0, n, out); break;
      }
      for (int j = 0; j < nd; ++j) {
        const int d = d0 + j;
        for (int row = 0; row < 2; ++row) {
          const int cc = c + row;
          if (d < cc) continue;  // (c + 1, c): the lower triangle, mirrored from (c, c + 1)
          const double v = out[row * 4 + j];
          if (d == kP) g[cc] = v;
          else N[cc * kP + d] = N[d * kP + cc] = v;
        }
      }
    }
  }
}
void normal_sse2(const double* J, const double* w, const double* r, int n, double* WJ, double* N, double* g) {
  normal_body(J, w, r, n, WJ, N, g);
}
STA_TARGET_AVX2 void normal_avx2(const double* J, const double* w, const double* r, int n, double* WJ, double* N, double* g) {
  normal_body(J, w, r, n, WJ, N, g);
}

}  // namespace

namespace detail {
void normal_cdf_pdf(const double* u, int n, double* Phi, double* phi) {
  for (int i = 0; i < n; ++i) sta::normal_cdf_pdf(u[i], Phi[i], phi[i]);
}
void weighted_normal_equations(const double* J, const double* w, const double* r, int n, double* N, double* g) {
  std::vector<double> WJ(static_cast<size_t>(n) * kP);
  (simd::avx2_available() ? normal_avx2 : normal_sse2)(J, w, r, n, WJ.data(), N, g);
}
}  // namespace detail

namespace {

// Initial parameters: the ellipse's centre and shape matrix (rho^2 = q^T Q q, Q = R diag(1/a^2,
// 1/b^2) R^T), blur sigma 1 px; A and B zero.
Vec initial_parameters(const Ellipse2& initial) {
  const double ca = std::cos(initial.angle_rad), sa = std::sin(initial.angle_rad);
  const double ia = 1.0 / (initial.semi_major * initial.semi_major), ib = 1.0 / (initial.semi_minor * initial.semi_minor);
  Vec p = Vec::Zero();
  p[0] = initial.center.x();
  p[1] = initial.center.y();
  p[2] = ca * ca * ia + sa * sa * ib;
  p[3] = ca * sa * (ia - ib);
  p[4] = sa * sa * ia + ca * ca * ib;
  p[5] = 0.0;
  return p;
}

}  // namespace

namespace detail {

std::vector<cv::Point> blurred_edge_band(const cv::Mat& image, const cv::Mat& invalid, const Ellipse2& initial,
                                         const BlurredEdgeFitOptions& opt) {
  CV_Assert(image.type() == CV_32F);
  std::vector<cv::Point> band;
  const Vec p = initial_parameters(initial);
  const double reach = initial.semi_major + opt.band_outside_px + 1.0;
  const int x0 = std::max(0, static_cast<int>(std::floor(initial.center.x() - reach)));
  const int x1 = std::min(image.cols - 1, static_cast<int>(std::ceil(initial.center.x() + reach)));
  const int y0 = std::max(0, static_cast<int>(std::floor(initial.center.y() - reach)));
  const int y1 = std::min(image.rows - 1, static_cast<int>(std::ceil(initial.center.y() + reach)));
  // The signed distance d = (rho - 1) rho / |Q q| lies between (rho - 1) / sqrt(l2) and
  // (rho - 1) / sqrt(l1), l1 <= l2 the eigenvalues of Q (|Q q|^2 / rho^2 = q'Q^2 q / q'Q q
  // lies in [l1, l2]). Where that range, widened by a millionth (far above the roundoff of
  // rho and |Q q|, about 1e-16 times the axis ratio squared), is wholly inside or wholly
  // outside the band, the pixel's membership is known without |Q q| (std::hypot was a tenth
  // of the fit); only pixels near the band's edges, and any near the centre, take the exact
  // test, so the band is the very same (tested against the exact test).
  const double tr = p[2] + p[4], disc = std::sqrt((p[2] - p[4]) * (p[2] - p[4]) + 4.0 * p[3] * p[3]);
  const double l1 = 0.5 * (tr - disc), l2 = 0.5 * (tr + disc);
  const bool bounded = l1 > 0 && std::isfinite(l2);
  const double d_lo = bounded ? (1.0 - 1e-6) / std::sqrt(l2) : 0.0, d_hi = bounded ? (1.0 + 1e-6) / std::sqrt(l1) : 0.0;
  for (int y = y0; y <= y1; ++y) {
    const float* row = image.ptr<float>(y);
    const unsigned char* bad = invalid.empty() ? nullptr : invalid.ptr<unsigned char>(y);
    for (int x = x0; x <= x1; ++x) {
      if (bad && bad[x]) continue;
      const double qx = x - p[0], qy = y - p[1];
      const double gx = p[2] * qx + p[3] * qy, gy = p[3] * qx + p[4] * qy;
      const double rho = std::sqrt(qx * gx + qy * gy);
      const double e = rho - 1.0;
      const double lim = e >= 0.0 ? opt.band_outside_px : opt.band_inside_px;  // d has the sign of e
      bool in;
      if (bounded && rho > 1e-3 && std::abs(e) * d_lo > lim) in = false;
      else if (bounded && rho > 1e-3 && std::abs(e) * d_hi < lim) in = true;
      else {
        const double d = e * rho / std::max(1e-12, std::hypot(gx, gy));
        in = !(d < -opt.band_inside_px || d > opt.band_outside_px);
      }
      if (in && std::isfinite(row[x])) band.emplace_back(x, y);
    }
  }
  return band;
}

}  // namespace detail

std::optional<BlurredEdgeFit> fit_blurred_ellipse(const cv::Mat& image, const cv::Mat& invalid, const Ellipse2& initial,
                                                  const BlurredEdgeFitOptions& opt) {
  CV_Assert(image.type() == CV_32F);
  if (!(initial.semi_major > 0 && initial.semi_minor > 0) || !(opt.band_inside_px > 0 && opt.band_outside_px > 0)) return std::nullopt;
  const double r0 = std::sqrt(initial.semi_major * initial.semi_minor);
  Vec p = initial_parameters(initial);

  // The band, chosen once with the initial ellipse so that the objective stays fixed.
  std::vector<Pixel> px;
  {
    const std::vector<cv::Point> band = detail::blurred_edge_band(image, invalid, initial, opt);
    px.reserve(band.size());
    for (const cv::Point& q : band) {
      const double qx = q.x - p[0], qy = q.y - p[1];
      px.push_back({static_cast<double>(q.x), static_cast<double>(q.y), image.ptr<float>(q.y)[q.x], qx / r0, qy / r0});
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

  Band band;
  for (auto* v : {&band.x, &band.y, &band.value, &band.nx, &band.ny}) v->reserve(px.size());
  for (const Pixel& q : px) {
    band.x.push_back(q.x);
    band.y.push_back(q.y);
    band.value.push_back(q.value);
    band.nx.push_back(q.nx);
    band.ny.push_back(q.ny);
  }
  const int n = static_cast<int>(band.size());
  const auto evaluate = simd::avx2_available() ? evaluate_avx2 : evaluate_sse2;
  const auto normal = simd::avx2_available() ? normal_avx2 : normal_sse2;

  // One pass gives the residuals and the Jacobian columns: a trial point that is accepted
  // already holds the Jacobian of the next iteration.
  struct Eval {
    std::vector<double> r;
    Eigen::Matrix<double, Eigen::Dynamic, kP> J;  // column-major: each parameter's column contiguous
  };
  auto evaluate_all = [&](const Vec& params, Eval& e) {
    e.r.resize(static_cast<size_t>(n));
    e.J.resize(n, kP);
    evaluate(params.data(), std::exp(params[5]), band.x.data(), band.y.data(), band.value.data(), band.nx.data(),
             band.ny.data(), n, e.r.data(), e.J.data());
  };

  // A and B by linear least squares for the initial edge.
  Eval cur, trial_eval;
  {
    evaluate_all(p, cur);
    Eigen::Matrix<double, 6, 6> N = Eigen::Matrix<double, 6, 6>::Zero();
    Eigen::Matrix<double, 6, 1> b = Eigen::Matrix<double, 6, 1>::Zero();
    for (int i = 0; i < n; ++i) {
      const Eigen::Matrix<double, 6, 1> j = cur.J.row(i).tail<6>().transpose();
      N += j * j.transpose();
      b += j * band.value[static_cast<size_t>(i)];
    }
    p.tail<6>() = N.ldlt().solve(b);
    if (!p.allFinite()) return std::nullopt;
  }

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
  // J^T W J and J^T W r: the upper triangle's dot products over the Jacobian's columns.
  std::vector<double> w(static_cast<size_t>(n)), WJ(static_cast<size_t>(n) * kP);
  auto normal_matrix = [&](const Eval& e, double k, Mat& N, Vec* g) {
    for (int i = 0; i < n; ++i) {
      const double r = e.r[static_cast<size_t>(i)];
      w[static_cast<size_t>(i)] = std::abs(r) <= k ? 1.0 : k / std::abs(r);
    }
    normal(e.J.data(), w.data(), e.r.data(), n, WJ.data(), N.data(), g ? g->data() : nullptr);
  };

  BlurredEdgeFit out;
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
  // The step itself must stand out of the noise: over a flat patch (a bolt painted over) the
  // fitted contrast is roundoff, and whether the polarity test caught it was chance (the sign
  // of a 1e-16 number). Measured: such patches 0.01 sigma, real sockets 60-130 sigma.
  if (std::abs(contrast) < kMinContrastSigmas * std::sqrt(cov(9, 9))) return std::nullopt;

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
