// Simulation configuration (config/sim/sim.yaml): what the ICD does not say but a simulated
// bench needs: where each target sits in the arm base frame, the arm's positioning error,
// the prior error at the viewpoints the ICD gives no figure for, the camera's fixed-pattern
// seed and the arm shadow casters.
#pragma once

#include "algorithms/model/icd_types.hpp"
#include "simulators/render/effects.hpp"
#include "simulators/render/renderer.hpp"

#include <filesystem>
#include <map>
#include <optional>
#include <string>

namespace sta::sim {

struct SimConfig {
  std::map<std::string, Pose> T_base_target;  // rga: the terrain frame (z = terrain normal)
  double arm_error_translation_m = 0.0005;    // 1 sigma per axis
  double arm_error_rotation_deg = 0.05;
  double near_prior_translation_m = 0.003;    // intermediate / close prior, 1 sigma per axis
  double near_prior_rotation_deg = 0.5;
  uint64_t camera_seed = 20261214;
  render::ArmOccluders arm;
};

// The built-in defaults (the same values as config/sim/sim.yaml).
SimConfig default_sim_config();

// Loads a YAML file over the defaults; throws ConfigError naming the file and key.
SimConfig load_sim_config(const std::filesystem::path& file);

}  // namespace sta::sim
