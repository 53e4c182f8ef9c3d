// A GigE Vision device on a local interface (Aravis's fake GigE camera: GVCP control and
// GVSP streaming) whose frames are renders of the simulated world from the arm's pose, at
// the ExposureTimeAbs, GainRaw, pixel format and region the client set.
//
// Frame semantics (what a served frame is):
// - Exposure, gain, format, region: read from the device registers when the frame is filled
//   and applied to that frame (the sensor model runs in the fill), so a frame is always at
//   the settings in force when it was filled.
// - Pose: the arm pose is sampled from the arm simulator's telemetry. Rendering takes about
//   a second at full resolution, so a worker thread renders once per settled pose: after
//   every motion, at the first idle sample. A frame filled while the arm is idle waits until
//   the render of the current settled pose exists, so it shows that pose; a frame filled
//   during motion shows the last settled pose (a real camera would show a blur that no
//   consumer uses). The wait blocks the device's single thread (GVCP and GVSP), so the
//   device heartbeat timeout is raised to cover it.
#pragma once

#include "simulators/gige/gige_world.hpp"

#include <chrono>
#include <condition_variable>
#include <functional>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <thread>

struct _ArvGvFakeCamera;
struct _ArvBuffer;

namespace sta::gige {

struct PoseSample {
  Pose T_base_cam = Pose::Identity();
  bool moving = false;
};

struct SimGigeOptions {
  std::string interface_address = "127.0.0.1";  // an IPv4 address or interface name (lo)
  std::string serial = "STA-SIM-GV01";
  // Device-side heartbeat timeout (GevHeartbeatTimeout), raised from Aravis's 3 s so that a
  // fill waiting for a render does not drop the controller.
  int heartbeat_timeout_ms = 10000;
  // A fill waits at most this long for the render of the current pose, then serves the
  // latest render and counts a late frame.
  std::chrono::milliseconds max_fill_wait{8000};
  // An idle pose this far from the one rendered is a new pose even without a motion seen
  // (a move shorter than the poll period); far above the simulator's 5 um telemetry noise.
  double settled_jump_m = 1e-4;
  double settled_jump_deg = 0.01;
  std::chrono::milliseconds poll_period{10};
};

struct SimGigeStats {
  uint64_t frames_served = 0;
  uint64_t renders = 0;
  uint64_t motion_frames = 0;  // filled during arm motion: the last settled pose
  uint64_t waited_frames = 0;  // filled after waiting for the render of a new settled pose
  uint64_t late_frames = 0;    // the wait ran out: an older pose served
  double max_fill_wait_ms = 0;
  double last_render_ms = 0;
  double last_expose_ms = 0;
};

class SimGigeCamera {
 public:
  SimGigeCamera(GigeWorld world, std::function<PoseSample()> sample_pose, SimGigeOptions options);
  ~SimGigeCamera();
  SimGigeCamera(const SimGigeCamera&) = delete;
  SimGigeCamera& operator=(const SimGigeCamera&) = delete;

  // Binds the GigE Vision ports and starts the worker; throws std::runtime_error naming the
  // interface when the device cannot start (e.g. port 3956 already taken).
  void start();
  void stop();
  [[nodiscard]] SimGigeStats stats() const;

 private:
  struct Render {
    uint64_t epoch = 0;
    Pose T_base_cam = Pose::Identity();
    cv::Mat e_per_s;  // full sensor, CV_32F
  };

  void observe_locked(const PoseSample& s);
  void worker_loop();
  void fill(_ArvBuffer* buffer, unsigned exposure_us, unsigned gain_raw, unsigned pixel_format);
  static void fill_trampoline(_ArvBuffer* buffer, void* self, unsigned exposure_us, unsigned gain_raw,
                              unsigned pixel_format);

  GigeWorld world_;
  std::function<PoseSample()> sample_pose_;
  SimGigeOptions options_;
  std::shared_ptr<const render::RayTable> rays_;
  cv::Mat prnu_;

  mutable std::mutex mutex_;
  std::condition_variable cv_;
  bool stop_ = false;
  bool moving_ = false;
  uint64_t epoch_ = 0;  // one per settled pose
  std::optional<Pose> epoch_pose_;
  std::shared_ptr<const Render> latest_;
  uint64_t frame_index_ = 0;
  SimGigeStats stats_;
  bool warned_format_ = false;

  _ArvGvFakeCamera* device_ = nullptr;
  std::thread worker_;
};

}  // namespace sta::gige
