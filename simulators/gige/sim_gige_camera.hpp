// A GigE Vision device on a local interface (Aravis's fake GigE camera: GVCP control and
// GVSP streaming) whose frames are renders of the simulated world from the arm's pose, at
// the ExposureTime, Gain, PixelFormat and region the client set. It serves its own GenICam
// description (sim_gige_camera.xml, compiled in) with the SFNC feature names real cameras
// use, instead of Aravis's fake-camera model (ExposureTimeAbs, GainRaw, DeviceID).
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

// The GenICam XML the device serves (simulators/gige/sim_gige_camera.xml).
const char* sim_gige_genicam_xml();

// Mono8, Mono12, Mono12Packed and Mono16 (GigE Vision pixel format codes).
bool pixel_format_served(uint32_t pixel_format);

// The 12-bit DN window `dn` (CV_16UC1, row-major) in a served pixel format, into `size`
// bytes at `data`: Mono8 = DN >> 4; Mono12 and Mono16 = the DN in 16 bits, little-endian;
// Mono12Packed = two pixels in three bytes (GigE Vision 2.0: B0 = p0[11:4],
// B1 = p1[3:0] << 4 | p0[3:0], B2 = p1[11:4]). False for another format or a short buffer.
bool encode_pixels(const cv::Mat& dn, uint32_t pixel_format, uint8_t* data, size_t size);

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
  // Frame information stamped into the first pixels of Mono12/Mono16 frames
  // (drivers/camera/frame_info_stamp.hpp): what the sensor really applied to the frame.
  bool frame_info = false;
  // Fault injection: the first ExposureTime change seen at or after frame
  // `miss_exposure_after` (-1: never) is not applied by the sensor (the write was acknowledged
  // and reads back): frames keep the exposure before it until ExposureTime changes again.
  int miss_exposure_after = -1;
  // Fault injection: from frame `stuck_exposure_after` (-1: never) on, the sensor applies no
  // ExposureTime change at all (each write is acknowledged and reads back; the frames keep the
  // exposure they had), until clear_faults(): a sensor stuck for good, not once.
  int stuck_exposure_after = -1;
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
  uint64_t missed_exposure_frames = 0;  // frames exposed at a stale exposure (fault injection)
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
  // The camera repaired in the field (thread-safe): the injected exposure faults end, and the
  // next frame is exposed as ExposureTime says; the connection is untouched.
  void clear_faults();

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
  // The sensor's exposure as the fault injection sees it: the register's last value, and what
  // is applied (they differ while a missed change holds).
  unsigned register_exposure_us_ = 0, sensor_exposure_us_ = 0;
  bool exposure_missed_ = false;
  bool faults_cleared_ = false;
  SimGigeStats stats_;
  bool warned_format_ = false;

  _ArvGvFakeCamera* device_ = nullptr;
  std::thread worker_;
};

}  // namespace sta::gige
