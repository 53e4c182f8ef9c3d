#include "drivers/camera/v4l2_camera.hpp"

#include <linux/videodev2.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstring>
#include <ctime>

#include <fcntl.h>
#include <sys/mman.h>

namespace sta {
namespace {

uint64_t monotonic_ns() {
  timespec ts{};
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return static_cast<uint64_t>(ts.tv_sec) * 1'000'000'000ULL + static_cast<uint64_t>(ts.tv_nsec);
}

// errno values that mean the device went away (unplugged, driver unbound).
bool is_gone(int err) { return err == ENODEV || err == ENXIO || err == EIO || err == ESHUTDOWN; }

CameraBase::Traits v4l2_traits(const std::string& path) {
  CameraBase::Traits t;
  t.name = "v4l2 " + path;
  t.id_bits = 32;  // v4l2_buffer::sequence
  t.min_buffers = 2;
  t.stale = {true, 1};
  // Frames started before STREAMON cannot exist, but the sensor may still expose with the
  // previous setting for one frame: the same rule as mid-stream changes.
  t.restart_clears_stale = false;
  return t;
}

}  // namespace

V4l2Camera::V4l2Camera(std::string device_path, std::shared_ptr<V4l2Device> device)
    : CameraBase(v4l2_traits(device_path)), path_(std::move(device_path)), dev_(std::move(device)) {
  if (path_.empty()) throw CameraError(CameraErrorKind::invalid_parameter, "v4l2: empty device path");
  if (!dev_) throw CameraError(CameraErrorKind::invalid_parameter, "v4l2 " + path_ + ": no device interface given");
}

V4l2Camera::~V4l2Camera() { close(); }

void V4l2Camera::fail_errno(const std::string& what, int err) {
  const std::string msg = "v4l2 " + path_ + ": " + what + ": " + std::strerror(err);
  if (is_gone(err)) throw CameraError(CameraErrorKind::disconnected, msg);
  if (err == EINVAL || err == ERANGE) throw CameraError(CameraErrorKind::invalid_parameter, msg);
  throw CameraError(CameraErrorKind::device_error, msg);
}

int V4l2Camera::xioctl(unsigned long request, void* arg) {
  int r;
  do {
    r = dev_->ioctl(fd_, request, arg);
  } while (r < 0 && errno == EINTR);
  return r;
}

CameraBase::DeviceState V4l2Camera::device_open() {
  fd_ = dev_->open(path_, O_RDWR | O_NONBLOCK | O_CLOEXEC);
  if (fd_ < 0) {
    const int err = errno;
    const std::string msg = "v4l2: cannot open " + path_ + ": " + std::strerror(err);
    throw CameraError(err == ENOENT || is_gone(err) ? CameraErrorKind::disconnected : CameraErrorKind::device_error, msg);
  }
  try {
    v4l2_capability cap{};
    if (xioctl(VIDIOC_QUERYCAP, &cap) < 0) fail_errno("VIDIOC_QUERYCAP (is it a V4L2 device?)", errno);
    const uint32_t caps = (cap.capabilities & V4L2_CAP_DEVICE_CAPS) ? cap.device_caps : cap.capabilities;
    if (!(caps & V4L2_CAP_VIDEO_CAPTURE) || !(caps & V4L2_CAP_STREAMING))
      throw CameraError(CameraErrorKind::invalid_parameter, "v4l2 " + path_ + " cannot capture video by streaming I/O");
    DeviceState d;
    CameraInfo& info = d.info;
    info.backend = "v4l2";
    info.vendor = reinterpret_cast<const char*>(cap.driver);
    info.model = reinterpret_cast<const char*>(cap.card);
    info.serial = reinterpret_cast<const char*>(cap.bus_info);

    offered_.clear();
    v4l2_fmtdesc desc{};
    desc.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
    for (desc.index = 0; xioctl(VIDIOC_ENUM_FMT, &desc) == 0; ++desc.index) {
      offered_.push_back(desc.pixelformat);
      if (auto f = v4l2::delivered_format(desc.pixelformat);
          f && std::find(info.pixel_formats.begin(), info.pixel_formats.end(), *f) == info.pixel_formats.end())
        info.pixel_formats.push_back(*f);
    }
    std::sort(info.pixel_formats.begin(), info.pixel_formats.end());
    read_format();

    v4l2_selection sel{};
    sel.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
    sel.target = V4L2_SEL_TGT_CROP_BOUNDS;
    has_crop_ = xioctl(VIDIOC_G_SELECTION, &sel) == 0;
    crop_bounds_ = has_crop_ ? v4l2::Rect{sel.r.left, sel.r.top, static_cast<int>(sel.r.width), static_cast<int>(sel.r.height)}
                             : v4l2::Rect{0, 0, width_, height_};
    crop_origin_ = {};
    software_roi_.reset();
    info.sensor_width = crop_bounds_.width;
    info.sensor_height = crop_bounds_.height;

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
      info.exposure_min_us = v4l2::units_to_exposure_us(exposure_range_->minimum);
      info.exposure_max_us = v4l2::units_to_exposure_us(exposure_range_->maximum);
      // Manual exposure, or the driver ignores the absolute value.
      v4l2_control c{V4L2_CID_EXPOSURE_AUTO, V4L2_EXPOSURE_MANUAL};
      xioctl(VIDIOC_S_CTRL, &c);
      v4l2_control e{V4L2_CID_EXPOSURE_ABSOLUTE, 0};
      if (xioctl(VIDIOC_G_CTRL, &e) == 0) d.exposure_us = v4l2::units_to_exposure_us(e.value);
    }
    if (gain_range_) {
      info.gain_min = static_cast<double>(gain_range_->minimum);
      info.gain_max = static_cast<double>(gain_range_->maximum);
      v4l2_control g{gain_id_, 0};
      if (xioctl(VIDIOC_G_CTRL, &g) == 0) d.gain = g.value;
    }
    return d;
  } catch (...) {
    device_close();
    throw;
  }
}

void V4l2Camera::read_format() {
  v4l2_format fmt{};
  fmt.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
  if (xioctl(VIDIOC_G_FMT, &fmt) < 0) fail_errno("VIDIOC_G_FMT", errno);
  fourcc_ = fmt.fmt.pix.pixelformat;
  width_ = static_cast<int>(fmt.fmt.pix.width);
  height_ = static_cast<int>(fmt.fmt.pix.height);
  bytes_per_line_ = fmt.fmt.pix.bytesperline;
}

void V4l2Camera::device_close() noexcept {
  stream_stop();
  if (fd_ >= 0) dev_->close(fd_);
  fd_ = -1;
}

double V4l2Camera::device_exposure_us(double us) {
  if (!exposure_range_)
    throw CameraError(CameraErrorKind::invalid_parameter, path_ + " has no V4L2_CID_EXPOSURE_ABSOLUTE control");
  v4l2_control c{V4L2_CID_EXPOSURE_ABSOLUTE, static_cast<int32_t>(v4l2::exposure_us_to_units(us, *exposure_range_))};
  if (xioctl(VIDIOC_S_CTRL, &c) < 0) fail_errno("setting the exposure", errno);
  if (xioctl(VIDIOC_G_CTRL, &c) < 0) fail_errno("reading back the exposure", errno);
  return v4l2::units_to_exposure_us(c.value);
}

double V4l2Camera::device_gain(double gain) {
  if (!gain_range_) throw CameraError(CameraErrorKind::invalid_parameter, path_ + " has no gain control");
  v4l2_control c{gain_id_, static_cast<int32_t>(v4l2::to_control(gain, *gain_range_))};
  if (xioctl(VIDIOC_S_CTRL, &c) < 0) fail_errno("setting the gain", errno);
  if (xioctl(VIDIOC_G_CTRL, &c) < 0) fail_errno("reading back the gain", errno);
  return c.value;
}

void V4l2Camera::device_roi(const Roi& roi) {
  const v4l2::Rect crop = v4l2::roi_to_crop(roi, crop_bounds_);
  if (!has_crop_) {
    software_roi_ = v4l2::crop_to_roi(crop, crop_bounds_);  // cut from each full frame
    return;
  }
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
  read_format();
  software_roi_.reset();
}

void V4l2Camera::device_pixel_format(PixelFormat format) {
  const auto code = v4l2::choose_fourcc(format, offered_);
  if (!code)
    throw CameraError(CameraErrorKind::invalid_parameter, path_ + " offers no fourcc for " + std::string(to_string(format)));
  v4l2_format fmt{};
  fmt.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
  if (xioctl(VIDIOC_G_FMT, &fmt) < 0) fail_errno("VIDIOC_G_FMT", errno);
  fmt.fmt.pix.pixelformat = *code;
  if (xioctl(VIDIOC_S_FMT, &fmt) < 0) fail_errno("setting pixel format " + v4l2::fourcc_name(*code), errno);
  read_format();
  // Drivers substitute a format they do not have instead of failing S_FMT.
  if (fourcc_ != *code)
    throw CameraError(CameraErrorKind::device_error, path_ + " answered " + v4l2::fourcc_name(fourcc_) + " for " +
                                                         v4l2::fourcc_name(*code));
}

void V4l2Camera::stream_start(int buffers) {
  ++stream_epoch_;
  v4l2_requestbuffers req{};
  req.count = static_cast<uint32_t>(buffers);
  req.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
  req.memory = V4L2_MEMORY_MMAP;
  if (xioctl(VIDIOC_REQBUFS, &req) < 0) fail_errno("VIDIOC_REQBUFS", errno);
  try {
    if (req.count < 2) throw CameraError(CameraErrorKind::device_error, path_ + " granted fewer than 2 buffers");
    for (uint32_t i = 0; i < req.count; ++i) {
      v4l2_buffer b{};
      b.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
      b.memory = V4L2_MEMORY_MMAP;
      b.index = i;
      if (xioctl(VIDIOC_QUERYBUF, &b) < 0) fail_errno("VIDIOC_QUERYBUF", errno);
      void* p = dev_->mmap(b.length, PROT_READ | PROT_WRITE, MAP_SHARED, fd_, b.m.offset);
      if (p == MAP_FAILED) fail_errno("mmap", errno);
      buffers_.push_back({p, b.length});
      if (xioctl(VIDIOC_QBUF, &b) < 0) fail_errno("VIDIOC_QBUF", errno);
    }
    int type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
    if (xioctl(VIDIOC_STREAMON, &type) < 0) fail_errno("VIDIOC_STREAMON", errno);
  } catch (...) {
    stream_stop();  // nothing stays mapped or requested
    throw;
  }
}

void V4l2Camera::stream_stop() noexcept {
  ++stream_epoch_;
  if (fd_ < 0) {
    buffers_.clear();
    return;
  }
  int type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
  xioctl(VIDIOC_STREAMOFF, &type);
  for (const auto& m : buffers_) dev_->munmap(m.data, m.length);
  buffers_.clear();
  v4l2_requestbuffers req{};
  req.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
  req.memory = V4L2_MEMORY_MMAP;
  xioctl(VIDIOC_REQBUFS, &req);  // count 0 frees the driver's buffers
}

uint64_t V4l2Camera::clock_ns() const { return monotonic_ns(); }

std::optional<CapturedFrame> V4l2Camera::wait_frame(std::chrono::milliseconds timeout) {
  int fd;
  uint64_t epoch;
  {
    std::lock_guard lock(mutex());
    fd = fd_;
    epoch = stream_epoch_;
  }
  // Polled without the lock, so that setters are not held up; a stream re-made meanwhile
  // voids what the poll saw.
  pollfd p{fd, POLLIN, 0};
  const int r = dev_->poll(&p, 1, static_cast<int>(timeout.count()));
  const int poll_errno = errno;
  std::lock_guard lock(mutex());
  if (epoch != stream_epoch_ || buffers_.empty()) return std::nullopt;
  if (r < 0 && poll_errno != EINTR) fail_errno("poll", poll_errno);
  if (r <= 0) return std::nullopt;
  if (p.revents & (POLLERR | POLLHUP | POLLNVAL))
    throw CameraError(CameraErrorKind::disconnected, "v4l2 " + path_ + ": device reported an error or hang-up");
  v4l2_buffer b{};
  b.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
  b.memory = V4L2_MEMORY_MMAP;
  if (xioctl(VIDIOC_DQBUF, &b) < 0) {
    if (errno == EAGAIN) return std::nullopt;
    fail_errno("VIDIOC_DQBUF", errno);
  }
  CapturedFrame c;
  c.device_id = b.sequence;
  c.stamp_ns = static_cast<uint64_t>(b.timestamp.tv_sec) * 1'000'000'000ULL +
               static_cast<uint64_t>(b.timestamp.tv_usec) * 1000ULL;
  c.complete = !(b.flags & V4L2_BUF_FLAG_ERROR) && b.index < buffers_.size();
  if (c.complete) {
    try {
      cv::Mat image = v4l2::convert_frame(fourcc_, static_cast<const uint8_t*>(buffers_[b.index].data), b.bytesused,
                                          width_, height_, bytes_per_line_);
      if (software_roi_)
        image = image(cv::Rect(software_roi_->x, software_roi_->y, software_roi_->width, software_roi_->height)).clone();
      c.frame.image = image;
      c.frame.format = *v4l2::delivered_format(fourcc_);
      c.frame.device_timestamp_ns = c.stamp_ns;
      c.frame.roi = software_roi_ ? *software_roi_ : Roi{crop_origin_.x, crop_origin_.y, width_, height_};
    } catch (const CameraError&) {
      c.complete = false;  // a short buffer: dropped and counted, the stream goes on
    }
  }
  if (xioctl(VIDIOC_QBUF, &b) < 0) fail_errno("VIDIOC_QBUF", errno);
  return c;
}

}  // namespace sta
