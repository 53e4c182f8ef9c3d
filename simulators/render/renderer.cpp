#include "simulators/render/renderer.hpp"

#include "algorithms/common/parallel.hpp"

#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <numbers>
#include <stdexcept>

#include <sys/mman.h>

namespace sta::render {

namespace {

constexpr double kEps = 1e-9;           // ray start offset (m)
constexpr double kFarDepth = 10.0;      // depth recorded for rays that leave the scene
constexpr int kTile = 16;
constexpr double kInf = std::numeric_limits<double>::infinity();

// A new full-frame image whose pages the kernel may back with 2 MB pages: first-touch page
// faults of fresh 4 KB pages cost a 5 MP render a tenth of its time. A hint only; the
// image is the same if the kernel declines.
cv::Mat frame_image(cv::Size size) {
  cv::Mat m(size, CV_32F);
  constexpr uintptr_t kHuge = uintptr_t{2} << 20;
  const auto begin = reinterpret_cast<uintptr_t>(m.data);
  const uintptr_t lo = (begin + kHuge - 1) & ~(kHuge - 1), hi = (begin + m.total() * m.elemSize()) & ~(kHuge - 1);
  if (hi > lo) madvise(reinterpret_cast<void*>(lo), hi - lo, MADV_HUGEPAGE);
  return m;
}

double elapsed_ms(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
}

// --- ray / primitive intersection --------------------------------------------------------

// Returns the hit distance (or kInf) and the sub-material (disc inner part, tag cell colour,
// inside of a cylinder) of the nearest hit beyond kEps and before tmax.
double intersect(const Prim& p, const Scene& scene, const Vec3& o, const Vec3& d, double tmax, int& sub) {
  switch (p.shape) {
    case Shape::disc:
    case Shape::rect: {
      const double denom = d.dot(p.n);
      if (std::abs(denom) < 1e-15) return kInf;
      const double t = (p.c - o).dot(p.n) / denom;
      if (!(t > kEps && t < tmax)) return kInf;
      const Vec3 q = o + t * d - p.c;
      if (p.shape == Shape::disc) {
        const double r2 = q.squaredNorm();
        if (r2 > p.radius * p.radius) return kInf;
        sub = r2 < p.inner_radius * p.inner_radius ? 1 : 0;
        return t;
      }
      const double a = q.dot(p.u);
      const double b = q.dot(p.n.cross(p.u));
      if (std::abs(a) > p.half_u || std::abs(b) > p.half_v) return kInf;
      sub = 0;
      if (p.texture >= 0) {
        const TagTexture& tex = scene.tags[static_cast<size_t>(p.texture)];
        const int ci = std::clamp(static_cast<int>((a + p.half_u) / (2 * p.half_u) * tex.cells), 0, tex.cells - 1);
        const int cj = std::clamp(static_cast<int>((p.half_v - b) / (2 * p.half_v) * tex.cells), 0, tex.cells - 1);
        sub = tex.white[static_cast<size_t>(cj * tex.cells + ci)];
      }
      return t;
    }
    case Shape::cylinder: {
      const Vec3 oc = o - p.c;
      const double dn = d.dot(p.n), on = oc.dot(p.n);
      const Vec3 dp = d - dn * p.n, op = oc - on * p.n;
      const double A = dp.squaredNorm();
      if (A < 1e-18) return kInf;
      const double B = op.dot(dp), C = op.squaredNorm() - p.radius * p.radius;
      const double disc = B * B - A * C;
      if (disc < 0) return kInf;
      const double s = std::sqrt(disc);
      const double roots[2] = {(-B - s) / A, (-B + s) / A};
      for (int k = 0; k < 2; ++k) {
        const double t = roots[k];
        if (!(t > kEps && t < tmax)) continue;
        const double h = on + t * dn;
        if (h >= 0 && h <= p.length) {
          sub = k;
          return t;
        }
      }
      return kInf;
    }
    case Shape::sphere: {
      const Vec3 oc = o - p.c;
      const double B = oc.dot(d), C = oc.squaredNorm() - p.radius * p.radius;
      const double disc = B * B - C;
      if (disc < 0) return kInf;
      const double s = std::sqrt(disc);
      sub = 0;
      if (const double t0 = -B - s; t0 > kEps && t0 < tmax) return t0;
      if (const double t1 = -B + s; t1 > kEps && t1 < tmax) return t1;
      return kInf;
    }
    case Shape::paraboloid: {
      const Vec3 v = p.n.cross(p.u);
      const Vec3 oc = o - p.c;
      const double ox = oc.dot(p.u), oy = oc.dot(v), oz = oc.dot(p.n);
      const double dx = d.dot(p.u), dy = d.dot(v), dz = d.dot(p.n);
      const double K = p.curvature;
      const double a = (dx * dx + dy * dy) / (2 * K);
      const double b = dz + (ox * dx + oy * dy) / K;
      const double c = oz + (ox * ox + oy * oy) / (2 * K);
      double roots[2] = {kInf, kInf};
      if (std::abs(a) < 1e-14) {
        if (std::abs(b) < 1e-15) return kInf;
        roots[0] = -c / b;
      } else {
        const double disc = b * b - 4 * a * c;
        if (disc < 0) return kInf;
        const double s = std::sqrt(disc);
        roots[0] = (-b - s) / (2 * a);
        roots[1] = (-b + s) / (2 * a);
        if (roots[0] > roots[1]) std::swap(roots[0], roots[1]);
      }
      sub = 0;
      for (double t : roots) {
        if (!(t > kEps && t < tmax)) continue;
        const double x = ox + t * dx, y = oy + t * dy;
        if (x * x + y * y <= p.radius * p.radius) return t;
      }
      return kInf;
    }
    case Shape::box: {
      const Vec3 v = p.n.cross(p.u);
      const Vec3 oc = o - p.c;
      const Vec3 ol(oc.dot(p.u), oc.dot(v), oc.dot(p.n));
      const Vec3 dl(d.dot(p.u), d.dot(v), d.dot(p.n));
      const Vec3 half(p.half_u, p.half_v, p.half_n);
      double t0 = -kInf, t1 = kInf;
      int face = 0;
      for (int k = 0; k < 3; ++k) {
        if (std::abs(dl[k]) < 1e-15) {
          if (std::abs(ol[k]) > half[k]) return kInf;
          continue;
        }
        double a = (-half[k] - ol[k]) / dl[k], b = (half[k] - ol[k]) / dl[k];
        if (a > b) std::swap(a, b);
        if (a > t0) {
          t0 = a;
          face = 2 * k + (dl[k] > 0 ? 0 : 1);
        }
        t1 = std::min(t1, b);
      }
      if (t0 > t1) return kInf;
      sub = face;
      if (t0 > kEps && t0 < tmax) return t0;
      if (t1 > kEps && t1 < tmax) return t1;
      return kInf;
    }
  }
  return kInf;
}

Vec3 surface_normal(const Prim& p, const Vec3& x) {
  switch (p.shape) {
    case Shape::disc:
    case Shape::rect:
      return p.n;
    case Shape::cylinder: {
      Vec3 q = x - p.c;
      q -= q.dot(p.n) * p.n;
      return q.normalized();
    }
    case Shape::sphere:
      return (x - p.c).normalized();
    case Shape::paraboloid: {
      const Vec3 v = p.n.cross(p.u);
      const Vec3 q = x - p.c;
      return (p.n + q.dot(p.u) / p.curvature * p.u + q.dot(v) / p.curvature * v).normalized();
    }
    case Shape::box: {
      const Vec3 v = p.n.cross(p.u);
      const Vec3 q = x - p.c;
      const double a = q.dot(p.u) / p.half_u, b = q.dot(v) / p.half_v, c = q.dot(p.n) / p.half_n;
      if (std::abs(a) >= std::abs(b) && std::abs(a) >= std::abs(c)) return a > 0 ? p.u : Vec3(-p.u);
      if (std::abs(b) >= std::abs(c)) return b > 0 ? v : Vec3(-v);
      return c > 0 ? p.n : Vec3(-p.n);
    }
  }
  return p.n;
}

// --- procedural terrain (sand): value noise, deterministic from the scene's seed -----------

uint64_t mix64(uint64_t x) {
  x ^= x >> 30;
  x *= 0xbf58476d1ce4e5b9ULL;
  x ^= x >> 27;
  x *= 0x94d049bb133111ebULL;
  x ^= x >> 31;
  return x;
}

double lattice(uint64_t seed, int64_t i, int64_t j) {
  const uint64_t h = mix64(seed ^ mix64(static_cast<uint64_t>(i) * 0x9E3779B97F4A7C15ULL + static_cast<uint64_t>(j)));
  return static_cast<double>(h >> 11) * (2.0 / 9007199254740992.0) - 1.0;  // [-1, 1)
}

// Lattice values of one noise octave over the part of the terrain a render can see: shading
// reads them instead of hashing. A cache of lattice() (same values, same bits), falling back
// to the hash outside the window.
struct LatticeTable {
  uint64_t seed = 0;
  int64_t i0 = 0, j0 = 0, w = 0, h = 0;
  std::vector<double> v;
  // The four values around cell (i, j): a, b along +i, then c, e one row up.
  void cell(int64_t i, int64_t j, double& a, double& b, double& c, double& e) const {
    const int64_t li = i - i0, lj = j - j0;
    if (li >= 0 && lj >= 0 && li + 1 < w && lj + 1 < h) {
      const double* r0 = &v[static_cast<size_t>(lj * w + li)];
      const double* r1 = r0 + w;
      a = r0[0];
      b = r0[1];
      c = r1[0];
      e = r1[1];
      return;
    }
    a = lattice(seed, i, j);
    b = lattice(seed, i + 1, j);
    c = lattice(seed, i, j + 1);
    e = lattice(seed, i + 1, j + 1);
  }
};

// Inverse octave cell sizes (1/m) of the sand: from 20 mm ripples down to 2.5 mm grains (a
// multiply, not a division: the sand is evaluated three times per terrain sample).
constexpr double kSandInv[3] = {1 / 0.020, 1 / 0.006, 1 / 0.0025};
constexpr double kSandWeight[3] = {0.55, 0.30, 0.15};

// floor() for |x| < 2^62 as an integer, without the library call's generic code path.
int64_t floor_int(double x) {
  const auto i = static_cast<int64_t>(x);
  return i - (x < static_cast<double>(i) ? 1 : 0);
}

// Value noise at lattice coordinates (x, y) and its gradient there (per lattice unit).
double value_noise(const LatticeTable& table, double x, double y, double& dx, double& dy) {
  const int64_t i = floor_int(x), j = floor_int(y);
  const double fx = x - static_cast<double>(i), fy = y - static_cast<double>(j);
  const double tx = fx * fx * (3 - 2 * fx), ty = fy * fy * (3 - 2 * fy);
  double a, b, c, e;
  table.cell(i, j, a, b, c, e);
  const double lo = a + (b - a) * tx, hi = c + (e - c) * tx;
  dx = ((b - a) * (1 - ty) + (e - c) * ty) * 6 * fx * (1 - fx);
  dy = (hi - lo) * 6 * fy * (1 - fy);
  return lo * (1 - ty) + hi * ty;
}

// Three octaves of value noise, with the gradient (per metre) in (gx, gy).
double sand(const LatticeTable (&tables)[3], double x, double y, double& gx, double& gy) {
  double h = 0;
  gx = gy = 0;
  for (int k = 0; k < 3; ++k) {
    double dx, dy;
    h += kSandWeight[k] * value_noise(tables[k], x * kSandInv[k], y * kSandInv[k], dx, dy);
    gx += kSandWeight[k] * kSandInv[k] * dx;
    gy += kSandWeight[k] * kSandInv[k] * dy;
  }
  return h;
}

// --- shadow acceleration: primitives binned on a grid in the plane normal to the sun --------

struct ShadowGrid {
  Vec3 e1, e2;
  double u0 = 0, v0 = 0, cell = 1, inv_cell = 1;
  int nu = 0, nv = 0;
  std::vector<int> start;  // CSR
  std::vector<int> items;

  void build(const std::vector<Prim>& prims, const Vec3& L, double margin) {
    e1 = L.unitOrthogonal();
    e2 = L.cross(e1);
    struct Box2 {
      int prim;
      double u_lo, u_hi, v_lo, v_hi;
    };
    std::vector<Box2> boxes;
    double ulo = kInf, uhi = -kInf, vlo = kInf, vhi = -kInf;
    for (size_t i = 0; i < prims.size(); ++i) {
      if (!prims[i].casts_shadow) continue;
      Vec3 lo, hi;
      prim_bounds(prims[i], lo, hi);
      Box2 b{static_cast<int>(i), kInf, -kInf, kInf, -kInf};
      for (int k = 0; k < 8; ++k) {
        const Vec3 corner((k & 1) ? hi.x() : lo.x(), (k & 2) ? hi.y() : lo.y(), (k & 4) ? hi.z() : lo.z());
        const double u = corner.dot(e1), v = corner.dot(e2);
        b.u_lo = std::min(b.u_lo, u - margin);
        b.u_hi = std::max(b.u_hi, u + margin);
        b.v_lo = std::min(b.v_lo, v - margin);
        b.v_hi = std::max(b.v_hi, v + margin);
      }
      ulo = std::min(ulo, b.u_lo);
      uhi = std::max(uhi, b.u_hi);
      vlo = std::min(vlo, b.v_lo);
      vhi = std::max(vhi, b.v_hi);
      boxes.push_back(b);
    }
    if (boxes.empty()) {
      nu = nv = 0;
      return;
    }
    constexpr int kCells = 192;
    cell = std::max(uhi - ulo, vhi - vlo) / kCells + 1e-9;
    inv_cell = 1 / cell;
    u0 = ulo;
    v0 = vlo;
    nu = static_cast<int>((uhi - ulo) / cell) + 1;
    nv = static_cast<int>((vhi - vlo) / cell) + 1;
    std::vector<int> count(static_cast<size_t>(nu * nv) + 1, 0);
    auto for_cells = [&](const Box2& b, auto&& fn) {
      const int i0 = std::clamp(static_cast<int>((b.u_lo - u0) * inv_cell), 0, nu - 1);
      const int i1 = std::clamp(static_cast<int>((b.u_hi - u0) * inv_cell), 0, nu - 1);
      const int j0 = std::clamp(static_cast<int>((b.v_lo - v0) * inv_cell), 0, nv - 1);
      const int j1 = std::clamp(static_cast<int>((b.v_hi - v0) * inv_cell), 0, nv - 1);
      for (int j = j0; j <= j1; ++j)
        for (int i = i0; i <= i1; ++i) fn(j * nu + i);
    };
    for (const auto& b : boxes) for_cells(b, [&](int c) { ++count[static_cast<size_t>(c) + 1]; });
    for (size_t c = 1; c < count.size(); ++c) count[c] += count[c - 1];
    start = count;
    items.assign(static_cast<size_t>(count.back()), 0);
    std::vector<int> fill(count.begin(), count.end() - 1);
    for (const auto& b : boxes) for_cells(b, [&](int c) { items[static_cast<size_t>(fill[static_cast<size_t>(c)]++)] = b.prim; });
  }

  bool occluded(const std::vector<Prim>& prims, const Scene& scene, const Vec3& x, const Vec3& L, int self) const {
    if (nu == 0) return false;
    const int i = static_cast<int>(std::floor((x.dot(e1) - u0) * inv_cell));
    const int j = static_cast<int>(std::floor((x.dot(e2) - v0) * inv_cell));
    if (i < 0 || j < 0 || i >= nu || j >= nv) return false;
    const size_t c = static_cast<size_t>(j * nu + i);
    int sub = 0;
    for (int k = start[c]; k < start[c + 1]; ++k) {
      const int pi = items[static_cast<size_t>(k)];
      if (pi == self) continue;
      if (intersect(prims[static_cast<size_t>(pi)], scene, x, L, kInf, sub) < kInf) return true;
    }
    return false;
  }
};

// --- scratches: per scratched disc, its segments binned on a grid in the disc's plane -------

struct ScratchGrid {
  int cells = 0;  // per side; about 2 mm each, so that most hits find an empty cell
  Vec3 c, u, v;
  double x0 = 0, inv_cell = 1;
  struct Seg {
    double ax, ay, dx, dy, inv_len2, half_width, factor;
  };
  std::vector<Seg> segs;
  std::vector<int> start, items;  // CSR over cells x cells

  // Segments of `prim` within `margin` (plus their half width) of each cell.
  void build(const Prim& p, const std::vector<Scratch>& all, int prim, double margin) {
    c = p.c;
    u = p.u - p.u.dot(p.n) * p.n;
    u.normalize();
    v = p.n.normalized().cross(u);
    x0 = -p.radius;
    cells = std::clamp(static_cast<int>(std::ceil(p.radius / 0.001)), 8, 128);
    const double cell = 2 * p.radius / cells;
    inv_cell = 1 / cell;
    std::vector<std::vector<int>> lists(cells * cells);
    for (const Scratch& sc : all) {
      if (sc.prim != prim) continue;
      const double ax = (sc.a - c).dot(u), ay = (sc.a - c).dot(v), bx = (sc.b - c).dot(u), by = (sc.b - c).dot(v);
      const double len2 = std::max(1e-18, (bx - ax) * (bx - ax) + (by - ay) * (by - ay));
      segs.push_back({ax, ay, bx - ax, by - ay, 1 / len2, sc.half_width, sc.albedo_factor});
      const double pad = sc.half_width + margin;
      const int i0 = std::clamp(static_cast<int>((std::min(ax, bx) - pad - x0) * inv_cell), 0, cells - 1);
      const int i1 = std::clamp(static_cast<int>((std::max(ax, bx) + pad - x0) * inv_cell), 0, cells - 1);
      const int j0 = std::clamp(static_cast<int>((std::min(ay, by) - pad - x0) * inv_cell), 0, cells - 1);
      const int j1 = std::clamp(static_cast<int>((std::max(ay, by) + pad - x0) * inv_cell), 0, cells - 1);
      const Seg& sg = segs.back();
      for (int j = j0; j <= j1; ++j)
        for (int i = i0; i <= i1; ++i) {
          // Only the cells the thickened segment reaches (centre within pad + half a diagonal).
          const double qx = x0 + (i + 0.5) * cell - sg.ax, qy = x0 + (j + 0.5) * cell - sg.ay;
          const double t = std::clamp((qx * sg.dx + qy * sg.dy) * sg.inv_len2, 0.0, 1.0);
          const double reach = pad + 0.7072 * cell;
          if (std::pow(qx - t * sg.dx, 2) + std::pow(qy - t * sg.dy, 2) > reach * reach) continue;
          lists[static_cast<size_t>(j * cells + i)].push_back(static_cast<int>(segs.size() - 1));
        }
    }
    start.assign(1, 0);
    for (const auto& l : lists) {
      items.insert(items.end(), l.begin(), l.end());
      start.push_back(static_cast<int>(items.size()));
    }
  }

  // Albedo factor at x; `near` is set when a segment passes within `margin` of its edge.
  double factor(const Vec3& x, double margin, bool& near) const {
    const Vec3 q = x - c;
    const double px = q.dot(u), py = q.dot(v);
    const int i = std::clamp(static_cast<int>((px - x0) * inv_cell), 0, cells - 1);
    const int j = std::clamp(static_cast<int>((py - x0) * inv_cell), 0, cells - 1);
    const size_t cell = static_cast<size_t>(j * cells + i);
    double f = 1.0;
    for (int k = start[cell]; k < start[cell + 1]; ++k) {
      const Seg& s = segs[static_cast<size_t>(items[static_cast<size_t>(k)])];
      const double t = std::clamp(((px - s.ax) * s.dx + (py - s.ay) * s.dy) * s.inv_len2, 0.0, 1.0);
      const double ex = px - s.ax - t * s.dx, ey = py - s.ay - t * s.dy;
      const double d2 = ex * ex + ey * ey;
      if (d2 < s.half_width * s.half_width) f *= s.factor;
      // |d - half_width| < margin, without the square root.
      const double lo = std::max(0.0, s.half_width - margin), hi = s.half_width + margin;
      if (d2 < hi * hi && d2 > lo * lo) near = true;
    }
    return f;
  }
};

// --- one-bounce indirect light ------------------------------------------------------------
//
// Every visible disc and cylinder wall carries a coarse grid of nodes (discs: a square grid in
// their plane, walls: angle x height). Each node is a Lambertian patch whose radiosity is its
// direct light, albedo x (sun cosine if the sun reaches its centre + sky); the irradiance it
// sends to a node of another primitive is B A cos_r cos_e / (pi r^2 + A) (the point-to-patch
// form factor, kept finite at contact). Visibility between patches is their mutual facing
// only (both cosines positive): exact for a convex wall and its plane, and the Bit Carousel's
// exchanges are walls (hub, bolts, glove) with the planes they stand on. Two parallel discs
// facing the same way exchange nothing, and are skipped. Patches covered within 30 mm along
// their normal (the face under the hub or a bolt head) do not emit. A shaded hit adds its
// diffuse albedo times the irradiance interpolated bilinearly from its primitive's nodes.
struct IndirectGrid {
  bool disc = true;
  int prim = -1;
  Vec3 c, u, v, n;
  double radius = 0, length = 0;
  int ni = 0, nj = 0;    // disc: along u, along v; wall: around, along the axis
  double cell = 0;       // disc: node spacing (m)
  std::vector<float> E;  // irradiance per node, in units of the sun's

  Vec3 node(int i, int j, Vec3& normal) const {
    if (disc) {
      normal = n;
      return c + (-radius + (i + 0.5) * cell) * u + (-radius + (j + 0.5) * cell) * v;
    }
    const double a = (i + 0.5) * 2 * std::numbers::pi / ni, h = (j + 0.5) * length / nj;
    normal = std::cos(a) * u + std::sin(a) * v;
    return c + radius * normal + h * n;
  }
  double node_area(int i, int j) const {
    if (!disc) return 2 * std::numbers::pi * radius / ni * length / nj;
    Vec3 nn;
    const Vec3 q = node(i, j, nn) - c;
    return q.squaredNorm() <= radius * radius ? cell * cell : 0.0;  // emitters: nodes inside the disc
  }
  double lookup(const Vec3& x) const {
    const Vec3 q = x - c;
    double fi, fj;
    if (disc) {
      fi = (q.dot(u) + radius) / cell - 0.5;
      fj = (q.dot(v) + radius) / cell - 0.5;
    } else {
      double a = std::atan2(q.dot(v), q.dot(u));
      if (a < 0) a += 2 * std::numbers::pi;
      fi = a / (2 * std::numbers::pi) * ni - 0.5;
      fj = q.dot(n) / length * nj - 0.5;
    }
    fj = std::clamp(fj, 0.0, nj - 1.0);
    const int j0 = std::min(static_cast<int>(fj), nj - 1), j1 = std::min(j0 + 1, nj - 1);
    int i0, i1;
    if (disc) {
      fi = std::clamp(fi, 0.0, ni - 1.0);
      i0 = std::min(static_cast<int>(fi), ni - 1);
      i1 = std::min(i0 + 1, ni - 1);
    } else {  // periodic around the wall
      if (fi < 0) fi += ni;
      i0 = static_cast<int>(fi) % ni;
      i1 = (i0 + 1) % ni;
    }
    const double wi = fi - std::floor(fi), wj = fj - j0;
    auto at = [&](int i, int j) { return static_cast<double>(E[static_cast<size_t>(j * ni + i)]); };
    return (1 - wj) * ((1 - wi) * at(i0, j0) + wi * at(i1, j0)) + wj * ((1 - wi) * at(i0, j1) + wi * at(i1, j1));
  }
};

// Key bit of a corner that asks for its pixels to be supersampled (thin scratches and the
// glints of a fillet are narrower than the spacing of the corners).
constexpr uint32_t kForceSupersample = 1u << 31;

// --- the tracer ----------------------------------------------------------------------------

struct MaterialParams {
  double albedo, specular, exponent, sky;
};

struct Sample {
  float radiance = 0;
  float depth = static_cast<float>(kFarDepth);
  uint32_t key = 0;
};

class Tracer {
 public:
  Tracer(const Scene& scene, const CameraModel& cam, const RayTable& rays, const Pose& T_cam_scene,
         const RenderOptions& opt)
      : scene_(scene), cam_(cam), rays_(rays), opt_(opt) {
    prims_ = scene.prims;
    T_cam_scene_ = T_cam_scene;
    const Pose T_scene_cam = T_cam_scene.inverse();
    if (opt.arm.enabled)
      for (const Prim& p : arm_occluder_prims(opt.arm, T_scene_cam)) prims_.push_back(p);
    R_ = T_scene_cam.linear();
    origin_ = T_scene_cam.translation();
    cam_z_ = T_cam_scene.linear().row(2).transpose();  // camera z axis in the scene frame
    L_ = scene.sun.direction.normalized();
    for (const Material& m : scene.materials) add_material(m);
    if (opt.held_tube.enabled) add_held_tube(T_scene_cam * opt.arm.T_cam_flange);
    grid_.build(prims_, L_, scene.sun.angular_radius_rad * 2.0 + 1e-4);
    if (opt.indirect) build_indirect();
    if (!scene.scratches.empty()) {
      scratch_grid_.assign(prims_.size(), -1);
      for (const Scratch& sc : scene.scratches) {
        if (sc.prim < 0 || sc.prim >= static_cast<int>(scene.prims.size()) || scene.prims[static_cast<size_t>(sc.prim)].shape != Shape::disc)
          throw std::invalid_argument("a scratch lies on a primitive that is not a disc");
        int& g = scratch_grid_[static_cast<size_t>(sc.prim)];
        if (g >= 0) continue;
        const Prim& p = prims_[static_cast<size_t>(sc.prim)];
        g = static_cast<int>(scratch_grids_.size());
        scratch_grids_.emplace_back();
        // The widest footprint margin any hit on this disc can ask for (see shade()).
        scratch_grids_.back().build(p, scene.scratches, sc.prim, footprint_margin((p.c - origin_).norm() + p.radius));
      }
    }
    // Sun-disc sample offsets (Vogel spiral) for the supersampled pixels' soft shadows.
    const int n2 = opt.supersample * opt.supersample;
    for (int k = 0; k < n2; ++k) {
      const double r = std::sqrt((k + 0.5) / n2) * scene.sun.angular_radius_rad;
      const double a = k * 2.399963229728653;
      sun_offsets_.emplace_back(r * std::cos(a), r * std::sin(a));
    }
  }

  void bin_tiles(const cv::Rect& area) {
    area_ = area;
    ntx_ = (area.width + kTile - 1) / kTile;
    nty_ = (area.height + kTile - 1) / kTile;
    tiles_.assign(static_cast<size_t>(ntx_ * nty_), {});
    // Bounds in undistorted normalised coordinates: pinhole projection maps the convex hull of
    // a primitive's box corners onto a convex set that contains the primitive's image.
    struct NBox {
      double x0, x1, y0, y1;
      bool all;
      bool none = false;
    };
    std::vector<NBox> pboxes;
    const Pose& T_cam_scene = T_cam_scene_;
    bool any_in_front = false;
    for (const Prim& p : prims_) {
      NBox b{kInf, -kInf, kInf, -kInf, false};
      if (!p.visible) {
        pboxes.push_back({0, 0, 0, 0, false, true});
        continue;
      }
      Vec3 lo, hi;
      prim_bounds(p, lo, hi);
      int behind = 0;
      for (int k = 0; k < 8; ++k) {
        const Vec3 corner((k & 1) ? hi.x() : lo.x(), (k & 2) ? hi.y() : lo.y(), (k & 4) ? hi.z() : lo.z());
        const Vec3 pc = T_cam_scene * corner;
        if (pc.z() < 1e-4) {
          ++behind;
          continue;
        }
        b.x0 = std::min(b.x0, pc.x() / pc.z());
        b.x1 = std::max(b.x1, pc.x() / pc.z());
        b.y0 = std::min(b.y0, pc.y() / pc.z());
        b.y1 = std::max(b.y1, pc.y() / pc.z());
      }
      if (behind == 8) b.none = true;
      else if (behind > 0) b.all = true;
      if (behind < 8) any_in_front = true;
      pboxes.push_back(b);
    }
    if (!any_in_front) throw std::invalid_argument("the whole scene is behind the camera (impossible pose)");
    constexpr double kPad = 1e-6;
    for (int ty = 0; ty < nty_; ++ty)
      for (int tx = 0; tx < ntx_; ++tx) {
        const int i0 = area.x + tx * kTile, i1 = std::min(area.x + area.width, i0 + kTile);
        const int j0 = area.y + ty * kTile, j1 = std::min(area.y + area.height, j0 + kTile);
        double x0 = kInf, x1 = -kInf, y0 = kInf, y1 = -kInf;
        auto take = [&](int i, int j) {
          const float* n = rays_.corner(i, j);
          x0 = std::min(x0, static_cast<double>(n[0]));
          x1 = std::max(x1, static_cast<double>(n[0]));
          y0 = std::min(y0, static_cast<double>(n[1]));
          y1 = std::max(y1, static_cast<double>(n[1]));
        };
        for (int i = i0; i <= i1; ++i) {
          take(i, j0);
          take(i, j1);
        }
        for (int j = j0; j <= j1; ++j) {
          take(i0, j);
          take(i1, j);
        }
        auto& list = tiles_[static_cast<size_t>(ty * ntx_ + tx)];
        for (size_t k = 0; k < pboxes.size(); ++k) {
          const NBox& b = pboxes[k];
          if (b.none) continue;
          if (b.all || (b.x0 <= x1 + kPad && b.x1 >= x0 - kPad && b.y0 <= y1 + kPad && b.y1 >= y0 - kPad))
            list.push_back(static_cast<int>(k));
        }
      }
    tabulate_sand(area);
  }

  // Shades the ray through undistorted normalised coordinates (nx, ny) with sun direction L.
  Sample shade(double nx, double ny, int tile, const Vec3& L) const {
    Vec3 d = R_ * Vec3(nx, ny, 1.0);
    d.normalize();
    double tbest = kInf;
    int best = -1, best_sub = 0;
    for (int pi : tiles_[static_cast<size_t>(tile)]) {
      int sub = 0;
      const double t = intersect(prims_[static_cast<size_t>(pi)], scene_, origin_, d, tbest, sub);
      if (t < tbest) {
        tbest = t;
        best = pi;
        best_sub = sub;
      }
    }
    Sample s;
    if (best < 0) {
      s.radiance = static_cast<float>(opt_.background);
      return s;
    }
    const Prim& p = prims_[static_cast<size_t>(best)];
    const Vec3 x = origin_ + tbest * d;
    s.depth = static_cast<float>(tbest * d.dot(cam_z_));
    Vec3 N = surface_normal(p, x);
    if (N.dot(d) > 0) N = -N;
    int mat = p.material;
    double albedo_override = -1;
    if (p.shape == Shape::disc && best_sub == 1) mat = p.inner_material;
    if (p.texture >= 0) {
      const TagTexture& tex = scene_.tags[static_cast<size_t>(p.texture)];
      mat = best_sub ? tex.white_material : tex.black_material;
    } else if (p.texture == static_cast<int>(Texture::terrain)) {
      // One noise field gives both the albedo (0.15-0.35) and, through its gradient, the
      // bump-mapped normal of the sand ripples and grains.
      double gx, gy;
      const double h0 = sand(sand_, x.x(), x.y(), gx, gy);
      albedo_override = std::clamp(0.25 + 0.11 * h0, 0.15, 0.35);
      constexpr double amp = 4e-4;  // bump height scale (m per unit of noise)
      gx *= amp;
      gy *= amp;
      N = (N - gx * p.u - gy * p.n.cross(p.u)).normalized();
    }
    bool force = false;
    if (p.shape == Shape::disc && p.fillet_m > 0) {
      // Rounded outer edge: the normal turns outward along a quarter circle.
      const Vec3 q = x - p.c;
      const double r = q.norm(), s0 = (r - (p.radius - p.fillet_m)) / p.fillet_m;
      if (s0 > 0 && r > 0) {
        const double sn = std::min(1.0, s0);
        N = (std::sqrt(1 - sn * sn) * N + sn * (q / r)).normalized();
        force = true;
      }
    }
    const MaterialParams& m = mats_[static_cast<size_t>(mat)];
    double albedo = albedo_override >= 0 ? albedo_override : m.albedo;
    if (!scratch_grid_.empty() && scratch_grid_[static_cast<size_t>(best)] >= 0)
      albedo *= scratch_grids_[static_cast<size_t>(scratch_grid_[static_cast<size_t>(best)])].factor(x, footprint_margin(tbest), force);
    double rad = m.sky * (albedo + m.specular);
    const double NL = N.dot(L);
    bool lit = false;
    if (NL > 0) {
      lit = !grid_.occluded(prims_, scene_, x + 1e-7 * N, L, best);
      if (lit) {
        double spec = 0;
        if (m.specular > 0) {
          const Vec3 H = (L - d).normalized();
          const double NH = std::max(0.0, N.dot(H));
          spec = m.specular * (m.exponent + 8.0) / 8.0 * std::pow(NH, m.exponent);
        }
        rad += NL * (albedo + spec);
      }
    }
    if (!indirect_of_.empty() && indirect_of_[static_cast<size_t>(best)] >= 0) {
      const IndirectGrid& g = indirect_[static_cast<size_t>(indirect_of_[static_cast<size_t>(best)])];
      // The side the grid's normals face (discs: +n; walls: the outside).
      if (g.disc ? N.dot(g.n) > 0 : best_sub == 0) rad += albedo * g.lookup(x);
    }
    s.radiance = static_cast<float>(rad);
    s.key = (static_cast<uint32_t>(best + 1) << 4) | (static_cast<uint32_t>(best_sub & 7) << 1) | (lit ? 1u : 0u);
    if (force) s.key |= kForceSupersample;
    return s;
  }

  int tile_of(int i, int j) const {  // i, j: corner or pixel coordinates on the sensor
    const int li = std::clamp(i - area_.x, 0, area_.width - 1), lj = std::clamp(j - area_.y, 0, area_.height - 1);
    return (lj / kTile) * ntx_ + li / kTile;
  }

  // (c, s): cosine and sine of the pixel's rotation of the sun-disc pattern.
  Vec3 jittered_sun(int k, double c, double s) const {
    const auto& o = sun_offsets_[static_cast<size_t>(k)];
    return (L_ + (c * o.x() - s * o.y()) * grid_.e1 + (s * o.x() + c * o.y()) * grid_.e2).normalized();
  }

  const Vec3& sun() const { return L_; }
  double indirect_ms() const { return indirect_ms_; }
  int indirect_nodes() const { return indirect_nodes_; }

 private:
  void build_indirect() {
    const auto t0 = std::chrono::steady_clock::now();
    indirect_of_.assign(prims_.size(), -1);
    constexpr double kMinCell = 0.004;  // m
    constexpr int kMaxNodes = 1000;     // per primitive
    for (size_t pi = 0; pi < scene_.prims.size(); ++pi) {
      const Prim& p = prims_[pi];
      if (!p.visible || p.texture != static_cast<int>(Texture::none)) continue;
      if (p.shape != Shape::disc && p.shape != Shape::cylinder) continue;
      IndirectGrid g;
      g.prim = static_cast<int>(pi);
      g.disc = p.shape == Shape::disc;
      g.c = p.c;
      g.n = p.n.normalized();
      g.u = (p.u - p.u.dot(g.n) * g.n).normalized();
      g.v = g.n.cross(g.u);
      g.radius = p.radius;
      g.length = p.length;
      if (g.disc) {
        g.cell = std::max(kMinCell, 2 * p.radius / std::sqrt(static_cast<double>(kMaxNodes)));
        g.ni = g.nj = std::max(2, static_cast<int>(std::ceil(2 * p.radius / g.cell)));
        g.cell = 2 * p.radius / g.ni;
      } else {
        const double around = 2 * std::numbers::pi * p.radius;
        const double cell = std::max(kMinCell, std::sqrt(around * p.length / kMaxNodes));
        g.ni = std::max(6, static_cast<int>(std::ceil(around / cell)));
        g.nj = std::max(1, static_cast<int>(std::ceil(p.length / cell)));
      }
      g.E.assign(static_cast<size_t>(g.ni * g.nj), 0.0f);
      indirect_of_[pi] = static_cast<int>(indirect_.size());
      indirect_.push_back(std::move(g));
    }
    // Emitters: position, normal, B * A (radiosity times area), A.
    struct Emitter {
      Vec3 x, n;
      double BA, A;
    };
    std::vector<std::vector<Emitter>> emitters(indirect_.size());
    for (size_t gi = 0; gi < indirect_.size(); ++gi) {
      const IndirectGrid& g = indirect_[gi];
      const Prim& p = prims_[static_cast<size_t>(g.prim)];
      for (int j = 0; j < g.nj; ++j)
        for (int i = 0; i < g.ni; ++i) {
          const double A = g.node_area(i, j);
          if (A <= 0) continue;
          Vec3 n;
          const Vec3 x = g.node(i, j, n);
          if (covered(x, n, g.prim)) continue;
          int mat = p.material;
          if (g.disc && (x - p.c).squaredNorm() < p.inner_radius * p.inner_radius) mat = p.inner_material;
          const MaterialParams& m = mats_[static_cast<size_t>(mat)];
          double e = m.sky;
          const double NL = n.dot(L_);
          if (NL > 0 && !grid_.occluded(prims_, scene_, x + 1e-7 * n, L_, g.prim)) e += NL;
          emitters[gi].push_back({x, n, m.albedo * e * A, A});
        }
    }
    parallel_for(static_cast<int>(indirect_.size()), opt_.threads, [&](int gr) {
      IndirectGrid& g = indirect_[static_cast<size_t>(gr)];
      for (size_t ge = 0; ge < indirect_.size(); ++ge) {
        if (static_cast<int>(ge) == gr) continue;  // a disc or a convex wall does not light itself
        const IndirectGrid& h = indirect_[ge];
        if (g.disc && h.disc && g.n.dot(h.n) > 0.9999) continue;  // parallel planes facing the same way
        for (int j = 0; j < g.nj; ++j)
          for (int i = 0; i < g.ni; ++i) {
            Vec3 nr;
            const Vec3 xr = g.node(i, j, nr);
            double E = 0;
            for (const Emitter& em : emitters[ge]) {
              const Vec3 d = em.x - xr;
              const double r2 = d.squaredNorm();
              const double cr = nr.dot(d), ce = -em.n.dot(d);
              if (cr <= 0 || ce <= 0) continue;
              E += em.BA * cr * ce / (r2 * (std::numbers::pi * r2 + em.A));
            }
            g.E[static_cast<size_t>(j * g.ni + i)] += static_cast<float>(E);
          }
      }
    });
    for (const auto& g : indirect_) indirect_nodes_ += g.ni * g.nj;
    indirect_ms_ = elapsed_ms(t0);
  }

  // Whether another visible primitive lies within 30 mm along the normal of (x, n).
  bool covered(const Vec3& x, const Vec3& n, int self) const {
    int sub = 0;
    for (size_t k = 0; k < prims_.size(); ++k)
      if (static_cast<int>(k) != self && prims_[k].visible &&
          intersect(prims_[k], scene_, x + 1e-7 * n, n, 0.03, sub) < kInf)
        return true;
    return false;
  }

  // A pixel footprint at distance t: a pixel that a mark touches has a corner within 0.71
  // footprints of the mark's edge (more on a surface seen obliquely; 1 covers 45 deg).
  double footprint_margin(double t) const { return t / std::min(cam_.fx, cam_.fy); }

  int add_material(const Material& m) {
    const double alpha = std::max(1e-3, m.roughness * m.roughness);
    mats_.push_back({m.albedo, m.specular, std::max(0.0, 2.0 / (alpha * alpha) - 2.0), scene_.sky_fraction});
    return static_cast<int>(mats_.size()) - 1;
  }

  // The held tube: its wall, the cap disc at the tip and a disc closing the gripper end (so no
  // ray sees the inside of the wall), all visible and casting shadows. Its materials follow the
  // scene's, so no scene primitive's material index changes.
  void add_held_tube(const Pose& T_scene_flange) {
    const HeldTube& h = opt_.held_tube;
    const Vec3 a = T_scene_flange * h.axis_from_flange_m, b = T_scene_flange * h.axis_to_flange_m;
    const int side = add_material(h.side), cap = add_material(h.cap);
    Prim wall;
    wall.shape = Shape::cylinder;
    wall.c = a;
    wall.length = (b - a).norm();
    wall.n = (b - a) / wall.length;
    wall.radius = h.radius_m;
    wall.material = wall.inner_material = side;
    prims_.push_back(wall);
    Prim end;
    end.shape = Shape::disc;
    end.radius = h.radius_m;
    end.c = b;
    end.n = wall.n;
    end.material = end.inner_material = cap;
    prims_.push_back(end);
    end.c = a;
    end.n = -wall.n;
    end.material = end.inner_material = side;
    prims_.push_back(end);
  }

  // Fills the sand lattice tables over the terrain the area's rays can hit: the scene-frame
  // x, y box of the border rays' hits on each terrain plane (a plane's visible part is bounded
  // by the image of the area's border while every border ray meets it in front of the camera;
  // otherwise the whole rectangle), padded by two cells.
  void tabulate_sand(const cv::Rect& area) {
    double x0 = kInf, x1 = -kInf, y0 = kInf, y1 = -kInf;
    auto grow = [&](const Vec3& q) {
      x0 = std::min(x0, q.x());
      x1 = std::max(x1, q.x());
      y0 = std::min(y0, q.y());
      y1 = std::max(y1, q.y());
    };
    for (const Prim& p : prims_) {
      if (p.texture != static_cast<int>(Texture::terrain) || !p.visible) continue;
      Vec3 lo, hi;
      prim_bounds(p, lo, hi);
      double px0 = kInf, px1 = -kInf, py0 = kInf, py1 = -kInf;
      bool horizon = false;
      auto hit = [&](int i, int j) {
        const float* n = rays_.corner(i, j);
        const Vec3 d = R_ * Vec3(n[0], n[1], 1.0);
        const double denom = d.dot(p.n), t = (p.c - origin_).dot(p.n) / denom;
        if (!(std::abs(denom) > 1e-12 && t > 0)) {
          horizon = true;
          return;
        }
        const Vec3 q = origin_ + t * d;
        px0 = std::min(px0, q.x());
        px1 = std::max(px1, q.x());
        py0 = std::min(py0, q.y());
        py1 = std::max(py1, q.y());
      };
      const int i0 = area.x, i1 = area.x + area.width, j0 = area.y, j1 = area.y + area.height;
      for (int i = i0; i <= i1; ++i) {
        hit(i, j0);
        hit(i, j1);
      }
      for (int j = j0; j <= j1; ++j) {
        hit(i0, j);
        hit(i1, j);
      }
      if (horizon) {
        grow(lo);
        grow(hi);
      } else {
        grow(Vec3(std::max(px0, lo.x()), std::max(py0, lo.y()), 0.0));
        grow(Vec3(std::min(px1, hi.x()), std::min(py1, hi.y()), 0.0));
      }
    }
    for (int k = 0; k < 3; ++k) {
      LatticeTable& t = sand_[k];
      t.seed = scene_.terrain_seed + static_cast<uint64_t>(k);
      if (!(x0 <= x1 && y0 <= y1)) continue;
      t.i0 = floor_int(x0 * kSandInv[k]) - 2;
      t.j0 = floor_int(y0 * kSandInv[k]) - 2;
      const int64_t w = floor_int(x1 * kSandInv[k]) + 4 - t.i0;
      const int64_t h = floor_int(y1 * kSandInv[k]) + 4 - t.j0;
      constexpr int64_t kMaxEntries = int64_t{1} << 22;  // 32 MB; beyond, shading hashes
      if (w * h > kMaxEntries) continue;
      t.w = w;
      t.h = h;
      t.v.resize(static_cast<size_t>(w * h));
      for (int64_t j = 0; j < h; ++j)
        for (int64_t i = 0; i < w; ++i) t.v[static_cast<size_t>(j * w + i)] = lattice(t.seed, t.i0 + i, t.j0 + j);
    }
  }

  const Scene& scene_;
  const CameraModel& cam_;
  const RayTable& rays_;
  const RenderOptions& opt_;
  std::vector<Prim> prims_;
  std::vector<MaterialParams> mats_;
  Pose T_cam_scene_;
  Eigen::Matrix3d R_;
  Vec3 origin_, cam_z_, L_;
  ShadowGrid grid_;
  std::vector<int> scratch_grid_;  // per primitive: index into scratch_grids_ or -1
  std::vector<ScratchGrid> scratch_grids_;
  std::vector<int> indirect_of_;  // per primitive: index into indirect_ or -1
  std::vector<IndirectGrid> indirect_;
  double indirect_ms_ = 0;
  int indirect_nodes_ = 0;
  LatticeTable sand_[3];
  std::vector<Eigen::Vector2d> sun_offsets_;
  cv::Rect area_;
  int ntx_ = 0, nty_ = 0;
  std::vector<std::vector<int>> tiles_;
};

// Depth-dependent blur: Gaussian stand-in for the defocus pillbox (sigma = c / 4, the
// pillbox's own RMS radius) in quadrature with the diffraction sigma, evaluated at a few
// sigma levels and interpolated per pixel between the two nearest levels. The levels are
// global (one grid from the frame's minimum to maximum sigma), but each strip of rows is
// blurred only at the levels its own pixels interpolate between, reading the rows around it
// from the whole image: the result is the full-frame blur, at a fraction of its cost.
cv::Mat defocus(const cv::Mat& radiance, const cv::Mat& depth, const CameraModel& cam, int threads) {
  cv::Mat sigma = frame_image(radiance.size());
  // c(z) = K |z - s| / z with K = (f/N) f/(s-f) in pixels.
  const double f = cam.focal_length_mm * 1e-3, fs = cam.focus_distance_m;
  const double K = (f / cam.f_number) * f / (fs - f) / (cam.pixel_pitch_um * 1e-6);
  const double sd2 = cam.diffraction_psf_sigma_px * cam.diffraction_psf_sigma_px;
  std::vector<double> row_min(static_cast<size_t>(depth.rows), kInf), row_max(static_cast<size_t>(depth.rows), 0.0);
  parallel_for(depth.rows, threads, [&](int y) {
    const float* z = depth.ptr<float>(y);
    float* s = sigma.ptr<float>(y);
    double lo = kInf, hi = 0;
    for (int x = 0; x < depth.cols; ++x) {
      const double zz = std::max(0.01, static_cast<double>(z[x]));
      const double c = K * std::abs(zz - fs) / zz;
      const double v = std::sqrt(c * c / 16.0 + sd2);
      s[x] = static_cast<float>(v);
      // Rays that left the scene carry no light: they do not widen the range of levels.
      if (z[x] < kFarDepth) {
        lo = std::min(lo, v);
        hi = std::max(hi, v);
      }
    }
    row_min[static_cast<size_t>(y)] = lo;
    row_max[static_cast<size_t>(y)] = hi;
  });
  double smin = *std::min_element(row_min.begin(), row_min.end());
  double smax = *std::max_element(row_max.begin(), row_max.end());
  if (smin > smax) smin = smax = std::sqrt(sd2);
  constexpr double kStep = 0.2;  // sigma spacing of the levels (px)
  const int levels = std::clamp(static_cast<int>(std::ceil((smax - smin) / kStep)) + 1, 1, 12);
  const double step = levels > 1 ? (smax - smin) / (levels - 1) : 1.0;
  auto blur_rows = [&](int k, int y0, int y1) -> cv::Mat {  // level k, rows y0..y1-1
    const double s = smin + k * step;
    const cv::Rect rows(0, y0, radiance.cols, y1 - y0);
    if (s < 0.05) return radiance(rows);
    const int ksize = 2 * static_cast<int>(std::ceil(3.5 * s)) + 1;
    cv::Mat out;
    // A sub-matrix: OpenCV takes the rows beyond it from the parent image, so the strip gets
    // exactly the full-frame result; BORDER_REPLICATE applies at the image's own edges.
    cv::GaussianBlur(radiance(rows), out, cv::Size(ksize, ksize), s, s, cv::BORDER_REPLICATE);
    return out;
  };
  if (levels == 1) return blur_rows(0, 0, radiance.rows);
  cv::Mat out = frame_image(radiance.size());
  constexpr int kStrip = 32;
  const int strips = (radiance.rows + kStrip - 1) / kStrip;
  parallel_for(strips, threads, [&](int strip) {
    const int y0 = strip * kStrip, y1 = std::min(radiance.rows, y0 + kStrip);
    int klo = levels - 2, khi = 0;
    for (int y = y0; y < y1; ++y) {
      const float* s = sigma.ptr<float>(y);
      for (int x = 0; x < radiance.cols; ++x) {
        const int k = std::clamp(static_cast<int>((s[x] - smin) / step), 0, levels - 2);
        klo = std::min(klo, k);
        khi = std::max(khi, k);
      }
    }
    std::vector<cv::Mat> blurred(static_cast<size_t>(levels));
    for (int k = klo; k <= khi + 1; ++k) blurred[static_cast<size_t>(k)] = blur_rows(k, y0, y1);
    for (int y = y0; y < y1; ++y) {
      const float* s = sigma.ptr<float>(y);
      float* o = out.ptr<float>(y);
      for (int x = 0; x < out.cols; ++x) {
        const double lf = (s[x] - smin) / step;
        const int k = std::clamp(static_cast<int>(lf), 0, levels - 2);
        const double w = std::clamp(lf - k, 0.0, 1.0);
        const float* b0 = blurred[static_cast<size_t>(k)].ptr<float>(y - y0);
        const float* b1 = blurred[static_cast<size_t>(k + 1)].ptr<float>(y - y0);
        o[x] = static_cast<float>((1 - w) * b0[x] + w * b1[x]);
      }
    }
  });
  return out;
}

void apply_photometry(cv::Mat& img, const CameraModel& cam, const cv::Rect& roi, bool vignetting, int threads = 1) {
  parallel_for(img.rows, threads, [&](int y) {
    float* p = img.ptr<float>(y);
    for (int x = 0; x < img.cols; ++x) {
      const double v = vignetting ? cam.vignetting_at(roi.x + x, roi.y + y) : 1.0;
      p[x] = static_cast<float>(p[x] * cam.sun_albedo1_e_per_s * v);
    }
  });
}

cv::Rect sensor_roi(const CameraModel& cam, cv::Rect roi) {
  const cv::Rect full(0, 0, cam.width, cam.height);
  if (roi.empty()) return full;
  const cv::Rect r = roi & full;
  if (r != roi) throw std::invalid_argument("render ROI lies outside the sensor");
  return r;
}

}  // namespace

namespace {

// Undistorted normalised (x, y) whose Brown-Conrady image is (tx, ty): Newton on the forward
// model with its analytic Jacobian from the start value in (x, y); converges to 1e-15 in a few steps.
void undistort(const CameraModel& cam, double tx, double ty, double& x, double& y) {
  for (int it = 0; it < 30; ++it) {
    const double r2 = x * x + y * y;
    const double rad = 1 + r2 * (cam.k1 + r2 * (cam.k2 + r2 * cam.k3));
    const double drad = cam.k1 + r2 * (2 * cam.k2 + 3 * cam.k3 * r2);
    const double xd = x * rad + 2 * cam.p1 * x * y + cam.p2 * (r2 + 2 * x * x);
    const double yd = y * rad + cam.p1 * (r2 + 2 * y * y) + 2 * cam.p2 * x * y;
    const double fx = xd - tx, fy = yd - ty;
    if (fx * fx + fy * fy < 1e-30) break;
    const double a = rad + 2 * x * x * drad + 2 * cam.p1 * y + 6 * cam.p2 * x;
    const double b = 2 * x * y * drad + 2 * cam.p1 * x + 2 * cam.p2 * y;
    const double c = 2 * x * y * drad + 2 * cam.p1 * x + 2 * cam.p2 * y;
    const double e = rad + 2 * y * y * drad + 6 * cam.p1 * y + 2 * cam.p2 * x;
    const double det = a * e - b * c;
    x -= (e * fx - b * fy) / det;
    y -= (-c * fx + a * fy) / det;
  }
}

std::shared_ptr<RayTable> empty_ray_table(const CameraModel& cam) {
  auto table = std::make_shared<RayTable>();
  table->width = cam.width;
  table->height = cam.height;
  table->nxy.resize(static_cast<size_t>(cam.width + 1) * static_cast<size_t>(cam.height + 1) * 2);
  return table;
}

}  // namespace

std::shared_ptr<const RayTable> make_ray_table(const CameraModel& cam, int threads) {
  auto table = empty_ray_table(cam);
  // Each corner warm-started from the neighbouring one.
  parallel_for(cam.height + 1, threads, [&](int j) {
    double x = 0, y = 0;
    for (int i = 0; i <= cam.width; ++i) {
      const double tx = (i - 0.5 - cam.cx) / cam.fx, ty = (j - 0.5 - cam.cy) / cam.fy;
      if (i == 0) {
        x = tx;
        y = ty;
      }
      undistort(cam, tx, ty, x, y);
      float* out = &table->nxy[(static_cast<size_t>(j) * static_cast<size_t>(cam.width + 1) + static_cast<size_t>(i)) * 2];
      out[0] = static_cast<float>(x);
      out[1] = static_cast<float>(y);
    }
  });
  return table;
}

std::shared_ptr<const RayTable> derive_ray_table(const RayTable& base_rays, const CameraModel& base,
                                                 const CameraModel& cam, int threads) {
  if (base_rays.width != cam.width || base_rays.height != cam.height || base.width != cam.width ||
      base.height != cam.height)
    throw std::invalid_argument("derive_ray_table: the cameras differ in size");
  constexpr int kStep = 8;
  const int W = cam.width + 1, H = cam.height + 1;  // corners
  const int gw = (W - 1 + kStep - 1) / kStep + 1, gh = (H - 1 + kStep - 1) / kStep + 1;
  auto node = [&](int g, int n) { return std::min(g * kStep, n - 1); };
  // Exact difference (cam minus base) on the grid nodes, both solved in double.
  std::vector<double> delta(static_cast<size_t>(gw) * static_cast<size_t>(gh) * 2);
  parallel_for(gh, threads, [&](int gj) {
    const int j = node(gj, H);
    for (int gi = 0; gi < gw; ++gi) {
      const int i = node(gi, W);
      const float* s = base_rays.corner(i, j);
      double bx = s[0], by = s[1], x = s[0], y = s[1];
      undistort(base, (i - 0.5 - base.cx) / base.fx, (j - 0.5 - base.cy) / base.fy, bx, by);
      undistort(cam, (i - 0.5 - cam.cx) / cam.fx, (j - 0.5 - cam.cy) / cam.fy, x, y);
      double* d = &delta[(static_cast<size_t>(gj) * static_cast<size_t>(gw) + static_cast<size_t>(gi)) * 2];
      d[0] = x - bx;
      d[1] = y - by;
    }
  });
  auto table = empty_ray_table(cam);
  parallel_for(H, threads, [&](int j) {
    const int gj = std::min(j / kStep, gh - 2);
    const int j0 = node(gj, H), j1 = node(gj + 1, H);
    const double v = j1 > j0 ? static_cast<double>(j - j0) / (j1 - j0) : 0.0;
    for (int i = 0; i < W; ++i) {
      const int gi = std::min(i / kStep, gw - 2);
      const int i0 = node(gi, W), i1 = node(gi + 1, W);
      const double u = i1 > i0 ? static_cast<double>(i - i0) / (i1 - i0) : 0.0;
      const double* d00 = &delta[(static_cast<size_t>(gj) * static_cast<size_t>(gw) + static_cast<size_t>(gi)) * 2];
      const double* d10 = d00 + 2;
      const double* d01 = d00 + 2 * static_cast<size_t>(gw);
      const double* d11 = d01 + 2;
      const float* s = base_rays.corner(i, j);
      float* out = &table->nxy[(static_cast<size_t>(j) * static_cast<size_t>(W) + static_cast<size_t>(i)) * 2];
      for (int k = 0; k < 2; ++k)
        out[k] = static_cast<float>(s[k] + (1 - v) * ((1 - u) * d00[k] + u * d10[k]) + v * ((1 - u) * d01[k] + u * d11[k]));
    }
  });
  return table;
}

HeldTube held_tube_from_icd(const Icd& icd, const Material& side) {
  const HandEye& he = icd.hand_eye;
  if (!(he.grasped_tube_radius_m > 0) || (he.grasped_tube_axis_to - he.grasped_tube_axis_from).norm() <= 0)
    throw std::invalid_argument("the ICD hand-eye model gives no grasped_tube (radius and axis length must be > 0)");
  const auto cap = icd.os_container.materials.find("tube_cap");
  if (cap == icd.os_container.materials.end())
    throw std::invalid_argument("the os_container target model has no material 'tube_cap'");
  HeldTube h;
  h.enabled = true;
  h.axis_from_flange_m = he.grasped_tube_axis_from;
  h.axis_to_flange_m = he.grasped_tube_axis_to;
  h.radius_m = he.grasped_tube_radius_m;
  h.cap = cap->second;
  h.side = side;
  return h;
}

Irradiance render_irradiance(const Scene& scene, const CameraModel& cam, const RayTable& rays,
                             const Pose& T_cam_scene, const RenderOptions& opt) {
  const auto t0 = std::chrono::steady_clock::now();
  if (rays.width != cam.width || rays.height != cam.height)
    throw std::invalid_argument("ray table was built for another camera size");
  if (opt.supersample < 1) throw std::invalid_argument("supersample must be >= 1");
  const cv::Rect roi = sensor_roi(cam, opt.roi);
  // Blur needs a margin of real pixels around the requested window.
  const int margin = opt.blur ? 10 : 0;
  const cv::Rect area = cv::Rect(roi.x - margin, roi.y - margin, roi.width + 2 * margin, roi.height + 2 * margin) &
                        cv::Rect(0, 0, cam.width, cam.height);

  Tracer tracer(scene, cam, rays, T_cam_scene, opt);
  tracer.bin_tiles(area);

  // Bands of rows, each in two passes. Pass 1: shade every pixel corner of the band once
  // (shared by the four pixels around it; a band's last corner row is shaded again as the
  // next band's first, which keeps the bands independent). Pass 2: a pixel whose corners see
  // the same surface, material and sun visibility is the mean of its corners; any other pixel
  // is supersampled on a stratified n x n grid, each sample with its own point on the sun
  // disc (soft shadow edges).
  const int cw = area.width + 1;
  cv::Mat radiance = frame_image(area.size()), depth = frame_image(area.size());
  std::vector<long> ss_count(static_cast<size_t>(area.height), 0);
  const int n = opt.supersample;
  constexpr int kBand = 32;
  const int bands = (area.height + kBand - 1) / kBand;
  parallel_for(bands, opt.threads, [&](int band) {
    const int ly0 = band * kBand, ly1 = std::min(area.height, ly0 + kBand);
    std::vector<Sample> corners(static_cast<size_t>(ly1 - ly0 + 1) * static_cast<size_t>(cw));
    for (int lj = ly0; lj <= ly1; ++lj) {
      const int j = area.y + lj;
      Sample* row = &corners[static_cast<size_t>(lj - ly0) * static_cast<size_t>(cw)];
      for (int li = 0; li < cw; ++li) {
        const int i = area.x + li;
        const float* nc = rays.corner(i, j);
        row[li] = tracer.shade(nc[0], nc[1], tracer.tile_of(i, j), tracer.sun());
      }
    }
    for (int ly = ly0; ly < ly1; ++ly) {
      float* rad = radiance.ptr<float>(ly);
      float* dep = depth.ptr<float>(ly);
      const int y = area.y + ly;
      for (int lx = 0; lx < area.width; ++lx) {
        const int x = area.x + lx;
        const Sample& s00 = corners[static_cast<size_t>(ly - ly0) * static_cast<size_t>(cw) + static_cast<size_t>(lx)];
        const Sample& s10 = (&s00)[1];
        const Sample& s01 = (&s00)[cw];
        const Sample& s11 = (&s00)[cw + 1];
        // Corners that see the same surface, material and sun visibility; whether any of them
        // asks for samples (a mark or glint nearby).
        constexpr uint32_t kSurface = ~kForceSupersample;
        const uint32_t k00 = s00.key & kSurface;
        const bool same = k00 == (s10.key & kSurface) && k00 == (s01.key & kSurface) && k00 == (s11.key & kSurface);
        const bool forced = ((s00.key | s10.key | s01.key | s11.key) & kForceSupersample) != 0;
        if (same && !forced) {
          rad[lx] = 0.25f * (s00.radiance + s10.radiance + s01.radiance + s11.radiance);
          dep[lx] = 0.25f * (s00.depth + s10.depth + s01.depth + s11.depth);
          continue;
        }
        ++ss_count[static_cast<size_t>(ly)];
        // A pixel supersampled only because a mark or glint may cross it (its corners agree)
        // needs area, not edge, accuracy: n/2 x n/2 samples, spread over the sun-disc pattern.
        const int ns = same ? std::max(1, n / 2) : n;
        const int sun_stride = (n * n) / (ns * ns);
        const float* c00 = rays.corner(x, y);
        const float* c10 = rays.corner(x + 1, y);
        const float* c01 = rays.corner(x, y + 1);
        const float* c11 = rays.corner(x + 1, y + 1);
        const int tile = tracer.tile_of(x, y);
        // Per-pixel rotation of the sun-disc pattern, from the pixel position (deterministic).
        const double rot = static_cast<double>(mix64(static_cast<uint64_t>(y) * 100003ULL + static_cast<uint64_t>(x)) >> 11) *
                           (2 * std::numbers::pi / 9007199254740992.0);
        const double rot_c = std::cos(rot), rot_s = std::sin(rot);
        double acc = 0, dacc = 0;
        for (int sy = 0; sy < ns; ++sy) {
          const double fy = (sy + 0.5) / ns;
          for (int sx = 0; sx < ns; ++sx) {
            const double fx = (sx + 0.5) / ns;
            const double w00 = (1 - fx) * (1 - fy), w10 = fx * (1 - fy), w01 = (1 - fx) * fy, w11 = fx * fy;
            const double nx = w00 * c00[0] + w10 * c10[0] + w01 * c01[0] + w11 * c11[0];
            const double ny = w00 * c00[1] + w10 * c10[1] + w01 * c01[1] + w11 * c11[1];
            const Sample s = tracer.shade(nx, ny, tile, tracer.jittered_sun((sy * ns + sx) * sun_stride, rot_c, rot_s));
            acc += s.radiance;
            dacc += s.depth;
          }
        }
        rad[lx] = static_cast<float>(acc / (ns * ns));
        dep[lx] = static_cast<float>(dacc / (ns * ns));
      }
    }
  });
  Irradiance out;
  for (long c : ss_count) out.stats.supersampled_pixels += c;
  out.stats.indirect_ms = tracer.indirect_ms();
  out.stats.indirect_nodes = tracer.indirect_nodes();
  out.stats.trace_ms = elapsed_ms(t0);

  const auto t1 = std::chrono::steady_clock::now();
  cv::Mat img = opt.blur ? defocus(radiance, depth, cam, opt.threads) : radiance;
  out.stats.blur_ms = elapsed_ms(t1);
  const cv::Rect inner(roi.x - area.x, roi.y - area.y, roi.width, roi.height);
  // A full-sensor render has no margin: its images are the result as they are.
  const bool whole = inner == cv::Rect(0, 0, area.width, area.height);
  out.e_per_s = whole ? img : img(inner).clone();
  out.depth_m = whole ? depth : depth(inner).clone();
  out.roi = roi;
  apply_photometry(out.e_per_s, cam, roi, opt.vignetting, opt.threads);
  out.stats.total_ms = elapsed_ms(t0);
  return out;
}

std::vector<Prim> arm_occluder_prims(const ArmOccluders& a, const Pose& T_scene_cam) {
  if (!a.enabled) return {};
  // T_a_b maps b into a: the flange in the scene is the camera's pose times the flange's pose
  // in the camera frame.
  const Pose T_scene_flange = T_scene_cam * a.T_cam_flange;
  Prim box;
  box.shape = Shape::box;
  box.u = T_scene_cam.linear().col(0);
  box.n = T_scene_cam.linear().col(2);
  box.c = T_scene_cam * Vec3(0, 0, a.housing_offset_z_m);
  box.half_u = a.housing_half_m[0];
  box.half_v = a.housing_half_m[1];
  box.half_n = a.housing_half_m[2];
  box.visible = false;
  Prim link;
  link.shape = Shape::cylinder;
  link.n = -T_scene_flange.linear().col(2);
  link.c = T_scene_flange.translation();
  link.radius = a.link_radius_m;
  link.length = a.link_length_m;
  link.visible = false;
  return {box, link};
}

bool segment_hits(const std::vector<Prim>& prims, const Scene& scene, const Vec3& from, const Vec3& to) {
  const double len = (to - from).norm();
  if (!(len > 2 * kEps)) return false;
  const Vec3 d = (to - from) / len;
  int sub = 0;
  for (const Prim& p : prims)
    if (intersect(p, scene, from, d, len - kEps, sub) < kInf) return true;
  return false;
}

Irradiance render_flat_irradiance(const CameraModel& cam, double relative_radiance, cv::Rect roi) {
  Irradiance out;
  out.roi = sensor_roi(cam, roi);
  out.e_per_s = cv::Mat(out.roi.size(), CV_32F, cv::Scalar(relative_radiance));
  out.depth_m = cv::Mat(out.roi.size(), CV_32F, cv::Scalar(cam.focus_distance_m));
  apply_photometry(out.e_per_s, cam, out.roi, true);
  return out;
}

}  // namespace sta::render
