// The camera interface every backend implements (Aravis, V4L2, simulated).
// Small on purpose: the daemon and the exposure control use only this.
#pragma once

#include <opencv2/core.hpp>

#include <chrono>
#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

namespace sta {

enum class CameraErrorKind { timeout, disconnected, invalid_parameter, device_error };

const char* to_string(CameraErrorKind kind);

// Every camera failure is typed and carries the device's own message.
class CameraError : public std::runtime_error {
 public:
  CameraError(CameraErrorKind kind, const std::string& message)
      : std::runtime_error(std::string(to_string(kind)) + ": " + message), kind_(kind) {}
  [[nodiscard]] CameraErrorKind kind() const { return kind_; }

 private:
  CameraErrorKind kind_;
};

enum class PixelFormat { mono8, mono12, mono16 };
const char* to_string(PixelFormat f);

struct Roi {
  int x = 0, y = 0, width = 0, height = 0;  // width/height 0 = full sensor
};

struct CameraInfo {
  std::string vendor, model, serial, backend;  // backend: "aravis", "v4l2", "sim"
  int sensor_width = 0, sensor_height = 0;
  std::vector<PixelFormat> pixel_formats;
  double exposure_min_us = 0, exposure_max_us = 0;
  double gain_min = 0, gain_max = 0;
};

struct Frame {
  cv::Mat image;               // CV_8UC1 (mono8) or CV_16UC1 (mono12/mono16: DN values unchanged)
  PixelFormat format = PixelFormat::mono16;
  double exposure_us = 0.0;    // the exposure the device reports it applied to this frame
  double gain = 0.0;
  uint64_t frame_id = 0;       // monotonically increasing (device ids that wrap are unwrapped)
  uint64_t device_timestamp_ns = 0;
  std::chrono::system_clock::time_point host_timestamp;
  Roi roi;
};

struct CameraStats {
  uint64_t frames_delivered = 0;
  uint64_t frames_dropped = 0;        // incomplete or lost buffers
  uint64_t missing_packets = 0;       // GigE: packets never received
  uint64_t resent_packets = 0;
  uint64_t stale_frames_discarded = 0;  // frames taken before the last exposure change
  uint64_t reconnects = 0;
};

class Camera {
 public:
  virtual ~Camera() = default;
  Camera() = default;
  Camera(const Camera&) = delete;
  Camera& operator=(const Camera&) = delete;

  virtual void open() = 0;
  virtual void close() = 0;
  [[nodiscard]] virtual bool is_open() const = 0;
  [[nodiscard]] virtual CameraInfo info() const = 0;

  // Applies the exposure; returns what the device accepted (it may round).
  // Frames grabbed afterwards are guaranteed to have been taken at that exposure.
  virtual double set_exposure_us(double us) = 0;
  virtual double set_gain(double gain) = 0;
  virtual void set_roi(const Roi& roi) = 0;
  virtual void set_pixel_format(PixelFormat format) = 0;

  // One frame, taken after every setting made so far.
  virtual Frame grab(std::chrono::milliseconds timeout) = 0;

  // Continuous acquisition into a pool of `buffers` buffers; `on_frame` runs on the
  // acquisition thread. stop_streaming() joins it.
  virtual void start_streaming(int buffers, std::function<void(Frame&&)> on_frame) = 0;
  virtual void stop_streaming() = 0;

  // Tries to re-open a camera that reported `disconnected`. Returns true when it is back.
  virtual bool reconnect() = 0;

  [[nodiscard]] virtual CameraStats stats() const = 0;

  // Called on the acquisition thread when streaming ends on its own (e.g. `disconnected`),
  // so that a supervisor can react without polling. Set it before start_streaming().
  void set_stream_error_handler(std::function<void(const CameraError&)> handler) {
    stream_error_handler_ = std::move(handler);
  }

 protected:
  void report_stream_error(const CameraError& error) const {
    if (stream_error_handler_) stream_error_handler_(error);
  }

 private:
  std::function<void(const CameraError&)> stream_error_handler_;
};

}  // namespace sta
