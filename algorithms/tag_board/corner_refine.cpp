#include "algorithms/tag_board/corner_refine.hpp"

#include "algorithms/common/blurred_edge_fit.hpp"
#include "algorithms/common/median.hpp"
#include "algorithms/geometry/camera_projection.hpp"

#include <Eigen/Dense>

#include <algorithm>
#include <cmath>
#include <limits>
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

// The robust refit cuts each edge into this many segments and keeps at least kMinSegments
// (half the edge) of them; a segment is foreign when its residual RMS exceeds kSegmentRmsRatio
// times what its brightness explains.
constexpr int kRobustSegments = 6;
constexpr int kMinSegments = 3;
constexpr double kSegmentRmsRatio = 2.0;
// A second pass may move a corner this far (cells) from the detector's (an occluded corner).
constexpr double kMaxCornerMoveCells = 1.5;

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

// Per segment of an edge (the band cut into equal lengths along t) after a fit: what the
// robust refit judges it by.
struct SegmentStats {
  int pixels = 0;
  double rms = 0;       // residual RMS, radiance units
  double level = 0;     // mean pixel value
  double contrast = 0;  // the step B at the segment's centre
};

// The blurred-step line fit of one edge (see the header) with the band cut into `segments`
// equal lengths along t, each with its own affine levels A, B (one segment: the plain model;
// several: a cast-shadow edge across the tag edge changes the levels from one segment to the
// next, not the line). Segments with active[k] false are left out. m0: a point on the initial
// line, n0 its outward normal.
std::optional<EdgeLineFit> fit_edge(const std::vector<BandPixel>& px, const Eigen::Vector2d& m0, const Eigen::Vector2d& n0, double w,
                                    double blur_guess, const CornerRefineOptions& opt, std::string* why, int segments = 1,
                                    const std::vector<bool>& active = {}, std::vector<SegmentStats>* seg_stats = nullptr,
                                    int stat_bins = 1, const EdgeLineFit* start = nullptr) {
  auto fail = [&](const std::string& s) -> std::optional<EdgeLineFit> {
    if (why) *why = s;
    return std::nullopt;
  };
  const int K = std::max(1, segments);
  auto seg_of = [&](double t) { return std::clamp(static_cast<int>((t + 1) / 2 * K), 0, K - 1); };
  auto local_t = [&](double t, int k) { return (t + 1) * K - 2 * k - 1; };  // -1..1 over segment k
  // Initial levels per segment from the two halves of the band; with several segments one
  // that misses a side or shows no step is left out (the robust fit judges what is left).
  std::vector<double> in_sum(static_cast<size_t>(K), 0), out_sum(static_cast<size_t>(K), 0);
  std::vector<int> n_in(static_cast<size_t>(K), 0), n_out(static_cast<size_t>(K), 0);
  for (const auto& p : px) {
    const double d = n0.dot(p.u - m0);
    const auto k = static_cast<size_t>(seg_of(p.t));
    if (d < -w / 2) in_sum[k] += p.value, ++n_in[k];
    if (d > w / 2) out_sum[k] += p.value, ++n_out[k];
  }
  const double phi0 = std::atan2(n0.y(), n0.x());
  // x = (dphi, r, log s, then per segment a0, a1, b0, b1); d = n(phi) . (u - m0) - r.
  const int P = 3 + 4 * K;
  Eigen::VectorXd x = Eigen::VectorXd::Zero(P);
  std::vector<bool> live(static_cast<size_t>(K), false);
  for (int k = 0; k < K; ++k) {
    const auto kk = static_cast<size_t>(k);
    if (!active.empty() && !active[kk]) continue;
    const bool sides = n_in[kk] >= 5 && n_out[kk] >= 5;
    const double black = sides ? in_sum[kk] / n_in[kk] : 0, white = sides ? out_sum[kk] / n_out[kk] : 0;
    if (K == 1 && !sides) return fail("the band misses one side of an edge");
    if (K == 1 && !(white > black)) return fail("an edge is not dark inside, bright outside");
    if (!sides || !(white > black)) continue;
    x(3 + 4 * k) = black;
    x(5 + 4 * k) = white - black;
    live[kk] = true;
  }
  std::vector<BandPixel> use;
  std::vector<int> seg;
  std::vector<double> t_edge;  // t over the whole edge (the statistics' bins)
  for (const auto& p : px) {
    const int k = seg_of(p.t);
    if (!live[static_cast<size_t>(k)]) continue;
    use.push_back({p.u, local_t(p.t, k), p.value});
    seg.push_back(k);
    t_edge.push_back(p.t);
  }
  if (static_cast<int>(use.size()) < 40) return fail("too few valid pixels along an edge");
  x(2) = std::log(std::clamp(blur_guess, 0.4, w / 3));
  if (start) {
    // A warm start from a fit of the same band (the plain fit, or the robust refit's previous
    // round): its line and blur; the levels from the band as above. From the band's own
    // line the segmented fits took about 30 iterations each.
    const double phi_s = std::atan2(start->normal.y(), start->normal.x());
    x(0) = std::remainder(phi_s - phi0, 2 * M_PI);
    x(1) = start->rho - Eigen::Vector2d(std::cos(phi_s), std::sin(phi_s)).dot(m0);
    x(2) = std::log(std::clamp(start->blur_sigma_px, 0.3, w / 2));
  }
  const int N = static_cast<int>(use.size());
  Eigen::VectorXd res(N), wts = Eigen::VectorXd::Ones(N), zv(N), Phiv(N), phiv(N);
  // A segment left out keeps its parameters: unit rows in the normal equations.
  Eigen::VectorXd fixed_diag = Eigen::VectorXd::Zero(P);
  for (int k = 0; k < K; ++k)
    if (!live[static_cast<size_t>(k)]) fixed_diag.segment(3 + 4 * k, 4).setOnes();
  // The Jacobian is sparse: a row depends on the three line parameters and on its own
  // segment's four levels, whose derivatives are (1, t, Phi, t Phi); only the first three are
  // stored, and the normal equations are summed row by row (normal_equations).
  Eigen::Matrix<double, Eigen::Dynamic, 3> Jg(N, 3);
  double sigma = 0;
  auto evaluate = [&](const Eigen::VectorXd& p, bool jac) {
    const double phi = phi0 + p(0), s = std::exp(p(2));
    const Eigen::Vector2d n(std::cos(phi), std::sin(phi)), e(-std::sin(phi), std::cos(phi));
    for (int i = 0; i < N; ++i) zv(i) = (n.dot(use[static_cast<size_t>(i)].u - m0) - p(1)) / s;
    ::sta::detail::normal_cdf_pdf(zv.data(), N, Phiv.data(), phiv.data());
    for (int i = 0; i < N; ++i) {
      const BandPixel& q = use[static_cast<size_t>(i)];
      const int o = 3 + 4 * seg[static_cast<size_t>(i)];
      const Eigen::Vector2d r = q.u - m0;
      const double z = zv(i), Phi = Phiv(i);
      const double B = p(o + 2) + p(o + 3) * q.t;
      res(i) = p(o) + p(o + 1) * q.t + B * Phi - q.value;
      if (!jac) continue;
      const double g = B * phiv(i) / s;  // dI/dd
      Jg(i, 0) = g * e.dot(r);
      Jg(i, 1) = -g;
      Jg(i, 2) = -g * s * z;
    }
  };
  // H = J^T W J and g = J^T W res from the row structure: per row a 3x3, a 3x4 and a 4x4
  // outer product instead of the dense P x P one (P = 27 with six segments: 15x the work).
  std::vector<Eigen::Matrix<double, 3, 4>> Hgl(static_cast<size_t>(K));
  std::vector<Eigen::Matrix4d> Hll(static_cast<size_t>(K));
  auto normal_equations = [&](Eigen::MatrixXd& H, Eigen::VectorXd& g) {
    Eigen::Matrix3d Hgg = Eigen::Matrix3d::Zero();
    Eigen::Vector3d gg = Eigen::Vector3d::Zero();
    for (auto& b : Hgl) b.setZero();
    for (auto& b : Hll) b.setZero();
    g.setZero(P);
    for (int i = 0; i < N; ++i) {
      const auto k = static_cast<size_t>(seg[static_cast<size_t>(i)]);
      const double t = use[static_cast<size_t>(i)].t, Phi = Phiv(i), wi = wts(i), wr = wi * res(i);
      const Eigen::Vector3d a = Jg.row(i).transpose();
      const Eigen::Vector4d l(1.0, t, Phi, t * Phi);
      const Eigen::Vector3d wa = wi * a;
      Hgg.noalias() += wa * a.transpose();
      Hgl[k].noalias() += wa * l.transpose();
      Hll[k].noalias() += (wi * l) * l.transpose();
      gg += wr * a;
      g.segment<4>(3 + 4 * static_cast<int>(k)) += wr * l;
    }
    H.setZero(P, P);
    H.topLeftCorner<3, 3>() = Hgg;
    g.head<3>() = gg;
    for (int k = 0; k < K; ++k) {
      const auto kk = static_cast<size_t>(k);
      H.block<3, 4>(0, 3 + 4 * k) = Hgl[kk];
      H.block<4, 3>(3 + 4 * k, 0) = Hgl[kk].transpose();
      H.block<4, 4>(3 + 4 * k, 3 + 4 * k) = Hll[kk];
    }
    H.diagonal() += fixed_diag;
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
  for (int it = 0; it < (K == 1 ? opt.max_iterations : 2 * opt.max_iterations); ++it) {
    for (int i = 0; i < N; ++i) {
      const double a = std::abs(res(i)) / sigma;
      wts(i) = a <= opt.huber_k ? 1.0 : opt.huber_k / a;
    }
    Eigen::MatrixXd H;
    Eigen::VectorXd g;
    normal_equations(H, g);
    const double c0 = weighted_cost(res);
    bool stepped = false;
    for (int tries = 0; tries < 8 && !stepped; ++tries) {
      Eigen::MatrixXd Hd = H;
      Hd.diagonal() *= 1 + lambda;
      const Eigen::VectorXd dx = -Hd.ldlt().solve(g);
      Eigen::VectorXd xn = x + dx;
      xn(2) = std::clamp(xn(2), std::log(0.3), std::log(w / 2));
      Eigen::VectorXd saved = res;
      evaluate(xn, false);
      if (weighted_cost(res) <= c0) {
        // 1e-3 px across the edge (a twentieth of the corners' noise, or less): the robust
        // scale and weights move with the line, so the last digits come only linearly.
        const bool small = std::abs(dx(1)) < 1e-3 && std::abs(dx(0)) < 1e-5;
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
  if (seg_stats) {
    // Over stat_bins equal lengths of the edge (the segments themselves when segmented).
    const int M = std::max(1, stat_bins);
    seg_stats->assign(static_cast<size_t>(M), SegmentStats{});
    std::vector<double> tsum(static_cast<size_t>(M), 0.0);
    for (int i = 0; i < N; ++i) {
      const auto b = static_cast<size_t>(std::clamp(static_cast<int>((t_edge[static_cast<size_t>(i)] + 1) / 2 * M), 0, M - 1));
      SegmentStats& st = (*seg_stats)[b];
      ++st.pixels;
      st.rms += res(i) * res(i);
      st.level += use[static_cast<size_t>(i)].value;
      // The step B at this pixel's place: summed, its mean is the bin's contrast.
      const int o = 3 + 4 * seg[static_cast<size_t>(i)];
      tsum[b] += x(o + 2) + x(o + 3) * use[static_cast<size_t>(i)].t;
    }
    for (int b = 0; b < M; ++b) {
      SegmentStats& st = (*seg_stats)[static_cast<size_t>(b)];
      if (st.pixels == 0) continue;
      st.rms = std::sqrt(st.rms / st.pixels);
      st.level /= st.pixels;
      st.contrast = tsum[static_cast<size_t>(b)] / st.pixels;
    }
  }
  if (!converged) return fail("an edge fit did not converge");
  for (int i = 0; i < N; ++i) {
    const double a = std::abs(res(i)) / sigma;
    wts(i) = a <= opt.huber_k ? 1.0 : opt.huber_k / a;
  }
  Eigen::MatrixXd H;
  Eigen::VectorXd g_unused;
  normal_equations(H, g_unused);
  // Scaled to unit diagonal first: the angle's column is ~100x the levels' (its lever is the
  // edge's half-length), which a plain pivot threshold mistakes for rank loss.
  const Eigen::VectorXd dg = H.diagonal();
  if (!(dg.minCoeff() > 0)) return fail("an edge fit is degenerate");
  const Eigen::VectorXd sc = dg.cwiseSqrt().cwiseInverse();
  Eigen::FullPivLU<Eigen::MatrixXd> lu(sc.asDiagonal() * H * sc.asDiagonal());
  if (!lu.isInvertible()) return fail("an edge fit is degenerate");
  const Eigen::MatrixXd C = sigma * sigma * (sc.asDiagonal() * lu.inverse() * sc.asDiagonal());
  EdgeLineFit f;
  const double phi = phi0 + x(0);
  f.normal = Eigen::Vector2d(std::cos(phi), std::sin(phi));
  f.rho = f.normal.dot(m0) + x(1);
  // (phi, rho) = (phi0 + dphi, n(phi) . m0 + r): d rho / d dphi = e(phi) . m0.
  Eigen::Matrix2d A;
  A << 1, 0, Eigen::Vector2d(-std::sin(phi), std::cos(phi)).dot(m0), 1;
  f.covariance = A * C.topLeftCorner<2, 2>() * A.transpose();
  f.blur_sigma_px = std::exp(x(2));
  f.noise_rms = sigma;
  double contrast = std::numeric_limits<double>::infinity();
  for (int k = 0; k < K; ++k)
    if (live[static_cast<size_t>(k)]) contrast = std::min(contrast, x(5 + 4 * k));
  f.contrast = contrast;
  f.pixels = N;
  if (!(f.contrast > opt.min_contrast_snr * sigma)) return fail("an edge's step is lost in the noise");
  // Segmented, the band may lie askew on the edge (placed from a corner an occluder bent):
  // the line need only stay inside it.
  if (std::abs(x(1)) > (K == 1 ? w / 2 : w)) return fail("an edge fit wandered off the detected edge");
  return f;
}

// The segments that do not belong to the edge line: a segment's residual well above what its
// brightness explains (photon noise: sigma^2 proportional to the level, the scale taken as
// the segments' median) holds something else (an occluder's edge, a shadow edge's penumbra
// running along the band), and a segment with no step of its own (an occluder over it, or
// deep shadow) measures nothing. Returns the worst such live segment, or -1.
int worst_segment(const std::vector<SegmentStats>& st, const std::vector<bool>& active, double min_contrast_snr) {
  std::vector<double> scale;
  for (size_t k = 0; k < st.size(); ++k)
    if (active[k] && st[k].pixels > 0 && st[k].level > 0) scale.push_back(st[k].rms / std::sqrt(st[k].level));
  if (scale.size() < 2) return -1;
  const double c = median(scale);
  int worst = -1;
  double wv = 1.0;
  for (size_t k = 0; k < st.size(); ++k) {
    if (!active[k] || st[k].pixels == 0) continue;
    const double expect = c * std::sqrt(std::max(st[k].level, 1e-12)) + 1e-12;
    double badness = st[k].rms / (kSegmentRmsRatio * expect);
    if (!(st[k].contrast > min_contrast_snr * st[k].rms)) badness = std::max(badness, 2.0);
    if (badness > wv) {
      wv = badness;
      worst = static_cast<int>(k);
    }
  }
  return worst;
}

// The robust fit of one edge: the segmented model, then segments that do not belong to the
// edge left out one at a time (worst first) while at least kMinSegments remain; each round
// starts from the line the last ended on (the plain fit first, when it did not fail).
std::optional<EdgeLineFit> fit_edge_robust(const std::vector<BandPixel>& px, const Eigen::Vector2d& m0, const Eigen::Vector2d& n0,
                                           double w, double blur_guess, const CornerRefineOptions& opt, std::string* why,
                                           const std::optional<EdgeLineFit>& plain) {
  std::vector<bool> active(static_cast<size_t>(kRobustSegments), true);
  std::vector<SegmentStats> st;
  std::string last;
  std::optional<EdgeLineFit> start = plain;  // each round starts where the last fit ended
  for (;;) {
    auto f = fit_edge(px, m0, n0, w, blur_guess, opt, &last, kRobustSegments, active, &st, kRobustSegments,
                      start ? &*start : nullptr);
    int live = 0;
    for (size_t k = 0; k < st.size(); ++k) live += active[k] && st[k].pixels > 0 ? 1 : 0;
    if (f && live < kMinSegments) {
      f.reset();
      last = "too much of an edge is covered";
    }
    // A fit that failed still says which segment is wrong when it got far enough.
    const int worst = st.empty() ? -1 : worst_segment(st, active, opt.min_contrast_snr);
    if (f && worst < 0) return f;
    if (worst < 0 || live <= kMinSegments) break;
    if (st.empty()) break;
    active[static_cast<size_t>(worst)] = false;
    st.clear();
    if (f) start = f;
  }
  if (why) *why = last.empty() ? "too much of an edge is covered" : last;
  return std::nullopt;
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
  for (size_t k = 0; k < 4; ++k)
    if ((u[(k + 1) % 4] - u[k]).norm() < 4.0 * cells_across / 2) {
      if (why) *why = "the tag is too small for the edge fit";
      return std::nullopt;
    }
  // One pass: the four edges fitted in bands placed from corners q, the corners intersected.
  // An edge whose plain fit fails, or whose residual along it shows something that is not
  // the edge (worst_segment), is refitted robustly.
  auto pass = [&](const std::array<Eigen::Vector2d, 4>& q, std::string* fail_why) -> std::optional<RefinedCorners> {
    Eigen::Vector2d qc = Eigen::Vector2d::Zero();
    for (const auto& p : q) qc += p / 4;
    RefinedCorners out;
    for (size_t k = 0; k < 4; ++k) {
      const Eigen::Vector2d& a = q[k];
      const Eigen::Vector2d& b = q[(k + 1) % 4];
      const double L = (b - a).norm();
      const double cell = L / cells_across;
      const Eigen::Vector2d e = (b - a) / L;
      Eigen::Vector2d n(-e.y(), e.x());
      if (n.dot((a + b) / 2 - qc) < 0) n = -n;
      // Across the edge the black ring is one cell of the tag's other direction: seen steeply
      // (foreshortened) that is much less than a cell along this edge, and a band as wide as
      // a cell along it reached into the data cells (corners 0.4-0.6 px off at 60-70 deg on
      // the steep set). The ring's width across is the adjacent edges' extent along n.
      const double across = std::min(std::abs(n.dot(a - q[(k + 3) % 4])), std::abs(n.dot(q[(k + 2) % 4] - b))) / cells_across;
      const double w = opt.band_cells * std::min(cell, across);
      const double margin = opt.end_margin_cells * cell;
      const auto px = band_pixels(radiance, invalid, U, a, e, n, margin, L - margin, w, opt.max_pixels_per_edge);
      std::vector<SegmentStats> st;
      auto f = fit_edge(px, (a + b) / 2, n, w, blur_guess_px, opt, fail_why, 1, {}, &st, kRobustSegments);
      if (!f || worst_segment(st, std::vector<bool>(st.size(), true), opt.min_contrast_snr) >= 0) {
        f = fit_edge_robust(px, (a + b) / 2, n, w, blur_guess_px, opt, fail_why, f);
        if (!f) return std::nullopt;
      }
      out.edges[k] = *f;
    }
    // Corner k is where edge k-1 (from corner k-1) meets edge k.
    for (size_t k = 0; k < 4; ++k) {
      const EdgeLineFit& l1 = out.edges[(k + 3) % 4];
      const EdgeLineFit& l2 = out.edges[k];
      const double p1 = std::atan2(l1.normal.y(), l1.normal.x()), p2 = std::atan2(l2.normal.y(), l2.normal.x());
      if (std::abs(std::sin(p2 - p1)) < 0.2) {
        if (fail_why) *fail_why = "two adjacent edges are nearly parallel";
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
    }
    return out;
  };
  auto moved = [&](const RefinedCorners& r, const std::array<Eigen::Vector2d, 4>& from) {
    double m = 0;  // the largest corner move, in cells
    for (size_t k = 0; k < 4; ++k)
      m = std::max(m, (r.corners_undist_px[k] - from[k]).norm() / ((from[(k + 1) % 4] - from[k]).norm() / cells_across));
    return m;
  };
  auto out = pass(u, why);
  if (!out) return std::nullopt;
  if (moved(*out, u) > 0.25) {
    // A corner far from the detector's: an occluder over it bent the detector's quad, which
    // placed the bands off the edges. Once more with the bands on the fitted lines: the
    // result stands when the lines hold still (a quarter cell) and the corners stay within
    // kMaxCornerMoveCells of the detector's.
    std::array<Eigen::Vector2d, 4> q1;
    for (size_t k = 0; k < 4; ++k) q1[k] = out->corners_undist_px[k];
    auto again = pass(q1, why);
    if (!again) return std::nullopt;
    if (moved(*again, q1) > 0.25 || moved(*again, u) > kMaxCornerMoveCells) {
      if (why) *why = "a refined corner moved more than a quarter cell from the detector's";
      return std::nullopt;
    }
    out = again;
  }
  return out;
}

}  // namespace sta::tag_board::detail
