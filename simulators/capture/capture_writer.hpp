// Writes one simulated capture (sta-capture/1) with its ground truth: the work behind
// `sta-sim capture` and each case of `sta-sim dataset`.
#pragma once

#include "algorithms/model/icd_types.hpp"
#include "simulators/render/effects.hpp"
#include "simulators/render/renderer.hpp"
#include "simulators/capture/sim_config.hpp"

#include <filesystem>
#include <memory>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

namespace sta::sim {

// Bad request (unknown target or viewpoint, impossible pose, ...): nothing was written.
class SimInputError : public std::invalid_argument {
 public:
  using std::invalid_argument::invalid_argument;
};

// Which OS slots hold tubes. The served slot is always empty (a tube is coming to it).
struct Occupancy {
  enum class Mode { random, all, none, list };
  Mode mode = Mode::random;  // random: each slot full with probability 1/2 (from the seed)
  std::vector<int> slots;    // list: the full slots
};

// "random", "all", "none" or a comma-separated list of slot indices (0 to slot_count - 1, no
// repeats). Throws SimInputError naming --occupancy.
Occupancy parse_occupancy(const std::string& text, int slot_count);
std::string occupancy_name(const Occupancy& o);  // random / all / none / list

struct CaptureRequest {
  std::string target;
  std::string viewpoint;                // far / intermediate / close (not for rga or --pose)
  std::optional<Pose> T_cam_target;     // explicit camera pose instead of a viewpoint
  std::optional<int> slot;              // os_container: served slot (default: drawn from the seed)
  uint64_t seed = 1;
  std::optional<double> sun_azimuth_deg, sun_elevation_deg;  // default: drawn from the seed
  std::vector<double> exposures_us;     // empty: the automatic oracle bracket
  bool noise = true;
  bool blur = true;
  bool flat = true;                     // also write flat.png
  bool write_irradiance = false;        // also write the noise-free irradiance (32-bit TIFF)
  int supersample = 8;
  int threads = 1;
  // Departures from the ICD's ideal bench (docs/simulator.md, "Effects"); none by default.
  render::EffectSet effects;
  double calibration_scale = 1.0;                          // times the ICD calibration sigmas
  std::optional<render::IntrinsicsDelta> calibration_delta;  // explicit residual instead of a draw
  // os_container only (SimInputError for another target).
  Occupancy occupancy;
  // Prior error bounds overriding the ICD far bound and the sim config's intermediate/close
  // bounds (>= 0); magnitudes drawn uniformly up to the bound, or exactly at it.
  std::optional<double> prior_bound_translation_m, prior_bound_rotation_deg;
  bool prior_error_exact = false;
  // The viewpoint's roll about the tool axis (deg), replacing the ICD roll_deg plus the arm roll
  // that os_container::choose_arm_roll picks for the served slot.
  std::optional<double> roll_deg;
  // Tag boards only (SimInputError for another target). clutter: occluders, shadow casters and
  // stray tags drawn from the seed (render::random_tag_clutter). tilt_max_deg: the camera
  // orbits the board origin off the ICD viewpoint by a tilt drawn uniformly in [tilt_min_deg,
  // tilt_max_deg] toward a random azimuth, then rolls about its optical axis by up to +-30 deg
  // (tilt_max_deg 0: the ICD viewpoint exactly). tilt_min_deg 0 draws exactly as before it
  // existed (same seed, same bytes); above 0 it keeps a steep set steep.
  bool clutter = false;
  double tilt_max_deg = 0.0;
  double tilt_min_deg = 0.0;
};

// The largest tilt_max_deg accepted: beyond it the far tags of a board shrink to slivers.
inline constexpr double kMaxTiltDeg = 75.0;

struct CaptureSummary {
  std::filesystem::path dir;
  std::vector<std::vector<double>> exposures_us;  // per view
  double render_ms = 0;
  double sun_azimuth_deg = 0, sun_elevation_deg = 0;
};

struct SimContext {
  Icd icd;
  std::filesystem::path camera_file;  // copied into every capture
  SimConfig config;
  std::shared_ptr<const render::RayTable> rays;
  // The ICD camera's calibration_uncertainty, when its camera file states one (needed to
  // draw the calibration effect).
  std::optional<render::CalibrationSigma> calibration_sigma;
  render::HandEyeSigma hand_eye_sigma;
};

// Renders and writes the capture folder `out` atomically (a temporary sibling folder, then a
// rename). Throws SimInputError for a bad request and std::runtime_error for I/O failures;
// either way no folder named `out` appears.
CaptureSummary write_capture(const SimContext& ctx, const CaptureRequest& request, const std::filesystem::path& out);

}  // namespace sta::sim
