// `sta hwcheck`: the hardware-layer demonstration. Opens the configured camera (the
// simulated one over the ICD test pattern by default), runs a short exposure sweep and
// checks that the response is linear, then drives the arm simulator over the CAN protocol
// (socket pair carrying struct can_frame bytes): a move, its telemetry, a refused move.
#include "algorithms/geometry/pose.hpp"
#include "drivers/arm/can_arm.hpp"
#include "drivers/camera/camera_factory.hpp"
#include "drivers/camera/test_pattern_source.hpp"
#include "protocol/icd/icd_loader.hpp"
#include "server/tools.hpp"
#include "simulators/arm/arm_sim.hpp"

#include <CLI/CLI.hpp>
#include <fmt/core.h>

#include <algorithm>
#include <cmath>
#include <numeric>

namespace sta {

namespace {

constexpr auto kGrabTimeout = std::chrono::milliseconds(5000);

int camera_check(const std::string& spec, const CameraModel& model, const std::vector<double>& sweep_us) {
  CameraFactoryContext ctx;
  ctx.model = model;
  TestPatternOptions pattern;
  pattern.width = 640;  // a small frame keeps the demonstration quick; the pattern is the ICD sensor model
  pattern.height = 512;
  auto source = std::make_shared<TestPatternSource>(model, pattern);
  ctx.sim_source = source;
  auto camera = make_camera(spec, ctx);
  camera->open();
  const CameraInfo info = camera->info();
  fmt::print("camera {} ({} {} serial {}): {}x{}, exposure {:g}..{:g} us\n", spec, info.vendor, info.model, info.serial,
             info.sensor_width, info.sensor_height, info.exposure_min_us, info.exposure_max_us);
  camera->set_pixel_format(PixelFormat::mono16);

  // Linearity on the test pattern's brightest patch that stays below 70 % of full well at the
  // longest exposure of the sweep (for a real camera: the whole frame).
  const double t_longest = *std::max_element(sweep_us.begin(), sweep_us.end()) * 1e-6;
  cv::Rect probe;
  double probe_rate = 0.0;
  for (int i = 0; i < source->patch_count(); ++i)
    if (source->patch_rate(i) * t_longest < 0.7 * model.full_well_e && source->patch_rate(i) > probe_rate) {
      probe_rate = source->patch_rate(i);
      probe = source->patch_rect(i);
    }
  std::vector<double> rate;
  for (double t : sweep_us) {
    const double applied = camera->set_exposure_us(t);
    const Frame f = camera->grab(kGrabTimeout);
    const cv::Mat roi = spec == "sim" && probe_rate > 0.0 ? f.image(probe) : f.image;
    const double mean_dn = cv::mean(roi)[0] - model.black_level_dn;
    rate.push_back(mean_dn / f.exposure_us);
    fmt::print("  exposure set {:>8.1f} us  applied {:>8.1f} us  frame {:>3}  mean {:>7.1f} DN above black  ({:.4f} DN/us)\n",
               t, applied, f.frame_id, mean_dn, rate.back());
  }
  const double mean_rate = std::accumulate(rate.begin(), rate.end(), 0.0) / static_cast<double>(rate.size());
  double worst = 0.0;
  for (double r : rate) worst = std::max(worst, std::abs(r / mean_rate - 1.0));
  fmt::print("  response linear to {:.2f} % over the sweep\n", 100.0 * worst);
  const CameraStats s = camera->stats();
  fmt::print("  frames delivered {}, dropped {}, stale discarded {}\n", s.frames_delivered, s.frames_dropped,
             s.stale_frames_discarded);
  camera->close();
  return worst < 0.05 ? 0 : 1;
}

int arm_check() {
  ArmSimulator sim;
  auto [client_end, controller_end] = can::SeqPacketTransport::make_pair();
  sim.add_port(std::move(controller_end));
  sim.start();
  CanArm arm(std::move(client_end), CanArmOptions{});
  arm.connect();
  const ArmTelemetry t0 = arm.telemetry();
  fmt::print("arm sim over CAN (socket pair): state {}, telemetry at {} Hz, flange at [{:.4f} {:.4f} {:.4f}] m\n",
             to_string(t0.state), arm.advertised_telemetry_rate_hz(), t0.T_base_flange.translation().x(),
             t0.T_base_flange.translation().y(), t0.T_base_flange.translation().z());

  Pose goal = t0.T_base_flange;
  goal.translation() += Eigen::Vector3d(0.05, -0.03, 0.02);
  const auto start = std::chrono::steady_clock::now();
  arm.move_to(goal, 0.1);
  const ArmTelemetry t1 = arm.wait_until_settled(std::chrono::seconds(10));
  const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  const PoseError e = pose_error(t1.T_base_flange, goal);
  fmt::print("  move of {:.1f} mm settled in {:.2f} s, {:.3f} mm / {:.4f} deg from the goal, state {}\n",
             1e3 * (goal.translation() - t0.T_base_flange.translation()).norm(), secs, 1e3 * e.translation_m.norm(),
             rad2deg(e.rotation_rad.norm()), to_string(t1.state));

  Pose outside = goal;
  outside.translation().x() += 5.0;
  try {
    arm.move_to(outside, 0.1);
    fmt::print("  ERROR: a move 5 m away was accepted\n");
    return 1;
  } catch (const ArmError& err) {
    fmt::print("  move outside the workspace refused: {}\n", err.what());
  }
  arm.disconnect();
  sim.stop();
  return e.translation_m.norm() < 1e-3 ? 0 : 1;
}

}  // namespace

int hwcheck_tool_main(int argc, char** argv) {
  CLI::App app{"Hardware-layer check: camera exposure sweep and an arm move over the CAN protocol"};
  std::string camera_spec = "sim";
  std::string icd_dir = default_icd_dir().string();
  std::vector<double> sweep{100, 400, 1600, 6400};
  app.add_option("--camera", camera_spec, "camera spec: sim | aravis:<address> | v4l2:/dev/videoN")->capture_default_str();
  app.add_option("--sweep", sweep, "exposures (us)")->delimiter(',');
  app.add_option("--icd", icd_dir, "ICD folder")->capture_default_str();
  CLI11_PARSE(app, argc, argv);
  try {
    const Icd icd = load_icd(icd_dir);
    const int cam = camera_check(camera_spec, icd.camera, sweep);
    const int arm = arm_check();
    fmt::print("hardware check: camera {}, arm {}\n", cam == 0 ? "ok" : "FAILED", arm == 0 ? "ok" : "FAILED");
    return cam == 0 && arm == 0 ? 0 : 1;
  } catch (const std::exception& e) {
    fmt::print(stderr, "sta hwcheck: {}\n", e.what());
    return 2;
  }
}

}  // namespace sta
