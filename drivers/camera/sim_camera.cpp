#include "drivers/camera/sim_camera.hpp"

#include <cmath>
#include <string>

namespace sta {

namespace {

std::string fmt_num(double v) {
  std::string s = std::to_string(v);
  s.erase(s.find_last_not_of('0') + 1);
  if (!s.empty() && s.back() == '.') s.pop_back();
  return s;
}

// Converts the source's 12-bit raw DN to the delivered pixel format.
cv::Mat to_format(const cv::Mat& raw, PixelFormat f) {
  if (f != PixelFormat::mono8) return raw;  // Mono12 and Mono16 carry the DN unchanged
  cv::Mat out(raw.rows, raw.cols, CV_8UC1);
  for (int y = 0; y < raw.rows; ++y) {
    const auto* s = raw.ptr<uint16_t>(y);
    auto* d = out.ptr<uint8_t>(y);
    for (int x = 0; x < raw.cols; ++x) d[x] = static_cast<uint8_t>(std::min<int>(255, s[x] >> 4));
  }
  return out;
}

}  // namespace

SimCamera::SimCamera(std::shared_ptr<FrameSource> source, const CameraModel& model, SimCameraOptions options)
    : source_(std::move(source)), model_(model), options_(std::move(options)) {
  if (!source_) throw CameraError(CameraErrorKind::invalid_parameter, "sim camera: no frame source given");
  if (!(options_.frame_rate_hz > 0.0))
    throw CameraError(CameraErrorKind::invalid_parameter, "sim camera: frame_rate_hz must be positive");
  if (!(model_.exposure_min_us > 0.0) || model_.exposure_max_us < model_.exposure_min_us)
    throw CameraError(CameraErrorKind::invalid_parameter,
                      "sim camera: camera model '" + model_.name + "' has no valid exposure range");
  settings_ = {std::clamp(10000.0, model_.exposure_min_us, model_.exposure_max_us), 1.0,
               Roi{0, 0, source_->width(), source_->height()}, PixelFormat::mono16, 0};
}

SimCamera::~SimCamera() { close(); }

void SimCamera::open() {
  std::lock_guard lock(mutex_);
  if (disconnected_) throw CameraError(CameraErrorKind::disconnected, "sim camera " + options_.serial + " is unplugged");
  if (!open_) device_epoch_ = std::chrono::steady_clock::now();
  open_ = true;
}

void SimCamera::close() {
  stop_streaming();
  std::lock_guard lock(mutex_);
  open_ = false;
}

bool SimCamera::is_open() const {
  std::lock_guard lock(mutex_);
  return open_ && !disconnected_;
}

CameraInfo SimCamera::info() const {
  CameraInfo i;
  i.vendor = "STA EGSE";
  i.model = "simulated " + model_.name;
  i.serial = options_.serial;
  i.backend = "sim";
  i.sensor_width = source_->width();
  i.sensor_height = source_->height();
  i.pixel_formats = {PixelFormat::mono8, PixelFormat::mono12, PixelFormat::mono16};
  i.exposure_min_us = model_.exposure_min_us;
  i.exposure_max_us = model_.exposure_max_us;
  i.gain_min = 1.0;
  i.gain_max = options_.gain_max;
  return i;
}

void SimCamera::require_usable(const char* what) const {
  if (disconnected_)
    throw CameraError(CameraErrorKind::disconnected, std::string(what) + ": sim camera " + options_.serial + " is unplugged");
  if (!open_) throw CameraError(CameraErrorKind::device_error, std::string(what) + ": camera is not open");
}

double SimCamera::set_exposure_us(double us) {
  std::lock_guard lock(mutex_);
  require_usable("set_exposure_us");
  if (!std::isfinite(us) || us <= 0.0)
    throw CameraError(CameraErrorKind::invalid_parameter, "exposure " + fmt_num(us) + " us must be positive");
  settings_.exposure_us = std::clamp(us, model_.exposure_min_us, model_.exposure_max_us);
  ++settings_.generation;
  return settings_.exposure_us;
}

double SimCamera::set_gain(double gain) {
  std::lock_guard lock(mutex_);
  require_usable("set_gain");
  if (!std::isfinite(gain) || gain <= 0.0)
    throw CameraError(CameraErrorKind::invalid_parameter, "gain " + fmt_num(gain) + " must be positive");
  settings_.gain = std::clamp(gain, 1.0, options_.gain_max);
  ++settings_.generation;
  return settings_.gain;
}

void SimCamera::set_roi(const Roi& roi) {
  std::lock_guard lock(mutex_);
  require_usable("set_roi");
  const int w = roi.width == 0 ? source_->width() - roi.x : roi.width;
  const int h = roi.height == 0 ? source_->height() - roi.y : roi.height;
  if (roi.x < 0 || roi.y < 0 || w <= 0 || h <= 0 || roi.x + w > source_->width() || roi.y + h > source_->height())
    throw CameraError(CameraErrorKind::invalid_parameter,
                      "ROI x=" + std::to_string(roi.x) + " y=" + std::to_string(roi.y) + " w=" + std::to_string(roi.width) +
                          " h=" + std::to_string(roi.height) + " lies outside the " + std::to_string(source_->width()) +
                          "x" + std::to_string(source_->height()) + " sensor");
  settings_.roi = {roi.x, roi.y, w, h};
  ++settings_.generation;
}

void SimCamera::set_pixel_format(PixelFormat format) {
  std::lock_guard lock(mutex_);
  require_usable("set_pixel_format");
  settings_.format = format;
  ++settings_.generation;
}

Frame SimCamera::take_frame(const Settings& s) {
  FrameRequest req;
  req.exposure_us = s.exposure_us;
  req.gain = s.gain;
  req.roi_x = s.roi.x;
  req.roi_y = s.roi.y;
  req.roi_width = s.roi.width;
  req.roi_height = s.roi.height;
  uint64_t id;
  {
    std::lock_guard lock(mutex_);
    id = next_frame_id_++;
  }
  req.frame_index = id;
  Frame f;
  f.image = to_format(source_->render(req), s.format);
  f.format = s.format;
  f.exposure_us = s.exposure_us;
  f.gain = s.gain;
  f.frame_id = id;
  f.device_timestamp_ns = static_cast<uint64_t>(
      std::chrono::duration_cast<std::chrono::nanoseconds>(std::chrono::steady_clock::now() - device_epoch_).count());
  f.host_timestamp = std::chrono::system_clock::now();
  f.roi = s.roi;
  return f;
}

Frame SimCamera::grab(std::chrono::milliseconds timeout) {
  Settings s;
  {
    std::lock_guard lock(mutex_);
    require_usable("grab");
    if (streaming_) throw CameraError(CameraErrorKind::invalid_parameter, "grab() while streaming");
    s = settings_;
  }
  const auto exposure = std::chrono::microseconds(static_cast<int64_t>(std::llround(s.exposure_us)));
  if (exposure > timeout) {
    if (options_.real_time) std::this_thread::sleep_for(timeout);
    throw CameraError(CameraErrorKind::timeout, "no frame within " + std::to_string(timeout.count()) +
                                                    " ms (exposure " + fmt_num(s.exposure_us) + " us)");
  }
  if (options_.real_time) std::this_thread::sleep_for(exposure);
  Frame f = take_frame(s);
  std::lock_guard lock(mutex_);
  ++stats_.frames_delivered;
  return f;
}

void SimCamera::start_streaming(int buffers, std::function<void(Frame&&)> on_frame) {
  if (buffers < 1) throw CameraError(CameraErrorKind::invalid_parameter, "streaming needs at least 1 buffer");
  if (!on_frame) throw CameraError(CameraErrorKind::invalid_parameter, "streaming needs a frame callback");
  {
    std::lock_guard lock(mutex_);
    require_usable("start_streaming");
    if (streaming_) throw CameraError(CameraErrorKind::invalid_parameter, "already streaming");
  }
  join_streaming();  // threads of a stream that ended on its own
  on_frame_ = std::move(on_frame);
  queue_.clear();
  streaming_ = true;
  producer_ = std::thread([this, buffers] { producer_loop(buffers); });
  consumer_ = std::thread([this] { consumer_loop(); });
}

void SimCamera::producer_loop(int buffers) {
  const auto period = std::chrono::duration<double>(1.0 / options_.frame_rate_hz);
  auto next = std::chrono::steady_clock::now();
  while (streaming_) {
    Settings s;
    {
      std::unique_lock lock(mutex_);
      if (disconnected_) break;
      s = settings_;
    }
    if (options_.real_time) {
      next += std::chrono::duration_cast<std::chrono::steady_clock::duration>(
          std::max(period, std::chrono::duration<double>(s.exposure_us * 1e-6)));
      std::unique_lock lock(mutex_);
      if (queue_cv_.wait_until(lock, next, [this] { return !streaming_ || disconnected_; })) continue;
    }
    Frame f = take_frame(s);
    std::unique_lock lock(mutex_);
    if (!options_.real_time)  // no device clock to keep up with: wait for a free buffer instead
      queue_cv_.wait(lock, [&] { return !streaming_ || static_cast<int>(queue_.size()) < buffers; });
    if (static_cast<int>(queue_.size()) >= buffers) {
      ++stats_.frames_dropped;  // every buffer still held by the consumer: the frame is lost
      continue;
    }
    queue_.push_back({std::move(f), s.generation});
    queue_cv_.notify_all();
  }
  std::unique_lock lock(mutex_);
  const bool lost = disconnected_ && streaming_;
  if (lost) lost_stream_buffers_ = buffers;
  streaming_ = false;
  queue_cv_.notify_all();
  lock.unlock();
  if (lost)
    report_stream_error(CameraError(CameraErrorKind::disconnected, "sim camera " + options_.serial + " unplugged while streaming"));
}

void SimCamera::consumer_loop() {
  for (;;) {
    std::unique_lock lock(mutex_);
    queue_cv_.wait(lock, [this] { return !streaming_ || !queue_.empty(); });
    if (!streaming_) return;
    Pending p = std::move(queue_.front());
    queue_.pop_front();
    queue_cv_.notify_all();
    if (p.generation != settings_.generation) {
      ++stats_.stale_frames_discarded;  // taken before the latest settings change
      continue;
    }
    ++stats_.frames_delivered;
    lock.unlock();
    on_frame_(std::move(p.frame));
  }
}

void SimCamera::join_streaming() {
  if (producer_.joinable()) producer_.join();
  if (consumer_.joinable()) consumer_.join();
}

void SimCamera::stop_streaming() {
  {
    std::lock_guard lock(mutex_);
    streaming_ = false;
    queue_cv_.notify_all();
  }
  join_streaming();
  std::lock_guard lock(mutex_);
  queue_.clear();
  lost_stream_buffers_ = 0;
}

void SimCamera::simulate_disconnect() {
  std::lock_guard lock(mutex_);
  disconnected_ = true;
  queue_cv_.notify_all();
}

bool SimCamera::reconnect() {
  join_streaming();
  int resume = 0;
  {
    std::lock_guard lock(mutex_);
    disconnected_ = false;
    open_ = true;
    ++stats_.reconnects;
    std::swap(resume, lost_stream_buffers_);
  }
  // A stream cut by the disconnection resumes with the same callback, as on the devices.
  if (resume > 0) start_streaming(resume, on_frame_);
  return true;
}

CameraStats SimCamera::stats() const {
  std::lock_guard lock(mutex_);
  return stats_;
}

}  // namespace sta
