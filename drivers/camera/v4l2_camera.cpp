#include "drivers/camera/v4l2_camera.hpp"

#include <linux/videodev2.h>

#include <cerrno>
#include <cmath>
#include <cstring>
#include <ctime>

#include <fcntl.h>
#include <poll.h>
#include <sys/ioctl.h>
#include <sys/mman.h>
#include <unistd.h>

namespace sta {
namespace {

uint64_t monotonic_ns() {
  timespec ts{};
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return static_cast<uint64_t>(ts.tv_sec) * 1'000'000'000ULL + static_cast<uint64_t>(ts.tv_nsec);
}

// errno values that mean the device went away (unplugged, driver unbound).
bool is_gone(int err) { return err == ENODEV || err == ENXIO || err == EIO || err == ESHUTDOWN; }

}  // namespace

V4l2Camera::V4l2Camera(std::string device_path) : path_(std::move(device_path)) {
  if (path_.empty()) throw CameraError(CameraErrorKind::invalid_parameter, "v4l2: empty device path");
}

V4l2Camera::~V4l2Camera() { close(); }

void V4l2Camera::fail_errno(const std::string& what, int err) {
  const std::string msg = "v4l2 " + path_ + ": " + what + ": " + std::strerror(err);
  if (is_gone(err)) {
    disconnected_ = true;
    throw CameraError(CameraErrorKind::disconnected, msg);
  }
  if (err == EINVAL || err == ERANGE) throw CameraError(CameraErrorKind::invalid_parameter, msg);
  throw CameraError(CameraErrorKind::device_error, msg);
}

int V4l2Camera::xioctl(unsigned long request, void* arg) {
  int r;
  do {
    r = ::ioctl(fd_, request, arg);
  } while (r < 0 && errno == EINTR);
  return r;
}

void V4l2Camera::open() {
  std::lock_guard lock(mutex_);
  if (fd_ >= 0) return;
  open_locked();
}

void V4l2Camera::open_locked() {
  fd_ = ::open(path_.c_str(), O_RDWR | O_NONBLOCK | O_CLOEXEC);
  if (fd_ < 0) {
    const int err = errno;
    const std::string msg = "v4l2: cannot open " + path_ + ": " + std::strerror(err);
    throw CameraError(err == ENOENT || is_gone(err) ? CameraErrorKind::disconnected : CameraErrorKind::device_error, msg);
  }
  disconnected_ = false;
  v4l2_capability cap{};
  if (xioctl(VIDIOC_QUERYCAP, &cap) < 0) {
    const int err = errno;
    close_locked();
    fail_errno("VIDIOC_QUERYCAP (is it a V4L2 device?)", err);
  }
  const uint32_t caps = (cap.capabilities & V4L2_CAP_DEVICE_CAPS) ? cap.device_caps : cap.capabilities;
  if (!(caps & V4L2_CAP_VIDEO_CAPTURE) || !(caps & V4L2_CAP_STREAMING)) {
    close_locked();
    throw CameraError(CameraErrorKind::invalid_parameter, "v4l2 " + path_ + " cannot capture video by streaming I/O");
  }
  info_ = {};
  info_.backend = "v4l2";
  info_.vendor = reinterpret_cast<const char*>(cap.driver);
  info_.model = reinterpret_cast<const char*>(cap.card);
  info_.serial = reinterpret_cast<const char*>(cap.bus_info);

  offered_.clear();
  v4l2_fmtdesc desc{};
  desc.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
  for (desc.index = 0; xioctl(VIDIOC_ENUM_FMT, &desc) == 0; ++desc.index) {
    offered_.push_back(desc.pixelformat);
    if (auto f = v4l2::delivered_format(desc.pixelformat);
        f && std::find(info_.pixel_formats.begin(), info_.pixel_formats.end(), *f) == info_.pixel_formats.end())
      info_.pixel_formats.push_back(*f);
  }
  std::sort(info_.pixel_formats.begin(), info_.pixel_formats.end());
  read_format_locked();

  v4l2_selection sel{};
  sel.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
  sel.target = V4L2_SEL_TGT_CROP_BOUNDS;
  has_crop_ = xioctl(VIDIOC_G_SELECTION, &sel) == 0;
  crop_bounds_ = has_crop_ ? v4l2::Rect{sel.r.left, sel.r.top, static_cast<int>(sel.r.width), static_cast<int>(sel.r.height)}
                           : v4l2::Rect{0, 0, width_, height_};
  info_.sensor_width = crop_bounds_.width;
  info_.sensor_height = crop_bounds_.height;

  auto query = [&](uint32_t id) -> std::optional<v4l2::ControlRange> {
    v4l2_queryctrl q{};
    q.id = id;
    if (xioctl(VIDIOC_QUERYCTRL, &q) < 0 || (q.flags & V4L2_CTRL_FLAG_DISABLED)) return std::nullopt;
    return v4l2::ControlRange{q.minimum, q.maximum, q.step, q.default_value};
  };
  exposure_range_ = query(V4L2_CID_EXPOSURE_ABSOLUTE);
  gain_id_ = V4L2_CID_GAIN;
  gain_range_ = query(V4L2_CID_GAIN);
  if (!gain_range_) {
    gain_id_ = V4L2_CID_ANALOGUE_GAIN;
    gain_range_ = query(V4L2_CID_ANALOGUE_GAIN);
  }
  if (exposure_range_) {
    info_.exposure_min_us = v4l2::units_to_exposure_us(exposure_range_->minimum);
    info_.exposure_max_us = v4l2::units_to_exposure_us(exposure_range_->maximum);
    // Manual exposure, or the driver ignores the absolute value.
    v4l2_control c{V4L2_CID_EXPOSURE_AUTO, V4L2_EXPOSURE_MANUAL};
    xioctl(VIDIOC_S_CTRL, &c);
    v4l2_control e{V4L2_CID_EXPOSURE_ABSOLUTE, 0};
    if (xioctl(VIDIOC_G_CTRL, &e) == 0) exposure_us_ = v4l2::units_to_exposure_us(e.value);
  }
  if (gain_range_) {
    info_.gain_min = static_cast<double>(gain_range_->minimum);
    info_.gain_max = static_cast<double>(gain_range_->maximum);
    v4l2_control g{gain_id_, 0};
    if (xioctl(VIDIOC_G_CTRL, &g) == 0) gain_ = g.value;
  }
  ids_ = FrameIdUnwrapper(32);
  // Restore what the user set (after a reconnect the device starts from its defaults).
  const Settings s = settings_;
  if (s.format) set_pixel_format(*s.format);
  if (s.roi) set_roi(*s.roi);
  if (s.exposure_us) set_exposure_us(*s.exposure_us);
  if (s.gain) set_gain(*s.gain);
}

void V4l2Camera::read_format_locked() {
  v4l2_format fmt{};
  fmt.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
  if (xioctl(VIDIOC_G_FMT, &fmt) < 0) fail_errno("VIDIOC_G_FMT", errno);
  fourcc_ = fmt.fmt.pix.pixelformat;
  width_ = static_cast<int>(fmt.fmt.pix.width);
  height_ = static_cast<int>(fmt.fmt.pix.height);
  bytes_per_line_ = fmt.fmt.pix.bytesperline;
}

void V4l2Camera::close() {
  stop_streaming();
  std::lock_guard lock(mutex_);
  close_locked();
}

void V4l2Camera::close_locked() {
  stop_capture_locked();
  if (fd_ >= 0) ::close(fd_);
  fd_ = -1;
}

bool V4l2Camera::is_open() const {
  std::lock_guard lock(mutex_);
  return fd_ >= 0 && !disconnected_;
}

CameraInfo V4l2Camera::info() const {
  std::lock_guard lock(mutex_);
  require_open("info");
  return info_;
}

void V4l2Camera::require_open(const char* what) const {
  if (disconnected_) throw CameraError(CameraErrorKind::disconnected, std::string(what) + ": " + path_ + " is disconnected");
  if (fd_ < 0) throw CameraError(CameraErrorKind::device_error, std::string(what) + ": " + path_ + " is not open");
}

void V4l2Camera::mark_settings_changed_locked() {
  stale_until_ns_ = monotonic_ns() + static_cast<uint64_t>(exposure_us_ * 1000.0);
  stale_margin_frames_ = 1;
}

double V4l2Camera::set_exposure_us(double us) {
  std::lock_guard lock(mutex_);
  require_open("set_exposure_us");
  if (!std::isfinite(us) || us <= 0.0)
    throw CameraError(CameraErrorKind::invalid_parameter, "exposure " + std::to_string(us) + " us must be positive");
  if (!exposure_range_)
    throw CameraError(CameraErrorKind::invalid_parameter, path_ + " has no V4L2_CID_EXPOSURE_ABSOLUTE control");
  v4l2_control c{V4L2_CID_EXPOSURE_ABSOLUTE, static_cast<int32_t>(v4l2::exposure_us_to_units(us, *exposure_range_))};
  if (xioctl(VIDIOC_S_CTRL, &c) < 0) fail_errno("setting the exposure", errno);
  if (xioctl(VIDIOC_G_CTRL, &c) < 0) fail_errno("reading back the exposure", errno);
  exposure_us_ = v4l2::units_to_exposure_us(c.value);
  settings_.exposure_us = us;
  mark_settings_changed_locked();
  return exposure_us_;
}

double V4l2Camera::set_gain(double gain) {
  std::lock_guard lock(mutex_);
  require_open("set_gain");
  if (!gain_range_) throw CameraError(CameraErrorKind::invalid_parameter, path_ + " has no gain control");
  if (!std::isfinite(gain)) throw CameraError(CameraErrorKind::invalid_parameter, "gain is not a number");
  v4l2_control c{gain_id_, static_cast<int32_t>(v4l2::to_control(gain, *gain_range_))};
  if (xioctl(VIDIOC_S_CTRL, &c) < 0) fail_errno("setting the gain", errno);
  if (xioctl(VIDIOC_G_CTRL, &c) < 0) fail_errno("reading back the gain", errno);
  gain_ = c.value;
  settings_.gain = gain;
  mark_settings_changed_locked();
  return gain_;
}

void V4l2Camera::set_roi(const Roi& roi) {
  std::lock_guard lock(mutex_);
  require_open("set_roi");
  const v4l2::Rect crop = v4l2::roi_to_crop(roi, crop_bounds_);
  const bool was = !buffers_.empty();
  const int n = stream_buffers_;
  if (was) stop_capture_locked();
  if (has_crop_) {
    v4l2_selection sel{};
    sel.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
    sel.target = V4L2_SEL_TGT_CROP;
    sel.r = {crop.left, crop.top, static_cast<uint32_t>(crop.width), static_cast<uint32_t>(crop.height)};
    if (xioctl(VIDIOC_S_SELECTION, &sel) < 0) fail_errno("setting the crop rectangle", errno);
    // The driver may align the rectangle: S_SELECTION returns what it applied.
    crop_origin_ = {sel.r.left - crop_bounds_.left, sel.r.top - crop_bounds_.top};
    v4l2_format fmt{};
    fmt.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
    if (xioctl(VIDIOC_G_FMT, &fmt) < 0) fail_errno("VIDIOC_G_FMT", errno);
    fmt.fmt.pix.width = sel.r.width;
    fmt.fmt.pix.height = sel.r.height;
    if (xioctl(VIDIOC_S_FMT, &fmt) < 0) fail_errno("sizing the format to the crop", errno);
    read_format_locked();
    software_roi_.reset();
  } else {
    software_roi_ = v4l2::crop_to_roi(crop, crop_bounds_);  // cut from each full frame
  }
  settings_.roi = roi;
  mark_settings_changed_locked();
  if (was) start_capture_locked(n);
}

void V4l2Camera::set_pixel_format(PixelFormat format) {
  std::lock_guard lock(mutex_);
  require_open("set_pixel_format");
  const auto code = v4l2::choose_fourcc(format, offered_);
  if (!code)
    throw CameraError(CameraErrorKind::invalid_parameter, path_ + " offers no fourcc for " + std::string(to_string(format)));
  const bool was = !buffers_.empty();
  const int n = stream_buffers_;
  if (was) stop_capture_locked();
  v4l2_format fmt{};
  fmt.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
  if (xioctl(VIDIOC_G_FMT, &fmt) < 0) fail_errno("VIDIOC_G_FMT", errno);
  fmt.fmt.pix.pixelformat = *code;
  if (xioctl(VIDIOC_S_FMT, &fmt) < 0) fail_errno("setting pixel format " + v4l2::fourcc_name(*code), errno);
  read_format_locked();
  if (fourcc_ != *code)
    throw CameraError(CameraErrorKind::device_error, path_ + " answered " + v4l2::fourcc_name(fourcc_) + " for " +
                                                         v4l2::fourcc_name(*code));
  settings_.format = format;
  mark_settings_changed_locked();
  if (was) start_capture_locked(n);
}

void V4l2Camera::start_capture_locked(int buffers) {
  v4l2_requestbuffers req{};
  req.count = static_cast<uint32_t>(buffers);
  req.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
  req.memory = V4L2_MEMORY_MMAP;
  if (xioctl(VIDIOC_REQBUFS, &req) < 0) fail_errno("VIDIOC_REQBUFS", errno);
  if (req.count < 2) throw CameraError(CameraErrorKind::device_error, path_ + " granted fewer than 2 buffers");
  for (uint32_t i = 0; i < req.count; ++i) {
    v4l2_buffer b{};
    b.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
    b.memory = V4L2_MEMORY_MMAP;
    b.index = i;
    if (xioctl(VIDIOC_QUERYBUF, &b) < 0) fail_errno("VIDIOC_QUERYBUF", errno);
    void* p = ::mmap(nullptr, b.length, PROT_READ | PROT_WRITE, MAP_SHARED, fd_, b.m.offset);
    if (p == MAP_FAILED) fail_errno("mmap", errno);
    buffers_.push_back({p, b.length});
    if (xioctl(VIDIOC_QBUF, &b) < 0) fail_errno("VIDIOC_QBUF", errno);
  }
  int type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
  if (xioctl(VIDIOC_STREAMON, &type) < 0) fail_errno("VIDIOC_STREAMON", errno);
  stream_buffers_ = buffers;
}

void V4l2Camera::stop_capture_locked() {
  if (buffers_.empty() || fd_ < 0) {
    buffers_.clear();
    return;
  }
  int type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
  xioctl(VIDIOC_STREAMOFF, &type);
  for (const auto& m : buffers_) ::munmap(m.data, m.length);
  buffers_.clear();
  v4l2_requestbuffers req{};
  req.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
  req.memory = V4L2_MEMORY_MMAP;
  xioctl(VIDIOC_REQBUFS, &req);  // count 0 frees the driver's buffers
}

std::optional<Frame> V4l2Camera::dequeue_locked(std::chrono::milliseconds timeout, bool& got_buffer) {
  got_buffer = false;
  pollfd p{fd_, POLLIN, 0};
  const int r = ::poll(&p, 1, static_cast<int>(timeout.count()));
  if (r < 0 && errno != EINTR) fail_errno("poll", errno);
  if (r <= 0) return std::nullopt;
  if (p.revents & (POLLERR | POLLHUP | POLLNVAL)) {
    disconnected_ = true;
    throw CameraError(CameraErrorKind::disconnected, "v4l2 " + path_ + ": device reported an error or hang-up");
  }
  v4l2_buffer b{};
  b.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
  b.memory = V4L2_MEMORY_MMAP;
  if (xioctl(VIDIOC_DQBUF, &b) < 0) {
    if (errno == EAGAIN) return std::nullopt;
    fail_errno("VIDIOC_DQBUF", errno);
  }
  got_buffer = true;
  std::optional<Frame> out;
  const auto id = ids_.next(b.sequence);
  stats_.frames_dropped += id.skipped;
  const uint64_t stamp = static_cast<uint64_t>(b.timestamp.tv_sec) * 1'000'000'000ULL +
                         static_cast<uint64_t>(b.timestamp.tv_usec) * 1000ULL;
  if (b.flags & V4L2_BUF_FLAG_ERROR) {
    ++stats_.frames_dropped;
  } else if (stamp < stale_until_ns_ || stale_margin_frames_ > 0) {
    if (stamp >= stale_until_ns_) --stale_margin_frames_;
    ++stats_.stale_frames_discarded;
  } else if (!id.repeated) {
    Frame f;
    cv::Mat image = v4l2::convert_frame(fourcc_, static_cast<const uint8_t*>(buffers_[b.index].data), b.bytesused, width_,
                                        height_, bytes_per_line_);
    if (software_roi_)
      image = image(cv::Rect(software_roi_->x, software_roi_->y, software_roi_->width, software_roi_->height)).clone();
    f.image = image;
    f.format = *v4l2::delivered_format(fourcc_);
    f.exposure_us = exposure_us_;
    f.gain = gain_;
    f.frame_id = id.id;
    f.device_timestamp_ns = stamp;
    f.host_timestamp = std::chrono::system_clock::now();
    f.roi = software_roi_ ? *software_roi_ : Roi{crop_origin_.x, crop_origin_.y, width_, height_};
    ++stats_.frames_delivered;
    out = std::move(f);
  }
  if (xioctl(VIDIOC_QBUF, &b) < 0) fail_errno("VIDIOC_QBUF", errno);
  return out;
}

Frame V4l2Camera::grab(std::chrono::milliseconds timeout) {
  std::lock_guard lock(mutex_);
  require_open("grab");
  if (streaming_) throw CameraError(CameraErrorKind::invalid_parameter, "grab() while streaming");
  start_capture_locked(2);
  // Frames started before STREAMON cannot exist, but the sensor may still expose with the
  // previous setting for one frame: the same rule as mid-stream changes.
  const auto deadline = std::chrono::steady_clock::now() + timeout;
  try {
    while (std::chrono::steady_clock::now() < deadline) {
      bool got = false;
      const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(deadline - std::chrono::steady_clock::now());
      if (auto f = dequeue_locked(std::max(left, std::chrono::milliseconds(1)), got)) {
        stop_capture_locked();
        return std::move(*f);
      }
    }
  } catch (...) {
    stop_capture_locked();
    throw;
  }
  stop_capture_locked();
  throw CameraError(CameraErrorKind::timeout, "no frame from " + path_ + " within " + std::to_string(timeout.count()) + " ms");
}

void V4l2Camera::start_streaming(int buffers, std::function<void(Frame&&)> on_frame) {
  if (buffers < 2) throw CameraError(CameraErrorKind::invalid_parameter, "v4l2 streaming needs at least 2 buffers");
  if (!on_frame) throw CameraError(CameraErrorKind::invalid_parameter, "streaming needs a frame callback");
  if (thread_.joinable()) thread_.join();
  std::lock_guard lock(mutex_);
  require_open("start_streaming");
  if (streaming_) throw CameraError(CameraErrorKind::invalid_parameter, "already streaming");
  on_frame_ = std::move(on_frame);
  start_capture_locked(buffers);
  resume_after_reconnect_ = false;
  stop_ = false;
  streaming_ = true;
  thread_ = std::thread([this] { acquisition_loop(); });
}

void V4l2Camera::acquisition_loop() {
  while (!stop_) {
    std::optional<Frame> frame;
    try {
      std::lock_guard lock(mutex_);
      bool got = false;
      frame = dequeue_locked(std::chrono::milliseconds(100), got);
    } catch (const CameraError& e) {
      {
        std::lock_guard lock(mutex_);
        streaming_ = false;
        resume_after_reconnect_ = e.kind() == CameraErrorKind::disconnected;
      }
      report_stream_error(e);
      return;
    }
    if (frame) on_frame_(std::move(*frame));
  }
}

void V4l2Camera::stop_streaming() {
  stop_ = true;
  if (thread_.joinable()) thread_.join();
  std::lock_guard lock(mutex_);
  streaming_ = false;
  resume_after_reconnect_ = false;
  stop_capture_locked();
}

bool V4l2Camera::reconnect() {
  stop_ = true;
  if (thread_.joinable()) thread_.join();
  bool resume;
  int n;
  {
    std::lock_guard lock(mutex_);
    resume = resume_after_reconnect_;
    n = stream_buffers_;
    streaming_ = false;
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
  if (resume) start_streaming(n, on_frame_);
  return true;
}

CameraStats V4l2Camera::stats() const {
  std::lock_guard lock(mutex_);
  return stats_;
}

}  // namespace sta
