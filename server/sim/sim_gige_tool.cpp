// `sta sim-gige --arm-socket PATH`: the simulated GigE Vision camera as its own process. It
// serves renders of the simulated world, seen from the pose of a running `sta arm-sim`, as a
// GigE Vision device on 127.0.0.1 (Aravis's fake GigE camera), so that AravisCamera drives it
// exactly as it drives the bench camera. SIGTERM or SIGINT stops it cleanly; SIGUSR1 repairs
// the injected faults (--miss-exposure-after, --stuck-exposure-after).
#include "drivers/arm/can_arm.hpp"
#include "drivers/arm/can_transport.hpp"
#include "protocol/icd/yaml_reader.hpp"
#include "server/tools.hpp"
#include "simulators/gige/sim_gige_camera.hpp"

#include <CLI/CLI.hpp>
#include <fmt/core.h>

#include <csignal>
#include <pthread.h>

namespace sta {

int sim_gige_tool_main(int argc, char** argv) {
  CLI::App app{"Simulated GigE Vision camera: renders of the simulated world from the simulated arm's pose"};
  gige::GigeWorldRequest world_request;
  gige::SimGigeOptions options;
  std::string arm_socket;
  std::string sun;
  int max_fill_wait_ms = static_cast<int>(options.max_fill_wait.count());
  bool no_noise = false, no_blur = false;
  app.add_option("--arm-socket", arm_socket, "Unix socket of a running `sta arm-sim` (the pose source)")->required();
  app.add_option("--target", world_request.target,
                 "target in the world: bit_carousel, os_container, rga, os_lid, workbench, or a comma-separated list of "
                 "them in one world (e.g. os_lid,os_container; not the rga)")
      ->capture_default_str();
  app.add_option("--seed", world_request.seed, "scene randomisation and temporal-noise seed")->capture_default_str();
  app.add_option("--sun", sun, "sun direction AZ,EL in degrees (default: drawn from the seed)");
  app.add_option("--config", world_request.config_file, "simulation configuration YAML: the world (config/sim/sim.yaml)");
  app.add_option("--icd", world_request.icd_dir, "ICD folder (default: the installed one)");
  app.add_option("--scale", world_request.scale, "sensor scale in (0, 1]: same field of view, fewer pixels (tests)")
      ->capture_default_str();
  app.add_option("--threads", world_request.threads, "render and exposure threads")->capture_default_str();
  app.add_flag("--no-noise", no_noise, "no shot or read noise (PRNU and dark current stay)");
  app.add_flag("--no-blur", no_blur, "no defocus or diffraction blur");
  app.add_option("--interface", options.interface_address, "interface address or name to serve on")->capture_default_str();
  app.add_option("--serial", options.serial, "device serial number")->capture_default_str();
  app.add_option("--heartbeat-timeout-ms", options.heartbeat_timeout_ms, "device heartbeat timeout")->capture_default_str();
  app.add_option("--max-fill-wait-ms", max_fill_wait_ms, "longest a frame waits for the render of a new pose")
      ->check(CLI::Range(1, 60000))
      ->capture_default_str();
  app.add_flag("--frame-info", options.frame_info,
               "stamp the applied exposure and gain into the first 5 pixels of Mono12/Mono16 frames");
  app.add_option("--miss-exposure-after", options.miss_exposure_after,
                 "fault injection: the first ExposureTime change at or after this frame is acknowledged but not applied "
                 "(frames keep the previous exposure until the next change)")
      ->check(CLI::Range(0, 1 << 30));
  app.add_option("--stuck-exposure-after", options.stuck_exposure_after,
                 "fault injection: from this frame on the sensor applies no ExposureTime change (acknowledged, read "
                 "back, never applied) until SIGUSR1 repairs it")
      ->check(CLI::Range(0, 1 << 30));
  CLI11_PARSE(app, argc, argv);

  try {
    if (!sun.empty()) {
      double az = 0, el = 0;
      char tail = 0;
      if (std::sscanf(sun.c_str(), "%lf,%lf%c", &az, &el, &tail) != 2)
        throw std::invalid_argument("--sun '" + sun + "': expected AZ,EL in degrees");
      world_request.sun_azimuth_deg = az;
      world_request.sun_elevation_deg = el;
    }
    world_request.noise = !no_noise;
    world_request.blur = !no_blur;
    options.max_fill_wait = std::chrono::milliseconds(max_fill_wait_ms);
    if (options.serial.empty() || options.serial.size() >= 16)
      throw std::invalid_argument("--serial '" + options.serial + "' must have 1 to 15 characters");

    // Block the stop signals in every thread, then wait for them here.
    sigset_t stop_signals;
    sigemptyset(&stop_signals);
    sigaddset(&stop_signals, SIGTERM);
    sigaddset(&stop_signals, SIGINT);
    sigaddset(&stop_signals, SIGUSR1);  // not a stop: the injected faults repaired
    pthread_sigmask(SIG_BLOCK, &stop_signals, nullptr);

    gige::GigeWorld world = gige::make_gige_world(world_request);
    const Pose T_flange_cam = world.T_flange_cam;
    const int width = world.cam.width, height = world.cam.height;

    CanArm arm(can::SeqPacketTransport::connect(arm_socket), CanArmOptions{});
    arm.connect();
    auto sample = [&arm, T_flange_cam] {
      const ArmTelemetry t = arm.telemetry();
      return gige::PoseSample{t.T_base_flange * T_flange_cam, t.state == ArmState::moving};
    };
    gige::SimGigeCamera camera(std::move(world), sample, options);
    camera.start();
    fmt::print("sim-gige: serving {} (seed {}) as GigE Vision camera {} on {}, {}x{}, pose from {}\n",
               world_request.target, world_request.seed, options.serial, options.interface_address, width, height,
               arm_socket);
    std::fflush(stdout);
    int sig = 0;
    while (sigwait(&stop_signals, &sig) == 0 && sig == SIGUSR1) {
      camera.clear_faults();
      fmt::print("sim-gige: faults cleared (SIGUSR1): exposures applied again\n");
      std::fflush(stdout);
    }
    camera.stop();
    arm.disconnect();
    const auto st = camera.stats();
    fmt::print("sim-gige: stopped by signal {}: {} frames served ({} waited for a new pose, {} during motion, {} late), "
               "{} renders (last {:.0f} ms), longest fill wait {:.0f} ms, last exposure {:.0f} ms, {} at a missed "
               "exposure\n",
               sig, st.frames_served, st.waited_frames, st.motion_frames, st.late_frames, st.renders,
               st.last_render_ms, st.max_fill_wait_ms, st.last_expose_ms, st.missed_exposure_frames);
    return 0;
  } catch (const std::exception& e) {
    fmt::print(stderr, "sta sim-gige: {}\n", e.what());
    return 2;
  }
}

}  // namespace sta
