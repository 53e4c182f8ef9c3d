#include "drivers/camera/aravis_camera.hpp"

#include <arv.h>

#include <algorithm>
#include <cmath>
#include <cstring>

namespace sta {
namespace {

uint64_t realtime_ns() {
  return static_cast<uint64_t>(
      std::chrono::duration_cast<std::chrono::nanoseconds>(std::chrono::system_clock::now().time_since_epoch())
          .count());
}

const char* arv_name(PixelFormat f) {
  switch (f) {
    case PixelFormat::mono8: return "Mono8";
    case PixelFormat::mono12: return "Mono12";
    case PixelFormat::mono16: return "Mono16";
  }
  return "Mono8";
}

std::optional<PixelFormat> from_arv(ArvPixelFormat f) {
  switch (f) {
    case ARV_PIXEL_FORMAT_MONO_8: return PixelFormat::mono8;
    case ARV_PIXEL_FORMAT_MONO_12: return PixelFormat::mono12;
    case ARV_PIXEL_FORMAT_MONO_16: return PixelFormat::mono16;
    default: return std::nullopt;
  }
}

// Errors of the control channel that mean the device is gone rather than refusing a value.
bool is_link_error(const GError* e) {
  return e != nullptr && e->domain == ARV_DEVICE_ERROR &&
         (e->code == ARV_DEVICE_ERROR_TIMEOUT || e->code == ARV_DEVICE_ERROR_NOT_CONNECTED ||
          e->code == ARV_DEVICE_ERROR_TRANSFER_ERROR || e->code == ARV_DEVICE_ERROR_NOT_FOUND);
}

// The first of `names` the device offers (SFNC name first), or "" when it has none.
std::string first_available(ArvCamera* camera, std::initializer_list<const char*> names) {
  for (const char* n : names)
    if (arv_camera_is_feature_available(camera, n, nullptr)) return n;
  return "";
}

AravisFeatureNames resolve_feature_names(ArvCamera* camera) {
  return {first_available(camera, {"ExposureTime", "ExposureTimeAbs"}), first_available(camera, {"Gain", "GainRaw"}),
          first_available(camera, {"DeviceSerialNumber", "DeviceID"})};
}

// A number feature that is a Float on most devices and an Integer on some (GainRaw, and
// ExposureTime on a few older models).
bool is_float_feature(ArvCamera* camera, const std::string& name) {
  return ARV_IS_GC_FLOAT(arv_device_get_feature(arv_camera_get_device(camera), name.c_str()));
}
double get_number(ArvCamera* camera, const std::string& name, GError** error) {
  return is_float_feature(camera, name) ? arv_camera_get_float(camera, name.c_str(), error)
                                        : static_cast<double>(arv_camera_get_integer(camera, name.c_str(), error));
}
void set_number(ArvCamera* camera, const std::string& name, double value, GError** error) {
  if (is_float_feature(camera, name))
    arv_camera_set_float(camera, name.c_str(), value, error);
  else
    arv_camera_set_integer(camera, name.c_str(), static_cast<gint64>(std::llround(value)), error);
}
void number_bounds(ArvCamera* camera, const std::string& name, double* lo, double* hi, GError** error) {
  if (is_float_feature(camera, name)) {
    arv_camera_get_float_bounds(camera, name.c_str(), lo, hi, error);
    return;
  }
  gint64 a = 0, b = 0;
  arv_camera_get_integer_bounds(camera, name.c_str(), &a, &b, error);
  *lo = static_cast<double>(a);
  *hi = static_cast<double>(b);
}

struct ErrorGuard {
  GError* error = nullptr;
  ~ErrorGuard() { g_clear_error(&error); }
  GError** operator&() { return &error; }
  explicit operator bool() const { return error != nullptr; }
};

}  // namespace

AravisCamera::AravisCamera(std::string address_or_id, AravisOptions options)
    : address_(std::move(address_or_id)), options_(options) {
  if (address_.empty()) throw CameraError(CameraErrorKind::invalid_parameter, "aravis: empty camera address or id");
  settings_.packet_size = options_.packet_size;
  if (options_.frame_rate_hz > 0) settings_.frame_rate_hz = options_.frame_rate_hz;
}

AravisCamera::~AravisCamera() { close(); }

void AravisCamera::fail(const char* what, GError* error) {
  const std::string msg = std::string(what) + " on " + address_ + ": " + (error ? error->message : "unknown error");
  const bool link = is_link_error(error) || control_lost_;
  g_clear_error(&error);
  if (link) {
    disconnected_ = true;
    throw CameraError(CameraErrorKind::disconnected, msg);
  }
  throw CameraError(CameraErrorKind::device_error, msg);
}

void AravisCamera::on_control_lost(void* /*device*/, void* self) {
  static_cast<AravisCamera*>(self)->control_lost_ = true;
}

void AravisCamera::open() {
  std::lock_guard lock(mutex_);
  if (camera_) return;
  open_locked();
}

void AravisCamera::open_locked() {
  GError* error = nullptr;
  ArvCamera* cam = arv_camera_new(address_.c_str(), &error);
  if (!cam) {
    const std::string msg = "aravis: cannot open camera '" + address_ + "': " + (error ? error->message : "not found");
    g_clear_error(&error);
    throw CameraError(CameraErrorKind::disconnected, msg);
  }
  camera_ = cam;
  control_lost_ = false;
  disconnected_ = false;
  is_gv_ = arv_camera_is_gv_device(camera_);
  g_signal_connect(arv_camera_get_device(camera_), "control-lost", G_CALLBACK(&AravisCamera::on_control_lost), this);

  CameraInfo i;
  i.backend = "aravis";
  auto str = [&](const char* s) { return std::string(s ? s : ""); };
  i.vendor = str(arv_camera_get_vendor_name(camera_, nullptr));
  i.model = str(arv_camera_get_model_name(camera_, nullptr));
  names_ = resolve_feature_names(camera_);
  if (names_.exposure.empty()) {
    const std::string msg = "aravis: camera '" + address_ + "' has neither ExposureTime nor ExposureTimeAbs";
    close_locked();
    throw CameraError(CameraErrorKind::device_error, msg);
  }
  if (!names_.serial.empty()) i.serial = str(arv_camera_get_string(camera_, names_.serial.c_str(), nullptr));
  arv_camera_get_sensor_size(camera_, &i.sensor_width, &i.sensor_height, &error);
  if (error) fail("reading the sensor size", error);
  guint n = 0;
  const char** formats = arv_camera_dup_available_pixel_formats_as_strings(camera_, &n, nullptr);
  for (guint k = 0; formats && k < n; ++k)
    for (PixelFormat f : {PixelFormat::mono8, PixelFormat::mono12, PixelFormat::mono16})
      if (std::strcmp(formats[k], arv_name(f)) == 0) i.pixel_formats.push_back(f);
  g_free(static_cast<void*>(formats));
  std::sort(i.pixel_formats.begin(), i.pixel_formats.end());
  number_bounds(camera_, names_.exposure, &i.exposure_min_us, &i.exposure_max_us, &error);
  if (error) fail("reading the exposure range", error);
  if (!names_.gain.empty()) number_bounds(camera_, names_.gain, &i.gain_min, &i.gain_max, nullptr);
  info_ = i;

  ids_ = FrameIdUnwrapper(16);
  exposure_us_ = get_number(camera_, names_.exposure, nullptr);
  gain_ = names_.gain.empty() ? 0.0 : get_number(camera_, names_.gain, nullptr);
  int x = 0, y = 0, w = 0, h = 0;
  arv_camera_get_region(camera_, &x, &y, &w, &h, nullptr);
  roi_ = {x, y, w, h};
  if (auto f = from_arv(arv_camera_get_pixel_format(camera_, nullptr))) format_ = *f;
  apply_settings_locked();
}

// Re-applies what the user set (after a reconnect the device may have power-cycled).
void AravisCamera::apply_settings_locked() {
  const Settings s = settings_;
  if (s.format) set_pixel_format(*s.format);
  if (s.roi) set_roi(*s.roi);
  if (s.frame_rate_hz) set_frame_rate(*s.frame_rate_hz);
  if (s.exposure_us) set_exposure_us(*s.exposure_us);
  if (s.gain) set_gain(*s.gain);
  if (is_gv_ && options_.auto_packet_size) auto_packet_size();
  if (is_gv_ && s.packet_size > 0) set_packet_size(s.packet_size);
}

void AravisCamera::close() {
  stop_streaming();
  std::lock_guard lock(mutex_);
  close_locked();
}

void AravisCamera::close_locked() {
  stop_acquisition_locked();
  if (camera_) {
    g_signal_handlers_disconnect_by_data(arv_camera_get_device(camera_), this);
    g_object_unref(camera_);
    camera_ = nullptr;
  }
}

bool AravisCamera::is_open() const {
  std::lock_guard lock(mutex_);
  return camera_ != nullptr && !disconnected_;
}

CameraInfo AravisCamera::info() const {
  std::lock_guard lock(mutex_);
  require_open("info");
  return info_;
}

void AravisCamera::require_open(const char* what) const {
  if (disconnected_)
    throw CameraError(CameraErrorKind::disconnected, std::string(what) + ": camera " + address_ + " is disconnected");
  if (!camera_) throw CameraError(CameraErrorKind::device_error, std::string(what) + ": camera " + address_ + " is not open");
}

void AravisCamera::mark_settings_changed_locked(double exposure_us) {
  // Frames that started reading out before the change finished one full exposure later
  // can hold old-setting pixels; one more frame covers sensors that expose the next
  // frame while reading out the current one.
  stale_until_host_ns_ = realtime_ns() + static_cast<uint64_t>(exposure_us * 1000.0);
  stale_margin_frames_ = 1;
}

double AravisCamera::set_exposure_us(double us) {
  std::lock_guard lock(mutex_);
  require_open("set_exposure_us");
  if (!std::isfinite(us) || us <= 0.0)
    throw CameraError(CameraErrorKind::invalid_parameter, "exposure " + std::to_string(us) + " us must be positive");
  const double target = std::clamp(us, info_.exposure_min_us, info_.exposure_max_us);
  GError* error = nullptr;
  set_number(camera_, names_.exposure, target, &error);
  if (error) fail("setting the exposure", error);
  const double applied = get_number(camera_, names_.exposure, &error);
  if (error) fail("reading back the exposure", error);
  exposure_us_ = applied;
  settings_.exposure_us = us;
  mark_settings_changed_locked(applied);
  return applied;
}

double AravisCamera::set_gain(double gain) {
  std::lock_guard lock(mutex_);
  require_open("set_gain");
  if (!std::isfinite(gain))
    throw CameraError(CameraErrorKind::invalid_parameter, "gain " + std::to_string(gain) + " is not a number");
  GError* error = nullptr;
  if (names_.gain.empty())
    throw CameraError(CameraErrorKind::invalid_parameter, "camera " + address_ + " has no gain control (Gain, GainRaw)");
  set_number(camera_, names_.gain, std::clamp(gain, info_.gain_min, info_.gain_max), &error);
  if (error) fail("setting the gain", error);
  gain_ = get_number(camera_, names_.gain, &error);
  if (error) fail("reading back the gain", error);
  settings_.gain = gain;
  mark_settings_changed_locked(exposure_us_);
  return gain_;
}

void AravisCamera::set_roi(const Roi& roi) {
  std::lock_guard lock(mutex_);
  require_open("set_roi");
  const int w = roi.width == 0 ? info_.sensor_width - roi.x : roi.width;
  const int h = roi.height == 0 ? info_.sensor_height - roi.y : roi.height;
  if (roi.x < 0 || roi.y < 0 || w <= 0 || h <= 0 || roi.x + w > info_.sensor_width || roi.y + h > info_.sensor_height)
    throw CameraError(CameraErrorKind::invalid_parameter,
                      "ROI x=" + std::to_string(roi.x) + " y=" + std::to_string(roi.y) + " w=" + std::to_string(roi.width) +
                          " h=" + std::to_string(roi.height) + " lies outside the " + std::to_string(info_.sensor_width) +
                          "x" + std::to_string(info_.sensor_height) + " sensor of " + address_);
  // The payload size changes: the stream's buffers are re-made around the change.
  const bool was = stream_ != nullptr;
  const int buffers = stream_buffers_;
  if (was) stop_acquisition_locked();
  GError* error = nullptr;
  // Shrink first so that the new offset always fits, then place and size the region.
  arv_camera_set_region(camera_, 0, 0, w, h, &error);
  if (!error) arv_camera_set_region(camera_, roi.x, roi.y, w, h, &error);
  if (error) fail("setting the ROI", error);
  int x = 0, y = 0, aw = 0, ah = 0;
  arv_camera_get_region(camera_, &x, &y, &aw, &ah, &error);
  if (error) fail("reading back the ROI", error);
  roi_ = {x, y, aw, ah};
  settings_.roi = roi;
  mark_settings_changed_locked(exposure_us_);
  if (was) start_acquisition_locked(buffers);
}

void AravisCamera::set_pixel_format(PixelFormat format) {
  std::lock_guard lock(mutex_);
  require_open("set_pixel_format");
  if (std::find(info_.pixel_formats.begin(), info_.pixel_formats.end(), format) == info_.pixel_formats.end())
    throw CameraError(CameraErrorKind::invalid_parameter,
                      std::string("camera ") + address_ + " does not offer pixel format " + to_string(format));
  const bool was = stream_ != nullptr;
  const int buffers = stream_buffers_;
  if (was) stop_acquisition_locked();
  GError* error = nullptr;
  arv_camera_set_pixel_format_from_string(camera_, arv_name(format), &error);
  if (error) fail("setting the pixel format", error);
  format_ = format;
  settings_.format = format;
  mark_settings_changed_locked(exposure_us_);
  if (was) start_acquisition_locked(buffers);
}

double AravisCamera::set_frame_rate(double hz) {
  std::lock_guard lock(mutex_);
  require_open("set_frame_rate");
  GError* error = nullptr;
  if (!arv_camera_is_frame_rate_available(camera_, &error)) {
    if (error) fail("checking for a frame-rate control", error);
    throw CameraError(CameraErrorKind::invalid_parameter, "camera " + address_ + " has no frame-rate control");
  }
  double lo = 0, hi = 0;
  arv_camera_get_frame_rate_bounds(camera_, &lo, &hi, &error);
  if (!error) arv_camera_set_frame_rate(camera_, std::clamp(hz, lo, hi), &error);
  if (error) fail("setting the frame rate", error);
  settings_.frame_rate_hz = hz;
  const double applied = arv_camera_get_frame_rate(camera_, &error);
  if (error) fail("reading back the frame rate", error);
  return applied;
}

AravisFeatureNames AravisCamera::feature_names() const {
  std::lock_guard lock(mutex_);
  require_open("feature_names");
  return names_;
}

int AravisCamera::packet_size() const {
  std::lock_guard lock(mutex_);
  require_open("packet_size");
  if (!is_gv_) return 0;
  return static_cast<int>(arv_camera_gv_get_packet_size(camera_, nullptr));
}

int AravisCamera::auto_packet_size() {
  std::lock_guard lock(mutex_);
  require_open("auto_packet_size");
  if (!is_gv_) throw CameraError(CameraErrorKind::invalid_parameter, "packet size: " + address_ + " is not a GigE camera");
  GError* error = nullptr;
  const guint size = arv_camera_gv_auto_packet_size(camera_, &error);
  if (error) fail("negotiating the packet size", error);
  return static_cast<int>(size);
}

void AravisCamera::set_packet_size(int bytes) {
  std::lock_guard lock(mutex_);
  require_open("set_packet_size");
  if (!is_gv_) throw CameraError(CameraErrorKind::invalid_parameter, "packet size: " + address_ + " is not a GigE camera");
  if (bytes < 576 || bytes > 65536)
    throw CameraError(CameraErrorKind::invalid_parameter, "packet size " + std::to_string(bytes) + " outside 576..65536");
  GError* error = nullptr;
  arv_camera_gv_set_packet_size(camera_, bytes, &error);
  if (error) fail("setting the packet size", error);
  settings_.packet_size = bytes;
}

void AravisCamera::start_acquisition_locked(int buffers) {
  GError* error = nullptr;
  const guint payload = arv_camera_get_payload(camera_, &error);
  if (error) fail("reading the payload size", error);
  ArvStream* stream = arv_camera_create_stream(camera_, nullptr, nullptr, &error);
  if (!stream) fail("creating the stream", error);
  for (int k = 0; k < buffers; ++k) arv_stream_push_buffer(stream, arv_buffer_new_allocate(payload));
  arv_camera_set_acquisition_mode(camera_, ARV_ACQUISITION_MODE_CONTINUOUS, &error);
  if (!error) arv_camera_start_acquisition(camera_, &error);
  if (error) {
    g_object_unref(stream);
    fail("starting the acquisition", error);
  }
  stream_ = stream;
  stream_buffers_ = buffers;
}

void AravisCamera::harvest_stream_stats_locked() {
  if (!stream_ || !is_gv_) return;
  guint64 resent = 0, missing = 0;
  arv_gv_stream_get_statistics(ARV_GV_STREAM(stream_), &resent, &missing);
  harvested_resent_ += resent;
  harvested_missing_ += missing;
}

void AravisCamera::stop_acquisition_locked() {
  if (!stream_) return;
  // A lost device cannot answer: skip the command rather than wait for its timeouts.
  if (!disconnected_) arv_camera_stop_acquisition(camera_, nullptr);
  harvest_stream_stats_locked();
  g_object_unref(stream_);
  stream_ = nullptr;
}

bool AravisCamera::probe_alive() {
  std::lock_guard lock(mutex_);
  if (control_lost_) return false;
  if (!camera_) return false;
  GError* error = nullptr;
  arv_camera_get_integer(camera_, "Width", &error);
  const bool alive = error == nullptr || !is_link_error(error);
  g_clear_error(&error);
  return alive && !control_lost_;
}

std::optional<Frame> AravisCamera::take_buffer(ArvBuffer* b) {
  std::lock_guard lock(mutex_);
  if (arv_buffer_get_status(b) != ARV_BUFFER_STATUS_SUCCESS) {
    ++stats_.frames_dropped;  // incomplete: missing packets, timeout, size mismatch
    return std::nullopt;
  }
  const auto id = ids_.next(arv_buffer_get_frame_id(b));
  if (id.repeated) return std::nullopt;
  stats_.frames_dropped += id.skipped;  // whole frames the stream never saw
  if (arv_buffer_get_system_timestamp(b) < stale_until_host_ns_) {
    ++stats_.stale_frames_discarded;
    return std::nullopt;
  }
  if (stale_margin_frames_ > 0) {
    --stale_margin_frames_;
    ++stats_.stale_frames_discarded;
    return std::nullopt;
  }
  const int w = arv_buffer_get_image_width(b), h = arv_buffer_get_image_height(b);
  const auto fmt = from_arv(arv_buffer_get_image_pixel_format(b));
  size_t size = 0;
  const void* data = arv_buffer_get_data(b, &size);
  if (!fmt) {
    ++stats_.frames_dropped;
    return std::nullopt;
  }
  const int type = *fmt == PixelFormat::mono8 ? CV_8UC1 : CV_16UC1;
  const size_t need = static_cast<size_t>(w) * static_cast<size_t>(h) * (type == CV_8UC1 ? 1u : 2u);
  if (data == nullptr || size < need || w <= 0 || h <= 0) {
    ++stats_.frames_dropped;
    return std::nullopt;
  }
  Frame f;
  // The buffer goes back to the pool right away: the frame owns a copy.
  f.image = cv::Mat(h, w, type, const_cast<void*>(data)).clone();
  f.format = *fmt;
  f.exposure_us = exposure_us_;
  f.gain = gain_;
  f.frame_id = id.id;
  f.device_timestamp_ns = arv_buffer_get_timestamp(b);
  f.host_timestamp = std::chrono::system_clock::now();
  f.roi = {arv_buffer_get_image_x(b), arv_buffer_get_image_y(b), w, h};
  ++stats_.frames_delivered;
  return f;
}

Frame AravisCamera::grab(std::chrono::milliseconds timeout) {
  std::lock_guard lock(mutex_);
  require_open("grab");
  if (streaming_) throw CameraError(CameraErrorKind::invalid_parameter, "grab() while streaming");
  // A fresh acquisition: every frame of it was exposed after the settings made so far.
  start_acquisition_locked(2);
  stale_margin_frames_ = 0;
  stale_until_host_ns_ = 0;
  const auto deadline = std::chrono::steady_clock::now() + timeout;
  std::optional<Frame> frame;
  while (!frame && std::chrono::steady_clock::now() < deadline && !control_lost_) {
    const auto left = std::chrono::duration_cast<std::chrono::microseconds>(deadline - std::chrono::steady_clock::now());
    ArvBuffer* b = arv_stream_timeout_pop_buffer(stream_, static_cast<guint64>(std::max<int64_t>(1, left.count())));
    if (!b) continue;
    frame = take_buffer(b);
    arv_stream_push_buffer(stream_, b);
  }
  if (frame) {
    stop_acquisition_locked();
    return std::move(*frame);
  }
  const bool alive = probe_alive();
  if (!alive) disconnected_ = true;
  stop_acquisition_locked();
  if (!alive) throw CameraError(CameraErrorKind::disconnected, "camera " + address_ + " stopped answering during grab");
  throw CameraError(CameraErrorKind::timeout, "no complete frame from " + address_ + " within " +
                                                  std::to_string(timeout.count()) + " ms");
}

void AravisCamera::start_streaming(int buffers, std::function<void(Frame&&)> on_frame) {
  if (buffers < 2) throw CameraError(CameraErrorKind::invalid_parameter, "aravis streaming needs at least 2 buffers");
  if (!on_frame) throw CameraError(CameraErrorKind::invalid_parameter, "streaming needs a frame callback");
  if (thread_.joinable()) thread_.join();  // a stream that ended on its own
  std::lock_guard lock(mutex_);
  require_open("start_streaming");
  if (streaming_) throw CameraError(CameraErrorKind::invalid_parameter, "already streaming");
  on_frame_ = std::move(on_frame);
  start_acquisition_locked(buffers);
  resume_after_reconnect_ = false;
  stop_ = false;
  streaming_ = true;
  thread_ = std::thread([this] { acquisition_loop(); });
}

void AravisCamera::acquisition_loop() {
  auto last_frame = std::chrono::steady_clock::now();
  while (!stop_) {
    ArvStream* stream;
    {
      std::lock_guard lock(mutex_);
      stream = stream_;
      if (stream) g_object_ref(stream);  // a ROI change may swap the stream meanwhile
    }
    ArvBuffer* b = stream ? arv_stream_timeout_pop_buffer(stream, 100000) : nullptr;
    std::optional<Frame> frame;
    if (b) {
      frame = take_buffer(b);
      arv_stream_push_buffer(stream, b);
      last_frame = std::chrono::steady_clock::now();
    }
    if (stream) g_object_unref(stream);
    if (frame) {
      on_frame_(std::move(*frame));
      continue;
    }
    if (b) continue;
    if (control_lost_) {
      lose_connection("control channel lost (heartbeat failed)");
      return;
    }
    if (std::chrono::steady_clock::now() - last_frame > options_.stall_timeout) {
      if (!probe_alive()) {
        lose_connection("no frame for " + std::to_string(options_.stall_timeout.count()) +
                        " ms and the control channel does not answer");
        return;
      }
      last_frame = std::chrono::steady_clock::now();
    }
  }
}

void AravisCamera::lose_connection(const std::string& why) {
  {
    std::lock_guard lock(mutex_);
    disconnected_ = true;
    resume_after_reconnect_ = true;
    streaming_ = false;
  }
  report_stream_error(CameraError(CameraErrorKind::disconnected, "camera " + address_ + ": " + why));
}

void AravisCamera::stop_streaming() {
  stop_ = true;
  if (thread_.joinable()) thread_.join();
  std::lock_guard lock(mutex_);
  streaming_ = false;
  resume_after_reconnect_ = false;
  if (camera_) stop_acquisition_locked();
}

bool AravisCamera::reconnect() {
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
  if (resume) start_streaming(buffers, on_frame_);
  return true;
}

CameraStats AravisCamera::stats() const {
  std::lock_guard lock(mutex_);
  CameraStats s = stats_;
  s.missing_packets = harvested_missing_;
  s.resent_packets = harvested_resent_;
  if (stream_ && is_gv_) {
    guint64 resent = 0, missing = 0;
    arv_gv_stream_get_statistics(ARV_GV_STREAM(stream_), &resent, &missing);
    s.missing_packets += missing;
    s.resent_packets += resent;
  }
  return s;
}

}  // namespace sta
