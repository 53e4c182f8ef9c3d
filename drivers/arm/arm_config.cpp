#include "drivers/arm/arm_config.hpp"

#include <string>

namespace sta {

WorkspaceLimits parse_workspace_limits(const YamlNode& node) {
  reject_unknown_keys(node, {"min_m", "max_m", "approach_axis_base", "max_tilt_deg", "max_speed_m_s"});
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
  return w;
}

WorkspaceLimits load_workspace_limits(const std::filesystem::path& file) {
  return parse_workspace_limits(YamlNode::load_file(file.string(), file.string()));
}

}  // namespace sta
