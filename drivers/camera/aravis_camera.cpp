#include "drivers/camera/aravis_camera.hpp"

#include "drivers/camera/frame_info_stamp.hpp"

#include <arv.h>

#include <algorithm>
#include <cmath>
#include <cstring>

namespace sta {
namespace {

constexpr std::chrono::milliseconds kStallCheckPeriod{100};

int64_t steady_ns() {
  return std::chrono::duration_cast<std::chrono::nanoseconds>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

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

CameraBase::Traits aravis_traits(const std::string& address) {
  CameraBase::Traits t;
  t.name = "camera " + address;
  t.id_bits = 16;  // GigE Vision block ids
  t.min_buffers = 2;
  t.stale = {true, 1};
  t.restart_clears_stale = true;  // a fresh acquisition exposes nothing before it
  return t;
}

}  // namespace

AravisCamera::AravisCamera(std::string address_or_id, AravisOptions options)
    : CameraBase(aravis_traits(address_or_id)), address_(std::move(address_or_id)), options_(options) {
  if (address_.empty()) throw CameraError(CameraErrorKind::invalid_parameter, "aravis: empty camera address or id");
  packet_size_ = options_.packet_size;
  if (options_.frame_rate_hz > 0) frame_rate_hz_ = options_.frame_rate_hz;
}

AravisCamera::~AravisCamera() { close(); }

void AravisCamera::fail(const char* what, GError* error) {
  const std::string msg = std::string(what) + " on " + address_ + ": " + (error ? error->message : "unknown error");
  const bool link = is_link_error(error) || control_lost_;
  g_clear_error(&error);
  if (link) {
    mark_disconnected();
    throw CameraError(CameraErrorKind::disconnected, msg);
  }
  throw CameraError(CameraErrorKind::device_error, msg);
}

void AravisCamera::on_control_lost(void* /*device*/, void* self) {
  static_cast<AravisCamera*>(self)->control_lost_ = true;
}

CameraBase::DeviceState AravisCamera::device_open() {
  GError* error = nullptr;
  ArvCamera* cam = arv_camera_new(address_.c_str(), &error);
  if (!cam) {
    const std::string msg = "aravis: cannot open camera '" + address_ + "': " + (error ? error->message : "not found");
    g_clear_error(&error);
    throw CameraError(CameraErrorKind::disconnected, msg);
  }
  camera_ = cam;
  control_lost_ = false;
  is_gv_ = arv_camera_is_gv_device(camera_);
  g_signal_connect(arv_camera_get_device(camera_), "control-lost", G_CALLBACK(&AravisCamera::on_control_lost), this);

  DeviceState d;
  CameraInfo& i = d.info;
  i.backend = "aravis";
  auto str = [&](const char* s) { return std::string(s ? s : ""); };
  i.vendor = str(arv_camera_get_vendor_name(camera_, nullptr));
  i.model = str(arv_camera_get_model_name(camera_, nullptr));
  names_ = resolve_feature_names(camera_);
  if (names_.exposure.empty()) {
    const std::string msg = "aravis: camera '" + address_ + "' has neither ExposureTime nor ExposureTimeAbs";
    device_close();
    throw CameraError(CameraErrorKind::device_error, msg);
  }
  if (!names_.serial.empty()) i.serial = str(arv_camera_get_string(camera_, names_.serial.c_str(), nullptr));
  arv_camera_get_sensor_size(camera_, &i.sensor_width, &i.sensor_height, &error);
  if (error) fail("reading the sensor size", error);
  guint n = 0;
  const char** formats = arv_camera_dup_available_pixel_formats_as_strings(camera_, &n, nullptr);
  mono12_packed_ = false;
  for (guint k = 0; formats && k < n; ++k) {
    for (PixelFormat f : {PixelFormat::mono8, PixelFormat::mono12, PixelFormat::mono16})
      if (std::strcmp(formats[k], arv_name(f)) == 0) i.pixel_formats.push_back(f);
    if (std::strcmp(formats[k], "Mono12Packed") == 0) mono12_packed_ = true;
  }
  g_free(static_cast<void*>(formats));
  if (mono12_packed_) i.pixel_formats.push_back(PixelFormat::mono12);
  std::sort(i.pixel_formats.begin(), i.pixel_formats.end());
  i.pixel_formats.erase(std::unique(i.pixel_formats.begin(), i.pixel_formats.end()), i.pixel_formats.end());
  number_bounds(camera_, names_.exposure, &i.exposure_min_us, &i.exposure_max_us, &error);
  if (error) fail("reading the exposure range", error);
  if (!names_.gain.empty()) number_bounds(camera_, names_.gain, &i.gain_min, &i.gain_max, nullptr);

  d.exposure_us = get_number(camera_, names_.exposure, nullptr);
  d.gain = names_.gain.empty() ? 0.0 : get_number(camera_, names_.gain, nullptr);
  return d;
}

// Re-applies the settings only this backend has (after a reconnect the device may have
// power-cycled); the base restores format, ROI, exposure and gain.
void AravisCamera::restore_device_settings() {
  if (frame_rate_hz_) set_frame_rate(*frame_rate_hz_);
  if (is_gv_ && options_.auto_packet_size) auto_packet_size();
  if (is_gv_ && packet_size_ > 0) set_packet_size(packet_size_);
}

void AravisCamera::device_close() noexcept {
  stream_stop();
  if (camera_) {
    g_signal_handlers_disconnect_by_data(arv_camera_get_device(camera_), this);
    g_object_unref(camera_);
    camera_ = nullptr;
  }
}

double AravisCamera::device_exposure_us(double us) {
  const double target = std::clamp(us, device_info().exposure_min_us, device_info().exposure_max_us);
  GError* error = nullptr;
  set_number(camera_, names_.exposure, target, &error);
  if (error) fail("setting the exposure", error);
  const double applied = get_number(camera_, names_.exposure, &error);
  if (error) fail("reading back the exposure", error);
  return applied;
}

double AravisCamera::device_gain(double gain) {
  GError* error = nullptr;
  if (names_.gain.empty())
    throw CameraError(CameraErrorKind::invalid_parameter, "camera " + address_ + " has no gain control (Gain, GainRaw)");
  set_number(camera_, names_.gain, std::clamp(gain, device_info().gain_min, device_info().gain_max), &error);
  if (error) fail("setting the gain", error);
  const double applied = get_number(camera_, names_.gain, &error);
  if (error) fail("reading back the gain", error);
  return applied;
}

void AravisCamera::device_roi(const Roi& roi) {
  GError* error = nullptr;
  // Shrink first so that the new offset always fits, then place and size the region.
  arv_camera_set_region(camera_, 0, 0, roi.width, roi.height, &error);
  if (!error) arv_camera_set_region(camera_, roi.x, roi.y, roi.width, roi.height, &error);
  if (error) fail("setting the ROI", error);
}

void AravisCamera::device_pixel_format(PixelFormat format) {
  GError* error = nullptr;
  const char* wire = format == PixelFormat::mono12 && mono12_packed_ ? "Mono12Packed" : arv_name(format);
  arv_camera_set_pixel_format_from_string(camera_, wire, &error);
  if (error) fail("setting the pixel format", error);
}

double AravisCamera::set_frame_rate(double hz) {
  std::lock_guard lock(mutex());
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
  frame_rate_hz_ = hz;
  const double applied = arv_camera_get_frame_rate(camera_, &error);
  if (error) fail("reading back the frame rate", error);
  return applied;
}

AravisFeatureNames AravisCamera::feature_names() const {
  std::lock_guard lock(mutex());
  require_open("feature_names");
  return names_;
}

int AravisCamera::packet_size() const {
  std::lock_guard lock(mutex());
  require_open("packet_size");
  if (!is_gv_) return 0;
  return static_cast<int>(arv_camera_gv_get_packet_size(camera_, nullptr));
}

int AravisCamera::auto_packet_size() {
  std::lock_guard lock(mutex());
  require_open("auto_packet_size");
  if (!is_gv_) throw CameraError(CameraErrorKind::invalid_parameter, "packet size: " + address_ + " is not a GigE camera");
  GError* error = nullptr;
  const guint size = arv_camera_gv_auto_packet_size(camera_, &error);
  if (error) fail("negotiating the packet size", error);
  return static_cast<int>(size);
}

void AravisCamera::set_packet_size(int bytes) {
  std::lock_guard lock(mutex());
  require_open("set_packet_size");
  if (!is_gv_) throw CameraError(CameraErrorKind::invalid_parameter, "packet size: " + address_ + " is not a GigE camera");
  if (bytes < 576 || bytes > 65536)
    throw CameraError(CameraErrorKind::invalid_parameter, "packet size " + std::to_string(bytes) + " outside 576..65536");
  GError* error = nullptr;
  arv_camera_gv_set_packet_size(camera_, bytes, &error);
  if (error) fail("setting the packet size", error);
  packet_size_ = bytes;
}

void AravisCamera::stream_start(int buffers) {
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
  last_buffer_ns_ = steady_ns();
  failed_probes_ = 0;
}

void AravisCamera::harvest_stream_stats_locked() {
  if (!stream_ || !is_gv_) return;
  guint64 resent = 0, missing = 0;
  arv_gv_stream_get_statistics(ARV_GV_STREAM(stream_), &resent, &missing);
  harvested_resent_ += resent;
  harvested_missing_ += missing;
}

void AravisCamera::stream_stop() noexcept {
  if (!stream_) return;
  // A lost device cannot answer: skip the command rather than wait for its timeouts.
  if (!disconnected()) arv_camera_stop_acquisition(camera_, nullptr);
  harvest_stream_stats_locked();
  g_object_unref(stream_);
  stream_ = nullptr;
}

bool AravisCamera::control_answers() {
  std::lock_guard lock(mutex());
  if (!camera_) return false;
  GError* error = nullptr;
  arv_camera_get_integer(camera_, "Width", &error);
  const bool alive = error == nullptr || !is_link_error(error);
  g_clear_error(&error);
  return alive;
}

bool AravisCamera::device_alive() { return !control_lost_ && control_answers() && !control_lost_; }

uint64_t AravisCamera::clock_ns() const { return realtime_ns(); }  // as arv_buffer_get_system_timestamp

CapturedFrame AravisCamera::capture(ArvBuffer* b) {
  CapturedFrame c;
  if (arv_buffer_get_status(b) != ARV_BUFFER_STATUS_SUCCESS) {
    c.complete = false;  // missing packets, timeout, size mismatch
    return c;
  }
  c.device_id = arv_buffer_get_frame_id(b);
  c.stamp_ns = arv_buffer_get_system_timestamp(b);
  const int w = arv_buffer_get_image_width(b), h = arv_buffer_get_image_height(b);
  const ArvPixelFormat wire = arv_buffer_get_image_pixel_format(b);
  const bool packed = wire == ARV_PIXEL_FORMAT_MONO_12_PACKED;
  const auto fmt = packed ? std::optional(PixelFormat::mono12) : from_arv(wire);
  size_t size = 0;
  const void* data = arv_buffer_get_data(b, &size);
  const int type = fmt == PixelFormat::mono8 ? CV_8UC1 : CV_16UC1;
  const size_t need = static_cast<size_t>(std::max(w, 0)) * static_cast<size_t>(std::max(h, 0)) * (type == CV_8UC1 ? 1u : 2u);
  if (!fmt || data == nullptr || w <= 0 || h <= 0 || (!packed && size < need)) {
    c.complete = false;
    return c;
  }
  // The buffer goes back to the pool right away: the frame owns a copy (unpacked).
  if (packed) {
    c.frame.image.create(h, w, CV_16UC1);
    if (!unpack_mono12_packed(data, size, c.frame.image)) {
      c.complete = false;
      return c;
    }
  } else {
    c.frame.image = cv::Mat(h, w, type, const_cast<void*>(data)).clone();
  }
  if (const auto stamp = take_frame_info_stamp(c.frame.image)) c.reported_exposure_us = stamp->exposure_us;
  c.frame.format = *fmt;
  c.frame.device_timestamp_ns = arv_buffer_get_timestamp(b);
  c.frame.roi = {arv_buffer_get_image_x(b), arv_buffer_get_image_y(b), w, h};
  return c;
}

std::optional<CapturedFrame> AravisCamera::wait_frame(std::chrono::milliseconds timeout) {
  ArvStream* stream;
  {
    std::lock_guard lock(mutex());
    stream = stream_;
    if (stream) g_object_ref(stream);  // a ROI change may swap the stream meanwhile
  }
  // At most a slice of the caller's timeout: a grab waits in one call for up to its whole
  // timeout (60 s on the bench), and the stall and heartbeat checks below must run meanwhile,
  // or a camera that died mid-grab is noticed only when the grab's time is up.
  const auto slice = std::min(timeout, kStallCheckPeriod);
  ArvBuffer* b = stream ? arv_stream_timeout_pop_buffer(stream, static_cast<guint64>(slice.count()) * 1000) : nullptr;
  std::optional<CapturedFrame> out;
  if (b) {
    out = capture(b);
    arv_stream_push_buffer(stream, b);
    last_buffer_ns_ = steady_ns();
  }
  if (stream) g_object_unref(stream);
  if (out) {
    failed_probes_ = 0;
    return out;
  }
  // No frame for stall_timeout: is the device still there? A control read that answers says
  // yes, even after the heartbeat's control-lost (a device busy for a few seconds: sim-gige's
  // control thread waits for renders); two failed in a row, a stall_timeout apart, say no.
  if (steady_ns() - last_buffer_ns_ > std::chrono::nanoseconds(options_.stall_timeout).count()) {
    if (control_answers()) {
      failed_probes_ = 0;
      control_lost_ = false;
    } else if (++failed_probes_ >= 2) {
      throw CameraError(CameraErrorKind::disconnected,
                        name() + ": no frame for " + std::to_string(options_.stall_timeout.count()) + " ms and the control " +
                            "channel did not answer twice" + (control_lost_ ? " (heartbeat failed)" : ""));
    }
    last_buffer_ns_ = steady_ns();
  }
  return std::nullopt;
}

void AravisCamera::add_device_stats(CameraStats& s) const {
  s.missing_packets += harvested_missing_;
  s.resent_packets += harvested_resent_;
  if (stream_ && is_gv_) {
    guint64 resent = 0, missing = 0;
    arv_gv_stream_get_statistics(ARV_GV_STREAM(stream_), &resent, &missing);
    s.missing_packets += missing;
    s.resent_packets += resent;
  }
}

bool unpack_mono12_packed(const void* data, size_t size, cv::Mat& dst) {
  CV_Assert(dst.type() == CV_16UC1 && dst.isContinuous());
  const size_t n = dst.total();
  if (size < n * 3 / 2) return false;
  const auto* p = static_cast<const uint8_t*>(data);
  auto* out = dst.ptr<uint16_t>();
  size_t k = 0;
  for (; k + 1 < n; k += 2, p += 3) {
    out[k] = static_cast<uint16_t>(p[0] << 4 | (p[1] & 0x0F));
    out[k + 1] = static_cast<uint16_t>(p[2] << 4 | p[1] >> 4);
  }
  if (k < n) {  // odd count: the last pixel's 8 MSBs, and its 4 LSBs when the sender padded a byte
    const unsigned lo = size >= (n * 3 + 1) / 2 ? (p[1] & 0x0Fu) : 0u;
    out[k] = static_cast<uint16_t>(p[0] << 4 | lo);
  }
  return true;
}

bool aravis_device_answers(const std::string& address) {
  GError* error = nullptr;
  if (ArvCamera* cam = arv_camera_new(address.c_str(), &error)) {
    g_object_unref(cam);
    return true;
  }
  g_clear_error(&error);
  return false;
}

}  // namespace sta
