#include "drivers/camera/camera_base.hpp"

#include <algorithm>
#include <cmath>

namespace sta {

std::string CameraBase::fmt_num(double v) {
  std::string s = std::to_string(v);
  s.erase(s.find_last_not_of('0') + 1);
  if (!s.empty() && s.back() == '.') s.pop_back();
  return s;
}

CameraBase::CameraBase(Traits traits)
    : traits_(std::move(traits)), stale_(traits_.stale), ids_(traits_.id_bits) {}

CameraBase::~CameraBase() {
  // Derived classes close() in their destructors, while their hooks still exist.
  stop_ = true;
  if (thread_.joinable()) thread_.join();
}

template <class F>
decltype(auto) CameraBase::device_call(F&& f) {
  try {
    return f();
  } catch (const CameraError& e) {
    if (e.kind() == CameraErrorKind::disconnected) disconnected_ = true;
    throw;
  }
}

void CameraBase::require_open(const char* what) const {
  if (disconnected_) throw CameraError(CameraErrorKind::disconnected, std::string(what) + ": " + name() + " is disconnected");
  if (!open_) throw CameraError(CameraErrorKind::device_error, std::string(what) + ": " + name() + " is not open");
}

void CameraBase::open() {
  std::lock_guard lock(mutex_);
  if (open_) return;
  open_locked();
}

void CameraBase::open_locked() {
  DeviceState d = device_call([&] { return device_open(); });
  open_ = true;
  disconnected_ = false;
  if (!traits_.static_info) info_ = std::move(d.info);
  exposure_us_ = d.exposure_us;
  gain_ = d.gain;
  begin_id_session();
  // Restore what the user set (after a reconnect the device starts from its defaults).
  const Settings s = settings_;
  if (s.format) set_pixel_format(*s.format);
  if (s.roi) set_roi(*s.roi);
  restore_device_settings();
  if (s.exposure_us) set_exposure_us(*s.exposure_us);
  if (s.gain) set_gain(*s.gain);
}

void CameraBase::close() {
  stop_streaming();
  std::lock_guard lock(mutex_);
  close_locked();
}

void CameraBase::close_locked() noexcept {
  if (stream_running_) stream_stop();
  stream_running_ = false;
  if (open_) device_close();
  open_ = false;
}

bool CameraBase::is_open() const {
  std::lock_guard lock(mutex_);
  return open_ && !disconnected_;
}

CameraInfo CameraBase::info() const {
  if (traits_.static_info) return info_;  // written once, in the constructor
  std::lock_guard lock(mutex_);
  require_open("info");
  return info_;
}

void CameraBase::begin_id_session() {
  ids_ = FrameIdUnwrapper(traits_.id_bits);
  session_first_.reset();
}

void CameraBase::mark_settings_changed_locked() { stale_.settings_changed(clock_ns(), exposure_us_); }

double CameraBase::set_exposure_us(double us) {
  std::lock_guard lock(mutex_);
  require_open("set_exposure_us");
  if (!std::isfinite(us) || us <= 0.0)
    throw CameraError(CameraErrorKind::invalid_parameter, "exposure " + fmt_num(us) + " us must be positive");
  exposure_us_ = device_call([&] { return device_exposure_us(us); });
  settings_.exposure_us = us;
  mark_settings_changed_locked();
  return exposure_us_;
}

double CameraBase::set_gain(double gain) {
  std::lock_guard lock(mutex_);
  require_open("set_gain");
  if (!std::isfinite(gain)) throw CameraError(CameraErrorKind::invalid_parameter, "gain " + fmt_num(gain) + " is not a number");
  gain_ = device_call([&] { return device_gain(gain); });
  settings_.gain = gain;
  mark_settings_changed_locked();
  return gain_;
}

template <class Apply>
void CameraBase::with_stream_remade(Apply&& apply) {
  const bool remake = stream_running_ && traits_.restart_for_geometry;
  if (remake) {
    stream_stop();
    stream_running_ = false;  // stays so if the change or the restart fails: the stream ends
  }
  device_call(apply);
  mark_settings_changed_locked();
  if (remake) {
    device_call([&] { stream_start(stream_buffers_); });
    stream_running_ = true;
    begin_id_session();
  }
}

void CameraBase::set_roi(const Roi& roi) {
  std::lock_guard lock(mutex_);
  require_open("set_roi");
  const int sw = info_.sensor_width, sh = info_.sensor_height;
  const int w = roi.width == 0 ? sw - roi.x : roi.width;
  const int h = roi.height == 0 ? sh - roi.y : roi.height;
  if (roi.x < 0 || roi.y < 0 || w <= 0 || h <= 0 || roi.x + w > sw || roi.y + h > sh)
    throw CameraError(CameraErrorKind::invalid_parameter,
                      "ROI x=" + std::to_string(roi.x) + " y=" + std::to_string(roi.y) + " w=" + std::to_string(roi.width) +
                          " h=" + std::to_string(roi.height) + " lies outside the " + std::to_string(sw) + "x" +
                          std::to_string(sh) + " sensor of " + name());
  with_stream_remade([&] { device_roi(Roi{roi.x, roi.y, w, h}); });
  settings_.roi = roi;
}

void CameraBase::set_pixel_format(PixelFormat format) {
  std::lock_guard lock(mutex_);
  require_open("set_pixel_format");
  if (std::find(info_.pixel_formats.begin(), info_.pixel_formats.end(), format) == info_.pixel_formats.end())
    throw CameraError(CameraErrorKind::invalid_parameter, name() + " does not offer pixel format " + to_string(format));
  with_stream_remade([&] { device_pixel_format(format); });
  settings_.format = format;
}

std::optional<Frame> CameraBase::screen(CapturedFrame&& c) {
  uint64_t frame_id = 0;
  if (c.device_id) {
    const auto id = ids_.next(*c.device_id);
    if (id.repeated) return std::nullopt;  // a duplicate or out-of-order buffer
    stats_.frames_dropped += id.skipped;    // whole frames the stream never saw
    if (!session_first_) {
      session_first_ = id.id;
      // The first session keeps the device's own numbering; later ones continue after it.
      id_offset_ = next_id_ == 0 ? id.id : next_id_;
    }
    frame_id = id_offset_ + (id.id - *session_first_);
  }
  if (!c.complete || !c.device_id) {
    ++stats_.frames_dropped;
    return std::nullopt;
  }
  if (stale_.stale(c.stamp_ns)) {
    ++stats_.stale_frames_discarded;
    return std::nullopt;
  }
  Frame f = std::move(c.frame);
  // A fresh frame was taken at what is applied now, unless it says otherwise (its stamp holds
  // whole microseconds): then the frame's own word is what it carries.
  f.exposure_us = c.reported_exposure_us && std::abs(*c.reported_exposure_us - exposure_us_) > 1.0 ? *c.reported_exposure_us
                                                                                                   : exposure_us_;
  f.gain = gain_;
  f.frame_id = frame_id;
  next_id_ = frame_id + 1;
  f.host_timestamp = std::chrono::system_clock::now();
  ++stats_.frames_delivered;
  return f;
}

Frame CameraBase::capture_one(std::chrono::milliseconds timeout) {
  if (stream_running_) stream_stop();  // left by a stream that ended on its own
  stream_start(2);
  stream_running_ = true;
  begin_id_session();
  if (traits_.restart_clears_stale) stale_.clear();
  const auto stop = [&] {
    stream_stop();
    stream_running_ = false;
  };
  const auto deadline = std::chrono::steady_clock::now() + timeout;
  try {
    while (std::chrono::steady_clock::now() < deadline) {
      const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(deadline - std::chrono::steady_clock::now());
      if (auto c = wait_frame(std::max(left, std::chrono::milliseconds(1))))
        if (auto f = screen(std::move(*c))) {
          stop();
          return std::move(*f);
        }
    }
  } catch (const CameraError& e) {
    if (e.kind() == CameraErrorKind::disconnected) disconnected_ = true;  // a lost device is not asked to stop
    stop();
    throw;
  }
  const bool alive = device_alive();
  if (!alive) disconnected_ = true;
  stop();
  if (!alive) throw CameraError(CameraErrorKind::disconnected, name() + " stopped answering during grab");
  throw CameraError(CameraErrorKind::timeout,
                    "no complete frame from " + name() + " within " + std::to_string(timeout.count()) + " ms");
}

Frame CameraBase::grab(std::chrono::milliseconds timeout) {
  std::lock_guard lock(mutex_);
  require_open("grab");
  if (streaming_) throw CameraError(CameraErrorKind::invalid_parameter, "grab() while streaming");
  return device_call([&] { return capture_one(timeout); });
}

void CameraBase::start_streaming(int buffers, std::function<void(Frame&&)> on_frame) {
  if (buffers < traits_.min_buffers)
    throw CameraError(CameraErrorKind::invalid_parameter,
                      name() + ": streaming needs at least " + std::to_string(traits_.min_buffers) + " buffer(s)");
  if (!on_frame) throw CameraError(CameraErrorKind::invalid_parameter, "streaming needs a frame callback");
  {
    std::lock_guard lock(mutex_);
    require_open("start_streaming");
    if (streaming_) throw CameraError(CameraErrorKind::invalid_parameter, "already streaming");
  }
  if (thread_.joinable()) thread_.join();  // a stream that ended on its own
  std::lock_guard lock(mutex_);
  require_open("start_streaming");
  if (stream_running_) stream_stop();  // what such a stream left
  stream_running_ = false;
  on_frame_ = std::move(on_frame);
  device_call([&] { stream_start(buffers); });
  stream_running_ = true;
  begin_id_session();
  stream_buffers_ = buffers;
  resume_after_reconnect_ = false;
  stop_ = false;
  streaming_ = true;
  thread_ = std::thread([this] { acquisition_loop(); });
}

void CameraBase::acquisition_loop() {
  while (!stop_) {
    bool running;
    {
      std::lock_guard lock(mutex_);
      running = stream_running_;
    }
    if (!running) {
      if (stop_) return;  // stop_streaming() stopped the device
      // A change's restart failed (the setter threw): say so, do not spin.
      end_stream(CameraError(CameraErrorKind::device_error, name() + ": the stream could not be re-made after a change"));
      return;
    }
    std::optional<CapturedFrame> c;
    try {
      c = wait_frame(std::chrono::milliseconds(100));
    } catch (const CameraError& e) {
      if (!stop_) end_stream(e);  // not an error of a stream being stopped on purpose
      return;
    }
    if (!c) continue;
    // A buffer cut short by stop_streaming() itself (the device stopped mid-frame, the stream
    // aborted its pending buffers) is not a frame the stream lost: not counted as dropped.
    if (stop_ && !c->complete) continue;
    std::optional<Frame> frame;
    {
      std::lock_guard lock(mutex_);
      frame = screen(std::move(*c));
    }
    if (frame) on_frame_(std::move(*frame));
  }
}

void CameraBase::end_stream(const CameraError& error) {
  {
    std::lock_guard lock(mutex_);
    streaming_ = false;
    if (error.kind() == CameraErrorKind::disconnected) {
      disconnected_ = true;
      resume_after_reconnect_ = true;
    }
  }
  report_stream_error(error);
}

void CameraBase::stop_streaming() {
  {
    // The device stops first, so that it does not lose frames into full buffers while the
    // thread winds down (a wait in progress comes back empty).
    std::lock_guard lock(mutex_);
    stop_ = true;
    if (stream_running_) stream_stop();
    stream_running_ = false;
  }
  if (thread_.joinable()) thread_.join();
  std::lock_guard lock(mutex_);
  streaming_ = false;
  resume_after_reconnect_ = false;
}

bool CameraBase::reconnect() {
  stop_ = true;
  if (thread_.joinable()) thread_.join();
  bool resume;
  int buffers;
  {
    std::lock_guard lock(mutex_);
    resume = resume_after_reconnect_;
    buffers = stream_buffers_;
    streaming_ = false;
    disconnected_ = true;  // whatever is left of the old connection cannot be trusted
    close_locked();
    try {
      open_locked();
    } catch (const CameraError&) {
      close_locked();
      disconnected_ = true;
      return false;
    }
    ++stats_.reconnects;
  }
  // A stream the loss cut resumes with the same callback.
  if (resume) {
    try {
      start_streaming(buffers, on_frame_);
    } catch (const CameraError&) {
      // Lost again at once: still to be resumed by the next reconnect().
      std::lock_guard lock(mutex_);
      disconnected_ = true;
      resume_after_reconnect_ = true;
      return false;
    }
  }
  return true;
}

CameraStats CameraBase::stats() const {
  std::lock_guard lock(mutex_);
  CameraStats s = stats_;
  add_device_stats(s);
  return s;
}

}  // namespace sta
