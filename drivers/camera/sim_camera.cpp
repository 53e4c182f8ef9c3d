#include "drivers/camera/sim_camera.hpp"

#include <cmath>
#include <string>

namespace sta {

namespace {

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

CameraBase::Traits sim_traits(const SimCameraOptions& o) {
  CameraBase::Traits t;
  t.name = "sim camera " + o.serial;
  t.id_bits = 64;
  t.min_buffers = 1;
  // Frames are stamped when their settings were read: exact, no settling, no margin.
  t.stale = {false, 0};
  t.restart_for_geometry = false;  // every buffer holds any frame size
  t.static_info = true;
  return t;
}

}  // namespace

SimCamera::SimCamera(std::shared_ptr<FrameSource> source, const CameraModel& model, SimCameraOptions options)
    : CameraBase(sim_traits(options)), source_(std::move(source)), model_(model), options_(std::move(options)) {
  if (!source_) throw CameraError(CameraErrorKind::invalid_parameter, "sim camera: no frame source given");
  if (!(options_.frame_rate_hz > 0.0))
    throw CameraError(CameraErrorKind::invalid_parameter, "sim camera: frame_rate_hz must be positive");
  if (!(model_.exposure_min_us > 0.0) || model_.exposure_max_us < model_.exposure_min_us)
    throw CameraError(CameraErrorKind::invalid_parameter,
                      "sim camera: camera model '" + model_.name + "' has no valid exposure range");
  device_ = {std::clamp(10000.0, model_.exposure_min_us, model_.exposure_max_us), 1.0,
             Roi{0, 0, source_->width(), source_->height()}, PixelFormat::mono16};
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
  set_static_info(std::move(i));
}

SimCamera::~SimCamera() { close(); }

void SimCamera::open() {
  {
    std::lock_guard lock(device_mutex_);
    if (unplugged_) throw CameraError(CameraErrorKind::disconnected, name() + " is unplugged");
  }
  CameraBase::open();
}

CameraBase::DeviceState SimCamera::device_open() {
  std::lock_guard lock(device_mutex_);
  unplugged_ = false;  // reconnect() is the replug
  if (!epoch_set_) device_epoch_ = std::chrono::steady_clock::now();  // the device clock runs on across reconnects
  epoch_set_ = true;
  return {{}, device_.exposure_us, device_.gain};
}

void SimCamera::device_close() noexcept {}

void SimCamera::check_plugged(const char* what) const {
  if (unplugged_) throw CameraError(CameraErrorKind::disconnected, std::string(what) + ": " + name() + " is unplugged");
}

double SimCamera::device_exposure_us(double us) {
  std::lock_guard lock(device_mutex_);
  check_plugged("set_exposure_us");
  device_.exposure_us = std::clamp(us, model_.exposure_min_us, model_.exposure_max_us);
  return device_.exposure_us;
}

double SimCamera::device_gain(double gain) {
  if (gain <= 0.0) throw CameraError(CameraErrorKind::invalid_parameter, "gain " + fmt_num(gain) + " must be positive");
  std::lock_guard lock(device_mutex_);
  check_plugged("set_gain");
  device_.gain = std::clamp(gain, 1.0, options_.gain_max);
  return device_.gain;
}

void SimCamera::device_roi(const Roi& roi) {
  std::lock_guard lock(device_mutex_);
  check_plugged("set_roi");
  device_.roi = roi;
}

void SimCamera::device_pixel_format(PixelFormat format) {
  std::lock_guard lock(device_mutex_);
  check_plugged("set_pixel_format");
  device_.format = format;
}

uint64_t SimCamera::clock_ns() const {
  return static_cast<uint64_t>(
      std::chrono::duration_cast<std::chrono::nanoseconds>(std::chrono::steady_clock::now().time_since_epoch()).count());
}

CapturedFrame SimCamera::render(const Settings& s, uint64_t stamp_ns) {
  FrameRequest req;
  req.exposure_us = s.exposure_us;
  req.gain = s.gain;
  req.roi_x = s.roi.x;
  req.roi_y = s.roi.y;
  req.roi_width = s.roi.width;
  req.roi_height = s.roi.height;
  {
    std::lock_guard lock(device_mutex_);
    req.frame_index = next_render_++;
  }
  CapturedFrame c;
  c.frame.image = to_format(source_->render(req), s.format);
  c.frame.format = s.format;
  c.frame.device_timestamp_ns = static_cast<uint64_t>(
      std::chrono::duration_cast<std::chrono::nanoseconds>(std::chrono::steady_clock::now() - device_epoch_).count());
  c.frame.roi = s.roi;
  c.stamp_ns = stamp_ns;
  return c;
}

Frame SimCamera::capture_one(std::chrono::milliseconds timeout) {
  Settings s;
  uint64_t stamp;
  {
    std::lock_guard lock(device_mutex_);
    check_plugged("grab");
    s = device_;
    stamp = clock_ns();
  }
  const auto exposure = std::chrono::microseconds(static_cast<int64_t>(std::llround(s.exposure_us)));
  if (exposure > timeout) {
    if (options_.real_time) std::this_thread::sleep_for(timeout);
    throw CameraError(CameraErrorKind::timeout, "no frame within " + std::to_string(timeout.count()) +
                                                    " ms (exposure " + fmt_num(s.exposure_us) + " us)");
  }
  if (options_.real_time) std::this_thread::sleep_for(exposure);
  CapturedFrame c = render(s, stamp);
  {
    std::lock_guard lock(device_mutex_);
    c.device_id = next_sequence_++;
  }
  auto f = screen(std::move(c));
  if (!f) throw CameraError(CameraErrorKind::device_error, name() + ": the grabbed frame predates a setting");
  return std::move(*f);
}

void SimCamera::stream_start(int buffers) {
  std::lock_guard lock(device_mutex_);
  check_plugged("start_streaming");
  queue_.clear();
  producing_ = true;
  producer_ = std::thread([this, buffers] { producer_loop(buffers); });
}

void SimCamera::stream_stop() noexcept {
  {
    std::lock_guard lock(device_mutex_);
    producing_ = false;
  }
  device_cv_.notify_all();
  if (producer_.joinable()) producer_.join();
  std::lock_guard lock(device_mutex_);
  queue_.clear();
}

void SimCamera::producer_loop(int buffers) {
  const auto period = std::chrono::duration<double>(1.0 / options_.frame_rate_hz);
  auto next = std::chrono::steady_clock::now();
  std::unique_lock lock(device_mutex_);
  const auto running = [this] { return producing_ && !unplugged_; };
  while (running()) {
    const Settings s = device_;
    const uint64_t stamp = clock_ns();
    if (options_.real_time) {
      next += std::chrono::duration_cast<std::chrono::steady_clock::duration>(
          std::max(period, std::chrono::duration<double>(s.exposure_us * 1e-6)));
      if (device_cv_.wait_until(lock, next, [&] { return !running(); })) break;
    }
    lock.unlock();
    CapturedFrame c = render(s, stamp);
    lock.lock();
    if (!options_.real_time)  // no device clock to keep up with: wait for a free buffer instead
      device_cv_.wait(lock, [&] { return !running() || static_cast<int>(queue_.size()) < buffers; });
    if (!running()) break;
    if (static_cast<int>(queue_.size()) >= buffers) {
      ++lost_no_buffer_;  // every buffer still held by the consumer: the frame is lost
      continue;
    }
    c.device_id = next_sequence_++;
    queue_.push_back(std::move(c));
    device_cv_.notify_all();
  }
}

std::optional<CapturedFrame> SimCamera::wait_frame(std::chrono::milliseconds timeout) {
  std::unique_lock lock(device_mutex_);
  device_cv_.wait_for(lock, timeout, [this] { return unplugged_ || !producing_ || !queue_.empty(); });
  if (unplugged_) throw CameraError(CameraErrorKind::disconnected, name() + " unplugged while streaming");
  if (queue_.empty()) return std::nullopt;
  CapturedFrame c = std::move(queue_.front());
  queue_.pop_front();
  device_cv_.notify_all();  // a buffer is free again
  return c;
}

void SimCamera::add_device_stats(CameraStats& stats) const {
  std::lock_guard lock(device_mutex_);
  stats.frames_dropped += lost_no_buffer_;
}

void SimCamera::simulate_disconnect() {
  {
    std::lock_guard lock(device_mutex_);
    unplugged_ = true;
  }
  mark_disconnected();
  device_cv_.notify_all();
}

}  // namespace sta
