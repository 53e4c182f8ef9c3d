#include "simulators/gige/gige_world.hpp"

#include "algorithms/geometry/camera_projection.hpp"
#include "protocol/icd/icd_loader.hpp"
#include "simulators/capture/sim_config.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>

namespace sta::gige {

GigeWorld make_gige_world(const GigeWorldRequest& r) {
  // A comma-separated list puts several targets in one world (render::build_world_scene).
  std::vector<std::string> targets;
  for (size_t at = 0; at <= r.target.size();) {
    const size_t comma = std::min(r.target.find(',', at), r.target.size());
    targets.push_back(r.target.substr(at, comma - at));
    at = comma + 1;
  }
  for (const std::string& t : targets) {
    if (!render::is_known_target(t))
      throw std::invalid_argument("unknown target '" + t + "' (expected bit_carousel, os_container, rga, os_lid or "
                                  "workbench, or a comma-separated list of them)");
    if (std::count(targets.begin(), targets.end(), t) > 1) throw std::invalid_argument("target '" + t + "' is listed twice");
  }
  if (targets.size() > 1 && std::count(targets.begin(), targets.end(), "rga"))
    throw std::invalid_argument("the rga stands alone in its world (its terrain is its own scene)");
  if (!(r.scale > 0.0 && r.scale <= 1.0))
    throw std::invalid_argument("--scale " + std::to_string(r.scale) + " must be in (0, 1]");
  if (r.threads < 1) throw std::invalid_argument("--threads must be >= 1");
  if (r.sun_elevation_deg && !(*r.sun_elevation_deg > 0.0 && *r.sun_elevation_deg <= 90.0))
    throw std::invalid_argument("sun elevation " + std::to_string(*r.sun_elevation_deg) +
                                " deg must be in (0, 90] (the upper hemisphere)");
  GigeWorld w;
  w.icd = load_icd(r.icd_dir.empty() ? default_icd_dir() : std::filesystem::path(r.icd_dir));
  const sim::SimConfig cfg = r.config_file.empty() ? sim::default_sim_config() : sim::load_sim_config(r.config_file);
  w.cam = scaled_camera(w.icd.camera, r.scale);
  if (w.cam.width < 16 || w.cam.height < 16)
    throw std::invalid_argument("--scale " + std::to_string(r.scale) + " leaves a sensor smaller than 16x16");
  std::vector<render::PlacedTarget> placed;
  for (const std::string& t : targets) {
    render::SceneSpec spec = render::random_scene_spec(w.icd, t, r.seed);
    if (r.sun_azimuth_deg) spec.sun_azimuth_deg = *r.sun_azimuth_deg;
    if (r.sun_elevation_deg) spec.sun_elevation_deg = *r.sun_elevation_deg;
    const auto it = cfg.T_base_target.find(t);
    if (it == cfg.T_base_target.end())
      throw std::invalid_argument("simulation configuration '" + (r.config_file.empty() ? "built-in" : r.config_file) +
                                  "' places no '" + t + "' in the world");
    placed.push_back({spec, it->second});
  }
  w.spec = placed.front().spec;
  if (placed.size() == 1) {
    w.scene = render::build_scene(w.icd, w.spec);
    w.T_base_scene = placed.front().T_world_target;
  } else {
    w.scene = render::build_world_scene(w.icd, placed);  // its frame is the base frame
    w.T_base_scene = Pose::Identity();
  }
  w.T_flange_cam = w.icd.hand_eye.T_flange_cam;
  w.render_options.threads = r.threads;
  w.render_options.blur = r.blur;
  w.render_options.arm = cfg.arm;
  w.render_options.arm.T_cam_flange = w.T_flange_cam.inverse();
  w.render_options.held_tube = sim::held_tube_for(w.icd, cfg, targets.front());
  w.expose_options.noise = r.noise;
  w.expose_options.camera_seed = cfg.camera_seed;
  w.expose_options.threads = r.threads;
  w.noise_seed = r.seed;
  return w;
}

cv::Mat expose_window(const GigeWorld& world, const cv::Mat& e_per_s_full, const cv::Mat& prnu_full, cv::Rect roi,
                      double exposure_us, double gain, uint64_t frame_index) {
  render::ExposeOptions eo = world.expose_options;
  eo.gain = gain;
  return render::expose(e_per_s_full(roi), roi.tl(), world.cam, exposure_us,
                        render::mix_seed(world.noise_seed, frame_index), eo,
                        eo.prnu ? prnu_full(roi) : cv::Mat());
}

}  // namespace sta::gige
