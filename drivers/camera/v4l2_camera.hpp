// UVC and other V4L2 cameras through the kernel API (linux/videodev2.h), a transport of
// CameraBase: mmap streaming with poll timeouts, GREY / Y16 / Y10 / Y12 (and packed Y10P /
// Y12P), exposure through V4L2_CID_EXPOSURE_ABSOLUTE (100 us units) and gain through
// V4L2_CID_GAIN or V4L2_CID_ANALOGUE_GAIN, ROI through the crop selection (or in software
// when the driver has none). The base's stale rule runs on the buffers' CLOCK_MONOTONIC
// timestamps. Every system call goes through a V4l2Device, the kernel's by default.
#pragma once

#include "drivers/camera/camera_base.hpp"
#include "drivers/camera/v4l2_device.hpp"
#include "drivers/camera/v4l2_format.hpp"

namespace sta {

class V4l2Camera final : public CameraBase {
 public:
  explicit V4l2Camera(std::string device_path, std::shared_ptr<V4l2Device> device = kernel_v4l2_device());
  ~V4l2Camera() override;

 private:
  struct Mapped {
    void* data = nullptr;
    size_t length = 0;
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
  [[nodiscard]] uint64_t clock_ns() const override;

  [[noreturn]] void fail_errno(const std::string& what, int err);
  int xioctl(unsigned long request, void* arg);
  void read_format();

  std::string path_;
  std::shared_ptr<V4l2Device> dev_;
  int fd_ = -1;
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
  std::vector<Mapped> buffers_;
  uint64_t stream_epoch_ = 0;  // bumped whenever the buffers are made or freed
};

}  // namespace sta
