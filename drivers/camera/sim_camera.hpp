// The simulated camera: a CameraBase whose pixels come from a pluggable FrameSource (the test
// pattern of known radiance, or the scene renderer). Its "device" is a producer thread that
// renders at the frame rate into a bounded pool of buffers (a frame with no free buffer is
// lost and counted); the base's streaming thread takes them out like a real transport's.
// Exposure is clamped to the ICD limits; every frame is stamped with the instant its
// settings were read, so the stale rule is exact here; an injectable disconnection drives
// the reconnect logic.
#pragma once

#include "algorithms/model/icd_types.hpp"
#include "drivers/camera/camera_base.hpp"
#include "drivers/camera/frame_source.hpp"

#include <condition_variable>
#include <deque>

namespace sta {

struct SimCameraOptions {
  double frame_rate_hz = 30.0;  // streaming rate (slower when the exposure is longer)
  // true: a frame takes its exposure time in wall-clock time (timeouts behave as on a
  // device); false: frames are produced as fast as the source renders them.
  bool real_time = true;
  double gain_max = 16.0;
  std::string serial = "SIM-0001";
};

class SimCamera final : public CameraBase {
 public:
  SimCamera(std::shared_ptr<FrameSource> source, const CameraModel& model, SimCameraOptions options = {});
  ~SimCamera() override;

  void open() override;  // refuses while unplugged; reconnect() plugs it back

  // Fault injection: the camera behaves as if unplugged until reconnect().
  void simulate_disconnect();

 private:
  struct Settings {
    double exposure_us;
    double gain;
    Roi roi;
    PixelFormat format;
  };

  DeviceState device_open() override;
  void device_close() noexcept override;
  double device_exposure_us(double us) override;
  double device_gain(double gain) override;
  void device_roi(const Roi& roi) override;
  void device_pixel_format(PixelFormat format) override;
  void stream_start(int buffers) override;
  void stream_stop() noexcept override;
  std::optional<CapturedFrame> wait_frame(std::chrono::milliseconds timeout) override;
  Frame capture_one(std::chrono::milliseconds timeout) override;
  [[nodiscard]] uint64_t clock_ns() const override;
  void add_device_stats(CameraStats& stats) const override;

  CapturedFrame render(const Settings& s, uint64_t stamp_ns);  // one frame with those settings
  void check_plugged(const char* what) const;
  void producer_loop(int buffers);

  std::shared_ptr<FrameSource> source_;
  CameraModel model_;
  SimCameraOptions options_;

  // The device's side, under its own mutex (the producer never takes the base's).
  mutable std::mutex device_mutex_;
  std::condition_variable device_cv_;
  Settings device_;
  bool unplugged_ = false;
  bool producing_ = false;
  uint64_t next_render_ = 0;    // the source's frame index (its noise is a function of it)
  uint64_t next_sequence_ = 0;  // ids of the frames that reach a buffer
  uint64_t lost_no_buffer_ = 0;
  bool epoch_set_ = false;
  std::chrono::steady_clock::time_point device_epoch_;
  std::deque<CapturedFrame> queue_;
  std::thread producer_;
};

}  // namespace sta
