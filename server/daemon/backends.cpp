// Builds the camera and arm backends the configuration names. In simulation the camera
// renders the configured world seen from the simulated arm's true pose, so every frame
// shows what the arm's camera would see; the truth (target pose, scene parameters) is
// kept for results marked as such and never reaches the localizer.
#include "algorithms/geometry/camera_projection.hpp"
#include "algorithms/geometry/pose.hpp"
#include "drivers/arm/can_arm.hpp"
#include "drivers/arm/can_transport.hpp"
#include "drivers/camera/camera_factory.hpp"
#include "protocol/icd/icd_loader.hpp"
#include "server/daemon/hardware.hpp"
#include "server/daemon/pipelines.hpp"
#include "simulators/arm/arm_sim.hpp"
#include "simulators/render/scene.hpp"
#include "simulators/render/scene_frame_source.hpp"

#include <opencv2/imgcodecs.hpp>

namespace sta::daemon {

Hardware::~Hardware() {
  camera.reset();
  arm.reset();
  for (auto& t : teardown) t();
}

namespace {

struct SimArm {
  std::shared_ptr<ArmSimulator> simulator;  // in-process only
  std::function<Pose()> true_T_base_flange;
};

}  // namespace

Hardware make_hardware(const DaemonConfig& config, const Icd& icd) {
  Hardware hw;
  hw.hand_eye = icd.hand_eye;
  const CameraModel icd_model = load_camera_model(config.camera.model_file, config.camera.model_file.filename().string());

  // ---- arm ----
  CanArmOptions arm_options;
  arm_options.limits = config.arm.workspace;
  SimArm sim_arm;
  if (config.arm.backend == "sim") {
    ArmSimConfig sc;
    sc.initial_T_base_flange = config.arm.T_base_flange_home;
    sc.motion.max_speed_m_s = std::max(sc.motion.max_speed_m_s, config.arm.workspace.max_speed_m_s);
    sc.seed = config.simulation->seed;
    sc.noise_position_m = config.simulation->arm_noise_position_m;
    sc.noise_rotation_deg = config.simulation->arm_noise_rotation_deg;
    auto simulator = std::make_shared<ArmSimulator>(sc);
    auto [client, server] = can::SeqPacketTransport::make_pair();
    simulator->add_port(std::move(server));
    simulator->start();
    sim_arm.simulator = simulator;
    sim_arm.true_T_base_flange = [simulator] { return simulator->T_base_flange(); };
    hw.teardown.push_back([simulator] { simulator->stop(); });
    hw.arm = std::make_unique<CanArm>(std::move(client), arm_options);
  } else {
    // A separate controller: the daemon re-opens the link with this when the transport dies.
    CanArm::TransportOpener open;
    if (config.arm.backend.rfind("sim:", 0) == 0)
      open = [path = config.arm.backend.substr(4)] { return can::SeqPacketTransport::connect(path); };
    else
      open = [name = config.arm.backend.substr(10)] { return std::make_unique<can::SocketCanTransport>(name); };
    hw.arm = std::make_unique<CanArm>(open(), arm_options, open);
  }
  hw.arm->connect();
  if (!sim_arm.true_T_base_flange) {
    // A separate simulator process: its telemetry (5 um noise) is the best pose we have.
    Arm* arm = hw.arm.get();
    sim_arm.true_T_base_flange = [arm] { return arm->telemetry().T_base_flange; };
  }

  // ---- camera ----
  if (config.camera.backend == "sim") {
    const auto& sim = *config.simulation;
    hw.camera_model = scaled_camera(icd_model, config.camera.sim_scale);
    const std::string target = config.taught_T_base_target.begin()->first;
    // Every taught target stands in the one simulated world (the OS lid beside the OS, the
    // workbench); the rga's terrain needs a scene of its own, so with it only the first target.
    std::vector<render::PlacedTarget> placed;
    for (const auto& [name, taught] : config.taught_T_base_target) {
      placed.push_back({render::random_scene_spec(icd, name, sim.seed), sim.world_T_base_target.at(name)});
      placed.back().spec.sun_azimuth_deg = sim.sun_azimuth_deg;
      placed.back().spec.sun_elevation_deg = sim.sun_elevation_deg;
    }
    const bool world = placed.size() > 1 && !config.taught_T_base_target.count("rga");
    const auto& spec = placed.front().spec;
    const Pose T_base_target = world ? Pose::Identity() : placed.front().T_world_target;  // the scene's frame
    render::RenderOptions ro;
    ro.threads = config.camera.render_threads;
    ro.arm.T_cam_flange = icd.hand_eye.T_flange_cam.inverse();
    if (target == "os_container") ro.held_tube = render::held_tube_from_icd(icd);  // the gripper's tube, in view
    render::ExposeOptions eo;
    eo.threads = config.camera.render_threads;
    eo.camera_seed = sim.seed;
    const Pose T_flange_cam = icd.hand_eye.T_flange_cam;
    auto pose = sim_arm.true_T_base_flange;
    auto source = std::make_shared<render::SceneFrameSource>(
        hw.camera_model, world ? render::build_world_scene(icd, placed) : render::build_scene(icd, spec),
        [pose, T_flange_cam] { return pose() * T_flange_cam; },
        T_base_target, ro, eo, sim.seed);
    CameraFactoryContext ctx;
    ctx.sim_source = source;
    ctx.model = hw.camera_model;
    ctx.sim.real_time = config.camera.sim_real_time;
    hw.camera = make_camera("sim", ctx);
    std::map<std::string, nlohmann::json> truths;
    for (const auto& p : placed) {
      if (!world && p.spec.target != target) continue;
      truths[p.spec.target] = {
          {"T_base_target", pose_to_json(p.T_world_target)},
          {"glove_offset_mm", {p.spec.glove_offset_m.x() * 1000.0, p.spec.glove_offset_m.y() * 1000.0}},
          {"hub_rotation_deg", p.spec.hub_rotation_deg},
          {"sun", {{"azimuth_deg", p.spec.sun_azimuth_deg}, {"elevation_deg", p.spec.sun_elevation_deg}}},
          {"seed", sim.seed}};
    }
    // A world target that is not rendered (the OS a lid is placed on) has its pose only.
    hw.truth = [truths, world_poses = sim.world_T_base_target](const std::string& t) -> std::optional<nlohmann::json> {
      if (const auto it = truths.find(t); it != truths.end()) return it->second;
      if (const auto it = world_poses.find(t); it != world_poses.end()) return nlohmann::json{{"T_base_target", pose_to_json(it->second)}};
      return std::nullopt;
    };
    hw.true_T_base_flange = pose;
  } else {
    hw.camera_model = icd_model;
    CameraFactoryContext ctx;
    ctx.model = icd_model;
    hw.camera = make_camera(config.camera.backend, ctx);
  }
  hw.camera->open();
  hw.camera->set_pixel_format(PixelFormat::mono16);
  if (config.camera.flat_field_file) {
    cv::Mat flat = cv::imread(config.camera.flat_field_file->string(), cv::IMREAD_UNCHANGED);
    if (flat.type() != CV_16UC1 || flat.cols != hw.camera_model.width || flat.rows != hw.camera_model.height)
      throw ConfigError(config.file.string(), "camera.flat_field",
                        "expected a 16-bit grayscale PNG of the camera's size");
    hw.flat_field = flat;
  }
  attach_pipelines(hw, config, icd);
  return hw;
}

}  // namespace sta::daemon
