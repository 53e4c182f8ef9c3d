// What the simulated GigE camera shows: the configured world (a target placed in the arm
// base frame by the simulation configuration, with the scene randomisation of a seed), the
// ICD camera (optionally scaled down for tests), and the sensor model. The tool and the
// tests build it the same way, so a test can render in process what the camera must serve.
#pragma once

#include "algorithms/model/icd_types.hpp"
#include "simulators/render/renderer.hpp"
#include "simulators/render/scene.hpp"
#include "simulators/render/sensor.hpp"

#include <optional>
#include <string>

namespace sta::gige {

struct GigeWorldRequest {
  std::string icd_dir;      // empty: default_icd_dir()
  std::string config_file;  // simulation configuration (config/sim/sim.yaml); empty: built-in defaults
  std::string target = "bit_carousel";  // or a comma-separated list: several targets in one world
                                        // (e.g. os_lid,os_container; the first sets the sun, held tube)
  uint64_t seed = 7;        // scene randomisation and temporal noise
  std::optional<double> sun_azimuth_deg, sun_elevation_deg;
  double scale = 1.0;       // sensor scale: same field of view, fewer pixels (0 < scale <= 1)
  int threads = 1;          // render and exposure threads
  bool noise = true;        // shot and read noise
  bool blur = true;         // defocus and diffraction
};

struct GigeWorld {
  Icd icd;
  CameraModel cam;  // the ICD camera, scaled
  render::Scene scene;
  render::SceneSpec spec;  // the first target's
  Pose T_base_scene = Pose::Identity();
  Pose T_flange_cam = Pose::Identity();
  render::RenderOptions render_options;
  render::ExposeOptions expose_options;
  uint64_t noise_seed = 0;
};

// Throws std::invalid_argument naming a bad parameter, ConfigError for bad files.
GigeWorld make_gige_world(const GigeWorldRequest& request);

// Noise-free-or-not DN (CV_16U, 12-bit) of the sensor window `roi` from a full-sensor
// irradiance and PRNU, for one frame: the one exposure path of the server and the tests.
cv::Mat expose_window(const GigeWorld& world, const cv::Mat& e_per_s_full, const cv::Mat& prnu_full, cv::Rect roi,
                      double exposure_us, double gain, uint64_t frame_index);

}  // namespace sta::gige
