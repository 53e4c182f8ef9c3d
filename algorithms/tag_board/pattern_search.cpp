// Prior-guided pattern search (DetectorOptions::search_pattern): when libapriltag found no
// layout tag at all, the layout's known cell patterns are registered to the image around the
// prior, and a tag is kept only when its cells, read back at the registered place, spell its
// own code.
//
// Why: on the development set (tag-dev os_lid far seed 21, close seed 48) cast shadow edges
// cross every tag's border and occluders cover corners, so no quad closes and libapriltag
// finds nothing in any variant; by eye the cells are plain. The criterion is illumination
// invariant: the orientation of the log-radiance gradient (a shadow is an offset in the log,
// so the ink-to-board edges keep their direction and polarity on both sides of a shadow edge)
// against the pattern's cell edges, and the cells are read from differences across their
// shared edges (a shadow line crossing a tag moves one or two of them, not the levels).
//
// 1. Coarse: the board (every layout tag) as a template of oriented edges, projected with the
//    prior and turned / scaled about the board's centre over the prior's range, correlated
//    with the image's gradient field at 1/kDown (8) resolution for every translation at once (one
//    complex DFT per rotation and scale: template tx + i ty against image gx + i gy).
// 2. Fine, per tag: its edges' samples at full resolution, translation / rotation / scale
//    about the tag's centre, two grid levels.
// 3. Read back: the 10 x 10 cells (white ring, black ring, 6 x 6 data) from robust
//    least squares on the log differences across shared cell edges; a tag is kept when at most
//    kMaxDataErrors of its 36 data bits (an unsure bit counts as wrong) and kMaxRingErrors of
//    its 28 black-ring cells differ from its code. tag36h11 codes are 11 bits apart, so a read
//    within 3 of one code is at least 8 from every other: the id cannot be confused, and a
//    misplaced registration reads noise, which lands within 3 of the code with odds ~1e-7.
#include "algorithms/geometry/camera_projection.hpp"
#include "algorithms/tag_board/stages.hpp"

#include <apriltag/apriltag.h>
#include <apriltag/tag36h11.h>

#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include <Eigen/Cholesky>
#include <Eigen/LU>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <optional>

namespace sta::tag_board::detail {

namespace {

constexpr int kCells = 10;  // tag36h11 texture: white ring, black ring, 6 x 6 data
constexpr int kDown = 8;    // coarse search resolution (a tag's cell is 2-3 px there at the far viewpoints)
constexpr double kGradFloor = 0.2;  // log units per pixel: weaker gradients count less than a unit vector

// Cell (r, c) of a tag's 10 x 10 texture, row 0 toward +y: its centre in the target frame.
Eigen::Vector3d cell_point(const TagMarker& t, double r, double c) {
  const double cell = t.size_m / 8.0;
  return t.center_m + Eigen::Vector3d((c - 4.5) * cell, (4.5 - r) * cell, 0.0);
}

// The tag's texture from libapriltag's family table: 1 = white.
TagCells tag_cells(apriltag_family_t* fam, int id) {
  TagCells out{};
  image_u8_t* img = apriltag_to_image(fam, id);
  for (int y = 0; y < kCells; ++y)
    for (int x = 0; x < kCells; ++x) out[static_cast<size_t>(y)][static_cast<size_t>(x)] = img->buf[y * img->stride + x] > 127;
  std::free(img->buf);  // image_u8_destroy is not exported by the Debian library
  std::free(img);
  return out;
}

// The textures of the layout's tags, in the model's order.
std::vector<TagCells> layout_cells(const TagBoardModel& model) {
  apriltag_family_t* fam = tag36h11_create();
  std::vector<TagCells> out;
  for (const TagMarker& t : model.tags) out.push_back(tag_cells(fam, t.id));
  tag36h11_destroy(fam);
  return out;
}

// One tag's texture.
TagCells tag_cells(int id) {
  apriltag_family_t* fam = tag36h11_create();
  const TagCells out = tag_cells(fam, id);
  tag36h11_destroy(fam);
  return out;
}

// The log radiance's gradient (Sobel / 8: per pixel), each vector scaled by 1 / max(|g|, floor).
cv::Mat unit_gradient(const cv::Mat& log_img) {
  cv::Mat gx, gy;
  cv::Sobel(log_img, gx, CV_32F, 1, 0, 3, 1.0 / 8);
  cv::Sobel(log_img, gy, CV_32F, 0, 1, 3, 1.0 / 8);
  cv::Mat out(log_img.size(), CV_32FC2);
  for (int y = 0; y < log_img.rows; ++y) {
    const float* a = gx.ptr<float>(y);
    const float* b = gy.ptr<float>(y);
    auto* o = out.ptr<cv::Vec2f>(y);
    for (int x = 0; x < log_img.cols; ++x) {
      const float m = std::max(std::hypot(a[x], b[x]), static_cast<float>(kGradFloor));
      o[x] = {a[x] / m, b[x] / m};
    }
  }
  return out;
}

cv::Mat log_of(const cv::Mat& rad) {
  double lo = 0, hi = 0;
  cv::minMaxLoc(rad, &lo, &hi);
  cv::Mat lg;
  cv::max(rad, std::max(hi * 1e-4, 1e-12), lg);
  cv::log(lg, lg);
  return lg;
}

cv::Vec2f bilinear2(const cv::Mat& m, double x, double y) {
  const int x0 = static_cast<int>(std::floor(x)), y0 = static_cast<int>(std::floor(y));
  if (x0 < 0 || y0 < 0 || x0 + 1 >= m.cols || y0 + 1 >= m.rows) return {0, 0};
  const float fx = static_cast<float>(x - x0), fy = static_cast<float>(y - y0);
  const cv::Vec2f* r0 = m.ptr<cv::Vec2f>(y0) + x0;
  const cv::Vec2f* r1 = m.ptr<cv::Vec2f>(y0 + 1) + x0;
  return (r0[0] * (1 - fx) + r0[1] * fx) * (1 - fy) + (r1[0] * (1 - fx) + r1[1] * fx) * fy;
}

float bilinear1(const cv::Mat& m, double x, double y) {
  const int x0 = static_cast<int>(std::floor(x)), y0 = static_cast<int>(std::floor(y));
  if (x0 < 0 || y0 < 0 || x0 + 1 >= m.cols || y0 + 1 >= m.rows) return std::numeric_limits<float>::quiet_NaN();
  const float fx = static_cast<float>(x - x0), fy = static_cast<float>(y - y0);
  const float* r0 = m.ptr<float>(y0) + x0;
  const float* r1 = m.ptr<float>(y0 + 1) + x0;
  return (r0[0] * (1 - fx) + r0[1] * fx) * (1 - fy) + (r1[0] * (1 - fx) + r1[1] * fx) * fy;
}

// A 2D similarity about a centre: x -> c + s R(theta) (x - c) + t.
struct Similarity {
  Eigen::Vector2d c = Eigen::Vector2d::Zero(), t = Eigen::Vector2d::Zero();
  double theta = 0, s = 1;
  [[nodiscard]] Eigen::Vector2d operator()(const Eigen::Vector2d& x) const {
    return c + s * (Eigen::Rotation2Dd(theta) * (x - c)) + t;
  }
};

// One tag's prediction: the image (full resolution) of its texture's cell-corner lattice.
struct TagLattice {
  std::array<std::array<Eigen::Vector2d, kCells + 1>, kCells + 1> px{};  // corner (r, c), r, c in 0..10
  bool ok = false;
};

TagLattice project_lattice(const CameraModel& cam, const TagMarker& t, const Pose& prior) {
  TagLattice L;
  L.ok = true;
  for (int r = 0; r <= kCells; ++r)
    for (int c = 0; c <= kCells; ++c) {
      const Eigen::Vector3d p = prior * cell_point(t, r - 0.5, c - 0.5);
      if (p.z() <= 1e-6) {
        L.ok = false;
        return L;
      }
      L.px[static_cast<size_t>(r)][static_cast<size_t>(c)] = project_point<double>(cam, p);
    }
  return L;
}

// An edge sample of a tag's pattern: a point on a cell edge between a black and a white cell
// and the unit normal toward the white one (image, full resolution).
struct EdgeSample {
  Eigen::Vector2d p, n;
};

std::vector<EdgeSample> edge_samples(const TagLattice& L, const TagCells& cells) {
  std::vector<EdgeSample> out;
  auto color = [&](int r, int c) { return cells[static_cast<size_t>(r)][static_cast<size_t>(c)]; };
  auto at = [&](int r, int c) { return L.px[static_cast<size_t>(r)][static_cast<size_t>(c)]; };
  for (int r = 0; r < kCells; ++r)
    for (int c = 0; c < kCells; ++c) {
      // the edge to the right neighbour (c + 1) and to the one below (r + 1)
      for (int dir = 0; dir < 2; ++dir) {
        const int r2 = r + (dir == 1), c2 = c + (dir == 0);
        if (r2 >= kCells || c2 >= kCells || color(r, c) == color(r2, c2)) continue;
        const Eigen::Vector2d a = dir == 0 ? at(r, c + 1) : at(r + 1, c);
        const Eigen::Vector2d b = at(r + 1, c + 1);
        // across the edge, from the black cell's centre toward the white one's
        const Eigen::Vector2d ctr1 = (at(r, c) + at(r + 1, c + 1)) / 2, ctr2 = (at(r2, c2) + at(r2 + 1, c2 + 1)) / 2;
        const Eigen::Vector2d along = (b - a).normalized();
        Eigen::Vector2d n = (ctr2 - ctr1) - (ctr2 - ctr1).dot(along) * along;
        n = (color(r2, c2) ? 1.0 : -1.0) * n.normalized();
        for (const double f : {0.2, 0.4, 0.6, 0.8}) out.push_back({a + f * (b - a), n});
      }
    }
  return out;
}

double samples_score(const std::vector<EdgeSample>& es, const Similarity& S, const cv::Mat& grad, const cv::Point& off) {
  double sum = 0;
  const Eigen::Rotation2Dd R(S.theta);
  for (const auto& e : es) {
    const Eigen::Vector2d p = S(e.p);
    const Eigen::Vector2d n = R * e.n;
    const cv::Vec2f g = bilinear2(grad, p.x() - off.x, p.y() - off.y);
    sum += n.x() * g[0] + n.y() * g[1];
  }
  return es.empty() ? 0.0 : sum / static_cast<double>(es.size());
}

// Each cell's log radiance at the registered lattice: the median of a 3 x 3 grid over its
// central half (NaN where outside the image).
CellAlbedo read_cells(const TagLattice& L, const Similarity& S, const cv::Mat& lg, const cv::Point& off) {
  CellAlbedo out{};
  auto at = [&](int r, int c) -> Eigen::Vector2d { return S(L.px[static_cast<size_t>(r)][static_cast<size_t>(c)]); };
  for (int r = 0; r < kCells; ++r)
    for (int c = 0; c < kCells; ++c) {
      const Eigen::Vector2d p00 = at(r, c), p01 = at(r, c + 1), p10 = at(r + 1, c), p11 = at(r + 1, c + 1);
      std::vector<double> v;
      for (const double u : {0.25, 0.5, 0.75})
        for (const double w : {0.25, 0.5, 0.75}) {
          const Eigen::Vector2d p = (1 - w) * ((1 - u) * p00 + u * p01) + w * ((1 - u) * p10 + u * p11);
          const float x = bilinear1(lg, p.x() - off.x, p.y() - off.y);
          if (std::isfinite(x)) v.push_back(x);
        }
      double m = std::numeric_limits<double>::quiet_NaN();
      if (!v.empty()) {
        std::nth_element(v.begin(), v.begin() + static_cast<long>(v.size() / 2), v.end());
        m = v[v.size() / 2];
      }
      out[static_cast<size_t>(r)][static_cast<size_t>(c)] = m;
    }
  return out;
}

}  // namespace

PatternRead read_tag_pattern(const TagCells& code, const CellAlbedo& log_cells) {
  // The shading the code's cells see, fitted under the code: one level, or two on either side
  // of a straight shadow line (24 directions x offsets every half cell), in the log each cell
  // is shading - contrast x (its cell is black). Levels and contrast by least squares,
  // re-weighted twice (residuals beyond a third of the contrast, an occluder or the penumbra on
  // a cell, counted at that bound); the model with the lowest truncated cost is the read.
  struct Cell {
    double x, y, v;
    bool black;
    bool ring;  // the black ring
  };
  std::vector<Cell> cells;
  for (int r = 0; r < 10; ++r)
    for (int c = 0; c < 10; ++c) {
      const double v = log_cells[static_cast<size_t>(r)][static_cast<size_t>(c)];
      if (!std::isfinite(v)) continue;
      const bool inner = r >= 1 && r <= 8 && c >= 1 && c <= 8;
      cells.push_back({c - 4.5, r - 4.5, v, code[static_cast<size_t>(r)][static_cast<size_t>(c)] == 0,
                       inner && (r == 1 || c == 1 || r == 8 || c == 8)});
    }
  PatternRead best;
  best.data_errors = 36;
  best.ring_errors = 28;
  double best_cost = std::numeric_limits<double>::infinity();
  std::vector<int> side(cells.size());
  auto evaluate = [&](bool split) {
    // unknowns: level on side 0, level on side 1, contrast
    Eigen::Vector3d x(0, 0, 2);
    std::vector<double> w(cells.size(), 1.0);
    double cost = 0;
    for (int it = 0; it < 3; ++it) {
      Eigen::Matrix3d A = Eigen::Matrix3d::Zero();
      Eigen::Vector3d b = Eigen::Vector3d::Zero();
      for (size_t i = 0; i < cells.size(); ++i) {
        const Eigen::Vector3d j(side[i] == 0 ? 1.0 : 0.0, side[i] == 1 ? 1.0 : 0.0, cells[i].black ? -1.0 : 0.0);
        A += w[i] * j * j.transpose();
        b += w[i] * j * cells[i].v;
      }
      if (!split) A(1, 1) += 1.0;  // no second side
      A.diagonal().array() += 1e-9;
      x = A.ldlt().solve(b);
      const double bound = std::max(0.05, std::abs(x(2)) / 3);
      cost = 0;
      for (size_t i = 0; i < cells.size(); ++i) {
        const double r = std::abs(cells[i].v - (side[i] == 0 ? x(0) : x(1)) + (cells[i].black ? x(2) : 0.0));
        w[i] = r < bound ? 1.0 : bound / r;
        cost += std::min(r, bound) * std::min(r, bound);
      }
      cost /= bound * bound;  // in units of the bound: comparable across contrasts
    }
    if (!(x(2) > 0) || cost >= best_cost) return;
    PatternRead pr;
    pr.contrast = x(2);
    for (size_t i = 0; i < cells.size(); ++i) {
      if (!cells[i].black && !cells[i].ring && (std::abs(cells[i].x) > 4 || std::abs(cells[i].y) > 4)) continue;  // the white ring: shading only
      const double t = cells[i].v - (side[i] == 0 ? x(0) : x(1)) + x(2) / 2;  // > 0: white
      const bool wrong = (t > 0) == cells[i].black || std::abs(t) < x(2) / 6;  // an unsure cell counts as wrong
      if (wrong) (cells[i].ring ? pr.ring_errors : pr.data_errors) += 1;
    }
    // the 36 data cells and 28 ring cells that were read; those outside the image count as wrong
    int data = 0, ring = 0;
    for (const auto& c : cells) {
      if (c.ring) ++ring;
      else if (std::abs(c.x) < 4 && std::abs(c.y) < 4) ++data;
    }
    pr.data_errors += 36 - data;
    pr.ring_errors += 28 - ring;
    best_cost = cost;
    best = pr;
  };
  std::fill(side.begin(), side.end(), 0);
  evaluate(false);
  for (int a = 0; a < 24; ++a) {
    const double th = a * M_PI / 24, nx = std::cos(th), ny = std::sin(th);
    for (double o = -6.75; o <= 6.75; o += 0.5) {
      int n1 = 0;
      for (size_t i = 0; i < cells.size(); ++i) n1 += (side[i] = cells[i].x * nx + cells[i].y * ny > o ? 1 : 0);
      if (n1 < 3 || n1 > static_cast<int>(cells.size()) - 3) continue;
      evaluate(true);
    }
  }
  return best;
}

std::optional<PatternRead> read_pattern_at(const cv::Mat& radiance, const CameraModel& cam, int id,
                                           const std::array<Eigen::Vector2d, 4>& corners_px) {
  // The black square's corners (-,-), (+,-), (+,+), (-,+) in cell units of the lattice (column,
  // row from the top-left of the white ring), a homography on undistorted normalised points.
  std::vector<cv::Point2f> src = {{1, 9}, {9, 9}, {9, 1}, {1, 1}}, dst;
  for (const auto& c : corners_px) {
    const Eigen::Vector2d u = undistort_pixel(cam, c);
    dst.emplace_back(static_cast<float>((u.x() - cam.cx) / cam.fx), static_cast<float>((u.y() - cam.cy) / cam.fy));
  }
  const cv::Mat H = cv::getPerspectiveTransform(src, dst);
  if (H.empty()) return std::nullopt;
  TagLattice L;
  double x0 = 1e300, y0 = 1e300, x1 = -1e300, y1 = -1e300;
  for (int r = 0; r <= kCells; ++r)
    for (int c = 0; c <= kCells; ++c) {
      const Eigen::Vector3d h = Eigen::Map<const Eigen::Matrix<double, 3, 3, Eigen::RowMajor>>(H.ptr<double>()) * Eigen::Vector3d(c, r, 1);
      if (!(h.z() != 0)) return std::nullopt;
      const Eigen::Vector2d p = project_point<double>(cam, Eigen::Vector3d(h.x() / h.z(), h.y() / h.z(), 1.0));
      L.px[static_cast<size_t>(r)][static_cast<size_t>(c)] = p;
      x0 = std::min(x0, p.x()), x1 = std::max(x1, p.x()), y0 = std::min(y0, p.y()), y1 = std::max(y1, p.y());
    }
  const cv::Rect roi = cv::Rect(static_cast<int>(std::floor(x0)) - 2, static_cast<int>(std::floor(y0)) - 2,
                                static_cast<int>(std::ceil(x1 - x0)) + 5, static_cast<int>(std::ceil(y1 - y0)) + 5) &
                       cv::Rect(0, 0, radiance.cols, radiance.rows);
  if (roi.width < 8 || roi.height < 8) return std::nullopt;
  return read_tag_pattern(tag_cells(id), read_cells(L, Similarity{}, log_of(radiance(roi)), roi.tl()));
}

namespace {

// Undistorted pixel <-> distorted pixel (the same intrinsics).
Eigen::Vector2d distort_undist_px(const CameraModel& cam, const Eigen::Vector2d& u) {
  return project_point<double>(cam, Eigen::Vector3d((u.x() - cam.cx) / cam.fx, (u.y() - cam.cy) / cam.fy, 1.0));
}

// The homography taking the lattice's black-square corners (column, row) (1, 9), (9, 9),
// (9, 1), (1, 1) to these four points; nullopt when they do not form a quad.
std::optional<Eigen::Matrix3d> homography_from_corners(const std::array<Eigen::Vector2d, 4>& c) {
  static const double src[4][2] = {{1, 9}, {9, 9}, {9, 1}, {1, 1}};
  Eigen::Matrix<double, 8, 8> A;
  Eigen::Matrix<double, 8, 1> b;
  for (int k = 0; k < 4; ++k) {
    // lattice coordinates centred on the tag for conditioning: x' = x - 5
    const double x = src[k][0] - 5, y = src[k][1] - 5, u = c[static_cast<size_t>(k)].x(), v = c[static_cast<size_t>(k)].y();
    A.row(2 * k) << x, y, 1, 0, 0, 0, -u * x, -u * y;
    A.row(2 * k + 1) << 0, 0, 0, x, y, 1, -v * x, -v * y;
    b(2 * k) = u, b(2 * k + 1) = v;
  }
  const Eigen::FullPivLU<Eigen::Matrix<double, 8, 8>> lu(A);
  if (!lu.isInvertible()) return std::nullopt;
  const Eigen::Matrix<double, 8, 1> h = lu.solve(b);
  Eigen::Matrix3d H;
  H << h(0), h(1), h(2), h(3), h(4), h(5), h(6), h(7), 1.0;
  return H;
}

Eigen::Vector2d apply_h(const Eigen::Matrix3d& H, const Eigen::Vector2d& q) {
  const Eigen::Vector3d p = H * Eigen::Vector3d(q.x() - 5, q.y() - 5, 1.0);
  return p.head<2>() / p.z();
}

float sample_radiance(const cv::Mat& rad, const cv::Mat& invalid, const Eigen::Vector2d& p) {
  const int x0 = static_cast<int>(std::floor(p.x())), y0 = static_cast<int>(std::floor(p.y()));
  if (x0 < 0 || y0 < 0 || x0 + 1 >= rad.cols || y0 + 1 >= rad.rows) return std::numeric_limits<float>::quiet_NaN();
  if (!invalid.empty() && (invalid.at<uchar>(y0, x0) || invalid.at<uchar>(y0, x0 + 1) || invalid.at<uchar>(y0 + 1, x0) ||
                           invalid.at<uchar>(y0 + 1, x0 + 1)))
    return std::numeric_limits<float>::quiet_NaN();
  return bilinear1(rad, p.x(), p.y());
}

}  // namespace

std::optional<CellEdgeFit> fit_tag_from_cells(const cv::Mat& radiance, const cv::Mat& invalid, const CameraModel& cam, int id,
                                              const std::array<Eigen::Vector2d, 4>& corners_px, std::string* why) {
  auto fail = [&](const std::string& w) -> std::optional<CellEdgeFit> {
    if (why) *why = w;
    return std::nullopt;
  };
  if (radiance.empty() || radiance.type() != CV_32FC1) return fail("no radiance");
  const TagCells code = tag_cells(id);
  // Every black-to-white cell edge of the 10 x 10 texture (the black square's border included:
  // the robust weights leave out what lies on it), as lattice segments with the unit normal
  // toward the white cell.
  struct Seg {
    Eigen::Vector2d a, b, m;
  };
  std::vector<Seg> segs;
  for (int r = 0; r < kCells; ++r)
    for (int c = 0; c < kCells; ++c)
      for (int dir = 0; dir < 2; ++dir) {
        const int r2 = r + (dir == 1), c2 = c + (dir == 0);
        if (r2 >= kCells || c2 >= kCells) continue;
        const int w1 = code[static_cast<size_t>(r)][static_cast<size_t>(c)], w2 = code[static_cast<size_t>(r2)][static_cast<size_t>(c2)];
        if (w1 == w2) continue;
        Seg s;
        s.a = dir == 0 ? Eigen::Vector2d(c + 1, r) : Eigen::Vector2d(c, r + 1);
        s.b = Eigen::Vector2d(c + 1, r + 1);
        s.m = (dir == 0 ? Eigen::Vector2d(1, 0) : Eigen::Vector2d(0, 1)) * (w2 ? 1.0 : -1.0);
        segs.push_back(s);
      }
  // Parameters: the black square's four corners in undistorted pixels.
  Eigen::Matrix<double, 8, 1> P;
  for (size_t k = 0; k < 4; ++k) P.segment<2>(2 * static_cast<long>(k)) = undistort_pixel(cam, corners_px[k]);
  auto corners_of = [](const Eigen::Matrix<double, 8, 1>& v) {
    std::array<Eigen::Vector2d, 4> c;
    for (size_t k = 0; k < 4; ++k) c[k] = v.segment<2>(2 * static_cast<long>(k));
    return c;
  };
  const double cell_px = 0.125 * 0.25 *
                         ((P.segment<2>(2) - P.segment<2>(0)).norm() + (P.segment<2>(4) - P.segment<2>(2)).norm() +
                          (P.segment<2>(6) - P.segment<2>(4)).norm() + (P.segment<2>(0) - P.segment<2>(6)).norm());
  if (!(cell_px >= kCellFitMinCellPx)) return fail("the cells are too small for the cell-edge fit");
  const std::array<double, 3> fs = {0.3, 0.5, 0.7};  // along each cell edge, clear of the cell corners
  const double half = 0.5;                           // the profile: from the black cell's centre to the white one's
  const int nprof = 2 * static_cast<int>(std::ceil(half * cell_px / 0.25)) + 1;
  struct Obs {
    Eigen::Vector2d q;   // lattice point on the edge
    Eigen::Vector2d u;   // measured edge point (undistorted px)
    Eigen::Vector2d n;   // unit normal there (undistorted px)
    int seg;
  };
  std::vector<Obs> obs;
  std::vector<double> w;
  double sigma = 0;
  Eigen::Matrix<double, 8, 8> JtJ = Eigen::Matrix<double, 8, 8>::Zero();
  int inliers = 0;
  std::vector<double> prof(static_cast<size_t>(nprof));
  for (int outer = 0; outer < 5; ++outer) {
    const auto H0 = homography_from_corners(corners_of(P));
    if (!H0) return fail("the cell-edge fit's corners do not form a quad");
    // 1. Measure every edge sample across its edge at the current homography: the step's
    //    position from the area under the profile normalised between its own two levels (on
    //    the linear radiance: a symmetric blur leaves the half-level crossing where the edge
    //    is, and a shadow over the profile scales both levels alike).
    obs.clear();
    for (size_t si = 0; si < segs.size(); ++si) {
      const Seg& s = segs[si];
      for (const double f : fs) {
        const Eigen::Vector2d q = s.a + f * (s.b - s.a);
        bool ok = true;
        for (int i = 0; i < nprof && ok; ++i) {
          const double t = -half + 2 * half * i / (nprof - 1);
          const float v = sample_radiance(radiance, invalid, distort_undist_px(cam, apply_h(*H0, q + t * s.m)));
          ok = std::isfinite(v);
          prof[static_cast<size_t>(i)] = v;
        }
        if (!ok) continue;
        const int nq = std::max(2, nprof / 4);
        double lo = 0, hi = 0;
        for (int i = 0; i < nq; ++i) lo += prof[static_cast<size_t>(i)], hi += prof[static_cast<size_t>(nprof - 1 - i)];
        lo /= nq, hi /= nq;
        if (!(hi > kCellFitMinRatio * std::max(lo, 1e-12) && hi > lo)) continue;  // no ink-to-board step here
        // Something on the profile that is not one step (a shadow edge, an occluder): a
        // plateau sample far from its level, or a step that is not monotone.
        double area = 0;
        bool clean = true;
        for (int i = 0; i < nprof; ++i) {
          const double z = (prof[static_cast<size_t>(i)] - lo) / (hi - lo);
          if ((i < nq && std::abs(z) > 0.3) || (i >= nprof - nq && std::abs(z - 1) > 0.3) || z < -0.3 || z > 1.3) clean = false;
          area += (i == 0 || i == nprof - 1 ? 0.5 : 1.0) * z;
        }
        if (!clean) continue;
        const double t0 = half - area * (2 * half / (nprof - 1));  // lattice units along m
        if (std::abs(t0) > 0.35) continue;
        const Eigen::Vector2d u0 = apply_h(*H0, q), um = apply_h(*H0, q + t0 * s.m);
        const Eigen::Vector2d e = apply_h(*H0, q + 0.05 * (s.b - s.a)) - u0;
        Eigen::Vector2d n(-e.y(), e.x());
        n.normalize();
        if (n.dot(apply_h(*H0, q + 0.05 * s.m) - u0) < 0) n = -n;
        obs.push_back({q, um, n, static_cast<int>(si)});
      }
    }
    if (obs.size() < static_cast<size_t>(kCellFitMinSamples)) return fail("too few cell edges could be measured");
    // 2. The corners that put every measured point on its edge: Gauss-Newton, Huber weights
    //    at 2 robust sigmas (an edge sample that a penumbra or an occluder moved).
    w.assign(obs.size(), 1.0);
    double step = 0;
    for (int it = 0; it < 6; ++it) {
      const auto H = homography_from_corners(corners_of(P));
      if (!H) return fail("the cell-edge fit's corners do not form a quad");
      Eigen::VectorXd r(static_cast<long>(obs.size()));
      Eigen::MatrixXd J(static_cast<long>(obs.size()), 8);
      for (size_t i = 0; i < obs.size(); ++i) r(static_cast<long>(i)) = obs[i].n.dot(obs[i].u - apply_h(*H, obs[i].q));
      for (int k = 0; k < 8; ++k) {
        Eigen::Matrix<double, 8, 1> Pk = P;
        Pk(k) += 1e-4;
        const auto Hk = homography_from_corners(corners_of(Pk));
        if (!Hk) return fail("the cell-edge fit's corners do not form a quad");
        for (size_t i = 0; i < obs.size(); ++i)
          J(static_cast<long>(i), k) = (obs[i].n.dot(obs[i].u - apply_h(*Hk, obs[i].q)) - r(static_cast<long>(i))) / 1e-4;
      }
      std::vector<double> ar(obs.size());
      for (size_t i = 0; i < obs.size(); ++i) ar[i] = std::abs(r(static_cast<long>(i)));
      std::nth_element(ar.begin(), ar.begin() + static_cast<long>(ar.size() / 2), ar.end());
      const double scale = std::max(1.4826 * ar[ar.size() / 2], 0.01);
      const double k_h = 2.0 * scale;
      double swr2 = 0, sw = 0;
      inliers = 0;
      for (size_t i = 0; i < obs.size(); ++i) {
        const double a = std::abs(r(static_cast<long>(i)));
        w[i] = a <= k_h ? 1.0 : k_h / a;
        inliers += a <= k_h;
        swr2 += w[i] * a * a, sw += w[i];
      }
      const Eigen::Map<const Eigen::VectorXd> wv(w.data(), static_cast<long>(w.size()));
      JtJ = J.transpose() * wv.asDiagonal() * J;
      const Eigen::Matrix<double, 8, 1> g = J.transpose() * wv.asDiagonal() * r;
      const Eigen::Matrix<double, 8, 1> d = -JtJ.ldlt().solve(g);
      if (!d.allFinite()) return fail("the cell-edge fit did not converge");
      P += d;
      step = d.cwiseAbs().maxCoeff();
      sigma = std::sqrt(swr2 / std::max(1.0, sw - 8));
      if (step < 1e-3) break;
    }
    if (step < 1e-3 && outer > 0) break;
  }
  if (inliers < kCellFitMinSamples || inliers < static_cast<int>(0.6 * static_cast<double>(obs.size())))
    return fail("too few cell edges agree with one homography");
  if (sigma > kCellFitMaxRmsPx) return fail("the cell edges do not fit one homography");
  // The covariance from the fit's own residual scatter; the samples on one cell edge share its
  // systematic error (the rendering's, the blur's), so each edge counts once, not per sample.
  const Eigen::Matrix<double, 8, 8> C = sigma * sigma * static_cast<double>(fs.size()) * JtJ.ldlt().solve(Eigen::Matrix<double, 8, 8>::Identity());
  if (!C.allFinite()) return fail("the cell-edge fit's covariance is singular");
  CellEdgeFit out;
  for (size_t k = 0; k < 4; ++k) {
    out.corners_undist_px[k] = P.segment<2>(2 * static_cast<long>(k));
    out.corners_px[k] = distort_undist_px(cam, out.corners_undist_px[k]);
    out.corner_covariance[k] = C.block<2, 2>(2 * static_cast<long>(k), 2 * static_cast<long>(k));
  }
  out.residual_rms_px = sigma;
  out.samples = static_cast<int>(obs.size());
  out.inliers = inliers;
  return out;
}

BoardPatternScorer::BoardPatternScorer(const cv::Mat& radiance, const CameraModel& cam, const TagBoardModel& model)
    : radiance_(radiance), cam_(cam), model_(model), codes_(layout_cells(model)) {}

std::vector<double> BoardPatternScorer::tag_scores(const Pose& T, int shift_px) {
  std::vector<double> out(model_.tags.size(), 0.0);
  if (radiance_.empty()) return out;
  const double w = radiance_.cols - 1, h = radiance_.rows - 1;
  std::vector<TagLattice> lat(model_.tags.size());
  cv::Rect need;
  for (size_t k = 0; k < model_.tags.size(); ++k) {
    TagLattice& L = lat[k];
    L = project_lattice(cam_, model_.tags[k], T);
    if (!L.ok) continue;
    for (const auto& p : {L.px[1][1], L.px[1][9], L.px[9][1], L.px[9][9]})
      L.ok = L.ok && p.x() >= 0 && p.y() >= 0 && p.x() <= w && p.y() <= h;
    if (!L.ok) continue;
    double x0 = 1e300, y0 = 1e300, x1 = -1e300, y1 = -1e300;
    for (const auto& row : L.px)
      for (const auto& p : row) x0 = std::min(x0, p.x()), x1 = std::max(x1, p.x()), y0 = std::min(y0, p.y()), y1 = std::max(y1, p.y());
    const int m = std::max(shift_px, kBoardPatternShiftPx) + 4;
    const cv::Rect r(static_cast<int>(std::floor(x0)) - m, static_cast<int>(std::floor(y0)) - m,
                     static_cast<int>(std::ceil(x1 - x0)) + 2 * m + 1, static_cast<int>(std::ceil(y1 - y0)) + 2 * m + 1);
    need = need.empty() ? r : (need | r);
  }
  need &= cv::Rect(0, 0, radiance_.cols, radiance_.rows);
  if (need.empty()) return out;
  // The gradient over the tags' region, grown (and recomputed) when a hypothesis reaches out of it.
  if (grad_.empty() || (roi_ & need) != need) {
    roi_ = grad_.empty() ? need : (roi_ | need);
    grad_ = unit_gradient(log_of(radiance_(roi_)));
  }
  for (size_t k = 0; k < model_.tags.size(); ++k) {
    const TagLattice& L = lat[k];
    if (!L.ok) continue;
    const auto es = edge_samples(L, codes_[k]);
    double best = 0;
    const int r = std::max(0, shift_px);
    for (int dy = -r; dy <= r; ++dy)
      for (int dx = -r; dx <= r; ++dx) {
        Similarity S;
        S.t = Eigen::Vector2d(dx, dy);
        best = std::max(best, samples_score(es, S, grad_, roi_.tl()));
      }
    out[k] = best;
  }
  return out;
}

double BoardPatternScorer::score(const Pose& T, int shift_px) {
  const auto s = tag_scores(T, shift_px);
  double sum = 0;
  for (const double v : s) sum += v;
  return s.empty() ? 0.0 : sum / static_cast<double>(s.size());
}

int search_pattern_tags(std::vector<TagDetection>& dets, const cv::Mat& radiance, const CameraModel& cam,
                        const TagBoardModel& model, const Pose& prior, const DetectorOptions& opt, DetectorStats& stats) {
  if (!opt.search_pattern || radiance.empty()) return 0;
  const std::vector<TagCells> codes = layout_cells(model);
  std::vector<TagLattice> lat;
  Eigen::Vector2d centre = Eigen::Vector2d::Zero();
  int nin = 0;
  for (const TagMarker& t : model.tags) {
    lat.push_back(project_lattice(cam, t, prior));
    if (lat.back().ok) centre += (lat.back().px[5][5]), ++nin;
  }
  if (nin == 0) return 0;
  centre /= nin;

  // 1. Coarse: the board's edge template against the 1/kDown resolution gradient field.
  cv::Mat small;
  cv::resize(radiance, small, cv::Size(radiance.cols / kDown, radiance.rows / kDown), 0, 0, cv::INTER_AREA);
  const cv::Mat gsmall = unit_gradient(log_of(small));
  auto to_small = [](const Eigen::Vector2d& p) { return (p - Eigen::Vector2d::Constant((kDown - 1) / 2.0)) / kDown; };
  const double range_rot = opt.pattern_rotation_range_deg * M_PI / 180, range_scale = opt.pattern_scale_range;
  // Template extent: the board's lattice turned and scaled over the whole range.
  double reach = 0;
  for (const auto& L : lat)
    if (L.ok)
      for (const auto& row : L.px)
        for (const auto& p : row) reach = std::max(reach, (to_small(p) - to_small(centre)).norm());
  reach = reach * (1 + range_scale) + 4;
  const int tsz = static_cast<int>(std::ceil(2 * reach)) + 1;
  const cv::Size dft(cv::getOptimalDFTSize(gsmall.cols + tsz), cv::getOptimalDFTSize(gsmall.rows + tsz));
  cv::Mat gpad = cv::Mat::zeros(dft, CV_32FC2), G;
  gsmall.copyTo(gpad(cv::Rect(0, 0, gsmall.cols, gsmall.rows)));
  cv::dft(gpad, G, cv::DFT_COMPLEX_OUTPUT);
  const Eigen::Vector2d c_small = to_small(centre);
  const Eigen::Vector2d tl = c_small - Eigen::Vector2d::Constant(reach);  // template (0, 0) in the small image
  struct Best {
    double score = -1e300, theta = 0, s = 1;
    Eigen::Vector2d t = Eigen::Vector2d::Zero();
  } best;
  const int nrot = std::max(0, static_cast<int>(std::ceil(range_rot / (opt.pattern_rotation_step_deg * M_PI / 180))));
  const int nsc = std::max(0, static_cast<int>(std::ceil(range_scale / opt.pattern_scale_step)));
  cv::Mat tmpl(tsz, tsz, CV_32F), T, C;
  for (int ir = -nrot; ir <= nrot; ++ir)
    for (int is = -nsc; is <= nsc; ++is) {
      Similarity S;
      S.c = c_small;
      S.theta = nrot ? ir * range_rot / nrot : 0.0;
      S.s = 1 + (nsc ? is * range_scale / nsc : 0.0);
      tmpl.setTo(0);
      for (size_t k = 0; k < lat.size(); ++k) {
        if (!lat[k].ok) continue;
        for (int r = 1; r < kCells - 1; ++r)
          for (int c = 1; c < kCells - 1; ++c) {
            if (codes[k][static_cast<size_t>(r)][static_cast<size_t>(c)]) continue;
            std::array<cv::Point, 4> poly;
            const int rr[4] = {r, r, r + 1, r + 1}, cc[4] = {c, c + 1, c + 1, c};
            for (int q = 0; q < 4; ++q) {
              const Eigen::Vector2d p = S(to_small(lat[k].px[static_cast<size_t>(rr[q])][static_cast<size_t>(cc[q])])) - tl;
              poly[static_cast<size_t>(q)] = cv::Point(static_cast<int>(std::lround(p.x() * 16)), static_cast<int>(std::lround(p.y() * 16)));
            }
            cv::fillConvexPoly(tmpl, poly.data(), 4, cv::Scalar(-1.0), cv::LINE_8, 4);
          }
      }
      cv::GaussianBlur(tmpl, T, cv::Size(0, 0), 0.7);
      cv::Mat tx, ty;
      cv::Sobel(T, tx, CV_32F, 1, 0, 3, 1.0 / 8);
      cv::Sobel(T, ty, CV_32F, 0, 1, 3, 1.0 / 8);
      cv::Mat mag;
      cv::magnitude(tx, ty, mag);
      const double norm = cv::sum(mag)[0];
      if (norm <= 0) continue;
      cv::Mat tc, tpad = cv::Mat::zeros(dft, CV_32FC2);
      cv::merge(std::vector<cv::Mat>{tx, ty}, tc);
      tc.copyTo(tpad(cv::Rect(0, 0, tsz, tsz)));
      cv::dft(tpad, T, cv::DFT_COMPLEX_OUTPUT);
      cv::mulSpectrums(G, T, C, 0, true);
      cv::idft(C, C, cv::DFT_SCALE | cv::DFT_COMPLEX_OUTPUT);
      cv::Mat parts[2];
      cv::split(C, parts);
      // Offsets (template origin in the small image) from -tsz to the image size, unwrapped.
      for (int y = 0; y < dft.height; ++y) {
        const float* row = parts[0].ptr<float>(y);
        const int oy = y > gsmall.rows ? y - dft.height : y;
        if (oy < -tsz) continue;
        for (int x = 0; x < dft.width; ++x) {
          const int ox = x > gsmall.cols ? x - dft.width : x;
          if (ox < -tsz) continue;
          const double sc = row[x] / norm;
          if (sc > best.score) {
            best.score = sc, best.theta = S.theta, best.s = S.s;
            best.t = Eigen::Vector2d(ox, oy) - tl;  // the template's origin moved from tl to (ox, oy)
          }
        }
      }
    }
  stats.pattern_coarse_score = best.score;
  // Full resolution: x_full = kDown * x_small + (kDown - 1) / 2, so the similarity keeps its
  // angle and scale about the (full-resolution) centre and its translation scales by kDown.
  Similarity board;
  board.c = centre;
  board.theta = best.theta;
  board.s = best.s;
  board.t = best.t * kDown;

  // 2. Fine, per tag, and 3. read back.
  int found = 0;
  const cv::Rect frame(0, 0, radiance.cols, radiance.rows);
  for (size_t k = 0; k < model.tags.size(); ++k) {
    if (!lat[k].ok) continue;
    TagLattice L = lat[k];
    for (auto& row : L.px)
      for (auto& p : row) p = board(p);
    double x0 = 1e300, y0 = 1e300, x1 = -1e300, y1 = -1e300;
    for (const auto& row : L.px)
      for (const auto& p : row) x0 = std::min(x0, p.x()), x1 = std::max(x1, p.x()), y0 = std::min(y0, p.y()), y1 = std::max(y1, p.y());
    const double m = 3.0 * kDown + 8;
    const cv::Rect roi = cv::Rect(static_cast<int>(std::floor(x0 - m)), static_cast<int>(std::floor(y0 - m)),
                                  static_cast<int>(std::ceil(x1 - x0 + 2 * m)), static_cast<int>(std::ceil(y1 - y0 + 2 * m))) & frame;
    // The black square must be in the image to be read.
    if (roi.width < 32 || roi.height < 32 || L.px[1][1].x() < 0 || L.px[1][1].y() < 0 || L.px[9][9].x() > frame.width - 1 ||
        L.px[9][9].y() > frame.height - 1 || L.px[1][9].x() > frame.width - 1 || L.px[9][1].y() > frame.height - 1)
      continue;
    const cv::Mat lg = log_of(radiance(roi));
    const cv::Mat grad = unit_gradient(lg);
    const auto es = edge_samples(L, codes[k]);
    Similarity S;
    S.c = L.px[5][5];
    double best_fine = -1e300;
    // (translation px, rotation rad, scale) half-ranges and steps of the two levels
    // (translation px, step, rotation rad, step, scale, step) of three levels, the first on one
    // sample an edge: the coarse search leaves a tag up to a cell or so off (its 1/8 resolution,
    // its steps of rotation and scale at the tag's distance from the board's centre).
    const double levels[3][6] = {{2.0 * kDown, 2.0, 3.0 * M_PI / 180, 1.0 * M_PI / 180, 0.06, 0.02},
                                 {2.0, 0.5, 0.75 * M_PI / 180, 0.375 * M_PI / 180, 0.015, 0.0075},
                                 {0.5, 0.125, 0.2 * M_PI / 180, 0.1 * M_PI / 180, 0.004, 0.002}};
    std::vector<EdgeSample> es1;
    for (size_t i = 1; i < es.size(); i += 4) es1.push_back(es[i]);  // one of the four per edge
    for (int level = 0; level < 3; ++level) {
      const auto& lv = levels[level];
      const auto& samples = level == 0 ? es1 : es;
      const Similarity s0 = S;
      best_fine = -1e300;
      for (double ty = -lv[0]; ty <= lv[0] + 1e-9; ty += lv[1])
        for (double tx = -lv[0]; tx <= lv[0] + 1e-9; tx += lv[1])
          for (double th = -lv[2]; th <= lv[2] + 1e-9; th += lv[3])
            for (double sc = -lv[4]; sc <= lv[4] + 1e-9; sc += lv[5]) {
              Similarity h = s0;
              h.t += Eigen::Vector2d(tx, ty);
              h.theta += th;
              h.s *= 1 + sc;
              const double v = samples_score(samples, h, grad, roi.tl());
              if (v > best_fine) best_fine = v, S = h;
            }
    }
    const PatternRead pr = read_tag_pattern(codes[k], read_cells(L, S, lg, roi.tl()));
    if (pr.data_errors > kMaxDataErrors || pr.ring_errors > kMaxRingErrors) continue;
    TagDetection t;
    t.id = model.tags[k].id;
    t.hamming = pr.data_errors;
    t.decision_margin = opt.min_decision_margin;  // no libapriltag margin: the read above is the test
    // The black square's corners in tag_corners_target's order: (-,-), (+,-), (+,+), (-,+),
    // i.e. lattice (row 9, col 1), (9, 9), (1, 9), (1, 1).
    t.corners_px = {S(L.px[9][1]), S(L.px[9][9]), S(L.px[1][9]), S(L.px[1][1])};
    t.corner_sigma_px.fill(kDetectorCornerSigmaPx);
    t.found_by_pattern = true;
    append_found(dets, t, static_cast<int>(k), stats);
    ++stats.found_by_pattern;
    ++found;
  }
  return found;
}

}  // namespace sta::tag_board::detail
