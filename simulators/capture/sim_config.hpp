// Simulation configuration (config/sim/sim.yaml): what the ICD does not say but a simulated
// bench needs: where each target sits in the arm base frame, the arm's positioning error,
// the prior error at the viewpoints the ICD gives no figure for, the camera's fixed-pattern
// seed, the arm shadow casters, the held tube and the bounds of the OS prior error.
#pragma once

#include "algorithms/model/icd_types.hpp"
#include "simulators/render/effects.hpp"
#include "simulators/render/renderer.hpp"

#include <filesystem>
#include <map>
#include <optional>
#include <string>

namespace sta::sim {

// The bound of a prior error drawn uniformly in magnitude (OS captures).
struct PriorBound {
  double translation_m = 0.0;
  double rotation_deg = 0.0;
};

struct SimConfig {
  std::map<std::string, Pose> T_base_target;  // rga: the terrain frame (z = terrain normal)
  double arm_error_translation_m = 0.0005;    // 1 sigma per axis
  double arm_error_rotation_deg = 0.05;
  double near_prior_translation_m = 0.003;    // intermediate / close prior, 1 sigma per axis
  double near_prior_rotation_deg = 0.5;
  uint64_t camera_seed = 20261214;
  render::ArmOccluders arm;
  // OS intermediate and close viewpoints: bounds of the prior error (far: the ICD's bound).
  // Twice the published Table 2 mean of the stage before (far 6.501 mm / 4.861 deg,
  // intermediate 1.240 mm / 1.659 deg): what the previous estimate leaves, with margin.
  std::map<std::string, PriorBound> os_prior_bound = {{"intermediate", {0.013, 9.7}}, {"close", {0.0025, 3.3}}};
  // Tag-board prior (os_lid, workbench), 1 sigma per axis at every viewpoint. The ICD gives
  // the boards no prior error; this is the Bit Carousel's teach-point error (arm/viewpoints.yaml),
  // the same kind of ground-taught approach.
  double tag_board_prior_translation_m = 0.020;
  double tag_board_prior_rotation_deg = 3.0;
  bool held_tube = true;  // render the gripper's tube in os_container captures
  Material held_tube_side = render::kHeldTubeSideMaterial;
};

// The held tube that `target`'s captures show: the ICD's for os_container (when the config
// enables it), disabled for every other target (their tools hold no tube).
render::HeldTube held_tube_for(const Icd& icd, const SimConfig& config, const std::string& target);

// The built-in defaults (the same values as config/sim/sim.yaml).
SimConfig default_sim_config();

// Loads a YAML file over the defaults; throws ConfigError naming the file and key.
SimConfig load_sim_config(const std::filesystem::path& file);

}  // namespace sta::sim
