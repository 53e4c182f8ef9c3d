// `sta bench-render`: time to render one full 2448x2048 frame of each target (trace + blur +
// photometry, then one exposure) on one thread and on all cores.
#include "algorithms/geometry/pose.hpp"
#include "algorithms/geometry/viewpoint.hpp"
#include "protocol/icd/icd_loader.hpp"
#include "server/tools.hpp"
#include "simulators/render/renderer.hpp"
#include "simulators/render/sensor.hpp"

#include <CLI/CLI.hpp>
#include <fmt/core.h>
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>

#include <chrono>
#include <ctime>
#include <thread>

namespace sta {

namespace {

// CPU time of the calling thread: on a shared, loaded machine this is what one render costs
// one core, whatever else runs.
double thread_cpu_ms() {
  timespec ts{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return static_cast<double>(ts.tv_sec) * 1e3 + static_cast<double>(ts.tv_nsec) * 1e-6;
}

double ms_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
}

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
  app.add_flag("--json", as_json, "print one JSON object");
  app.add_option("--viewpoint", viewpoint, "viewpoint of the vertical targets")->capture_default_str();
  app.add_option("--repeats", repeats, "renders per measurement (the best is kept)")->capture_default_str();
  app.add_option("--target", targets, "targets to render (default: all five)");
  CLI11_PARSE(app, argc, argv);
  try {
    const Icd icd = load_icd(default_icd_dir());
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
    }
    if (as_json) fmt::print("{}\n", j.dump());
    return 0;
  } catch (const std::exception& e) {
    fmt::print(stderr, "sta bench-render: {}\n", e.what());
    return 1;
  }
}

}  // namespace sta
