// The daemon's YAML configuration (config/server/*.yaml), validated at start: every error
// names the file and the key.
#pragma once

#include "algorithms/model/icd_types.hpp"
#include "drivers/arm/arm.hpp"

#include <filesystem>
#include <map>
#include <optional>
#include <string>

namespace sta::daemon {

struct CameraConfig {
  std::string backend;  // "sim", "aravis:<address>", "v4l2:/dev/videoN"
  std::filesystem::path model_file;  // camera model (ICD format)
  std::optional<std::filesystem::path> flat_field_file;  // 16-bit PNG
  double sim_scale = 1.0;   // sim: renders a sensor downscaled by this factor (tests)
  bool sim_real_time = false;  // sim: a frame takes its exposure in wall-clock time
  int render_threads = 2;
};

struct ArmConfig {
  std::string backend;  // "sim", "sim:<socket path>", "socketcan:<interface>"
  WorkspaceLimits workspace;
  double speed_m_s = 0.1;
  double settle_timeout_s = 30.0;
  Pose T_base_flange_home = Pose::Identity();  // where the simulated arm starts
};

struct AcquisitionConfig {
  double exposure_us = 2000.0;  // single frames until set_exposure changes it
  int bracket_frames = 3;       // HDR bracket length
  double bracket_ratio = 4.0;   // exposure ratio between consecutive bracket frames
  double frame_timeout_s = 20.0;
};

struct SimulationConfig {
  uint64_t seed = 1;
  double sun_azimuth_deg = 20.0;
  double sun_elevation_deg = 40.0;
  std::map<std::string, Pose> world_T_base_target;  // the true poses (the simulator's world)
  // The in-process arm simulator's telemetry noise (1 sigma). It is drawn once per telemetry
  // frame at wall-clock ticks, so which draw a capture records depends on timing: only with
  // zero noise is a whole approach bit-identical run to run (docs/daemon.md).
  double arm_noise_position_m = 5e-6;
  double arm_noise_rotation_deg = 5e-4;
};

// Where `pick_place` puts a picked target down (issue 14: the OS lid onto the OS container).
// The ICD gives no lid mechanics: the seat is the project's configuration (docs/protocol.md).
struct PlacementConfig {
  std::string onto;                    // the target it is put on
  Pose T_base_onto = Pose::Identity(); // where that is, as surveyed; a newer estimate of it replaces this
  Pose T_onto_target = Pose::Identity();  // the seated target's frame in the onto target's frame
  double hover_m = 0.10;               // approach and retreat distance along the target's z
};

// The kinds the shipped sequences (sequences/*.yaml) send: every kind but shutdown.
std::vector<std::string> default_sequencer_kinds();

struct DaemonConfig {
  std::filesystem::path file;
  std::string digest;  // of the file's bytes, published in Status
  std::string server_id = "egsed";
  std::filesystem::path icd_dir;
  uint32_t dds_domain = 0;
  std::filesystem::path dds_config;
  // dds.security: required = refuse to start unless dds.config turns DDS Security on (the
  // bench); off = refuse a secure dds.config; absent = whatever dds.config says.
  enum class Security { as_configured, required, off } dds_security = Security::as_configured;
  // dds.sequencer_kinds: what the sequencer role may send (docs/protocol.md, "Security").
  std::vector<std::string> sequencer_kinds = default_sequencer_kinds();
  std::filesystem::path archive_dir;
  CameraConfig camera;
  ArmConfig arm;
  AcquisitionConfig acquisition;
  std::map<std::string, Pose> taught_T_base_target;  // per target: the prior (teach point)
  std::map<std::string, PlacementConfig> placements;  // by the picked target (configured)
  std::optional<SimulationConfig> simulation;        // required when a backend is simulated
  int queue_depth = 4;
  double heartbeat_s = 1.0;
  double telemetry_hz = 20.0;
  bool publish_images = true;
  int image_downscale = 4;  // Image topic: live frames downscaled by this factor
};

// Loads and validates; relative paths are relative to the configuration file's folder.
DaemonConfig load_daemon_config(const std::filesystem::path& file);

}  // namespace sta::daemon
