// Workspace limits from YAML (config/arm/workspace.yaml, or a section of the daemon's
// configuration). Every key is required and unknown keys are rejected, because a typo in a
// safety limit must not silently fall back to a default.
#pragma once

#include "drivers/arm/arm.hpp"
#include "protocol/icd/yaml_reader.hpp"

#include <filesystem>

namespace sta {

// Keys: min_m [x,y,z], max_m [x,y,z], approach_axis_base [x,y,z], max_tilt_deg, max_speed_m_s,
// and keep_out (optional): a list of {name, box: {min_m, max_m}} or
// {name, cylinder: {center_xy_m [x,y], radius_m, z_min_m, z_max_m}} (base frame, metres).
WorkspaceLimits parse_workspace_limits(const YamlNode& node);
WorkspaceLimits load_workspace_limits(const std::filesystem::path& file);

}  // namespace sta
