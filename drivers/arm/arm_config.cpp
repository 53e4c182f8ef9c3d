#include "drivers/arm/arm_config.hpp"

#include <cmath>
#include <set>
#include <string>

namespace sta {

namespace {

void require_above(const YamlNode& hi_node, double hi, double lo, const std::string& what) {
  if (!(hi > lo)) hi_node.fail(what + " must be above " + std::to_string(lo) + " (got " + std::to_string(hi) + ")");
}

KeepOutZone parse_keep_out_zone(const YamlNode& node) {
  reject_unknown_keys(node, {"name", "box", "cylinder"});
  KeepOutZone z;
  z.name = node["name"].as_string();
  if (z.name.empty()) node["name"].fail("expected a non-empty name (it is given in every refusal)");
  if (node.has("box") == node.has("cylinder")) node.fail("expected exactly one of box or cylinder");
  static const char kAxes[] = "xyz";
  if (node.has("box")) {
    const auto box = node["box"];
    reject_unknown_keys(box, {"min_m", "max_m"});
    z.shape = KeepOutZone::Shape::box;
    z.min_m = box["min_m"].as_vector<3>();
    z.max_m = box["max_m"].as_vector<3>();
    for (int i = 0; i < 3; ++i) require_above(box["max_m"], z.max_m[i], z.min_m[i], std::string("the ") + kAxes[i] + " limit");
  } else {
    const auto cyl = node["cylinder"];
    reject_unknown_keys(cyl, {"center_xy_m", "radius_m", "z_min_m", "z_max_m"});
    z.shape = KeepOutZone::Shape::cylinder;
    z.center_xy_m = cyl["center_xy_m"].as_vector<2>();
    z.radius_m = cyl["radius_m"].as_positive();
    z.z_min_m = cyl["z_min_m"].as_double();
    z.z_max_m = cyl["z_max_m"].as_double();
    require_above(cyl["z_max_m"], z.z_max_m, z.z_min_m, "z_max_m");
  }
  if (!z.min_m.allFinite() || !z.max_m.allFinite() || !z.center_xy_m.allFinite() || !std::isfinite(z.z_min_m) ||
      !std::isfinite(z.z_max_m))
    node.fail("expected finite numbers");
  return z;
}

}  // namespace

WorkspaceLimits parse_workspace_limits(const YamlNode& node) {
  reject_unknown_keys(node, {"min_m", "max_m", "approach_axis_base", "max_tilt_deg", "max_speed_m_s", "keep_out"});
  WorkspaceLimits w;
  w.min_m = node["min_m"].as_vector<3>();
  w.max_m = node["max_m"].as_vector<3>();
  static const char kAxes[] = "xyz";
  for (int i = 0; i < 3; ++i)
    if (!(w.max_m[i] > w.min_m[i]))
      node["max_m"].fail(std::string("the ") + kAxes[i] + " limit must be above min_m's (" + std::to_string(w.max_m[i]) +
                         " <= " + std::to_string(w.min_m[i]) + ")");
  const auto axis = node["approach_axis_base"];
  w.approach_axis_base = axis.as_vector<3>();
  if (w.approach_axis_base.norm() < 1e-9) axis.fail("expected a non-zero direction");
  w.approach_axis_base.normalize();
  const auto tilt = node["max_tilt_deg"];
  w.max_tilt_deg = tilt.as_positive();
  if (w.max_tilt_deg > 180.0) tilt.fail("expected an angle in (0, 180] degrees");
  w.max_speed_m_s = node["max_speed_m_s"].as_positive();
  if (node.has("keep_out")) {
    const auto zones = node["keep_out"];
    if (!zones.raw().IsSequence()) zones.fail("expected a list of zones ({name, box} or {name, cylinder})");
    std::set<std::string> names;
    for (size_t i = 0; i < zones.size(); ++i) {
      w.keep_out.push_back(parse_keep_out_zone(zones.at(i)));
      if (!names.insert(w.keep_out.back().name).second)
        zones.at(i)["name"].fail("'" + w.keep_out.back().name + "' names two zones");
    }
  }
  return w;
}

WorkspaceLimits load_workspace_limits(const std::filesystem::path& file) {
  return parse_workspace_limits(YamlNode::load_file(file.string(), file.string()));
}

}  // namespace sta
