// The simulated camera: a Camera whose pixels come from a pluggable FrameSource (the test
// pattern of known radiance, or the scene renderer). It behaves like the real backends:
// exposure clamped to the ICD limits, typed errors, a device clock, frame ids, streaming
// with a bounded buffer pool on its own thread, frames in flight at a settings change
// discarded, and an injectable disconnection for the reconnect logic.
#pragma once

#include "algorithms/model/icd_types.hpp"
#include "drivers/camera/camera.hpp"
#include "drivers/camera/frame_source.hpp"

#include <atomic>
#include <condition_variable>
#include <deque>
#include <mutex>
#include <thread>

namespace sta {

struct SimCameraOptions {
  double frame_rate_hz = 30.0;  // streaming rate (slower when the exposure is longer)
  // true: a frame takes its exposure time in wall-clock time (timeouts behave as on a
  // device); false: frames are produced as fast as the source renders them.
  bool real_time = true;
  double gain_max = 16.0;
  std::string serial = "SIM-0001";
};

class SimCamera final : public Camera {
 public:
  SimCamera(std::shared_ptr<FrameSource> source, const CameraModel& model, SimCameraOptions options = {});
  ~SimCamera() override;

  void open() override;
  void close() override;
  [[nodiscard]] bool is_open() const override;
  [[nodiscard]] CameraInfo info() const override;

  double set_exposure_us(double us) override;
  double set_gain(double gain) override;
  void set_roi(const Roi& roi) override;
  void set_pixel_format(PixelFormat format) override;

  Frame grab(std::chrono::milliseconds timeout) override;
  void start_streaming(int buffers, std::function<void(Frame&&)> on_frame) override;
  void stop_streaming() override;
  bool reconnect() override;
  [[nodiscard]] CameraStats stats() const override;

  // Fault injection: the camera behaves as if unplugged until reconnect().
  void simulate_disconnect();

 private:
  struct Settings {
    double exposure_us;
    double gain;
    Roi roi;
    PixelFormat format;
    uint64_t generation;  // bumped by every change, so frames in flight can be recognised
  };
  struct Pending {
    Frame frame;
    uint64_t generation;
  };

  Frame take_frame(const Settings& s);  // renders one frame with the given settings
  void require_usable(const char* what) const;
  void producer_loop(int buffers);
  void consumer_loop();
  void join_streaming();

  std::shared_ptr<FrameSource> source_;
  CameraModel model_;
  SimCameraOptions options_;

  mutable std::mutex mutex_;  // guards settings_, stats_, open_, disconnected_, queue_
  std::condition_variable queue_cv_;
  Settings settings_;
  CameraStats stats_;
  bool open_ = false;
  bool disconnected_ = false;
  uint64_t next_frame_id_ = 0;
  int lost_stream_buffers_ = 0;  // > 0: a stream ended by a disconnection, resumed by reconnect()
  std::chrono::steady_clock::time_point device_epoch_;

  std::atomic<bool> streaming_{false};
  std::function<void(Frame&&)> on_frame_;
  std::deque<Pending> queue_;
  std::thread producer_, consumer_;
};

}  // namespace sta
