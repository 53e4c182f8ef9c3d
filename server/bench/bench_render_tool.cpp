// `sta bench-render`: time to render one full 2448x2048 frame of each target (trace + blur +
// photometry, then one exposure) on one thread and on all cores.
#include "algorithms/geometry/pose.hpp"
#include "algorithms/geometry/viewpoint.hpp"
#include "protocol/icd/icd_loader.hpp"
#include "server/bench/bench_clock.hpp"
#include "server/tools.hpp"
#include "simulators/render/effects.hpp"
#include "simulators/render/renderer.hpp"
#include "simulators/render/sensor.hpp"

#include <CLI/CLI.hpp>
#include <fmt/core.h>
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>

#include <chrono>
#include <thread>

namespace sta {

namespace {

// The calling thread's CPU time is what one render costs one core on a loaded machine.
using bench::ms_since;
using bench::thread_cpu_ms;

// The camera pose of the benchmark view: the named viewpoint (rga: 0.40 m straight above).
Pose bench_pose(const Icd& icd, const std::string& target, const std::string& viewpoint, const render::Scene& scene) {
  if (target != "rga") return viewpoint_T_cam_target(icd, target, viewpoint, target == "os_container" ? std::optional<int>(0) : std::nullopt);
  Eigen::Matrix3d R;
  R << 1, 0, 0, 0, -1, 0, 0, 0, -1;  // looking down the terrain normal
  const Eigen::Vector3d p = scene.T_scene_target.translation() + Eigen::Vector3d(0, 0, icd.viewpoints.targets.at("rga").camera_distance_m);
  return make_pose(R, p).inverse();
}

}  // namespace

int bench_render_tool_main(int argc, char** argv) {
  CLI::App app{"Render benchmark: one 2448x2048 frame per target, one thread and all cores"};
  bool as_json = false;
  std::string viewpoint = "far";
  int repeats = 1;
  std::vector<std::string> targets(kTargetNames.begin(), kTargetNames.end());
  std::string effects_list;
  app.add_flag("--json", as_json, "print one JSON object");
  app.add_option("--viewpoint", viewpoint, "viewpoint of the vertical targets")->capture_default_str();
  app.add_option("--repeats", repeats, "renders per measurement (the best is kept)")->capture_default_str();
  app.add_option("--target", targets, "targets to render (default: all five)");
  app.add_option("--effects", effects_list,
                 "also render each target with these sta-sim effects (one thread, same run) and print the ratio");
  CLI11_PARSE(app, argc, argv);
  try {
    const Icd icd = load_icd(default_icd_dir());
    const render::EffectSet effects = render::parse_effects(effects_list);
    const int all = std::max(1, static_cast<int>(std::thread::hardware_concurrency()));
    auto t0 = std::chrono::steady_clock::now();
    const auto rays = render::make_ray_table(icd.camera, all);
    const double table_ms = ms_since(t0);
    nlohmann::json j = {{"width", icd.camera.width}, {"height", icd.camera.height}, {"cores", all},
                        {"ray_table_ms", table_ms}, {"viewpoint", viewpoint}, {"targets", nlohmann::json::object()}};
    if (!as_json)
      fmt::print("{}x{} frames, {} cores, ray table (once per camera) {:.0f} ms\n{:<14} {:>12} {:>12} {:>12} {:>10} {:>12} {:>14}\n",
                 icd.camera.width, icd.camera.height, all, table_ms, "target", "1 thread ms", "1 thr CPU ms", "all cores ms",
                 "blur ms", "expose ms", "supersampled px");
    for (const std::string& target : targets) {
      if (!render::is_known_target(target)) throw std::invalid_argument("unknown target '" + target + "'");
      render::SceneSpec spec = render::random_scene_spec(icd, target, 1);
      spec.sun_azimuth_deg = 20;
      spec.sun_elevation_deg = 40;
      const render::Scene scene = render::build_scene(icd, spec);
      const std::string vp = icd.viewpoints.targets.at(target).named.count(viewpoint) ? viewpoint : "far";
      const Pose T_cam_scene = bench_pose(icd, target, vp, scene);
      render::RenderOptions ro;
      ro.arm.T_cam_flange = icd.hand_eye.T_flange_cam.inverse();
      double best1 = 1e18, bestn = 1e18, best_cpu = 1e18;
      render::Irradiance irr;
      for (int threads : {1, all}) {
        ro.threads = threads;
        cv::setNumThreads(threads == 1 ? 1 : all);
        for (int r = 0; r < std::max(1, repeats); ++r) {
          t0 = std::chrono::steady_clock::now();
          const double c0 = thread_cpu_ms();
          irr = render::render_irradiance(scene, icd.camera, *rays, T_cam_scene, ro);
          (threads == 1 ? best1 : bestn) = std::min(threads == 1 ? best1 : bestn, ms_since(t0));
          if (threads == 1) best_cpu = std::min(best_cpu, thread_cpu_ms() - c0);
        }
      }
      render::ExposeOptions eo;
      t0 = std::chrono::steady_clock::now();
      const cv::Mat prnu = render::prnu_gain(icd.camera, eo.camera_seed, {0, 0, icd.camera.width, icd.camera.height});
      const double prnu_ms = ms_since(t0);
      t0 = std::chrono::steady_clock::now();
      render::expose(irr.e_per_s, {0, 0}, icd.camera, 1000.0, 7, eo, prnu);
      const double expose_ms = ms_since(t0);
      j["targets"][target] = {{"render_1_thread_ms", best1}, {"render_1_thread_cpu_ms", best_cpu}, {"render_all_cores_ms", bestn},
                              {"blur_ms", irr.stats.blur_ms}, {"expose_1_thread_ms", expose_ms},
                              {"prnu_pattern_ms", prnu_ms}, {"supersampled_pixels", irr.stats.supersampled_pixels},
                              {"viewpoint", target == "rga" ? "0.40 m above" : vp}};
      if (!as_json)
        fmt::print("{:<14} {:>12.0f} {:>12.0f} {:>12.0f} {:>10.0f} {:>12.0f} {:>14}\n", target, best1, best_cpu, bestn,
                   irr.stats.blur_ms, expose_ms, irr.stats.supersampled_pixels);
      if (effects.any()) {
        // The same view with the effects, one thread, renders interleaved with effect-free
        // ones so that both see the same load; CPU time of this thread, best of the repeats.
        render::Scene fx_scene = scene;
        if (effects.scratches) render::add_scratches(fx_scene, 1);
        if (effects.specular) render::add_specular(fx_scene, 1);
        render::RenderOptions fx_ro = ro;
        fx_ro.threads = 1;
        fx_ro.indirect = effects.indirect;
        render::RenderOptions plain_ro = ro;
        plain_ro.threads = 1;
        cv::setNumThreads(1);
        render::WindowState window;
        if (effects.dust) window.dust = render::draw_dust(icd.camera, 1).dust;
        if (effects.smudge) window.smudges = render::draw_smudge(icd.camera, 1).smudges;
        double plain_cpu = 1e18, fx_cpu = 1e18, derive_cpu = 0, window_cpu = 1e18;
        render::Irradiance fx_irr;
        for (int r = 0; r < std::max(1, repeats); ++r) {
          double c0 = thread_cpu_ms();
          render::render_irradiance(scene, icd.camera, *rays, T_cam_scene, plain_ro);
          plain_cpu = std::min(plain_cpu, thread_cpu_ms() - c0);
          c0 = thread_cpu_ms();
          std::shared_ptr<const render::RayTable> fx_rays = rays;
          CameraModel fx_cam = icd.camera;
          if (effects.calibration) {  // a 1-sigma residual of the ICD's stated size
            fx_cam = render::apply_intrinsics_delta(icd.camera, {1.2, 1.2, 1.0, -1.0, 0.0008, -0.001});
            fx_rays = render::derive_ray_table(*rays, icd.camera, fx_cam, 1);
            derive_cpu = thread_cpu_ms() - c0;
          }
          fx_irr = render::render_irradiance(fx_scene, fx_cam, *fx_rays, T_cam_scene, fx_ro);
          const double c1 = thread_cpu_ms();
          render::apply_window(fx_irr.e_per_s, {0, 0}, fx_cam, window, 1);
          window_cpu = std::min(window_cpu, thread_cpu_ms() - c1);
          fx_cpu = std::min(fx_cpu, thread_cpu_ms() - c0);
        }
        j["targets"][target]["effects"] = {{"names", effects.names()}, {"plain_1_thread_cpu_ms", plain_cpu},
                                           {"effects_1_thread_cpu_ms", fx_cpu}, {"ratio", fx_cpu / plain_cpu},
                                           {"calibration_ray_table_cpu_ms", derive_cpu},
                                           {"window_cpu_ms", window_cpu}, {"indirect_ms", fx_irr.stats.indirect_ms},
                                           {"indirect_nodes", fx_irr.stats.indirect_nodes},
                                           {"supersampled_pixels", fx_irr.stats.supersampled_pixels}};
        if (!as_json)
          fmt::print("  with effects: {:.0f} ms CPU against {:.0f} ms without ({:.2f}x; calibration ray table {:.0f} ms, "
                     "window {:.0f} ms, indirect grids {:.0f} ms / {} nodes, {} supersampled px)\n",
                     fx_cpu, plain_cpu, fx_cpu / plain_cpu, derive_cpu, window_cpu, fx_irr.stats.indirect_ms,
                     fx_irr.stats.indirect_nodes, fx_irr.stats.supersampled_pixels);
      }
    }
    if (as_json) fmt::print("{}\n", j.dump());
    return 0;
  } catch (const std::exception& e) {
    fmt::print(stderr, "sta bench-render: {}\n", e.what());
    return 1;
  }
}

}  // namespace sta
