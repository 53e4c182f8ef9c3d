#include "server/daemon/config.hpp"

#include "algorithms/geometry/pose.hpp"
#include "drivers/arm/arm_config.hpp"
#include "protocol/dds/command_dictionary.hpp"
#include "protocol/dds/dds.hpp"
#include "protocol/icd/icd_loader.hpp"
#include "protocol/icd/yaml_reader.hpp"

#include <fmt/core.h>

#include <algorithm>
#include <fstream>
#include <functional>
#include <sstream>

namespace sta::daemon {

std::vector<std::string> default_sequencer_kinds() {
  std::vector<std::string> kinds;
  for (const auto& spec : dds::kCommands)
    if (spec.kind != "shutdown") kinds.emplace_back(spec.kind);
  return kinds;
}

namespace {

std::filesystem::path resolve(const std::filesystem::path& base, const std::string& p) {
  const std::filesystem::path path(p);
  return path.is_absolute() ? path : (base / path).lexically_normal();
}

Pose parse_pose(const YamlNode& n) {
  reject_unknown_keys(n, {"rotation", "translation_m", "rotation_rpy_deg"});
  Eigen::Matrix3d R = Eigen::Matrix3d::Identity();
  if (n.has("rotation") && n.has("rotation_rpy_deg")) n.fail("give either rotation or rotation_rpy_deg, not both");
  if (n.has("rotation")) R = n["rotation"].as_rotation();
  if (n.has("rotation_rpy_deg")) {
    const auto rpy = n["rotation_rpy_deg"].as_vector<3>();
    R = rot_z(deg2rad(rpy[2])) * rot_y(deg2rad(rpy[1])) * rot_x(deg2rad(rpy[0]));
  }
  return make_pose(R, n["translation_m"].as_vector<3>());
}

std::map<std::string, Pose> parse_target_poses(const YamlNode& n) {
  std::map<std::string, Pose> out;
  for (const auto& name : n.keys()) {
    bool known = false;
    for (const char* t : kTargetNames) known |= name == t;
    if (!known) n[name].fail("unknown target (expected one of bit_carousel, os_container, rga, os_lid, workbench)");
    const auto t = n[name];
    reject_unknown_keys(t, {"T_base_target"});
    out[name] = parse_pose(t["T_base_target"]);
  }
  return out;
}

// A path's status; one the system cannot look up at all (a name past NAME_MAX, a folder that
// cannot be searched) is the key's error, not a bare std::filesystem_error (found writing the fuzz
// seeds: tests/fuzz/corpus/daemon_config/regress_name_too_long.yaml).
std::filesystem::file_status status_of(const std::filesystem::path& p, const YamlNode& key) {
  std::error_code ec;
  const auto st = std::filesystem::status(p, ec);
  if (ec && st.type() != std::filesystem::file_type::not_found) key.fail("cannot look up '" + p.string() + "': " + ec.message());
  return st;
}
bool exists(const std::filesystem::path& p, const YamlNode& key) { return std::filesystem::exists(status_of(p, key)); }
bool is_directory(const std::filesystem::path& p, const YamlNode& key) {
  return std::filesystem::is_directory(status_of(p, key));
}

bool is_sim(const std::string& backend) { return backend == "sim" || backend.rfind("sim:", 0) == 0; }

std::string digest_of(const std::string& bytes) {
  // FNV-1a 64: identifies the configuration a server runs, not a security measure.
  uint64_t h = 1469598103934665603ull;
  for (const unsigned char c : bytes) h = (h ^ c) * 1099511628211ull;
  return fmt::format("{:016x}", h);
}

}  // namespace

DaemonConfig load_daemon_config(const std::filesystem::path& file) {
  std::ifstream in(file);
  if (!in) throw ConfigError(file.string(), "", "cannot read the configuration file");
  std::stringstream ss;
  ss << in.rdbuf();
  const auto root = YamlNode::load_string(ss.str(), file.string());
  const auto base = std::filesystem::absolute(file).parent_path();
  reject_unknown_keys(root, {"server_id", "icd_dir", "dds", "archive_dir", "camera", "arm", "acquisition", "targets",
                             "placement", "simulation", "queue_depth", "heartbeat_s", "telemetry_hz", "images"});
  DaemonConfig c;
  c.file = std::filesystem::absolute(file);
  c.digest = digest_of(ss.str());
  if (root.has("server_id")) c.server_id = root["server_id"].as_string();
  if (c.server_id.empty()) root["server_id"].fail("must not be empty");
  c.icd_dir = root.has("icd_dir") ? resolve(base, root["icd_dir"].as_string()) : default_icd_dir();
  if (!is_directory(c.icd_dir, root.has("icd_dir") ? root["icd_dir"] : root))
    (root.has("icd_dir") ? root["icd_dir"] : root)
        .fail((root.has("icd_dir") ? "" : "icd_dir: not given, and the default ") + std::string("ICD folder '") +
              c.icd_dir.string() + "' does not exist");

  const auto dds = root["dds"];
  reject_unknown_keys(dds, {"domain", "config", "security", "sequencer_kinds"});
  const int domain = dds["domain"].as_int();
  if (domain < 0 || domain > 232) dds["domain"].fail("expected a DDS domain id 0-232");
  c.dds_domain = static_cast<uint32_t>(domain);
  c.dds_config = resolve(base, dds["config"].as_string());
  if (!exists(c.dds_config, dds["config"])) dds["config"].fail("no such file '" + c.dds_config.string() + "'");
  if (dds.has("security")) {
    const std::string sec = dds["security"].as_string();
    if (sec == "required") c.dds_security = DaemonConfig::Security::required;
    else if (sec == "off") c.dds_security = DaemonConfig::Security::off;
    else dds["security"].fail("expected required or off, not '" + sec + "'");
  }
  if (c.dds_security != DaemonConfig::Security::as_configured) {
    std::ifstream xml_in(c.dds_config);
    std::stringstream xml;
    xml << xml_in.rdbuf();
    const bool secure = dds::config_enables_security(xml.str());
    if (c.dds_security == DaemonConfig::Security::required && !secure)
      dds["config"].fail("dds.security is required, and '" + c.dds_config.string() +
                         "' has no <Security> section (config/dds/bench-network.xml has one)");
    if (c.dds_security == DaemonConfig::Security::off && secure)
      dds["config"].fail("dds.security is off, and '" + c.dds_config.string() + "' turns DDS Security on");
  }
  if (dds.has("sequencer_kinds")) {
    const auto kinds = dds["sequencer_kinds"];
    if (!kinds.raw().IsSequence()) kinds.fail("expected a list of command kinds");
    c.sequencer_kinds.clear();
    for (size_t i = 0; i < kinds.size(); ++i) {
      const std::string k = kinds.at(i).as_string();
      if (dds::find_command(k) == nullptr) kinds.at(i).fail("unknown command kind '" + k + "' (known: " + dds::known_kinds() + ")");
      c.sequencer_kinds.push_back(k);
    }
  }

  c.archive_dir = resolve(base, root["archive_dir"].as_string());
  // The server creates a missing folder; a file in its place, or no folder to make it in, is
  // this key's error rather than a bare filesystem error at start.
  if (exists(c.archive_dir, root["archive_dir"]) && !is_directory(c.archive_dir, root["archive_dir"]))
    root["archive_dir"].fail("'" + c.archive_dir.string() + "' exists and is not a folder");
  for (auto up = c.archive_dir.parent_path(); !up.empty(); up = up.parent_path()) {
    if (exists(up, root["archive_dir"])) {
      if (!is_directory(up, root["archive_dir"]))
        root["archive_dir"].fail("cannot create '" + c.archive_dir.string() + "': '" + up.string() + "' is not a folder");
      break;
    }
    if (up == up.parent_path()) break;
  }

  const auto cam = root["camera"];
  reject_unknown_keys(cam, {"backend", "model", "flat_field", "sim_scale", "sim_real_time", "render_threads"});
  c.camera.backend = cam["backend"].as_string();
  if (!(c.camera.backend == "sim" || c.camera.backend.rfind("aravis:", 0) == 0 || c.camera.backend.rfind("v4l2:", 0) == 0))
    cam["backend"].fail("expected sim, aravis:<address> or v4l2:/dev/videoN, got '" + c.camera.backend + "'");
  c.camera.model_file =
      cam.has("model") ? resolve(base, cam["model"].as_string()) : c.icd_dir / "camera" / "sta_reference_camera.yaml";
  if (!exists(c.camera.model_file, cam.has("model") ? cam["model"] : cam)) cam["model"].fail("no such file '" + c.camera.model_file.string() + "'");
  if (cam.has("flat_field")) {
    c.camera.flat_field_file = resolve(base, cam["flat_field"].as_string());
    if (!exists(*c.camera.flat_field_file, cam["flat_field"]))
      cam["flat_field"].fail("no such file '" + c.camera.flat_field_file->string() + "'");
  }
  if (cam.has("sim_scale")) {
    c.camera.sim_scale = cam["sim_scale"].as_positive();
    if (c.camera.sim_scale > 1.0) cam["sim_scale"].fail("expected a factor in (0, 1]");
  }
  if (cam.has("sim_real_time")) c.camera.sim_real_time = cam["sim_real_time"].as_bool();
  if (cam.has("render_threads")) {
    c.camera.render_threads = cam["render_threads"].as_int();
    if (c.camera.render_threads < 1 || c.camera.render_threads > 64) cam["render_threads"].fail("expected 1-64 threads");
  }

  const auto arm = root["arm"];
  reject_unknown_keys(arm, {"backend", "workspace", "speed_m_s", "settle_timeout_s", "T_base_flange_home"});
  c.arm.backend = arm["backend"].as_string();
  if (!(c.arm.backend == "sim" || c.arm.backend.rfind("sim:", 0) == 0 || c.arm.backend.rfind("socketcan:", 0) == 0))
    arm["backend"].fail("expected sim, sim:<socket path> or socketcan:<interface>, got '" + c.arm.backend + "'");
  c.arm.workspace = parse_workspace_limits(arm["workspace"]);
  if (arm.has("speed_m_s")) c.arm.speed_m_s = arm["speed_m_s"].as_positive();
  if (c.arm.speed_m_s > c.arm.workspace.max_speed_m_s)
    arm["speed_m_s"].fail(fmt::format("{} m/s exceeds workspace.max_speed_m_s {}", c.arm.speed_m_s, c.arm.workspace.max_speed_m_s));
  if (arm.has("settle_timeout_s")) c.arm.settle_timeout_s = arm["settle_timeout_s"].as_positive();
  if (arm.has("T_base_flange_home")) {
    c.arm.T_base_flange_home = parse_pose(arm["T_base_flange_home"]);
    if (const auto why = workspace_violation(c.arm.workspace, c.arm.T_base_flange_home); !why.empty())
      arm["T_base_flange_home"].fail("the home pose is outside arm.workspace: " + why);
    const Eigen::Vector3d home = c.arm.T_base_flange_home.translation();
    for (const auto& zone : c.arm.workspace.keep_out)
      if (segment_enters(zone, home, home))
        arm["T_base_flange_home"].fail("the home pose is inside arm.workspace.keep_out " + describe(zone));
  }

  if (root.has("acquisition")) {
    const auto a = root["acquisition"];
    reject_unknown_keys(a, {"exposure_us", "bracket_frames", "bracket_ratio", "frame_timeout_s"});
    if (a.has("exposure_us")) c.acquisition.exposure_us = a["exposure_us"].as_positive();
    if (a.has("bracket_frames")) {
      c.acquisition.bracket_frames = a["bracket_frames"].as_int();
      if (c.acquisition.bracket_frames < 1 || c.acquisition.bracket_frames > 8) a["bracket_frames"].fail("expected 1-8");
    }
    if (a.has("bracket_ratio")) c.acquisition.bracket_ratio = a["bracket_ratio"].as_positive();
    if (a.has("frame_timeout_s")) c.acquisition.frame_timeout_s = a["frame_timeout_s"].as_positive();
  }

  c.taught_T_base_target = parse_target_poses(root["targets"]);
  if (c.taught_T_base_target.empty()) root["targets"].fail("configure at least one target");
  if (root.has("placement"))
    for (const auto& name : root["placement"].keys()) {
      const auto pl = root["placement"][name];
      if (!c.taught_T_base_target.count(name)) pl.fail("target '" + name + "' is not configured (targets:): it cannot be picked");
      reject_unknown_keys(pl, {"onto", "T_base_onto", "T_onto_target", "hover_m"});
      PlacementConfig p;
      p.onto = pl["onto"].as_string();
      if (!std::count_if(kTargetNames.begin(), kTargetNames.end(), [&](const char* t) { return p.onto == t; }) || p.onto == name)
        pl["onto"].fail("expected another target name, got '" + p.onto + "'");
      p.T_base_onto = parse_pose(pl["T_base_onto"]);
      p.T_onto_target = parse_pose(pl["T_onto_target"]);
      if (pl.has("hover_m")) p.hover_m = pl["hover_m"].as_positive();
      if (p.hover_m > 0.5) pl["hover_m"].fail("expected at most 0.5 m");
      c.placements[name] = p;
    }

  if (root.has("simulation")) {
    const auto s = root["simulation"];
    reject_unknown_keys(s, {"seed", "sun", "world", "arm_telemetry_noise"});
    SimulationConfig sim;
    if (s.has("seed")) sim.seed = static_cast<uint64_t>(s["seed"].as_int());
    if (s.has("sun")) {
      const auto sun = s["sun"];
      reject_unknown_keys(sun, {"azimuth_deg", "elevation_deg"});
      sim.sun_azimuth_deg = sun["azimuth_deg"].as_double();
      sim.sun_elevation_deg = sun["elevation_deg"].as_double();
      if (sim.sun_elevation_deg < -90 || sim.sun_elevation_deg > 90) sun["elevation_deg"].fail("expected -90..90 degrees");
    }
    if (s.has("arm_telemetry_noise")) {
      const auto n = s["arm_telemetry_noise"];
      reject_unknown_keys(n, {"position_m", "rotation_deg"});
      if (n.has("position_m")) sim.arm_noise_position_m = n["position_m"].as_non_negative();
      if (n.has("rotation_deg")) sim.arm_noise_rotation_deg = n["rotation_deg"].as_non_negative();
    }
    sim.world_T_base_target = parse_target_poses(s["world"]);
    for (const auto& [name, pose] : c.taught_T_base_target)
      if (!sim.world_T_base_target.count(name))
        s["world"].fail("target '" + name + "' is configured but has no true pose in the simulated world");
    c.simulation = sim;
  }
  if ((is_sim(c.camera.backend) || is_sim(c.arm.backend)) && !c.simulation)
    root.fail("simulation: missing required key (a simulated camera or arm needs the simulated world)");
  if (c.camera.backend == "sim" && !is_sim(c.arm.backend))
    cam["backend"].fail("the simulated camera renders what the simulated arm sees: it needs arm.backend sim");

  if (root.has("queue_depth")) {
    c.queue_depth = root["queue_depth"].as_int();
    // At least one: with none, every queued kind is rejected whenever a job runs.
    if (c.queue_depth < 1 || c.queue_depth > 64) root["queue_depth"].fail("expected 1-64");
  }
  if (root.has("heartbeat_s")) c.heartbeat_s = root["heartbeat_s"].as_positive();
  if (root.has("telemetry_hz")) {
    c.telemetry_hz = root["telemetry_hz"].as_positive();
    // docs/protocol.md: 10-50 Hz (below, a console's pose is stale by a motion step; above,
    // the arm controller's own rate is the limit).
    if (c.telemetry_hz < 10 || c.telemetry_hz > 50) root["telemetry_hz"].fail("expected 10-50 Hz");
  }
  if (root.has("images")) {
    const auto im = root["images"];
    reject_unknown_keys(im, {"publish", "downscale"});
    if (im.has("publish")) c.publish_images = im["publish"].as_bool();
    if (im.has("downscale")) {
      c.image_downscale = im["downscale"].as_int();
      if (c.image_downscale < 1 || c.image_downscale > 16) im["downscale"].fail("expected 1-16");
    }
  }
  return c;
}

}  // namespace sta::daemon
