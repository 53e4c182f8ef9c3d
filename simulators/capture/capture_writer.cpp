#include "simulators/capture/capture_writer.hpp"

#include "algorithms/geometry/camera_projection.hpp"
#include "algorithms/geometry/pose.hpp"
#include "algorithms/geometry/viewpoint.hpp"
#include "algorithms/os_container/arm_roll.hpp"
#include "protocol/capture/capture_format.hpp"
#include "simulators/render/scene.hpp"
#include "simulators/render/sensor.hpp"

#include <opencv2/imgcodecs.hpp>

#include <unistd.h>

#include <algorithm>
#include <charconv>
#include <chrono>
#include <cmath>
#include <numbers>
#include <random>

namespace sta::sim {

namespace fs = std::filesystem;
using json = nlohmann::json;
using render::Vec3;

namespace {

using render::random_motion;

json vec_json(const Eigen::VectorXd& v) {
  json a = json::array();
  for (Eigen::Index i = 0; i < v.size(); ++i) a.push_back(v[i]);
  return a;
}

json camera_json(const CameraModel& c) {
  return {{"fx", c.fx}, {"fy", c.fy}, {"cx", c.cx}, {"cy", c.cy}, {"k1", c.k1}, {"k2", c.k2},
          {"p1", c.p1}, {"p2", c.p2}, {"k3", c.k3}};
}

json delta_json(const render::IntrinsicsDelta& d) {
  return {{"fx", d.fx}, {"fy", d.fy}, {"cx", d.cx}, {"cy", d.cy}, {"k1", d.k1}, {"k2", d.k2}};
}

// Where the centre of a window spot at (x_m, y_m) falls on the sensor (pixels).
json window_spot_json(const render::WindowGeometry& g, double x_m, double y_m) {
  const double L = g.window_distance_m;
  return json{g.cx + x_m / L * g.f_px, g.cy + y_m / L * g.f_px};
}

json window_json(const CameraModel& cam, const render::WindowState& w) {
  const render::WindowGeometry g = render::window_geometry(cam, w.window_distance_m);
  const double b = 0.5 * g.pupil_diameter_m;
  json j = {{"window_distance_m", w.window_distance_m}, {"pupil_diameter_m", g.pupil_diameter_m},
            {"beam_radius_px", b / w.window_distance_m * g.f_px}};
  json particles = json::array();
  for (const auto& p : w.dust) {
    const double r = 0.5 * p.diameter_m;
    particles.push_back({{"x_m", p.x_m}, {"y_m", p.y_m}, {"diameter_m", p.diameter_m},
                         {"centre_px", window_spot_json(g, p.x_m, p.y_m)},
                         {"peak_attenuation", render::disc_overlap_area(r, b, 0.0) / (std::numbers::pi * b * b)}});
  }
  json patches = json::array();
  for (const auto& s : w.smudges)
    patches.push_back({{"x_m", s.x_m}, {"y_m", s.y_m}, {"radius_m", s.radius_m}, {"scatter", s.scatter},
                       {"halo_sigma_px", s.halo_sigma_px}, {"centre_px", window_spot_json(g, s.x_m, s.y_m)},
                       {"radius_px", s.radius_m / w.window_distance_m * g.f_px}});
  if (!w.dust.empty() || w.smudges.empty()) j["particles"] = particles;
  if (!w.smudges.empty()) j["patches"] = patches;
  return j;
}

struct PlannedView {
  Pose T_base_flange;  // arm telemetry (the arm's actual pose)
  Pose T_base_cam;
};

// Per-tag ground truth of a tag-board capture: every tag of the layout and every stray tag,
// with where its black square's corners fall, how much of it the camera sees past the
// occluders, how much lies in shadow and at what angle it is seen.
json tag_truth(const Icd& icd, const std::string& target, const render::Scene& scene, const render::SceneSpec& spec,
               const CameraModel& cam, const Pose& T_cam_scene, const render::RenderOptions& ro, bool clutter) {
  const TagBoardModel& board = target == "os_lid" ? icd.os_lid : icd.workbench;
  const Pose T_scene_cam = T_cam_scene.inverse();
  const Vec3 eye = T_scene_cam.translation();
  const Vec3 L = scene.sun.direction.normalized();
  std::vector<render::Prim> sight, shadow = render::arm_occluder_prims(ro.arm, T_scene_cam);
  for (const render::Prim& p : render::occluder_prims(spec.clutter.occluders, 0)) {
    if (p.visible) sight.push_back(p);
    if (p.casts_shadow) shadow.push_back(p);
  }
  struct Entry {
    int id;
    double size, rot_deg;
    Vec3 c;
    std::string role;
  };
  std::vector<Entry> tags;
  for (const TagMarker& t : board.tags) tags.push_back({t.id, t.size_m, 0.0, t.center_m, "layout"});
  for (const render::StrayTag& t : spec.clutter.strays) tags.push_back({t.id, t.size_m, t.rotation_deg, t.center_m, t.origin});
  auto in_image = [&](const Vec3& x_scene, Eigen::Vector2d& px) {
    const Vec3 pc = T_cam_scene * x_scene;
    if (pc.z() <= 1e-6) return false;
    px = project_point(cam, Eigen::Vector3d(pc));
    return px.x() >= -0.5 && px.y() >= -0.5 && px.x() <= cam.width - 0.5 && px.y() <= cam.height - 0.5;
  };
  auto seen = [&](const Vec3& x) { return !render::segment_hits(sight, scene, eye, x); };
  auto lit = [&](const Vec3& x) { return L.z() > 0 && !render::segment_hits(shadow, scene, x, x + 10.0 * L); };
  json list = json::array();
  json in_view = json::array();
  int layout_in_view = 0;
  for (const Entry& t : tags) {
    const double a = deg2rad(t.rot_deg), h = t.size / 2;
    const Vec3 ex(std::cos(a), std::sin(a), 0), ey(-std::sin(a), std::cos(a), 0);
    auto at = [&](double u, double v) { return Vec3(t.c + h * (u * ex + v * ey)); };
    json corners_px = json::array(), corners_m = json::array();
    int in = 0, unoccluded = 0;
    for (const auto& [u, v] : {std::pair{-1.0, -1.0}, {1.0, -1.0}, {1.0, 1.0}, {-1.0, 1.0}}) {
      const Vec3 x = at(u, v);
      Eigen::Vector2d px(0, 0);
      const bool inside = in_image(x, px);
      in += inside;
      unoccluded += inside && seen(x);
      corners_m.push_back(vec_json(x));
      corners_px.push_back(inside || (T_cam_scene * x).z() > 0 ? json{px.x(), px.y()} : json(nullptr));
    }
    // A 9 x 9 grid of cell centres over the black square.
    constexpr int kGrid = 9;
    int visible = 0, shadowed = 0;
    for (int i = 0; i < kGrid; ++i)
      for (int j = 0; j < kGrid; ++j) {
        const Vec3 x = at(-1.0 + (2.0 * i + 1) / kGrid, -1.0 + (2.0 * j + 1) / kGrid);
        Eigen::Vector2d px;
        visible += in_image(x, px) && seen(x);
        shadowed += !lit(x);
      }
    const Vec3 to_eye = (eye - t.c).normalized();
    const bool whole = in == 4;
    json e = {{"id", t.id}, {"role", t.role}, {"size_m", t.size}, {"center_m", vec_json(t.c)},
              {"rotation_deg", t.rot_deg}, {"corners_m", corners_m}, {"corners_px", corners_px},
              {"in_view", whole}, {"corners_in_image", in}, {"unoccluded_corners", unoccluded},
              {"visible_fraction", static_cast<double>(visible) / (kGrid * kGrid)},
              {"shadowed_fraction", static_cast<double>(shadowed) / (kGrid * kGrid)},
              {"viewing_angle_deg", rad2deg(std::acos(std::clamp(to_eye.z(), -1.0, 1.0)))},
              {"distance_m", (eye - t.c).norm()}};
    list.push_back(e);
    if (whole) in_view.push_back(t.id);
    if (whole && t.role == "layout") ++layout_in_view;
  }
  json occ = json::array();
  for (const render::Occluder& o : spec.clutter.occluders) {
    json j = {{"kind", o.kind}, {"visible", o.visible}};
    if (o.shape == render::Shape::cylinder) {
      j["from_m"] = vec_json(o.a);
      j["to_m"] = vec_json(o.b);
      j["radius_m"] = o.radius_m;
    } else {
      j["center_m"] = vec_json(o.c);
      j["u"] = vec_json(o.u);
      j["n"] = vec_json(o.n);
      j["half_extents_m"] = {o.half_u, o.half_v, o.half_n};
    }
    occ.push_back(j);
  }
  return {{"clutter", clutter}, {"list", list}, {"in_view", in_view}, {"layout_tags_in_view", layout_in_view},
          {"occluders", occ},
          {"conventions",
           "target frame; corners of the black square in the tag's frame order (-,-), (+,-), (+,+), (-,+) (x right, y up "
           "before rotation_deg); corners_px distorted pixels, pixel centres at integers (OpenCV); in_view: all four "
           "corners in the image; visible_fraction: of a 9x9 grid over the black square, in the image and not hidden by "
           "an occluder; shadowed_fraction: of the same grid, sun blocked (occluders, arm) or behind the board; "
           "viewing_angle_deg: between the board normal and the line to the camera"}};
}

}  // namespace

Occupancy parse_occupancy(const std::string& text, int slot_count) {
  Occupancy o;
  if (text == "random") return o;
  if (text == "all" || text == "none") {
    o.mode = text == "all" ? Occupancy::Mode::all : Occupancy::Mode::none;
    return o;
  }
  o.mode = Occupancy::Mode::list;
  const std::string expected = "expected random, all, none or a comma-separated list of slots 0-" +
                               std::to_string(slot_count - 1);
  if (text.empty()) throw SimInputError("--occupancy: empty; " + expected);
  size_t at = 0;
  while (at <= text.size()) {
    const size_t comma = std::min(text.find(',', at), text.size());
    const std::string item = text.substr(at, comma - at);
    int v = -1;
    const auto [end, ec] = std::from_chars(item.data(), item.data() + item.size(), v);
    if (item.empty() || ec != std::errc() || end != item.data() + item.size())
      throw SimInputError("--occupancy: '" + item + "' is not a slot index; " + expected);
    if (v < 0 || v >= slot_count)
      throw SimInputError("--occupancy: slot " + item + " is out of range 0-" + std::to_string(slot_count - 1));
    if (std::find(o.slots.begin(), o.slots.end(), v) != o.slots.end())
      throw SimInputError("--occupancy: slot " + item + " is listed twice");
    o.slots.push_back(v);
    at = comma + 1;
  }
  std::sort(o.slots.begin(), o.slots.end());
  return o;
}

std::string occupancy_name(const Occupancy& o) {
  switch (o.mode) {
    case Occupancy::Mode::random: return "random";
    case Occupancy::Mode::all: return "all";
    case Occupancy::Mode::none: return "none";
    case Occupancy::Mode::list: return "list";
  }
  return "random";
}

CaptureSummary write_capture(const SimContext& ctx, const CaptureRequest& req, const fs::path& out) {
  const auto t_start = std::chrono::steady_clock::now();
  const Icd& icd = ctx.icd;
  if (!render::is_known_target(req.target)) throw SimInputError("unknown target '" + req.target + "'");
  if (out.empty()) throw SimInputError("no output folder given (--out)");
  if (fs::exists(out)) throw SimInputError("output folder '" + out.string() + "' already exists; not overwriting it");
  const auto world = ctx.config.T_base_target.find(req.target);
  if (world == ctx.config.T_base_target.end())
    throw SimInputError("simulation config places no '" + req.target + "' in the world");
  const Pose& T_base_world = world->second;  // target frame, or the terrain frame for rga
  const bool rga = req.target == "rga";
  const auto& tv = icd.viewpoints.targets.at(req.target);
  if (!rga && !req.T_cam_target) {
    if (req.viewpoint.empty()) throw SimInputError("no viewpoint given (--viewpoint or --pose)");
    if (!tv.named.count(req.viewpoint)) {
      std::string names;
      for (const auto& [n, v] : tv.named) names += (names.empty() ? "" : ", ") + n;
      throw SimInputError("target '" + req.target + "' has no viewpoint '" + req.viewpoint + "' (known: " + names + ")");
    }
  }
  if (rga && (req.T_cam_target || !req.viewpoint.empty()))
    throw SimInputError("rga captures are multi-view (ICD views_deg); --viewpoint and --pose do not apply");
  if (req.slot && (*req.slot < 0 || *req.slot >= icd.os_container.slot_count()))
    throw SimInputError("slot " + std::to_string(*req.slot) + " is out of range 0-" +
                        std::to_string(icd.os_container.slot_count() - 1));
  for (double e : req.exposures_us)
    if (!(e >= icd.camera.exposure_min_us && e <= icd.camera.exposure_max_us))
      throw SimInputError("exposure " + std::to_string(e) + " us is outside the camera's limits " +
                          std::to_string(icd.camera.exposure_min_us) + "-" + std::to_string(icd.camera.exposure_max_us) + " us");
  if (req.sun_elevation_deg && (*req.sun_elevation_deg < 0 || *req.sun_elevation_deg > 90))
    throw SimInputError("sun elevation must be 0-90 deg (upper hemisphere)");
  const bool os = req.target == "os_container";
  const int slot_count = icd.os_container.slot_count();
  if (!os) {
    if (req.occupancy.mode != Occupancy::Mode::random) throw SimInputError("--occupancy applies to os_container only");
    if (req.roll_deg) throw SimInputError("--roll-deg applies to os_container only");
    if (req.prior_bound_translation_m || req.prior_bound_rotation_deg || req.prior_error_exact)
      throw SimInputError("--prior-bound-translation-m, --prior-bound-rotation-deg and --prior-error-exact apply to "
                          "os_container only (the other targets' priors are the ICD's per-axis sigmas)");
  }
  if (req.prior_bound_translation_m && !(*req.prior_bound_translation_m >= 0))
    throw SimInputError("--prior-bound-translation-m must be >= 0 (got " + std::to_string(*req.prior_bound_translation_m) + ")");
  if (req.prior_bound_rotation_deg && !(*req.prior_bound_rotation_deg >= 0 && *req.prior_bound_rotation_deg <= 180))
    throw SimInputError("--prior-bound-rotation-deg must be in [0, 180] (got " + std::to_string(*req.prior_bound_rotation_deg) + ")");
  if (req.roll_deg && req.T_cam_target) throw SimInputError("--roll-deg applies to a viewpoint, not to --pose");
  if (req.roll_deg && !std::isfinite(*req.roll_deg)) throw SimInputError("--roll-deg must be a finite number of degrees");
  for (int i : req.occupancy.slots)
    if (i < 0 || i >= slot_count) throw SimInputError("--occupancy: slot " + std::to_string(i) + " is out of range");
  const bool tag = req.target == "os_lid" || req.target == "workbench";
  if (!tag && (req.clutter || req.tilt_max_deg != 0.0))
    throw SimInputError("--clutter and --tilt-max-deg apply to the tag boards (os_lid, workbench) only");
  if (!(req.tilt_max_deg >= 0 && req.tilt_max_deg <= kMaxTiltDeg))
    throw SimInputError("--tilt-max-deg must be in [0, " + std::to_string(static_cast<int>(kMaxTiltDeg)) + "] (got " +
                        std::to_string(req.tilt_max_deg) + ")");
  if (!(req.tilt_min_deg >= 0 && req.tilt_min_deg <= req.tilt_max_deg))
    throw SimInputError("--tilt-min-deg must be in [0, --tilt-max-deg] (got " + std::to_string(req.tilt_min_deg) +
                        " with --tilt-max-deg " + std::to_string(req.tilt_max_deg) + ")");
  if (tag && req.tilt_max_deg > 0 && req.T_cam_target)
    throw SimInputError("--tilt-max-deg perturbs a viewpoint, not an explicit --pose");

  render::SceneSpec spec = render::random_scene_spec(icd, req.target, req.seed);
  if (req.sun_azimuth_deg) spec.sun_azimuth_deg = *req.sun_azimuth_deg;
  if (req.sun_elevation_deg) spec.sun_elevation_deg = *req.sun_elevation_deg;
  if (req.clutter)  // its own generator: the other draws of the seed stay as without clutter
    spec.clutter = render::random_tag_clutter(icd, req.target, render::sun_direction(req.target, spec.sun_azimuth_deg,
                                                                                   spec.sun_elevation_deg),
                                              render::mix_seed(req.seed, 0xC1A7));
  std::mt19937_64 rng(render::mix_seed(req.seed, 0xCA97));
  std::optional<int> slot = req.slot;
  if (os) {
    const Occupancy& occ = req.occupancy;
    const bool listed = occ.mode == Occupancy::Mode::list;
    auto is_listed = [&](int i) { return std::find(occ.slots.begin(), occ.slots.end(), i) != occ.slots.end(); };
    if (slot && listed && is_listed(*slot))
      throw SimInputError("--occupancy lists slot " + std::to_string(*slot) +
                          ", the served slot (--slot): it must be empty, a tube is coming to it");
    if (!slot && listed) {  // served: one of the empty slots
      std::vector<int> empty;
      for (int i = 0; i < slot_count; ++i)
        if (!is_listed(i)) empty.push_back(i);
      if (empty.empty()) throw SimInputError("--occupancy lists every slot: the served slot must be empty");
      slot = empty[static_cast<size_t>(std::uniform_int_distribution<int>(0, static_cast<int>(empty.size()) - 1)(rng))];
    }
    if (!slot) slot = static_cast<int>(std::uniform_int_distribution<int>(0, slot_count - 1)(rng));
    if (occ.mode == Occupancy::Mode::all) {
      spec.occupied_slots.clear();
      for (int i = 0; i < slot_count; ++i) spec.occupied_slots.push_back(i);
    } else if (occ.mode == Occupancy::Mode::none) {
      spec.occupied_slots.clear();
    } else if (listed) {
      spec.occupied_slots = occ.slots;
    }
    std::erase(spec.occupied_slots, *slot);  // the served slot is empty: a tube is coming
  }
  const Pose T_flange_cam = icd.hand_eye.T_flange_cam;  // what the bench believes: plans moves with it
  const Pose arm_error = random_motion(rng, ctx.config.arm_error_translation_m, ctx.config.arm_error_rotation_deg);

  // Effects that change the camera or its mounting (each from its own generator).
  const render::EffectSet& fx = req.effects;
  json effects = json::object();
  CameraModel cam = icd.camera;  // the camera that renders; the capture's camera file stays nominal
  std::shared_ptr<const render::RayTable> rays = ctx.rays;
  if (fx.calibration || req.calibration_delta) {
    render::IntrinsicsDelta d;
    json c;
    if (req.calibration_delta) {
      d = *req.calibration_delta;
      c["source"] = "explicit (--calibration-delta)";
    } else {
      if (!ctx.calibration_sigma)
        throw SimInputError("the calibration effect draws from the ICD camera's calibration_uncertainty, which " +
                            ctx.camera_file.string() + " does not state (give --calibration-delta instead)");
      if (!(req.calibration_scale >= 0)) throw SimInputError("--calibration-scale must be >= 0");
      const auto& sg = *ctx.calibration_sigma;
      d = render::draw_calibration_residual(sg, req.calibration_scale, req.seed);
      c["source"] = "drawn from the ICD calibration_uncertainty";
      c["sigma"] = {{"fx", sg.fx}, {"fy", sg.fy}, {"cx", sg.cx}, {"cy", sg.cy}, {"k1", sg.k1}, {"k2", sg.k2}};
      c["scale"] = req.calibration_scale;
    }
    cam = render::apply_intrinsics_delta(icd.camera, d);
    if (!(cam.fx > 0 && cam.fy > 0)) throw SimInputError("calibration delta makes the focal length non-positive");
    rays = render::derive_ray_table(*ctx.rays, icd.camera, cam, req.threads);
    c["delta"] = delta_json(d);
    c["render_camera"] = camera_json(cam);
    c["written_camera"] = camera_json(icd.camera);
    c["note"] = "the frames were rendered by render_camera; the capture's camera file holds written_camera";
    effects["calibration"] = c;
  }
  render::WindowState window;  // front-window dust and smudge, the same for every view
  if (fx.dust) {
    window.dust = render::draw_dust(cam, req.seed).dust;
    effects["dust"] = window_json(cam, render::WindowState{window.window_distance_m, window.dust, {}});
  }
  if (fx.smudge) {
    window.smudges = render::draw_smudge(cam, req.seed).smudges;
    effects["smudge"] = window_json(cam, render::WindowState{window.window_distance_m, {}, window.smudges});
  }
  Pose T_flange_cam_true = T_flange_cam;  // the mounting the camera really has
  if (fx.hand_eye) {
    const Pose err = render::draw_hand_eye_error(ctx.hand_eye_sigma, req.seed);
    T_flange_cam_true = T_flange_cam * err;
    effects["hand_eye"] = {{"T_flange_cam_true", pose_to_json(T_flange_cam_true)},
                           {"T_flange_cam_icd", pose_to_json(T_flange_cam)},
                           {"error_rotvec_deg", vec_json(rotvec(err.linear()) * (180.0 / std::numbers::pi))},
                           {"error_translation_mm", vec_json(err.translation() * 1e3)},
                           {"sigma", {{"translation_mm", ctx.hand_eye_sigma.translation_m * 1e3},
                                      {"rotation_deg", ctx.hand_eye_sigma.rotation_deg}}},
                           {"note", "T_flange_cam_true = T_flange_cam_icd * error (camera frame)"}};
  }

  // Views and prior.
  std::vector<PlannedView> views;
  json truth = json::object();
  CaptureManifest m;
  m.target = req.target;
  render::Scene scene = render::build_scene(icd, spec);
  if (fx.scratches) {
    render::add_scratches(scene, req.seed);
    json list = json::array();
    for (const auto& sc : scene.scratches)
      list.push_back({{"prim", sc.prim}, {"kind", render::is_head_disc(scene.prims[static_cast<size_t>(sc.prim)]) ? "head" : "face"},
                      {"a_scene_m", vec_json(sc.a)}, {"b_scene_m", vec_json(sc.b)}, {"width_m", 2 * sc.half_width},
                      {"albedo_factor", sc.albedo_factor}});
    effects["scratches"] = {{"count", scene.scratches.size()}, {"scratches", list}};
  }
  if (fx.specular) {
    const render::SpecularHeads h = render::add_specular(scene, req.seed);
    effects["specular"] = {{"heads", h.heads}, {"fillet_m", h.fillet_m}, {"specular", h.material.specular},
                           {"roughness", h.material.roughness}, {"diffuse_albedo", h.material.albedo},
                           {"note", "polished heads with a rounded outer edge (normal 0-90 deg over the fillet)"}};
  }
  if (fx.indirect)
    effects["indirect"] = {{"model", "one bounce between discs and cylinder walls, coarse patch grids, mutual facing as visibility"}};
  if (!rga) {
    PlannedView v;
    if (req.T_cam_target) {
      v.T_base_cam = T_base_world * req.T_cam_target->inverse();
      v.T_base_flange = v.T_base_cam * T_flange_cam_true.inverse();
    } else {
      // OS: the roll about the tool axis that keeps the most slots in view past the held tube,
      // on top of the ICD's own roll_deg (or --roll-deg instead of both).
      double extra_roll_deg = 0.0;
      if (os) {
        const double icd_roll = tv.named.at(req.viewpoint).roll_deg;
        if (req.roll_deg) {
          extra_roll_deg = *req.roll_deg - icd_roll;
          truth["roll_source"] = "--roll-deg";
        } else {
          extra_roll_deg = os_container::choose_arm_roll(icd, *slot).roll_deg;
          truth["roll_source"] = "ICD roll_deg + os_container::choose_arm_roll";
          truth["arm_roll_deg"] = extra_roll_deg;
        }
        truth["roll_deg"] = icd_roll + extra_roll_deg;
      }
      Pose T_target_flange = viewpoint_T_target_flange(icd, req.target, req.viewpoint, slot, extra_roll_deg);
      if (tag && req.tilt_max_deg > 0) {
        // Orbit the board origin (the camera keeps looking at the board), then roll about the
        // optical axis; planned through the believed hand-eye, like every move.
        std::mt19937_64 vrng(render::mix_seed(req.seed, 0x7117));
        std::uniform_real_distribution<double> U(0.0, 1.0);
        const double tilt = req.tilt_min_deg + U(vrng) * (req.tilt_max_deg - req.tilt_min_deg), az = -180.0 + 360.0 * U(vrng), roll = -30.0 + 60.0 * U(vrng);
        const Vec3 axis(std::cos(deg2rad(az)), std::sin(deg2rad(az)), 0.0);
        const Pose orbit = make_pose(Eigen::AngleAxisd(deg2rad(tilt), axis).toRotationMatrix(), Vec3::Zero());
        const Pose spin = make_pose(Eigen::AngleAxisd(deg2rad(roll), Vec3::UnitZ()).toRotationMatrix(), Vec3::Zero());
        T_target_flange = orbit * T_target_flange * T_flange_cam * spin * T_flange_cam.inverse();
        truth["view_perturbation"] = {{"tilt_max_deg", req.tilt_max_deg}, {"tilt_deg", tilt}, {"tilt_azimuth_deg", az},
                                      {"roll_deg", roll},
                                      {"model", "camera orbits the target origin by tilt_deg about the in-plane axis at "
                                                "tilt_azimuth_deg (from target +x), then rolls about its optical axis"}};
        if (req.tilt_min_deg > 0) truth["view_perturbation"]["tilt_min_deg"] = req.tilt_min_deg;  // absent: as before
      }
      const Pose cmd = T_base_world * T_target_flange;
      v.T_base_flange = cmd * arm_error;
      v.T_base_cam = v.T_base_flange * T_flange_cam_true;
    }
    const Pose T_cam_target = v.T_base_cam.inverse() * T_base_world;
    if (T_cam_target.translation().z() <= 0)
      throw SimInputError("impossible pose: the target origin is behind the camera (z = " +
                          std::to_string(T_cam_target.translation().z()) + " m)");
    double sig_t = ctx.config.near_prior_translation_m, sig_r = ctx.config.near_prior_rotation_deg;
    std::string prior_source = "sim config near_prior_error";
    if (const auto pe = tv.prior_error.find(req.viewpoint); pe != tv.prior_error.end()) {
      sig_t = pe->second.translation_m;
      sig_r = pe->second.rotation_deg;
      prior_source = "ICD arm/viewpoints.yaml prior_error";
    } else if (tag) {
      sig_t = ctx.config.tag_board_prior_translation_m;
      sig_r = ctx.config.tag_board_prior_rotation_deg;
      prior_source = "sim config tag_board_prior_error (the ICD gives the tag boards none)";
    }
    // Prior error as the ICD measures errors: rotation vector of R_prior R_true^T and
    // t_prior - t_true, both in the camera frame (a rotation about the camera centre would
    // also swing the target origin by z * angle, far beyond the stated translation sigma).
    // OS: the ICD bounds the far error as magnitudes (15 cm, 15 deg, "must be survived"), drawn
    // uniformly up to the bound; intermediate and close carry what the stage before leaves
    // (sim config os_prior_error). An explicit pose takes the far bound. Others: per-axis sigmas.
    Pose err;
    PriorBound bound;
    if (os) {
      if (req.viewpoint.empty() || req.viewpoint == "far") {
        const auto far = tv.prior_error.find("far");
        if (far == tv.prior_error.end()) throw SimInputError("the ICD gives os_container no far prior_error bound");
        bound = {far->second.translation_m, far->second.rotation_deg};
      } else {
        const auto b = ctx.config.os_prior_bound.find(req.viewpoint);
        if (b == ctx.config.os_prior_bound.end())
          throw SimInputError("the simulation config gives no os_prior_error bound for viewpoint '" + req.viewpoint + "'");
        bound = b->second;
      }
      if (req.prior_bound_translation_m) bound.translation_m = *req.prior_bound_translation_m;
      if (req.prior_bound_rotation_deg) bound.rotation_deg = *req.prior_bound_rotation_deg;
      err = render::uniform_motion(rng, bound.translation_m, bound.rotation_deg, req.prior_error_exact);
    } else {
      err = random_motion(rng, sig_t, sig_r);
    }
    // With a hand-eye error the bench's prior is centred where telemetry and the ICD hand-eye
    // put the camera, not on the truth.
    Pose centre = T_cam_target;
    if (fx.hand_eye) {
      centre = (v.T_base_flange * T_flange_cam).inverse() * T_base_world;
      effects["hand_eye"]["T_cam_target_believed"] = pose_to_json(centre);
    }
    m.prior_T_cam_target = make_pose(err.linear() * centre.linear(), centre.translation() + err.translation());
    truth["T_cam_target"] = pose_to_json(T_cam_target);
    truth["T_base_target"] = pose_to_json(T_base_world);
    if (os) {
      const Eigen::Vector3d w = rotvec(err.linear()) * (180.0 / std::numbers::pi);
      truth["prior_error"] = {
          {"translation_m", vec_json(err.translation())}, {"translation_norm_m", err.translation().norm()},
          {"rotation_deg", vec_json(w)}, {"rotation_norm_deg", w.norm()},
          {"bound", {{"translation_m", bound.translation_m}, {"rotation_deg", bound.rotation_deg}}},
          {"draw", req.prior_error_exact ? "magnitudes at the bound, uniform directions"
                                         : "magnitudes uniform up to the bound, uniform directions"},
          {"convention", "camera frame: rotation vector of R_prior R_true^T, t_prior - t_true"}};
      if (fx.hand_eye) truth["prior_error"]["relative_to"] = "T_cam_target_believed (hand_eye effect), not the truth";
    } else {
      truth["prior_sigma"] = {{"translation_m", sig_t}, {"rotation_deg", sig_r}};
      if (tag) truth["prior_sigma"]["source"] = prior_source;
    }
    views.push_back(v);
  } else {
    const Pose T_base_target = T_base_world * spec.T_terrain_rga;
    const auto pe = tv.prior_error.begin();
    const double sig_t = pe != tv.prior_error.end() ? pe->second.translation_m : 0.05;
    const double sig_r = pe != tv.prior_error.end() ? pe->second.rotation_deg : 20.0;
    const Pose prior = random_motion(rng, 0.0, sig_r) * T_base_target;
    const Pose prior_shifted = make_pose(prior.linear(), T_base_target.translation() + random_motion(rng, sig_t, 0.0).translation());
    m.prior_T_base_target = prior_shifted;
    // Views look down at the prior grasp point from camera_distance_m, rotated about the
    // projection of the prior axis on the terrain.
    const Vec3 up = T_base_world.linear().col(2);
    Vec3 a = prior_shifted.linear().col(0);
    a -= a.dot(up) * up;
    a = a.norm() > 1e-3 ? a.normalized() : Vec3(T_base_world.linear().col(0));
    const Vec3 p = prior_shifted.translation();
    for (double phi : tv.views_deg) {
      const Vec3 dir = Eigen::AngleAxisd(deg2rad(phi), a) * up;
      Eigen::Matrix3d R;
      R.col(2) = -dir;
      R.col(0) = a;
      R.col(1) = R.col(2).cross(R.col(0));
      PlannedView v;
      const Pose cmd = make_pose(R, p + tv.camera_distance_m * dir) * T_flange_cam.inverse();
      v.T_base_flange = cmd * random_motion(rng, ctx.config.arm_error_translation_m, ctx.config.arm_error_rotation_deg);
      v.T_base_cam = v.T_base_flange * T_flange_cam_true;
      views.push_back(v);
    }
    truth["T_base_target"] = pose_to_json(T_base_target);
    truth["grasp_point_base_m"] = vec_json(T_base_target * icd.rga.grasp_point_m);
    truth["axis_base"] = vec_json(T_base_target.linear().col(0));
    truth["burial_m"] = spec.rga_burial_m;
    truth["prior_sigma"] = {{"translation_m", sig_t}, {"axis_deg", sig_r}};
  }

  // Render every view, then expose its bracket.
  render::RenderOptions ro;
  ro.blur = req.blur;
  ro.supersample = req.supersample;
  ro.threads = req.threads;
  ro.arm = ctx.config.arm;
  ro.arm.T_cam_flange = T_flange_cam_true.inverse();
  ro.held_tube = held_tube_for(icd, ctx.config, req.target);
  ro.indirect = fx.indirect;
  render::ExposeOptions eo;
  eo.noise = req.noise;
  eo.camera_seed = ctx.config.camera_seed;
  eo.threads = req.threads;
  struct RenderedView {
    cv::Mat irradiance;
    std::vector<double> exposures;
  };
  std::vector<RenderedView> rendered;
  json truth_views = json::array();
  for (const PlannedView& v : views) {
    const Pose T_cam_scene = v.T_base_cam.inverse() * T_base_world;
    render::Irradiance irr;
    try {
      irr = render::render_irradiance(scene, cam, *rays, T_cam_scene, ro);
    } catch (const std::invalid_argument& e) {
      throw SimInputError(std::string("impossible pose: ") + e.what());
    }
    // The bracket oracle plans on what the camera sees, window included, but only over the
    // pixels that see the scene: a smudge's halo over the simulator's black void would
    // otherwise pass for the darkest shadow and add frames up to the exposure limit.
    cv::Mat planning = irr.e_per_s;
    if (!window.dust.empty() || !window.smudges.empty()) {
      const cv::Mat dark = irr.e_per_s <= 0;
      render::apply_window(irr.e_per_s, irr.roi.tl(), cam, window, req.threads);
      planning = irr.e_per_s.clone();
      planning.setTo(0, dark);
    }
    RenderedView rv{irr.e_per_s, req.exposures_us};
    if (rv.exposures.empty()) {
      try {
        rv.exposures = render::auto_bracket(planning, cam).exposures_us;
      } catch (const std::invalid_argument& e) {
        throw SimInputError(std::string("impossible pose: ") + e.what());
      }
    }
    truth_views.push_back({{"T_cam_target", pose_to_json(v.T_base_cam.inverse() * T_base_world * scene.T_scene_target)}});
    rendered.push_back(std::move(rv));
  }

  // Manifest.
  m.camera_file = ctx.camera_file.filename().string();
  if (req.flat) m.flat_field_file = "flat.png";
  if (req.target == "os_container") {
    m.slot = slot;
    m.occupied_slots = spec.occupied_slots;
  }
  CaptureSummary summary;
  for (size_t vi = 0; vi < views.size(); ++vi) {
    CaptureView cv;
    cv.T_base_flange = views[vi].T_base_flange;
    for (size_t f = 0; f < rendered[vi].exposures.size(); ++f)
      cv.frames.push_back({"v" + std::to_string(vi) + "_f" + std::to_string(f) + ".png", rendered[vi].exposures[f]});
    m.views.push_back(cv);
    summary.exposures_us.push_back(rendered[vi].exposures);
  }
  truth["views"] = truth_views;
  truth["seed"] = req.seed;
  truth["viewpoint"] = rga ? "multi_view" : (req.T_cam_target ? "explicit_pose" : req.viewpoint);
  truth["sun_azimuth_deg"] = spec.sun_azimuth_deg;
  truth["sun_elevation_deg"] = spec.sun_elevation_deg;
  truth["sun_direction_scene"] = vec_json(scene.sun.direction);
  truth["sun_frame"] = rga ? "terrain (z up)" : "target (y up)";
  truth["noise"] = req.noise;
  truth["camera_seed"] = ctx.config.camera_seed;
  if (req.target == "bit_carousel") {
    truth["hub_rotation_deg"] = spec.hub_rotation_deg;
    truth["glove_offset_mm"] = {spec.glove_offset_m.x() * 1e3, spec.glove_offset_m.y() * 1e3};
  }
  if (os) {
    truth["slot"] = *slot;
    truth["occupancy"] = occupancy_name(req.occupancy);
    truth["occupied_slots"] = spec.occupied_slots;
    const render::HeldTube& h = ro.held_tube;
    json tube = {{"rendered", h.enabled}};
    if (h.enabled) {  // camera frame of view 0, through the true mounting
      tube["axis_from_cam_m"] = vec_json(ro.arm.T_cam_flange * h.axis_from_flange_m);
      tube["axis_to_cam_m"] = vec_json(ro.arm.T_cam_flange * h.axis_to_flange_m);
      tube["radius_m"] = h.radius_m;
    }
    truth["held_tube"] = tube;
  }
  if (tag) truth["tags"] = tag_truth(icd, req.target, scene, spec, cam, views.front().T_base_cam.inverse() * T_base_world,
                                     ro, req.clutter);
  if (!effects.empty()) truth["effects"] = effects;  // absent without effects: same bytes as before
  m.truth = truth;

  // Write into a temporary sibling folder, then rename: a half capture never looks whole.
  const fs::path parent = out.has_parent_path() ? out.parent_path() : fs::path(".");
  fs::create_directories(parent);
  const fs::path tmp = parent / (".tmp-" + out.filename().string() + "-" + std::to_string(::getpid()) + "-" +
                                 std::to_string(rng() & 0xffffff));
  try {
    fs::create_directories(tmp);
    for (size_t vi = 0; vi < views.size(); ++vi) {
      for (size_t f = 0; f < rendered[vi].exposures.size(); ++f) {
        const uint64_t noise_seed = render::mix_seed(req.seed, vi * 1000 + f + 1);
        const cv::Mat dn = render::expose(rendered[vi].irradiance, {0, 0}, cam, rendered[vi].exposures[f], noise_seed, eo);
        const fs::path file = tmp / m.views[vi].frames[f].file;
        if (!cv::imwrite(file.string(), dn)) throw std::runtime_error("cannot write " + file.string());
      }
      if (req.write_irradiance) {
        const fs::path file = tmp / ("v" + std::to_string(vi) + "_irradiance.tiff");
        if (!cv::imwrite(file.string(), rendered[vi].irradiance)) throw std::runtime_error("cannot write " + file.string());
      }
    }
    if (req.flat) {
      // The flat is the mean of many frames (its noise-free expectation, quantised), centre
      // pixel at half of saturation: vignetting x PRNU.
      // It is taken through the real camera (its vignetting centred on the real axis) and
      // predates the window's dust (see docs/simulator.md, Effects).
      const double t_us = 0.5 * render::saturation_electrons(cam) / cam.sun_albedo1_e_per_s * 1e6;
      render::ExposeOptions flat_eo = eo;
      flat_eo.noise = false;
      const cv::Mat flat = render::expose(render::render_flat_irradiance(cam, 1.0).e_per_s, {0, 0}, cam, t_us, 0, flat_eo);
      if (!cv::imwrite((tmp / "flat.png").string(), flat)) throw std::runtime_error("cannot write flat.png");
      m.truth["flat_exposure_us"] = t_us;
    }
    if (req.write_irradiance) m.truth["irradiance_note"] = "v*_irradiance.tiff: noise-free e/s per pixel, vignetting included, PRNU excluded";
    fs::copy_file(ctx.camera_file, tmp / ctx.camera_file.filename());
    write_file_atomic(tmp / "capture.json", capture_manifest_to_json(m).dump(2) + "\n");
    fs::rename(tmp, out);
  } catch (...) {
    std::error_code ec;
    fs::remove_all(tmp, ec);
    throw;
  }
  summary.dir = out;
  summary.sun_azimuth_deg = spec.sun_azimuth_deg;
  summary.sun_elevation_deg = spec.sun_elevation_deg;
  summary.render_ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t_start).count();
  return summary;
}

}  // namespace sta::sim
