// GigE Vision and USB3 Vision cameras through the Aravis 0.8 C API.
// Opened by address or device id only (arv_camera_new), never by broadcast discovery.
// Exposure guarantee: after an exposure or gain change, frames whose readout began before
// the change plus one full new exposure, and one frame more (overlapped exposure on real
// sensors), are discarded and counted in stats().stale_frames_discarded.
#pragma once

#include "drivers/camera/camera.hpp"
#include "drivers/camera/frame_id_unwrapper.hpp"

#include <atomic>
#include <mutex>
#include <thread>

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
  // Streaming: no frame for this long makes the camera probe its control channel and
  // report `disconnected` if it does not answer.
  std::chrono::milliseconds stall_timeout{1500};
};

// The GenICam features this backend drives, as the device names them: the SFNC names real
// cameras use (ExposureTime, Gain, DeviceSerialNumber) when the device has them, else the
// older ones (ExposureTimeAbs, GainRaw, DeviceID: Aravis's fake camera, pre-SFNC models).
// Empty when the device has neither (gain: no gain control).
struct AravisFeatureNames {
  std::string exposure, gain, serial;
};

class AravisCamera final : public Camera {
 public:
  explicit AravisCamera(std::string address_or_id, AravisOptions options = {});
  ~AravisCamera() override;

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

  // GigE only: the packet size in use, and the largest the path allows (Aravis probes it).
  [[nodiscard]] int packet_size() const;
  int auto_packet_size();
  void set_packet_size(int bytes);
  // AcquisitionFrameRate, when the device offers it; returns the rate applied.
  double set_frame_rate(double hz);
  // The feature names resolved when the camera was opened.
  [[nodiscard]] AravisFeatureNames feature_names() const;

 private:
  struct Settings {
    std::optional<double> exposure_us, gain, frame_rate_hz;
    std::optional<Roi> roi;
    std::optional<PixelFormat> format;
    int packet_size = 0;
  };

  void open_locked();
  void close_locked();
  void require_open(const char* what) const;
  [[noreturn]] void fail(const char* what, _GError* error);
  void apply_settings_locked();
  void start_acquisition_locked(int buffers);
  void stop_acquisition_locked();
  void mark_settings_changed_locked(double exposure_us);
  bool probe_alive();
  // Frame from a completed buffer, or nothing when it must be dropped (incomplete, stale).
  std::optional<Frame> take_buffer(_ArvBuffer* buffer);
  void acquisition_loop();
  void lose_connection(const std::string& why);
  void harvest_stream_stats_locked();
  static void on_control_lost(void* device, void* self);

  std::string address_;
  AravisOptions options_;
  mutable std::recursive_mutex mutex_;
  _ArvCamera* camera_ = nullptr;
  _ArvStream* stream_ = nullptr;
  bool is_gv_ = false;
  CameraInfo info_;
  AravisFeatureNames names_;
  Settings settings_;  // restored on reconnect
  double exposure_us_ = 0, gain_ = 0;  // applied, as read back
  Roi roi_;
  PixelFormat format_ = PixelFormat::mono8;

  // Exposure guarantee state (acquisition thread and setters, under mutex_).
  uint64_t stale_until_host_ns_ = 0;
  int stale_margin_frames_ = 0;

  CameraStats stats_;
  uint64_t harvested_missing_ = 0, harvested_resent_ = 0;
  FrameIdUnwrapper ids_;
  std::atomic<bool> control_lost_{false};
  std::atomic<bool> disconnected_{false};
  std::atomic<bool> streaming_{false};
  std::atomic<bool> stop_{false};
  std::thread thread_;
  std::function<void(Frame&&)> on_frame_;
  int stream_buffers_ = 0;
  bool resume_after_reconnect_ = false;
};

}  // namespace sta
