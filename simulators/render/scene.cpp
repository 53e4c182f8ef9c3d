#include "simulators/render/scene.hpp"

#include "algorithms/geometry/pose.hpp"

#include <apriltag/apriltag.h>
#include <apriltag/tag36h11.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdlib>
#include <map>
#include <random>
#include <stdexcept>

namespace sta::render {

namespace {

// Coplanar decals (stations, glove marks, tags) sit this far above their carrier plane so
// the nearest hit is unambiguous; 10 um moves nothing measurable (< 1e-4 px).
constexpr double kDecal = 1e-5;

class Builder {
 public:
  explicit Builder(Scene& s) : s_(s) {}

  int material(const std::map<std::string, Material>& mats, const std::string& name) {
    const auto key = "icd:" + name;
    if (const auto it = ids_.find(key); it != ids_.end()) return it->second;
    const auto it = mats.find(name);
    if (it == mats.end()) throw std::invalid_argument("target model has no material '" + name + "'");
    return ids_[key] = s_.add_material(it->second);
  }
  int material(const std::string& key, const Material& m) {
    if (const auto it = ids_.find(key); it != ids_.end()) return it->second;
    return ids_[key] = s_.add_material(m);
  }

  Prim& disc(const Vec3& c, const Vec3& n, double r, int mat, double inner_r = 0.0, int inner_mat = -1) {
    Prim p;
    p.shape = Shape::disc;
    p.c = c;
    p.n = n.normalized();
    p.radius = r;
    p.inner_radius = inner_r;
    p.material = mat;
    p.inner_material = inner_mat < 0 ? mat : inner_mat;
    s_.prims.push_back(p);
    return s_.prims.back();
  }
  Prim& cylinder(const Vec3& from, const Vec3& to, double r, int mat) {
    Prim p;
    p.shape = Shape::cylinder;
    p.c = from;
    p.length = (to - from).norm();
    p.n = (to - from) / p.length;
    p.radius = r;
    p.material = mat;
    s_.prims.push_back(p);
    return s_.prims.back();
  }
  Prim& sphere(const Vec3& c, double r, int mat) {
    Prim p;
    p.shape = Shape::sphere;
    p.c = c;
    p.radius = r;
    p.material = mat;
    s_.prims.push_back(p);
    return s_.prims.back();
  }
  Prim& rect(const Vec3& c, const Vec3& n, const Vec3& u, double hu, double hv, int mat) {
    Prim p;
    p.shape = Shape::rect;
    p.c = c;
    p.n = n.normalized();
    p.u = (u - u.dot(p.n) * p.n).normalized();
    p.half_u = hu;
    p.half_v = hv;
    p.material = mat;
    s_.prims.push_back(p);
    return s_.prims.back();
  }
  Prim& box(const Vec3& c, const Vec3& n, const Vec3& u, double hu, double hv, double hn, int mat) {
    Prim& p = rect(c, n, u, hu, hv, mat);
    p.shape = Shape::box;
    p.half_n = hn;
    return p;
  }
  // A bolt: head top disc (dark socket inside the bright head) on a cylinder standing on its plane.
  void bolt(const Vec3& top, const Vec3& n, double head_r, double socket_r, double height, int head_mat,
            int socket_mat) {
    disc(top, n, head_r, head_mat, socket_r, socket_mat);
    cylinder(top - height * n.normalized(), top, head_r, head_mat);
  }

 private:
  Scene& s_;
  std::map<std::string, int> ids_;
};

Vec3 polar(double r, double deg, double z) {
  const double a = deg2rad(deg);
  return {r * std::cos(a), r * std::sin(a), z};
}

void build_bit_carousel(const BitCarouselModel& m, const SceneSpec& spec, Scene& s) {
  Builder b(s);
  const auto& mats = m.materials;
  const Vec3 z = Vec3::UnitZ();
  const int face = b.material(mats, "face"), hub = b.material(mats, "hub"), head = b.material(mats, "head");
  const int socket = b.material(mats, "socket"), station = b.material(mats, "station");
  const int glove = b.material(mats, "glove"), mark = b.material(mats, "glove_mark");
  b.disc({0, 0, m.face_z_m}, z, m.face_radius_m, face);
  b.cylinder({0, 0, m.face_z_m - 0.03}, {0, 0, m.face_z_m}, m.face_radius_m, face);
  b.disc({0, 0, m.hub_z_m}, z, m.hub_radius_m, hub);
  b.cylinder({0, 0, m.face_z_m}, {0, 0, m.hub_z_m}, m.hub_radius_m, hub);
  for (const Vec3& c : m.static_bolt_centers())
    b.bolt(c, z, m.bolt_head_radius_m, m.bolt_socket_radius_m, m.bolt_head_height_m, head, socket);
  for (const Vec3& c : m.dynamic_bolt_centers(spec.hub_rotation_deg))
    b.bolt(c, z, m.bolt_head_radius_m, m.bolt_socket_radius_m, m.bolt_head_height_m, head, socket);
  for (double a : m.stations.angles_deg)
    b.disc(polar(m.stations.ring_radius_m, a, m.stations.z_m + kDecal), z, m.station_radius_m, station);
  const Vec3 g = m.glove_nominal_center_m + Vec3(spec.glove_offset_m.x(), spec.glove_offset_m.y(), 0.0);
  b.disc(g, z, m.glove_face_radius_m, glove);
  b.cylinder({g.x(), g.y(), m.face_z_m}, g, m.glove_face_radius_m, glove);
  for (const auto& o : m.glove_mark_offsets_m)
    b.disc(g + Vec3(o.x(), o.y(), kDecal), z, m.glove_mark_radius_m, mark);
}

void build_os_container(const OsContainerModel& m, const SceneSpec& spec, Scene& s) {
  Builder b(s);
  const auto& mats = m.materials;
  const Vec3 z = Vec3::UnitZ();
  const int face = b.material(mats, "face"), slot = b.material(mats, "slot"), chamfer = b.material(mats, "chamfer");
  const int cap = b.material(mats, "tube_cap"), core = b.material(mats, "tube_core");
  const int bolt = b.material(mats, "bolt"), plate = b.material(mats, "plate");
  Prim& dome = b.disc({0, 0, 0}, z, m.face_radius_m, face);
  dome.shape = Shape::paraboloid;
  dome.curvature = m.curvature_radius_m;
  const double rim_z = m.dome_z(m.face_radius_m);
  b.cylinder({0, 0, rim_z - 0.03}, {0, 0, rim_z}, m.face_radius_m, face);
  std::vector<bool> occupied(static_cast<size_t>(m.slot_count()), false);
  for (int i : spec.occupied_slots)
    if (i >= 0 && i < m.slot_count()) occupied[static_cast<size_t>(i)] = true;
  for (int i = 0; i < m.slot_count(); ++i) {
    const Vec3 top = m.slot_center(i);
    const double r = std::hypot(top.x(), top.y());
    const double bottom = m.dome_z(r + m.chamfer_radius_m) - 0.001;
    b.disc(top, z, m.chamfer_radius_m, chamfer, m.hole_radius_m, slot);
    b.cylinder({top.x(), top.y(), bottom}, top, m.chamfer_radius_m, chamfer);
    if (occupied[static_cast<size_t>(i)]) {
      const Vec3 cap_c = top + m.tube_protrusion_m * z;
      b.disc(cap_c, z, m.tube_cap_radius_m, cap, m.tube_core_radius_m, core);
      b.cylinder(top, cap_c, m.tube_cap_radius_m, cap);
    }
  }
  const double br = m.distractor_bolts.ring_radius_m;
  for (double a : m.distractor_bolts.angles_deg) {
    const Vec3 base = polar(br, a, m.dome_z(br));
    const Vec3 top = base + m.distractor_head_height_m * z;
    b.disc(top, z, m.distractor_head_radius_m, bolt, m.distractor_socket_radius_m, slot);
    const double bottom = m.dome_z(br + m.distractor_head_radius_m) - 0.001;
    b.cylinder({top.x(), top.y(), bottom}, top, m.distractor_head_radius_m, bolt);
  }
  // Plates lie tangent to the dome at their centre, 1 mm thick.
  for (const OsPlate& p : m.plates) {
    const double r = p.center_m.norm();
    const Vec3 n = Vec3(p.center_m.x() / m.curvature_radius_m, p.center_m.y() / m.curvature_radius_m, 1.0).normalized();
    const Vec3 c = Vec3(p.center_m.x(), p.center_m.y(), m.dome_z(r)) + 0.0005 * n;
    b.box(c, n, polar(1.0, p.angle_deg, 0.0), p.size_m.x() / 2, p.size_m.y() / 2, 0.0005, plate);
  }
}

// tag36h11: the black square is 8 cells, the texture 10 (a white ring of one cell).
constexpr double kTagOuterPerBlack = 10.0 / 8.0;

const TagBoardModel& tag_board(const Icd& icd, const std::string& target) {
  if (target == "os_lid") return icd.os_lid;
  if (target == "workbench") return icd.workbench;
  throw std::invalid_argument("target '" + target + "' is not a tag board");
}

// Adds tag `id` as a textured rect (white ring included) centred at c, rotated by rot_deg about z.
void add_tag(Builder& b, Scene& s, apriltag_family_t* family, int id, double size_m, const Vec3& c, double rot_deg,
             int ink, int board) {
  if (id < 0 || static_cast<uint32_t>(id) >= family->ncodes)
    throw std::invalid_argument("tag id " + std::to_string(id) + " is not in tag36h11");
  image_u8_t* img = apriltag_to_image(family, static_cast<uint32_t>(id));
  TagTexture tex;
  tex.cells = img->width;
  tex.black_material = ink;
  tex.white_material = board;
  for (int y = 0; y < img->height; ++y)
    for (int x = 0; x < img->width; ++x) tex.white.push_back(img->buf[y * img->stride + x] > 127 ? 1 : 0);
  // size_m is the black square's edge: width_at_border cells; the texture adds the white ring.
  const double cell = size_m / family->width_at_border;
  // image_u8_destroy is not exported by the Debian library; it is these two frees.
  std::free(img->buf);
  std::free(img);
  s.tags.push_back(std::move(tex));
  const double a = deg2rad(rot_deg);
  Prim& p = b.rect(c, Vec3::UnitZ(), Vec3(std::cos(a), std::sin(a), 0), cell * s.tags.back().cells / 2,
                   cell * s.tags.back().cells / 2, board);
  p.texture = static_cast<int>(s.tags.size()) - 1;
  p.casts_shadow = false;
}

// x0, x1, y0, y1 of the layout: every tag's centre +- its size, and the origin.
std::array<double, 4> layout_extent(const TagBoardModel& m) {
  std::array<double, 4> e{0, 0, 0, 0};
  for (const TagMarker& t : m.tags) {
    e[0] = std::min(e[0], t.center_m.x() - t.size_m);
    e[1] = std::max(e[1], t.center_m.x() + t.size_m);
    e[2] = std::min(e[2], t.center_m.y() - t.size_m);
    e[3] = std::max(e[3], t.center_m.y() + t.size_m);
  }
  return e;
}

void build_tag_board(const TagBoardModel& m, const TagClutter& clutter, Scene& s) {
  if (m.family != "tag36h11") throw std::invalid_argument("tag family '" + m.family + "' is not supported (tag36h11 only)");
  Builder b(s);
  const int board = b.material("board", {m.background_albedo, 0.0, 1.0});
  const int ink = b.material("ink", {0.03, 0.0, 1.0});
  const auto [x0, x1, y0, y1] = layout_extent(m);
  const double margin = 0.04;
  Prim& face = b.rect({(x0 + x1) / 2, (y0 + y1) / 2, -kDecal}, Vec3::UnitZ(), Vec3::UnitX(), (x1 - x0) / 2 + margin,
                      (y1 - y0) / 2 + margin, board);
  face.casts_shadow = false;
  apriltag_family_t* family = tag36h11_create();
  try {
    for (const TagMarker& t : m.tags) add_tag(b, s, family, t.id, t.size_m, t.center_m, 0.0, ink, board);
    // Stray tags sit a decal above the board: beside it they float on their own white ring.
    for (const StrayTag& t : clutter.strays)
      add_tag(b, s, family, t.id, t.size_m, t.center_m + Vec3(0, 0, kDecal), t.rotation_deg, ink, board);
  } catch (...) {
    tag36h11_destroy(family);
    throw;
  }
  tag36h11_destroy(family);
  if (!clutter.occluders.empty()) {
    const int mat = b.material("occluder", {0.25, 0.3, 0.4});  // anodised metal, cable sheath: a little sheen
    for (const Prim& p : occluder_prims(clutter.occluders, mat)) s.prims.push_back(p);
  }
}

void build_rga(const RgaModel& m, const SceneSpec& spec, Scene& s) {
  Builder b(s);
  const auto& mats = m.materials;
  const int tube = b.material(mats, "tube"), glove = b.material(mats, "glove"), terrain = b.material(mats, "terrain");
  Prim& ground = b.rect({0, 0, 0}, Vec3::UnitZ(), Vec3::UnitX(), 2.0, 2.0, terrain);
  ground.texture = static_cast<int>(Texture::terrain);
  ground.casts_shadow = false;
  const Pose& T = spec.T_terrain_rga;
  const Vec3 ax = T.linear().col(0);
  auto at = [&](double x) -> Vec3 { return T * Vec3(x, 0, 0); };
  b.cylinder(at(m.tube_from_x_m), at(m.tube_to_x_m), m.tube_radius_m, tube);
  if (m.tube_end_cap == "hemisphere") b.sphere(at(m.tube_from_x_m), m.tube_radius_m, tube);
  b.cylinder(at(m.glove_from_x_m), at(m.glove_to_x_m), m.glove_radius_m, glove);
  b.disc(at(m.glove_from_x_m), ax, m.glove_radius_m, glove);
  b.disc(at(m.glove_to_x_m), ax, m.glove_radius_m, glove);
  // Pebbles: partly sunk spheres, kept off the tube so they never bury the target.
  std::mt19937_64 rng(spec.terrain_seed);
  std::uniform_real_distribution<double> U(0.0, 1.0);
  std::vector<int> pebble_mats;
  for (int k = 0; k < 5; ++k)
    pebble_mats.push_back(b.material("pebble" + std::to_string(k), {0.15 + 0.05 * k, 0.02, 0.8}));
  const Vec3 a0 = at(m.tube_from_x_m - m.tube_radius_m), a1 = at(m.glove_to_x_m);
  for (int k = 0; k < 220; ++k) {
    const double r = 0.0015 + 0.0065 * std::pow(U(rng), 2.0);
    const Vec3 c(-0.30 + 0.60 * U(rng), -0.30 + 0.60 * U(rng), r * (-0.6 + 0.8 * U(rng)));
    const Eigen::Vector2d p(c.x(), c.y()), e0(a0.x(), a0.y()), e1(a1.x(), a1.y());
    const double t = std::clamp((p - e0).dot(e1 - e0) / (e1 - e0).squaredNorm(), 0.0, 1.0);
    const int mat = pebble_mats[static_cast<size_t>(U(rng) * 4.999)];
    if ((p - (e0 + t * (e1 - e0))).norm() < r + m.glove_radius_m + 0.004) continue;
    b.sphere(c, r, mat);
  }
}

}  // namespace

int Scene::add_material(const Material& m) {
  materials.push_back(m);
  return static_cast<int>(materials.size()) - 1;
}

bool is_known_target(const std::string& target) {
  return std::any_of(kTargetNames.begin(), kTargetNames.end(), [&](const char* t) { return target == t; });
}

Vec3 sun_direction(const std::string& target, double azimuth_deg, double elevation_deg) {
  const double az = deg2rad(azimuth_deg), el = deg2rad(elevation_deg);
  if (target == "rga") return {std::cos(el) * std::cos(az), std::cos(el) * std::sin(az), std::sin(el)};
  return {std::cos(el) * std::sin(az), std::sin(el), std::cos(el) * std::cos(az)};
}

SceneSpec random_scene_spec(const Icd& icd, const std::string& target, uint64_t seed) {
  if (!is_known_target(target)) throw std::invalid_argument("unknown target '" + target + "'");
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> U(0.0, 1.0);
  auto sym = [&](double half) { return (2.0 * U(rng) - 1.0) * half; };
  SceneSpec s;
  s.target = target;
  // Sun uniform over the upper hemisphere (uniform in solid angle).
  s.sun_elevation_deg = rad2deg(std::asin(U(rng)));
  s.sun_azimuth_deg = sym(180.0);
  const auto& bc = icd.bit_carousel;
  s.hub_rotation_deg = bc.hub_rotation_nominal_deg + sym(bc.hub_rotation_tolerance_deg);
  s.glove_offset_m = {sym(bc.glove_mechanical_error_m), sym(bc.glove_mechanical_error_m)};
  for (int i = 0; i < icd.os_container.slot_count(); ++i)
    if (U(rng) < 0.5) s.occupied_slots.push_back(i);
  // RGA: random heading, axis inclined within the ICD maximum, partly buried.
  const RgaModel& rga = icd.rga;
  const double yaw = deg2rad(sym(180.0));
  const double incl = deg2rad(sym(rga.max_axis_inclination_deg));
  s.rga_burial_m = U(rng) * rga.max_partially_buried_m;
  const Vec3 axis(std::cos(yaw) * std::cos(incl), std::sin(yaw) * std::cos(incl), std::sin(incl));
  const Vec3 y = Vec3::UnitZ().cross(axis).normalized();
  Eigen::Matrix3d R;
  R.col(0) = axis;
  R.col(1) = y;
  R.col(2) = axis.cross(y);
  // Height: the lowest point of tube and glove lies burial_m below the terrain.
  double zmin = 1e9;
  for (const auto& [x, rho] : {std::pair{rga.tube_from_x_m, rga.tube_radius_m}, {rga.tube_to_x_m, rga.tube_radius_m},
                               {rga.glove_from_x_m, rga.glove_radius_m}, {rga.glove_to_x_m, rga.glove_radius_m}})
    zmin = std::min(zmin, x * std::sin(incl) - rho * std::cos(incl));
  const Vec3 t(sym(0.01), sym(0.01), -s.rga_burial_m - zmin);
  s.T_terrain_rga = make_pose(R, t);
  s.terrain_seed = rng();
  return s;
}

std::vector<Prim> occluder_prims(const std::vector<Occluder>& occluders, int material) {
  std::vector<Prim> out;
  for (const Occluder& o : occluders) {
    Prim p;
    p.material = p.inner_material = material;
    p.visible = o.visible;
    if (o.shape == Shape::cylinder) {
      // A closed rod: the wall and a disc at each end.
      p.shape = Shape::cylinder;
      p.c = o.a;
      p.length = (o.b - o.a).norm();
      p.n = (o.b - o.a) / p.length;
      p.radius = o.radius_m;
      out.push_back(p);
      for (const auto& [c, n] : {std::pair{o.a, Vec3(-p.n)}, std::pair{o.b, p.n}}) {
        Prim d = p;
        d.shape = Shape::disc;
        d.c = c;
        d.n = n;
        d.length = 0;
        out.push_back(d);
      }
    } else {
      p.shape = Shape::box;
      p.c = o.c;
      p.n = o.n.normalized();
      p.u = (o.u - o.u.dot(p.n) * p.n).normalized();
      p.half_u = o.half_u;
      p.half_v = o.half_v;
      p.half_n = o.half_n;
      out.push_back(p);
    }
  }
  return out;
}

TagClutter random_tag_clutter(const Icd& icd, const std::string& target, const Vec3& sun_dir, uint64_t seed) {
  const TagBoardModel& m = tag_board(icd, target);
  const TagBoardModel& other = &m == &icd.os_lid ? icd.workbench : icd.os_lid;
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> U(0.0, 1.0);
  auto in = [&](double lo, double hi) { return lo + (hi - lo) * U(rng); };
  auto pick_tag = [&]() -> const TagMarker& { return m.tags[static_cast<size_t>(U(rng) * 0.999999 * m.tags.size())]; };
  auto in_plane = [&](double deg) { return Vec3(std::cos(deg2rad(deg)), std::sin(deg2rad(deg)), 0.0); };
  TagClutter c;
  if (m.tags.empty()) return c;
  // Visible occluders, crossing a tag (or a corner of it) so that some of it is hidden.
  if (U(rng) < 0.7) {
    const int n = U(rng) < 0.5 ? 1 : 2;
    for (int k = 0; k < n; ++k) {
      const TagMarker& t = pick_tag();
      Occluder o;
      if (U(rng) < 0.6) {
        o.kind = "rod";
        o.radius_m = in(0.002, 0.006);
        const Vec3 p = t.center_m + Vec3(in(-0.6, 0.6) * t.size_m, in(-0.6, 0.6) * t.size_m, o.radius_m + in(0.003, 0.040));
        const Vec3 d = in_plane(in(-180, 180));
        const double half = in(0.05, 0.15);
        o.a = p - half * d;
        o.b = p + half * d;
      } else {
        // A gripper finger: a 16 x 50 x 12 mm bar reaching in over a tag corner from outside.
        o.kind = "finger";
        o.shape = Shape::box;
        const double corner = deg2rad(45.0 + 90.0 * std::floor(in(0, 4)));
        const Vec3 out(std::cos(corner), std::sin(corner), 0.0);
        const double half_len = 0.025;
        o.half_u = half_len;
        o.half_v = 0.008;
        o.half_n = 0.006;
        o.u = out;
        o.n = Vec3::UnitZ();
        // Its tip over the black square, a little inside the corner.
        const Vec3 tip = t.center_m + out * (t.size_m / 2 * std::sqrt(2.0) * in(0.3, 1.0));
        o.c = tip + out * half_len + Vec3(0, 0, in(0.010, 0.060));
      }
      c.occluders.push_back(o);
    }
  }
  // A shadow-only cable whose shadow crosses a tag: it lies `h` above the board along the sun
  // ray through a point of the tag (the sun must be in front of the board for a shadow).
  const Vec3 L = sun_dir.normalized();
  if (U(rng) < 0.5 && L.z() > 0.15) {
    const TagMarker& t = pick_tag();
    const double h = in(0.03, 0.15);
    const Vec3 p = t.center_m + Vec3(in(-0.4, 0.4) * t.size_m, in(-0.4, 0.4) * t.size_m, 0.0);
    const Vec3 q = p + L * (h / L.z());
    Occluder o;
    o.kind = "cable";
    o.visible = false;
    o.radius_m = in(0.003, 0.010);
    const Vec3 d = in_plane(in(-180, 180));
    o.a = q - 0.2 * d;
    o.b = q + 0.2 * d;
    c.occluders.push_back(o);
  }
  // Stray tags, clear of the layout's tags (white rings 3 mm apart), within 5 cm of the layout
  // (the board's margin is 4 cm: beyond it a stray floats on its own white ring).
  const auto [x0, x1, y0, y1] = layout_extent(m);
  auto place = [&](StrayTag st) {
    const double r = st.size_m / 2 * kTagOuterPerBlack * std::sqrt(2.0);  // any rotation
    for (int attempt = 0; attempt < 200; ++attempt) {
      const Vec3 p(in(x0 - 0.05, x1 + 0.05), in(y0 - 0.05, y1 + 0.05), 0.0);
      bool clear = true;
      for (const TagMarker& t : m.tags) {
        const double h = t.size_m / 2 * kTagOuterPerBlack + r + 0.003;
        clear &= std::abs(p.x() - t.center_m.x()) > h || std::abs(p.y() - t.center_m.y()) > h;
      }
      for (const StrayTag& o : c.strays)
        clear &= (p - o.center_m).norm() > r + o.size_m / 2 * kTagOuterPerBlack * std::sqrt(2.0) + 0.003;
      if (!clear) continue;
      st.center_m = p;
      c.strays.push_back(st);
      return;
    }
  };
  if (U(rng) < 0.4 && !other.tags.empty()) {
    StrayTag st;
    const TagMarker& t = other.tags[static_cast<size_t>(U(rng) * 0.999999 * other.tags.size())];
    st.id = t.id;
    st.size_m = t.size_m;
    st.rotation_deg = in(-180, 180);
    st.origin = "other_layout";
    place(st);
  }
  if (U(rng) < 0.4) {
    StrayTag st;
    auto used = [&](int id) {
      for (const auto* b : {&m, &other})
        for (const TagMarker& t : b->tags)
          if (t.id == id) return true;
      return false;
    };
    do st.id = static_cast<int>(in(0, 587)); while (st.id > 586 || used(st.id));  // tag36h11 has 587 codes
    st.size_m = in(0.020, 0.040);
    st.rotation_deg = in(-180, 180);
    st.origin = "foreign";
    place(st);
  }
  return c;
}

Scene build_scene(const Icd& icd, const SceneSpec& spec) {
  Scene s;
  s.target = spec.target;
  s.sky_fraction = icd.camera.sky_fraction;
  s.sun.direction = sun_direction(spec.target, spec.sun_azimuth_deg, spec.sun_elevation_deg);
  s.terrain_seed = spec.terrain_seed;
  if (spec.target == "bit_carousel") build_bit_carousel(icd.bit_carousel, spec, s);
  else if (spec.target == "os_container") build_os_container(icd.os_container, spec, s);
  else if (spec.target == "os_lid") build_tag_board(icd.os_lid, spec.clutter, s);
  else if (spec.target == "workbench") build_tag_board(icd.workbench, spec.clutter, s);
  else if (spec.target == "rga") {
    build_rga(icd.rga, spec, s);
    s.T_scene_target = spec.T_terrain_rga;
  } else
    throw std::invalid_argument("unknown target '" + spec.target + "'");
  return s;
}

Scene build_world_scene(const Icd& icd, const std::vector<PlacedTarget>& targets) {
  if (targets.empty()) throw std::invalid_argument("a world needs at least one target");
  Scene world;
  for (size_t k = 0; k < targets.size(); ++k) {
    const PlacedTarget& t = targets[k];
    if (t.spec.target == "rga")
      throw std::invalid_argument("the rga cannot be placed in a world scene (its sand lives in its terrain frame): use build_scene");
    const Scene s = build_scene(icd, t.spec);
    const Pose& T = t.T_world_target;
    const Eigen::Matrix3d R = T.linear();
    if (k == 0) {
      world.target = s.target;
      world.sun = s.sun;
      world.sun.direction = R * s.sun.direction;
      world.sky_fraction = s.sky_fraction;
      world.terrain_seed = s.terrain_seed;
      world.T_scene_target = T * s.T_scene_target;
    }
    const int mat0 = static_cast<int>(world.materials.size()), tag0 = static_cast<int>(world.tags.size());
    const int prim0 = static_cast<int>(world.prims.size());
    world.materials.insert(world.materials.end(), s.materials.begin(), s.materials.end());
    for (TagTexture tex : s.tags) {
      tex.black_material += mat0;
      tex.white_material += mat0;
      world.tags.push_back(std::move(tex));
    }
    for (Prim p : s.prims) {
      p.c = T * p.c;
      p.n = R * p.n;
      p.u = R * p.u;
      p.material += mat0;
      p.inner_material += mat0;
      if (p.texture >= 0) p.texture += tag0;
      world.prims.push_back(p);
    }
    for (Scratch sc : s.scratches) {
      sc.prim += prim0;
      sc.a = T * sc.a;
      sc.b = T * sc.b;
      world.scratches.push_back(sc);
    }
  }
  return world;
}

void prim_bounds(const Prim& p, Vec3& lo, Vec3& hi) {
  auto disc_ext = [](const Vec3& n, double r) {
    return Vec3(r * std::sqrt(std::max(0.0, 1 - n.x() * n.x())), r * std::sqrt(std::max(0.0, 1 - n.y() * n.y())),
                r * std::sqrt(std::max(0.0, 1 - n.z() * n.z())));
  };
  const Vec3 v = p.n.cross(p.u);
  switch (p.shape) {
    case Shape::disc: {
      const Vec3 e = disc_ext(p.n, p.radius);
      lo = p.c - e;
      hi = p.c + e;
      return;
    }
    case Shape::cylinder: {
      const Vec3 e = disc_ext(p.n, p.radius);
      const Vec3 end = p.c + p.length * p.n;
      lo = p.c.cwiseMin(end) - e;
      hi = p.c.cwiseMax(end) + e;
      return;
    }
    case Shape::sphere:
      lo = p.c - Vec3::Constant(p.radius);
      hi = p.c + Vec3::Constant(p.radius);
      return;
    case Shape::paraboloid: {
      const Vec3 e = disc_ext(p.n, p.radius);
      const Vec3 rim = p.c - p.n * (p.radius * p.radius / (2 * p.curvature));
      lo = p.c.cwiseMin(rim) - e;
      hi = p.c.cwiseMax(rim) + e;
      return;
    }
    case Shape::rect:
    case Shape::box: {
      const double hn = p.shape == Shape::box ? p.half_n : 0.0;
      const Vec3 e = p.u.cwiseAbs() * p.half_u + v.cwiseAbs() * p.half_v + p.n.cwiseAbs() * hn;
      lo = p.c - e;
      hi = p.c + e;
      return;
    }
  }
}

}  // namespace sta::render
