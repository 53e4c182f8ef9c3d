// What every camera backend shares, written once: the streaming thread, the stale-frame rule
// (the exposure guarantee of camera.hpp), the settings a reconnect restores, the
// reconnect-and-resume sequence, frame-id unwrapping, the statistics and the typed
// `disconnected` state once a device is lost. A backend supplies only the transport hooks
// (open/close the device, apply one setting, start/stop its stream, wait for one buffer), as
// camera_aravis2 splits its CameraDriver from the GigE and USB3 transports.
#pragma once

#include "drivers/camera/camera.hpp"
#include "drivers/camera/frame_id_unwrapper.hpp"

#include <atomic>
#include <mutex>
#include <thread>

namespace sta {

// Which frames may still hold pixels of an earlier setting. After a change at time c with
// exposure t in force, a frame that reached the host before c + t cannot have been exposed
// entirely after c (settle_by_exposure), and `margin_frames` more cover sensors that expose
// frame k+1 while reading out frame k and so apply a setting one frame late. A transport
// that stamps each frame with the instant its exposure began (the simulator) needs neither:
// a frame stamped before c is stale, none after it is.
struct StaleFrameParams {
  bool settle_by_exposure = true;
  int margin_frames = 1;
};

class StaleFrameRule {
 public:
  using Params = StaleFrameParams;
  explicit StaleFrameRule(Params p) : p_(p) {}

  // A setting changed at `now_ns` (the clock of the frame stamps) with `exposure_us` in force.
  void settings_changed(uint64_t now_ns, double exposure_us) {
    until_ns_ = now_ns + (p_.settle_by_exposure ? static_cast<uint64_t>(exposure_us * 1000.0) : 0);
    margin_ = p_.margin_frames;
  }
  // A fresh acquisition on a device that starts clean: nothing of it can predate a setting.
  void clear() {
    until_ns_ = 0;
    margin_ = 0;
  }
  // Asked for every complete frame in arrival order; true: discard it.
  bool stale(uint64_t stamp_ns) {
    if (stamp_ns < until_ns_) return true;
    if (margin_ > 0) {
      --margin_;
      return true;
    }
    return false;
  }

 private:
  Params p_;
  uint64_t until_ns_ = 0;
  int margin_ = 0;
};

// One buffer as a transport hands it over, before the base screens it.
struct CapturedFrame {
  Frame frame;             // image, format, device_timestamp_ns and roi; the base fills the rest
  uint64_t stamp_ns = 0;   // in the transport's clock_ns(): what the stale rule compares
  std::optional<uint64_t> device_id;  // the device's (possibly wrapping) id; complete frames have one
  bool complete = true;    // false: incomplete or flagged bad by the device, counted as dropped
  // The exposure the frame itself reports (a frame information stamp), when it carries one.
  std::optional<double> reported_exposure_us;
};

class CameraBase : public Camera {
 public:
  // A derived class calls close() in its destructor: the streaming thread runs its hooks.
  ~CameraBase() override;

  void open() override;
  void close() final;
  [[nodiscard]] bool is_open() const final;
  [[nodiscard]] CameraInfo info() const final;

  double set_exposure_us(double us) final;
  double set_gain(double gain) final;
  void set_roi(const Roi& roi) final;
  void set_pixel_format(PixelFormat format) final;

  Frame grab(std::chrono::milliseconds timeout) final;
  void start_streaming(int buffers, std::function<void(Frame&&)> on_frame) final;
  void stop_streaming() final;
  bool reconnect() final;
  [[nodiscard]] CameraStats stats() const final;

  // What a backend tells the base about its transport.
  struct Traits {
    std::string name;              // names the device in every message: "camera 10.0.0.5", "v4l2 /dev/video0"
    int id_bits = 64;              // width of the device's frame ids (GigE Vision block ids: 16)
    int min_buffers = 2;           // the fewest streaming buffers the transport works with
    StaleFrameRule::Params stale;  // how the transport's frames relate to a setting change
    bool restart_clears_stale = true;  // a grab's fresh stream holds no frame of an old setting
    bool restart_for_geometry = true;  // ROI and format changes re-make the stream's buffers
    bool static_info = false;      // info() is known without the device (set_static_info)
  };

 protected:
  // What the device reports once open.
  struct DeviceState {
    CameraInfo info;
    double exposure_us = 0, gain = 0;
  };

  explicit CameraBase(Traits traits);

  // ---- Transport hooks. Called with mutex() held, except wait_frame() from the streaming
  // thread, which takes mutex() itself around whatever a concurrent setter may change.
  // They throw CameraError; a `disconnected` one marks the camera disconnected.
  virtual DeviceState device_open() = 0;
  virtual void device_close() noexcept = 0;  // the device may be gone: must not throw
  // Apply one setting (already checked for sanity, ROI resolved inside the sensor) and return
  // what the device applied, read back.
  virtual double device_exposure_us(double us) = 0;
  virtual double device_gain(double gain) = 0;
  virtual void device_roi(const Roi& roi) = 0;
  virtual void device_pixel_format(PixelFormat format) = 0;
  // Backend-only settings restored after a reconnect, before exposure and gain (frame rate...).
  virtual void restore_device_settings() {}
  virtual void stream_start(int buffers) = 0;
  virtual void stream_stop() noexcept = 0;
  // Up to `timeout` for the next buffer of the running stream; nothing when none came.
  virtual std::optional<CapturedFrame> wait_frame(std::chrono::milliseconds timeout) = 0;
  // One frame for grab(), or a timeout / disconnected error: by default a fresh two-buffer
  // stream whose buffers screen() passes or discards.
  virtual Frame capture_one(std::chrono::milliseconds timeout);
  // The clock of CapturedFrame::stamp_ns.
  [[nodiscard]] virtual uint64_t clock_ns() const = 0;
  // Asked when a grab found no frame (default capture_one): false turns the timeout into
  // `disconnected`.
  virtual bool device_alive() { return true; }
  virtual void add_device_stats(CameraStats& /*stats*/) const {}

  // ---- For the backends.
  std::recursive_mutex& mutex() const { return mutex_; }
  [[nodiscard]] const std::string& name() const { return traits_.name; }
  void require_open(const char* what) const;
  void mark_disconnected() { disconnected_ = true; }
  [[nodiscard]] bool disconnected() const { return disconnected_; }
  [[nodiscard]] double applied_exposure_us() const { return exposure_us_; }
  void set_static_info(CameraInfo info) { info_ = std::move(info); }
  static std::string fmt_num(double v);  // a number for messages: 1234.5, not 1234.500000
  [[nodiscard]] const CameraInfo& device_info() const { return info_; }  // mutex() held
  // The stale rule, id unwrapping and statistics for one buffer (mutex() held).
  std::optional<Frame> screen(CapturedFrame&& captured);

 private:
  struct Settings {  // what the user set, restored after a reconnect
    std::optional<double> exposure_us, gain;
    std::optional<Roi> roi;
    std::optional<PixelFormat> format;
  };

  void open_locked();
  void close_locked() noexcept;
  void mark_settings_changed_locked();
  void begin_id_session();
  // Stops the stream around a change of its buffers' size, and restarts it after.
  template <class Apply>
  void with_stream_remade(Apply&& apply);
  template <class F>
  decltype(auto) device_call(F&& f);
  void acquisition_loop();
  void end_stream(const CameraError& error);

  Traits traits_;
  mutable std::recursive_mutex mutex_;
  bool open_ = false;
  std::atomic<bool> disconnected_{false};
  CameraInfo info_;
  Settings settings_;
  double exposure_us_ = 0, gain_ = 0;  // applied, as read back
  StaleFrameRule stale_;
  FrameIdUnwrapper ids_;
  // Frame ids stay increasing across streams and reconnects, where a device may restart its
  // count (V4L2 restarts `sequence` at every STREAMON): each stream is a session of the
  // unwrapper, and a session after the first continues after the last id delivered.
  uint64_t next_id_ = 0;  // one past the last id delivered
  uint64_t id_offset_ = 0;
  std::optional<uint64_t> session_first_;  // the first unwrapped id of this session
  CameraStats stats_;

  bool stream_running_ = false;  // the transport's stream is started (grab or streaming)
  std::atomic<bool> streaming_{false}, stop_{false};
  bool resume_after_reconnect_ = false;
  int stream_buffers_ = 0;
  std::function<void(Frame&&)> on_frame_;
  std::thread thread_;
};

}  // namespace sta
