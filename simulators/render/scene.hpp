// Scene description for the ray tracer: analytic primitives built from the ICD target models,
// plus the per-capture random parameters (hub rotation, glove error, occupancy, RGA placement,
// sun). Pure data and pure functions: no file I/O.
#pragma once

#include "algorithms/model/icd_types.hpp"

#include <Eigen/Core>
#include <cstdint>
#include <string>
#include <vector>

namespace sta::render {

using Vec3 = Eigen::Vector3d;

enum class Shape : uint8_t {
  disc,        // plane disc, optional inner disc of another material (bolt socket inside head)
  cylinder,    // open side wall between c and c + length * n
  sphere,
  paraboloid,  // cap z = -r^2 / (2 curvature) along n from vertex c, r <= radius
  rect,        // plane rectangle (u, v = n x u), optionally carrying an AprilTag texture
  box          // closed box (u, v, n axes, half extents half_u, half_v, half_n)
};

// Textures a primitive may carry (rect only).
enum class Texture : int8_t { none = -1, terrain = -2 };  // >= 0: index into Scene::tags

struct Prim {
  Shape shape = Shape::disc;
  Vec3 c = Vec3::Zero();
  Vec3 n = Vec3::UnitZ();
  Vec3 u = Vec3::UnitX();
  double radius = 0.0;
  double inner_radius = 0.0;  // disc: r < inner_radius uses inner_material
  double length = 0.0;        // cylinder
  double half_u = 0.0, half_v = 0.0, half_n = 0.0;  // rect / box
  double curvature = 0.0;     // paraboloid radius of curvature
  int material = 0;
  int inner_material = 0;
  int texture = -1;           // see Texture
  bool visible = true;        // false: only casts shadows (arm, camera housing)
  bool casts_shadow = true;
  // disc: width of a rounded outer edge (effects: specular): over r in [radius - fillet_m,
  // radius] the normal tilts outward along a quarter circle, from 0 to 90 deg (bump-mapped:
  // the disc stays flat).
  double fillet_m = 0.0;
};

// A thin straight mark on a plane disc (effects: scratches): hits within half_width of the
// segment a-b (scene frame, in the disc's plane) have their diffuse albedo multiplied by
// albedo_factor (below 1: a groove or grime; above 1: bare metal under a coating).
struct Scratch {
  int prim = -1;
  Vec3 a = Vec3::Zero(), b = Vec3::Zero();
  double half_width = 0.0;
  double albedo_factor = 1.0;
};

// A real tag36h11 code as a grid of cells, row 0 at the top (+v), white border included.
struct TagTexture {
  int cells = 0;
  std::vector<uint8_t> white;  // cells x cells, 1 = white
  int black_material = 0, white_material = 0;
};

struct Sun {
  Vec3 direction = Vec3::UnitZ();          // unit, toward the sun, scene frame
  double angular_radius_rad = 0.00305;     // Mars: about 0.35 deg apparent diameter
};

struct Scene {
  std::string target;
  std::vector<Material> materials;
  std::vector<Prim> prims;
  std::vector<TagTexture> tags;
  Sun sun;
  double sky_fraction = 0.02;
  uint64_t terrain_seed = 0;
  std::vector<Scratch> scratches;
  // Where the target's own frame sits in the scene frame: identity for the vertical faces; for
  // the rga the scene frame is the terrain (z = terrain normal) and this is the tube's pose.
  Pose T_scene_target = Pose::Identity();
  int add_material(const Material& m);
};

// Clutter in front of a tag board (os_lid, workbench), target frame (z out of the board):
// objects that hide parts of tags from the camera and cast shadows across them. A
// shadow-only caster stands for something outside the view (a cable, a neighbouring rig)
// whose shadow still falls on the board.
struct Occluder {
  std::string kind;                 // rod, finger (visible) or cable (shadow only)
  Shape shape = Shape::cylinder;    // cylinder (a -> b, radius) or box (c, u, n, half extents)
  Vec3 a = Vec3::Zero(), b = Vec3::Zero();
  double radius_m = 0.0;
  Vec3 c = Vec3::Zero(), u = Vec3::UnitX(), n = Vec3::UnitZ();
  double half_u = 0.0, half_v = 0.0, half_n = 0.0;
  bool visible = true;              // false: casts a shadow only
};

// A tag that is not the layout's, printed near the board: the localizer must ignore it.
struct StrayTag {
  int id = 0;
  double size_m = 0.0;              // black square edge
  Vec3 center_m = Vec3::Zero();     // on the board plane
  double rotation_deg = 0.0;        // about the board normal (0: upright)
  std::string origin;               // "other_layout" (an id of the other board) or "foreign"
};

struct TagClutter {
  std::vector<Occluder> occluders;
  std::vector<StrayTag> strays;
  [[nodiscard]] bool empty() const { return occluders.empty() && strays.empty(); }
};

// The random parameters of one capture.
struct SceneSpec {
  std::string target;
  double hub_rotation_deg = 0.0;                          // bit_carousel
  Eigen::Vector2d glove_offset_m = Eigen::Vector2d::Zero();  // bit_carousel: true minus nominal
  std::vector<int> occupied_slots;                        // os_container
  Pose T_terrain_rga = Pose::Identity();                  // rga: tube pose on the terrain
  double rga_burial_m = 0.0;
  uint64_t terrain_seed = 1;                              // rga terrain texture and pebbles
  // Sun: elevation above the horizon, azimuth from the face normal (+z) toward +x for the
  // vertical faces (up = +y); from +x toward +y for the terrain (up = +z).
  double sun_azimuth_deg = 0.0;
  double sun_elevation_deg = 45.0;
  TagClutter clutter;                                     // os_lid / workbench; empty by default
};

bool is_known_target(const std::string& target);

// Draws every random parameter of a capture from `seed` (std::mt19937_64, explicitly seeded):
// hub rotation uniform within the tolerance, glove error uniform within +-mechanical error per
// axis, OS occupancy (each slot full with probability 1/2), RGA placement, sun uniform over the
// upper hemisphere. Throws std::invalid_argument for an unknown target.
SceneSpec random_scene_spec(const Icd& icd, const std::string& target, uint64_t seed);

// Draws the clutter of a tag-board capture from `seed`, with the sun toward `sun_dir`
// (target frame): with probability 0.7 one or two visible occluders (a rod 3-40 mm clear of the
// board across a tag, or a gripper finger over a tag corner), both casting shadows; with
// probability 0.5 (sun in front of the board) a shadow-only cable 3-15 cm up along the sun ray
// through a tag; with probability 0.4 each a stray tag of the other layout and one of an id in
// neither layout, placed within 5 cm of the layout's tags and clear of them. Throws
// std::invalid_argument for a target that is not a tag board.
TagClutter random_tag_clutter(const Icd& icd, const std::string& target, const Vec3& sun_dir, uint64_t seed);

// The primitives of the occluders (what build_scene adds for them), in the target frame.
std::vector<Prim> occluder_prims(const std::vector<Occluder>& occluders, int material);

// Sun direction in the scene frame (see SceneSpec for the angle conventions).
Vec3 sun_direction(const std::string& target, double azimuth_deg, double elevation_deg);

// Builds the primitives of a target. Throws std::invalid_argument for an unknown target.
Scene build_scene(const Icd& icd, const SceneSpec& spec);

// A target with its scene parameters, placed in a world frame (the arm base frame).
struct PlacedTarget {
  SceneSpec spec;
  Pose T_world_target = Pose::Identity();
};

// Several targets in one scene whose frame is the world: each target's own scene (build_scene)
// moved to where T_world_target puts it, its materials, tags and scratches renumbered, so a
// simulated bench can hold the OS lid beside the OS container, or the workbench. The sun is the
// first target's, carried into the world frame; scene.target names the first target. The rga
// cannot be placed (its sand texture lives in its own terrain frame: use build_scene):
// std::invalid_argument, as for an empty list or an unknown target.
Scene build_world_scene(const Icd& icd, const std::vector<PlacedTarget>& targets);

// Axis-aligned bounds of a primitive in the scene frame.
void prim_bounds(const Prim& p, Vec3& lo, Vec3& hi);

}  // namespace sta::render
