#include "protocol/icd/icd_loader.hpp"

#include "algorithms/geometry/pose.hpp"

#include <cmath>
#include <cstdlib>

#ifndef STA_DEFAULT_ICD_DIR
#define STA_DEFAULT_ICD_DIR "config/icd"
#endif

namespace sta {

namespace {

Material parse_material(const YamlNode& n) {
  Material m;
  m.albedo = n["albedo"].as_non_negative();
  m.specular = n.has("specular") ? n["specular"].as_non_negative() : 0.0;
  m.roughness = n.has("roughness") ? n["roughness"].as_positive() : 1.0;
  if (m.albedo > 1.0) n["albedo"].fail("albedo must be at most 1");
  return m;
}

std::map<std::string, Material> parse_materials(const YamlNode& n) {
  std::map<std::string, Material> out;
  for (const auto& key : n.keys()) out[key] = parse_material(n[key]);
  return out;
}

BoltRing parse_ring(const YamlNode& n, bool with_z = true) {
  BoltRing r;
  r.ring_radius_m = n["ring_radius_m"].as_positive();
  if (with_z) r.z_m = n["z_m"].as_double();
  r.angles_deg = n["angles_deg"].as_doubles();
  if (r.angles_deg.empty()) n["angles_deg"].fail("expected at least one angle");
  return r;
}

// Throws naming the first of `keys` missing from `materials`.
void require_materials(const YamlNode& node, const std::map<std::string, Material>& materials,
                       std::initializer_list<const char*> keys) {
  for (const char* k : keys)
    if (!materials.count(k)) throw ConfigError(node.file(), node.path() + "." + k, "missing required key");
}

void require_name(const YamlNode& root, const std::string& expected) {
  const std::string name = root["name"].as_string();
  if (name != expected) root["name"].fail("expected '" + expected + "', got '" + name + "'");
}

}  // namespace

CameraModel parse_camera_model(const YamlNode& root) {
  CameraModel c;
  c.name = root["name"].as_string();
  const std::string model = root["model"].as_string();
  if (model != "pinhole_brown_conrady") root["model"].fail("unsupported camera model '" + model + "'");
  c.width = root["resolution"]["width"].as_int();
  c.height = root["resolution"]["height"].as_int();
  if (c.width <= 0) root["resolution"]["width"].fail("expected a positive integer");
  if (c.height <= 0) root["resolution"]["height"].fail("expected a positive integer");
  c.pixel_pitch_um = root["pixel_pitch_um"].as_positive();
  const auto in = root["intrinsics"];
  c.fx = in["fx"].as_positive();
  c.fy = in["fy"].as_positive();
  c.cx = in["cx"].as_double();
  c.cy = in["cy"].as_double();
  const auto d = root["distortion"];
  c.k1 = d["k1"].as_double();
  c.k2 = d["k2"].as_double();
  c.p1 = d["p1"].as_double();
  c.p2 = d["p2"].as_double();
  c.k3 = d["k3"].as_double();
  if (root.has("calibration_uncertainty")) {  // absent: the calibration is taken as exact
    const auto u = root["calibration_uncertainty"];
    c.calibration_sigma.fx = u["fx"].as_non_negative();
    c.calibration_sigma.fy = u["fy"].as_non_negative();
    c.calibration_sigma.cx = u["cx"].as_non_negative();
    c.calibration_sigma.cy = u["cy"].as_non_negative();
    c.calibration_sigma.k1 = u["k1"].as_non_negative();
    c.calibration_sigma.k2 = u["k2"].as_non_negative();
  }
  const auto o = root["optics"];
  c.focal_length_mm = o["focal_length_mm"].as_positive();
  c.f_number = o["f_number"].as_positive();
  c.focus_distance_m = o["focus_distance_m"].as_positive();
  c.diffraction_psf_sigma_px = o["diffraction_psf_sigma_px"].as_non_negative();
  if (c.focus_distance_m <= c.focal_length_mm * 1e-3) o["focus_distance_m"].fail("must exceed the focal length");
  const auto s = root["sensor"];
  c.bit_depth = s["bit_depth"].as_int();
  if (c.bit_depth < 8 || c.bit_depth > 16) s["bit_depth"].fail("expected 8 to 16 bits");
  c.black_level_dn = s["black_level_dn"].as_non_negative();
  c.full_well_e = s["full_well_e"].as_positive();
  c.gain_e_per_dn = s["gain_e_per_dn"].as_positive();
  c.read_noise_e = s["read_noise_e"].as_non_negative();
  c.dark_current_e_per_s = s["dark_current_e_per_s"].as_non_negative();
  c.prnu_rms = s["prnu_rms"].as_non_negative();
  c.exposure_min_us = s["exposure_us"]["min"].as_positive();
  c.exposure_max_us = s["exposure_us"]["max"].as_positive();
  if (c.exposure_max_us < c.exposure_min_us) s["exposure_us"]["max"].fail("must not be below min");
  const auto v = root["vignetting"];
  c.vignetting_a1 = v["a1"].as_double();
  c.vignetting_a2 = v["a2"].as_double();
  const auto p = root["photometry"];
  c.sun_albedo1_e_per_s = p["sun_albedo1_e_per_s"].as_positive();
  c.sky_fraction = p["sky_fraction"].as_non_negative();
  return c;
}

HandEye parse_hand_eye(const YamlNode& root) {
  HandEye h;
  h.T_flange_cam = root["T_flange_cam"].as_pose();
  const auto tools = root["tools"];
  for (const auto& name : tools.keys()) h.tools[name].T_flange_tool = tools[name]["T_flange_tool"].as_pose();
  if (h.tools.empty()) tools.fail("expected at least one tool");
  const auto g = root["grasped_tube"];
  h.grasped_tube_axis_from = g["axis_from_m"].as_vector<3>();
  h.grasped_tube_axis_to = g["axis_to_m"].as_vector<3>();
  h.grasped_tube_radius_m = g["radius_m"].as_positive();
  return h;
}

ViewpointSet parse_viewpoints(const YamlNode& root) {
  ViewpointSet set;
  for (const auto& target : root.keys()) {
    const YamlNode t = root[target];
    TargetViewpoints tv;
    tv.tool = t["tool"].as_string();
    if (t.has("aim")) tv.aim = t["aim"].as_string();
    for (const char* name : {"far", "intermediate", "close"}) {
      if (!t.has(name)) continue;
      Viewpoint vp;
      vp.distance_m = t[name]["distance_m"].as_positive();
      vp.roll_deg = t[name].get_double("roll_deg", 0.0);
      tv.named[name] = vp;
    }
    if (t.has("camera_distance_m")) tv.camera_distance_m = t["camera_distance_m"].as_positive();
    if (t.has("views_deg")) tv.views_deg = t["views_deg"].as_doubles();
    if (tv.named.empty() && tv.views_deg.empty()) t.fail("expected named viewpoints (far/intermediate/close) or views_deg");
    if (t.has("prior_error")) {
      const YamlNode pe = t["prior_error"];
      if (pe.has("translation_m")) {  // rga form: one entry for the whole capture
        PriorError e;
        e.translation_m = pe["translation_m"].as_non_negative();
        e.rotation_deg = pe.has("axis_deg") ? pe["axis_deg"].as_non_negative() : pe["rotation_deg"].as_non_negative();
        tv.prior_error[""] = e;
      } else {
        for (const auto& vpname : pe.keys()) {
          PriorError e;
          e.translation_m = pe[vpname]["translation_m"].as_non_negative();
          e.rotation_deg = pe[vpname]["rotation_deg"].as_non_negative();
          tv.prior_error[vpname] = e;
        }
      }
    }
    set.targets[target] = tv;
  }
  return set;
}

BitCarouselModel parse_bit_carousel(const YamlNode& root) {
  require_name(root, "bit_carousel");
  BitCarouselModel m;
  m.materials = parse_materials(root["materials"]);
  require_materials(root["materials"], m.materials, {"face", "hub", "head", "socket", "station", "glove", "glove_mark"});
  m.face_radius_m = root["face"]["radius_m"].as_positive();
  m.face_z_m = root["face"]["z_m"].as_double();
  m.hub_radius_m = root["hub"]["radius_m"].as_positive();
  m.hub_z_m = root["hub"]["z_m"].as_double();
  m.hub_rotation_nominal_deg = root["hub"]["rotation_about_z_deg"]["nominal"].as_double();
  m.hub_rotation_tolerance_deg = root["hub"]["rotation_about_z_deg"]["tolerance"].as_non_negative();
  m.bolt_head_radius_m = root["bolt"]["head_radius_m"].as_positive();
  m.bolt_socket_radius_m = root["bolt"]["socket_radius_m"].as_positive();
  m.bolt_head_height_m = root["bolt"]["head_height_m"].as_non_negative();
  if (m.bolt_socket_radius_m >= m.bolt_head_radius_m)
    root["bolt"]["socket_radius_m"].fail("must be smaller than head_radius_m");
  m.static_bolts = parse_ring(root["static_bolts"]);
  m.dynamic_bolts = parse_ring(root["dynamic_bolts"]);
  m.station_radius_m = root["stations"]["radius_m"].as_positive();
  m.stations = parse_ring(root["stations"]);
  const auto g = root["glove"];
  m.glove_nominal_center_m = g["nominal_center_m"].as_vector<3>();
  m.glove_face_radius_m = g["face_radius_m"].as_positive();
  m.glove_mechanical_error_m = g["mechanical_error_m"].as_non_negative();
  m.glove_mark_radius_m = g["marks"]["radius_m"].as_positive();
  const auto offs = g["marks"]["offsets_m"];
  for (size_t i = 0; i < offs.size(); ++i) m.glove_mark_offsets_m.push_back(offs.at(i).as_vector<2>());
  return m;
}

OsContainerModel parse_os_container(const YamlNode& root) {
  require_name(root, "os_container");
  OsContainerModel m;
  m.materials = parse_materials(root["materials"]);
  require_materials(root["materials"], m.materials, {"face", "slot", "chamfer", "tube_cap", "tube_core", "bolt", "plate"});
  m.face_radius_m = root["face"]["radius_m"].as_positive();
  m.curvature_radius_m = root["face"]["curvature_radius_m"].as_positive();
  const auto s = root["slot"];
  m.hole_radius_m = s["hole_radius_m"].as_positive();
  m.chamfer_radius_m = s["chamfer_radius_m"].as_positive();
  m.top_above_dome_m = s["top_above_dome_m"].as_non_negative();
  if (m.hole_radius_m >= m.chamfer_radius_m) s["hole_radius_m"].fail("must be smaller than chamfer_radius_m");
  const auto rings = root["slots"];
  for (size_t i = 0; i < rings.size(); ++i) {
    SlotRing r;
    r.ring_radius_m = rings.at(i)["ring_radius_m"].as_positive();
    r.angles_deg = rings.at(i)["angles_deg"].as_doubles();
    m.slot_rings.push_back(r);
  }
  const auto t = root["inserted_tube"];
  m.tube_cap_radius_m = t["cap_radius_m"].as_positive();
  m.tube_core_radius_m = t["core_radius_m"].as_positive();
  m.tube_protrusion_m = t["protrusion_m"].as_non_negative();
  const auto b = root["distractors"]["bolts"];
  m.distractor_head_radius_m = b["head_radius_m"].as_positive();
  m.distractor_socket_radius_m = b["socket_radius_m"].as_positive();
  m.distractor_head_height_m = b["head_height_m"].as_non_negative();
  m.distractor_bolts = parse_ring(b, false);
  const auto plates = root["distractors"]["plates"];
  for (size_t i = 0; i < plates.size(); ++i) {
    OsPlate p;
    p.center_m = plates.at(i)["center_m"].as_vector<2>();
    p.size_m = plates.at(i)["size_m"].as_vector<2>();
    p.angle_deg = plates.at(i)["angle_deg"].as_double();
    m.plates.push_back(p);
  }
  return m;
}

RgaModel parse_rga(const YamlNode& root) {
  require_name(root, "rga");
  RgaModel m;
  m.materials = parse_materials(root["materials"]);
  require_materials(root["materials"], m.materials, {"tube", "glove", "terrain"});
  const auto t = root["tube"];
  m.tube_radius_m = t["radius_m"].as_positive();
  m.tube_from_x_m = t["from_x_m"].as_double();
  m.tube_to_x_m = t["to_x_m"].as_double();
  m.tube_end_cap = t["end_cap"].as_string();
  const auto g = root["glove"];
  m.glove_radius_m = g["radius_m"].as_positive();
  m.glove_from_x_m = g["from_x_m"].as_double();
  m.glove_to_x_m = g["to_x_m"].as_double();
  m.grasp_point_m = root["grasp_point_m"].as_vector<3>();
  m.max_axis_inclination_deg = root["placement"]["axis_inclination_deg"]["max"].as_non_negative();
  m.max_partially_buried_m = root["placement"]["partially_buried_m"]["max"].as_non_negative();
  return m;
}

namespace {

// The tag families the localizer decodes (libapriltag's tables): code count and the black
// square's width in cells (the white ring adds one cell each side).
struct TagFamilyInfo {
  const char* name;
  int codes;
  int width_at_border;
};
constexpr TagFamilyInfo kTagFamilies[] = {{"tag36h11", 587, 8}};

}  // namespace

TagBoardModel parse_tag_board(const YamlNode& root) {
  TagBoardModel m;
  m.name = root["name"].as_string();
  m.family = root["family"].as_string();
  const TagFamilyInfo* family = nullptr;
  for (const auto& f : kTagFamilies)
    if (m.family == f.name) family = &f;
  if (!family) root["family"].fail("unknown tag family '" + m.family + "' (known: tag36h11)");
  const auto tags = root["tags"];
  if (tags.size() == 0) tags.fail("expected a non-empty list of tags");
  // The printed square of a tag, white ring included: two tags' squares may touch, not overlap.
  const double outer = (family->width_at_border + 2.0) / family->width_at_border;
  for (size_t i = 0; i < tags.size(); ++i) {
    const YamlNode node = tags.at(i);
    TagMarker t;
    t.id = node["id"].as_int();
    if (t.id < 0 || t.id >= family->codes)
      node["id"].fail("tag id " + std::to_string(t.id) + " is not in " + m.family + " (0-" +
                      std::to_string(family->codes - 1) + ")");
    t.center_m = node["center_m"].as_vector<3>();
    t.size_m = node["size_m"].as_positive();
    for (size_t j = 0; j < m.tags.size(); ++j) {
      const TagMarker& o = m.tags[j];
      if (o.id == t.id) node["id"].fail("duplicate tag id " + std::to_string(t.id) + " (also tags[" + std::to_string(j) + "])");
      const double reach = outer * (t.size_m + o.size_m) / 2 - 1e-9;
      if (std::abs(t.center_m.x() - o.center_m.x()) < reach && std::abs(t.center_m.y() - o.center_m.y()) < reach &&
          std::abs(t.center_m.z() - o.center_m.z()) < 1e-6)
        node.fail("tag " + std::to_string(t.id) + " overlaps tag " + std::to_string(o.id) + " (tags[" + std::to_string(j) +
                  "]): their printed squares, white ring included, intersect");
    }
    m.tags.push_back(t);
  }
  m.background_albedo = root["background"]["albedo"].as_non_negative();
  if (root.has("tube_rest")) m.tube_rest_center_m = root["tube_rest"]["center_m"].as_vector<3>();
  return m;
}

CameraModel load_camera_model(const std::filesystem::path& file, const std::string& display_name) {
  return parse_camera_model(YamlNode::load_file(file.string(), display_name.empty() ? file.string() : display_name));
}

Icd load_icd(const std::filesystem::path& dir) {
  auto load = [&](const std::string& rel) { return YamlNode::load_file((dir / rel).string(), rel); };
  Icd icd;
  icd.camera = parse_camera_model(load("camera/sta_reference_camera.yaml"));
  icd.hand_eye = parse_hand_eye(load("arm/hand_eye.yaml"));
  icd.viewpoints = parse_viewpoints(load("arm/viewpoints.yaml"));
  icd.bit_carousel = parse_bit_carousel(load("targets/bit_carousel.yaml"));
  icd.os_container = parse_os_container(load("targets/os_container.yaml"));
  icd.rga = parse_rga(load("targets/rga.yaml"));
  icd.os_lid = parse_tag_board(load("targets/os_lid.yaml"));
  icd.workbench = parse_tag_board(load("targets/workbench.yaml"));
  for (const auto& [target, tv] : icd.viewpoints.targets)
    if (!icd.hand_eye.tools.count(tv.tool))
      throw ConfigError("arm/viewpoints.yaml", target + ".tool", "names tool '" + tv.tool + "', which arm/hand_eye.yaml does not define");
  return icd;
}

std::filesystem::path default_icd_dir() {
  if (const char* env = std::getenv("STA_ICD_DIR"); env && *env) return env;
  return STA_DEFAULT_ICD_DIR;
}

}  // namespace sta
