// UVC and other V4L2 cameras through the kernel API directly (linux/videodev2.h):
// mmap streaming with poll timeouts, GREY / Y16 / Y10 / Y12 (and packed Y10P / Y12P),
// exposure through V4L2_CID_EXPOSURE_ABSOLUTE (100 us units) and gain through
// V4L2_CID_GAIN or V4L2_CID_ANALOGUE_GAIN, ROI through the crop selection (or in software
// when the driver has none). The same exposure guarantee as the Aravis backend.
#pragma once

#include "drivers/camera/camera.hpp"
#include "drivers/camera/frame_id_unwrapper.hpp"
#include "drivers/camera/v4l2_format.hpp"

#include <atomic>
#include <mutex>
#include <thread>

namespace sta {

class V4l2Camera final : public Camera {
 public:
  explicit V4l2Camera(std::string device_path);
  ~V4l2Camera() override;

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

 private:
  struct Mapped {
    void* data = nullptr;
    size_t length = 0;
  };
  struct Settings {
    std::optional<double> exposure_us, gain;
    std::optional<Roi> roi;
    std::optional<PixelFormat> format;
  };

  void open_locked();
  void close_locked();
  void require_open(const char* what) const;
  [[noreturn]] void fail_errno(const std::string& what, int err);
  int xioctl(unsigned long request, void* arg);
  void read_format_locked();
  void start_capture_locked(int buffers);
  void stop_capture_locked();
  void mark_settings_changed_locked();
  // Waits up to `timeout` for one buffer; a frame when it is fresh and complete.
  std::optional<Frame> dequeue_locked(std::chrono::milliseconds timeout, bool& got_buffer);
  void acquisition_loop();

  std::string path_;
  mutable std::recursive_mutex mutex_;
  int fd_ = -1;
  CameraInfo info_;
  Settings settings_;
  std::vector<uint32_t> offered_;
  uint32_t fourcc_ = 0;
  int width_ = 0, height_ = 0;
  size_t bytes_per_line_ = 0;
  std::optional<v4l2::ControlRange> exposure_range_, gain_range_;
  uint32_t gain_id_ = 0;
  bool has_crop_ = false;
  v4l2::Rect crop_bounds_;
  std::optional<Roi> software_roi_;  // when the driver cannot crop
  cv::Point crop_origin_;            // applied crop offset inside the bounds
  double exposure_us_ = 0, gain_ = 0;
  std::vector<Mapped> buffers_;
  uint64_t stale_until_ns_ = 0;  // CLOCK_MONOTONIC, as V4L2 timestamps
  int stale_margin_frames_ = 0;
  FrameIdUnwrapper ids_{32};
  CameraStats stats_;
  std::atomic<bool> disconnected_{false};
  std::atomic<bool> streaming_{false}, stop_{false};
  bool resume_after_reconnect_ = false;
  int stream_buffers_ = 0;
  std::function<void(Frame&&)> on_frame_;
  std::thread thread_;
};

}  // namespace sta
