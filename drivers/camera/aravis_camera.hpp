// GigE Vision and USB3 Vision cameras through the Aravis 0.8 C API.
// Opened by address or device id only (arv_camera_new), never by broadcast discovery.
// The transport of a CameraBase: the exposure guarantee is the base's stale rule applied to
// each buffer's host arrival time (arv_buffer_get_system_timestamp).
#pragma once

#include "drivers/camera/camera_base.hpp"

// Aravis types, kept out of the users' translation units.
struct _ArvCamera;
struct _ArvStream;
struct _ArvBuffer;
struct _GError;

namespace sta {

struct AravisOptions {
  int packet_size = 0;        // GigE packet size in bytes; 0 = keep what the device negotiated
  bool auto_packet_size = false;  // ask Aravis for the largest size the path allows
  double frame_rate_hz = 0;   // AcquisitionFrameRate when the device has it; 0 = leave it
  // No frame for this long (streaming or in a grab) makes the camera probe its control
  // channel; two probes a stall_timeout apart that get no answer report `disconnected`.
  std::chrono::milliseconds stall_timeout{1500};
};

// The GenICam features this backend drives, as the device names them: the SFNC names real
// cameras use (ExposureTime, Gain, DeviceSerialNumber) when the device has them, else the
// older ones (ExposureTimeAbs, GainRaw, DeviceID: Aravis's fake camera, pre-SFNC models).
// Empty when the device has neither (gain: no gain control).
struct AravisFeatureNames {
  std::string exposure, gain, serial;
};

class AravisCamera final : public CameraBase {
 public:
  explicit AravisCamera(std::string address_or_id, AravisOptions options = {});
  ~AravisCamera() override;

  // GigE only: the packet size in use, and the largest the path allows (Aravis probes it).
  [[nodiscard]] int packet_size() const;
  int auto_packet_size();
  void set_packet_size(int bytes);
  // AcquisitionFrameRate, when the device offers it; returns the rate applied.
  double set_frame_rate(double hz);
  // The feature names resolved when the camera was opened.
  [[nodiscard]] AravisFeatureNames feature_names() const;

 private:
  DeviceState device_open() override;
  void device_close() noexcept override;
  double device_exposure_us(double us) override;
  double device_gain(double gain) override;
  void device_roi(const Roi& roi) override;
  void device_pixel_format(PixelFormat format) override;
  void restore_device_settings() override;
  void stream_start(int buffers) override;
  void stream_stop() noexcept override;
  std::optional<CapturedFrame> wait_frame(std::chrono::milliseconds timeout) override;
  [[nodiscard]] uint64_t clock_ns() const override;
  bool device_alive() override;
  bool control_answers();  // one control read (Width), whatever the heartbeat said
  void add_device_stats(CameraStats& stats) const override;

  [[noreturn]] void fail(const char* what, _GError* error);
  // A completed buffer as the base screens it (copied out: the buffer goes back at once).
  static CapturedFrame capture(_ArvBuffer* buffer);
  void harvest_stream_stats_locked();
  static void on_control_lost(void* device, void* self);

  std::string address_;
  AravisOptions options_;
  _ArvCamera* camera_ = nullptr;
  _ArvStream* stream_ = nullptr;
  bool is_gv_ = false;
  AravisFeatureNames names_;  // resolved when the device is opened
  // PixelFormat::mono12 travels as Mono12Packed when the device offers it: the same 12 bits in
  // three quarters of the bytes (a 5 MP frame is 7.5 MB instead of 10 on the link).
  bool mono12_packed_ = false;
  // Backend-only settings restored on reconnect (the base keeps the others).
  std::optional<double> frame_rate_hz_;
  int packet_size_ = 0;
  std::atomic<int64_t> last_buffer_ns_{0};  // steady clock: the stall watch of wait_frame()
  std::atomic<int> failed_probes_{0};       // control reads in a row that got no answer
  uint64_t harvested_missing_ = 0, harvested_resent_ = 0;
  std::atomic<bool> control_lost_{false};
};

// Whether a GigE Vision / USB3 Vision device answers its control channel at `address` (a
// direct open by address, no discovery broadcast): the readiness check of a camera started
// as a process (the fake and simulated cameras).
bool aravis_device_answers(const std::string& address);

// GigE Vision Mono12Packed (two pixels in three bytes: B0 = p0[11:4], B1 = p1[3:0] << 4 |
// p0[3:0], B2 = p1[11:4]; pixels run on across rows) into `dst` (CV_16UC1, already sized).
// False when `size` is short of what dst's pixels need.
bool unpack_mono12_packed(const void* data, size_t size, cv::Mat& dst);

}  // namespace sta
