#include "simulators/capture/sim_config.hpp"

#include "algorithms/geometry/pose.hpp"
#include "protocol/icd/yaml_reader.hpp"

namespace sta::sim {

namespace {

// Vertical faces stand 0.6 m in front of the arm base (base +x), facing it, +y up (= base z).
Pose facing_arm(double x, double y, double z) {
  Eigen::Matrix3d R;
  R << 0, 0, -1, -1, 0, 0, 0, 1, 0;
  return make_pose(R, {x, y, z});
}

}  // namespace

SimConfig default_sim_config() {
  SimConfig c;
  c.T_base_target["bit_carousel"] = facing_arm(0.80, 0.0, 0.30);
  c.T_base_target["os_container"] = facing_arm(0.80, 0.30, 0.30);
  c.T_base_target["os_lid"] = facing_arm(0.70, -0.30, 0.20);
  c.T_base_target["workbench"] = facing_arm(0.70, 0.0, -0.10);
  c.T_base_target["rga"] = make_pose(Eigen::Matrix3d::Identity(), {0.70, 0.0, -0.60});
  return c;
}

SimConfig load_sim_config(const std::filesystem::path& file) {
  SimConfig c = default_sim_config();
  const YamlNode root = YamlNode::load_file(file.string(), file.filename().string());
  reject_unknown_keys(root, {"world", "arm_positioning_error", "near_prior_error", "camera_seed", "arm_occluders",
                             "os_prior_error", "held_tube", "tag_board_prior_error"});
  if (root.has("world")) {
    const YamlNode world = root["world"];
    for (const auto& name : world.keys()) {
      bool known = false;
      for (const char* t : kTargetNames) known |= name == t;
      if (!known) world[name].fail("unknown target");
      c.T_base_target[name] = world[name].as_pose();
    }
  }
  if (root.has("arm_positioning_error")) {
    const YamlNode e = root["arm_positioning_error"];
    c.arm_error_translation_m = e["translation_m"].as_non_negative();
    c.arm_error_rotation_deg = e["rotation_deg"].as_non_negative();
  }
  if (root.has("near_prior_error")) {
    const YamlNode e = root["near_prior_error"];
    c.near_prior_translation_m = e["translation_m"].as_non_negative();
    c.near_prior_rotation_deg = e["rotation_deg"].as_non_negative();
  }
  if (root.has("tag_board_prior_error")) {
    const YamlNode e = root["tag_board_prior_error"];
    reject_unknown_keys(e, {"translation_m", "rotation_deg"});
    c.tag_board_prior_translation_m = e["translation_m"].as_non_negative();
    c.tag_board_prior_rotation_deg = e["rotation_deg"].as_non_negative();
  }
  if (root.has("camera_seed")) c.camera_seed = static_cast<uint64_t>(root["camera_seed"].as_int());
  if (root.has("arm_occluders")) {
    const YamlNode a = root["arm_occluders"];
    c.arm.enabled = a["enabled"].as_bool();
    const auto half = a["housing_half_m"].as_vector<3>();
    for (int k = 0; k < 3; ++k) c.arm.housing_half_m[k] = half[k];
    c.arm.housing_offset_z_m = a["housing_offset_z_m"].as_double();
    c.arm.link_radius_m = a["link_radius_m"].as_positive();
    c.arm.link_length_m = a["link_length_m"].as_positive();
  }
  if (root.has("os_prior_error")) {
    const YamlNode e = root["os_prior_error"];
    reject_unknown_keys(e, {"intermediate", "close"});
    for (const auto& name : e.keys()) {
      reject_unknown_keys(e[name], {"translation_m", "rotation_deg"});
      c.os_prior_bound[name] = {e[name]["translation_m"].as_non_negative(), e[name]["rotation_deg"].as_non_negative()};
    }
  }
  if (root.has("held_tube")) {
    const YamlNode h = root["held_tube"];
    reject_unknown_keys(h, {"enabled", "side_material"});
    if (h.has("enabled")) c.held_tube = h["enabled"].as_bool();
    if (h.has("side_material")) {
      const YamlNode m = h["side_material"];
      reject_unknown_keys(m, {"albedo", "specular", "roughness"});
      c.held_tube_side = {m["albedo"].as_non_negative(), m["specular"].as_non_negative(), m["roughness"].as_positive()};
    }
  }
  return c;
}

render::HeldTube held_tube_for(const Icd& icd, const SimConfig& config, const std::string& target) {
  if (target != "os_container" || !config.held_tube) return {};
  return render::held_tube_from_icd(icd, config.held_tube_side);
}

}  // namespace sta::sim
