// Workspace limits from YAML (config/arm/workspace.yaml, or a section of the daemon's
// configuration). Every key is required and unknown keys are rejected, because a typo in a
// safety limit must not silently fall back to a default.
#pragma once

#include "drivers/arm/arm.hpp"
#include "protocol/icd/yaml_reader.hpp"

#include <filesystem>

namespace sta {

// Keys: min_m [x,y,z], max_m [x,y,z], approach_axis_base [x,y,z], max_tilt_deg, max_speed_m_s.
WorkspaceLimits parse_workspace_limits(const YamlNode& node);
WorkspaceLimits load_workspace_limits(const std::filesystem::path& file);

}  // namespace sta
