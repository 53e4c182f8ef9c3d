#include "tests/drivers/camera/fake_v4l2_device.hpp"

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <ctime>

#include <sys/mman.h>

namespace sta::test {
namespace {

constexpr uint32_t kOffsetStride = 1u << 20;  // mmap offset of buffer k: k * stride

timeval monotonic_now() {
  timespec ts{};
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return {ts.tv_sec, ts.tv_nsec / 1000};
}

}  // namespace

FakeV4l2Device::FakeV4l2Device(FakeV4l2Options options) : o_(std::move(options)) {
  power_on();
  clock_ = std::thread([this] { clock_loop(); });
}

FakeV4l2Device::~FakeV4l2Device() {
  {
    std::lock_guard lock(m_);
    stop_ = true;
  }
  cv_.notify_all();
  clock_.join();
}

int FakeV4l2Device::depth(uint32_t fourcc) {
  if (fourcc == v4l2::kGrey) return 8;
  if (fourcc == v4l2::kY10 || fourcc == v4l2::kY10P) return 10;
  if (fourcc == v4l2::kY12 || fourcc == v4l2::kY12P) return 12;
  return 16;
}

uint32_t FakeV4l2Device::scene_dn(uint32_t fourcc, int x, int y, uint32_t sequence) {
  const uint32_t v16 = (static_cast<uint32_t>(x) * 1031u + static_cast<uint32_t>(y) * 257u + sequence * 97u) & 0xffffu;
  return v16 >> (16 - depth(fourcc));
}

void FakeV4l2Device::power_on() {
  s_ = State{};
  s_.fourcc = o_.initial_format;
  s_.width = o_.width;
  s_.height = o_.height;
  s_.crop = {0, 0, static_cast<uint32_t>(o_.width), static_cast<uint32_t>(o_.height)};
  s_.exposure = static_cast<int32_t>(o_.exposure.default_value);
  s_.gain = static_cast<int32_t>(o_.gain_range.default_value);
}

size_t FakeV4l2Device::bytes_per_line() const {
  const auto w = static_cast<size_t>(s_.width);
  size_t line = 2 * w;
  if (s_.fourcc == v4l2::kGrey) line = w;
  if (s_.fourcc == v4l2::kY12P) line = (w + 1) / 2 * 3;
  if (s_.fourcc == v4l2::kY10P) line = (w + 3) / 4 * 5;
  return line + o_.line_padding;
}

size_t FakeV4l2Device::image_size() const { return bytes_per_line() * static_cast<size_t>(s_.height); }

int FakeV4l2Device::fail(int err) {
  errno = err;
  return -1;
}

int FakeV4l2Device::check_fd(int fd) const {
  const auto it = fds_.find(fd);
  if (it == fds_.end()) return EBADF;
  if (!present_ || it->second != plug_generation_) return ENODEV;
  return 0;
}

int FakeV4l2Device::open(const std::string& path, int /*flags*/) {
  std::lock_guard lock(m_);
  if (path != o_.path || !present_) return fail(ENOENT);  // an unplugged device has no node
  const int fd = next_fd_++;
  fds_[fd] = plug_generation_;
  return fd;
}

int FakeV4l2Device::close(int fd) {
  std::lock_guard lock(m_);
  if (fds_.erase(fd) == 0) return fail(EBADF);
  return 0;
}

void* FakeV4l2Device::mmap(size_t length, int /*prot*/, int flags, int fd, off_t offset) {
  std::lock_guard lock(m_);
  if (const int err = check_fd(fd)) {
    errno = err;
    return MAP_FAILED;
  }
  const auto k = static_cast<size_t>(offset) / kOffsetStride;
  if (!(flags & MAP_SHARED) || static_cast<size_t>(offset) % kOffsetStride != 0 || k >= s_.buffers.size() ||
      length > s_.buffers[k].memory->size()) {
    errno = EINVAL;
    return MAP_FAILED;
  }
  void* p = s_.buffers[k].memory->data();
  maps_[p] = s_.buffers[k].memory;
  return p;
}

int FakeV4l2Device::munmap(void* addr, size_t /*length*/) {
  std::lock_guard lock(m_);
  if (maps_.erase(addr) == 0) return fail(EINVAL);
  return 0;
}

int FakeV4l2Device::poll(pollfd* fds, nfds_t count, int timeout_ms) {
  std::unique_lock lock(m_);
  auto ready = [&] {
    int n = 0;
    for (nfds_t k = 0; k < count; ++k) {
      fds[k].revents = 0;
      if (check_fd(fds[k].fd) != 0)
        fds[k].revents = POLLERR | POLLHUP;
      else if (!s_.streaming)
        fds[k].revents = POLLERR;  // as videobuf2: nothing can ever arrive
      else if (!s_.done.empty())
        fds[k].revents = static_cast<short>(fds[k].events & POLLIN);
      if (fds[k].revents) ++n;
    }
    return n;
  };
  int n = 0;
  cv_.wait_for(lock, std::chrono::milliseconds(std::max(timeout_ms, 0)), [&] { return stop_ || (n = ready()) > 0; });
  return n;
}

int FakeV4l2Device::ioctl(int fd, unsigned long request, void* arg) {
  std::lock_guard lock(m_);
  if (const int err = check_fd(fd)) return fail(err);
  return do_ioctl(request, arg);
}

void FakeV4l2Device::set_format(v4l2_pix_format& pix) {
  if (std::find(o_.formats.begin(), o_.formats.end(), pix.pixelformat) != o_.formats.end() &&
      std::find(o_.unsettable.begin(), o_.unsettable.end(), pix.pixelformat) == o_.unsettable.end())
    s_.fourcc = pix.pixelformat;
  s_.width = static_cast<int>(std::clamp<uint32_t>(pix.width == 0 ? s_.crop.width : pix.width, 2, s_.crop.width));
  s_.height = static_cast<int>(std::clamp<uint32_t>(pix.height == 0 ? s_.crop.height : pix.height, 1, s_.crop.height));
}

int FakeV4l2Device::do_ioctl(unsigned long request, void* arg) {
  const bool busy = s_.streaming || !s_.buffers.empty();
  switch (request) {
    case VIDIOC_QUERYCAP: {
      auto* cap = static_cast<v4l2_capability*>(arg);
      *cap = {};
      std::strncpy(reinterpret_cast<char*>(cap->driver), "fake-v4l2", sizeof(cap->driver) - 1);
      std::strncpy(reinterpret_cast<char*>(cap->card), "Fake Grey Camera", sizeof(cap->card) - 1);
      std::strncpy(reinterpret_cast<char*>(cap->bus_info), "usb-fake-1.2", sizeof(cap->bus_info) - 1);
      cap->device_caps = V4L2_CAP_VIDEO_CAPTURE | V4L2_CAP_STREAMING;
      cap->capabilities = cap->device_caps | V4L2_CAP_DEVICE_CAPS;
      return 0;
    }
    case VIDIOC_ENUM_FMT: {
      auto* d = static_cast<v4l2_fmtdesc*>(arg);
      if (d->type != V4L2_BUF_TYPE_VIDEO_CAPTURE || d->index >= o_.formats.size()) return fail(EINVAL);
      d->pixelformat = o_.formats[d->index];
      return 0;
    }
    case VIDIOC_G_FMT:
    case VIDIOC_S_FMT: {
      auto* f = static_cast<v4l2_format*>(arg);
      if (f->type != V4L2_BUF_TYPE_VIDEO_CAPTURE) return fail(EINVAL);
      if (request == VIDIOC_S_FMT) {
        if (busy) return fail(EBUSY);
        const bool known = std::find(o_.formats.begin(), o_.formats.end(), f->fmt.pix.pixelformat) != o_.formats.end();
        if (!known && !o_.substitute_unknown_format) return fail(EINVAL);
        set_format(f->fmt.pix);
      }
      f->fmt.pix = {};
      f->fmt.pix.width = static_cast<uint32_t>(s_.width);
      f->fmt.pix.height = static_cast<uint32_t>(s_.height);
      f->fmt.pix.pixelformat = s_.fourcc;
      f->fmt.pix.field = V4L2_FIELD_NONE;
      f->fmt.pix.bytesperline = static_cast<uint32_t>(bytes_per_line());
      f->fmt.pix.sizeimage = static_cast<uint32_t>(image_size());
      return 0;
    }
    case VIDIOC_G_SELECTION:
    case VIDIOC_S_SELECTION: {
      auto* sel = static_cast<v4l2_selection*>(arg);
      if (!o_.crop || sel->type != V4L2_BUF_TYPE_VIDEO_CAPTURE) return fail(EINVAL);
      const v4l2_rect bounds{0, 0, static_cast<uint32_t>(o_.width), static_cast<uint32_t>(o_.height)};
      if (request == VIDIOC_G_SELECTION) {
        if (sel->target == V4L2_SEL_TGT_CROP_BOUNDS || sel->target == V4L2_SEL_TGT_CROP_DEFAULT) sel->r = bounds;
        else if (sel->target == V4L2_SEL_TGT_CROP) sel->r = s_.crop;
        else return fail(EINVAL);
        return 0;
      }
      if (sel->target != V4L2_SEL_TGT_CROP) return fail(EINVAL);
      if (busy) return fail(EBUSY);
      // The sensor crops on even columns and even widths: the applied rectangle is returned.
      v4l2_rect r = sel->r;
      r.left = std::clamp(r.left & ~1, 0, o_.width - 2);
      r.top = std::clamp(r.top, 0, o_.height - 1);
      r.width = std::clamp<uint32_t>(r.width & ~1u, 2, static_cast<uint32_t>(o_.width - r.left));
      r.height = std::clamp<uint32_t>(r.height, 1, static_cast<uint32_t>(o_.height - r.top));
      s_.crop = r;
      s_.width = static_cast<int>(r.width);  // the format follows the crop
      s_.height = static_cast<int>(r.height);
      sel->r = r;
      return 0;
    }
    case VIDIOC_QUERYCTRL: {
      auto* q = static_cast<v4l2_queryctrl*>(arg);
      const uint32_t id = q->id;
      *q = {};
      q->id = id;
      if (id == V4L2_CID_EXPOSURE_ABSOLUTE) {
        q->type = V4L2_CTRL_TYPE_INTEGER;
        q->minimum = static_cast<int32_t>(o_.exposure.minimum);
        q->maximum = static_cast<int32_t>(o_.exposure.maximum);
        q->step = static_cast<int32_t>(o_.exposure.step);
        q->default_value = static_cast<int32_t>(o_.exposure.default_value);
      } else if (id == V4L2_CID_EXPOSURE_AUTO) {
        q->type = V4L2_CTRL_TYPE_MENU;
        q->maximum = V4L2_EXPOSURE_APERTURE_PRIORITY;
        q->default_value = V4L2_EXPOSURE_APERTURE_PRIORITY;
      } else if (id == V4L2_CID_GAIN && o_.gain) {
        q->type = V4L2_CTRL_TYPE_INTEGER;
        q->minimum = static_cast<int32_t>(o_.gain_range.minimum);
        q->maximum = static_cast<int32_t>(o_.gain_range.maximum);
        q->step = static_cast<int32_t>(o_.gain_range.step);
        q->default_value = static_cast<int32_t>(o_.gain_range.default_value);
      } else {
        return fail(EINVAL);
      }
      return 0;
    }
    case VIDIOC_G_CTRL:
    case VIDIOC_S_CTRL: {
      auto* c = static_cast<v4l2_control*>(arg);
      int32_t* value = nullptr;
      const v4l2::ControlRange* range = nullptr;
      const v4l2::ControlRange menu{V4L2_EXPOSURE_AUTO, V4L2_EXPOSURE_APERTURE_PRIORITY, 1, V4L2_EXPOSURE_APERTURE_PRIORITY};
      if (c->id == V4L2_CID_EXPOSURE_ABSOLUTE) {
        value = &s_.exposure;
        range = &o_.exposure;
      } else if (c->id == V4L2_CID_EXPOSURE_AUTO) {
        value = &s_.exposure_auto;
        range = &menu;
      } else if (c->id == V4L2_CID_GAIN && o_.gain) {
        value = &s_.gain;
        range = &o_.gain_range;
      } else {
        return fail(EINVAL);
      }
      if (request == VIDIOC_G_CTRL) {
        c->value = *value;
        return 0;
      }
      // The absolute exposure is inactive while the auto exposure runs (as on UVC cameras).
      if (c->id == V4L2_CID_EXPOSURE_ABSOLUTE && s_.exposure_auto != V4L2_EXPOSURE_MANUAL) return fail(EBUSY);
      // The control framework clamps integer controls to their range and step.
      const int64_t step = std::max<int64_t>(range->step, 1);
      const int64_t v = std::clamp<int64_t>(c->value, range->minimum, range->maximum);
      *value = static_cast<int32_t>(range->minimum + (v - range->minimum + step / 2) / step * step);
      c->value = *value;
      return 0;
    }
    case VIDIOC_REQBUFS: {
      auto* req = static_cast<v4l2_requestbuffers*>(arg);
      if (req->type != V4L2_BUF_TYPE_VIDEO_CAPTURE || req->memory != V4L2_MEMORY_MMAP) return fail(EINVAL);
      if (s_.streaming) return fail(EBUSY);
      for (const auto& b : s_.buffers)
        for (const auto& [p, memory] : maps_)
          if (memory == b.memory) return fail(EBUSY);  // still mapped: videobuf2 refuses to free it
      s_.buffers.clear();
      s_.queued.clear();
      s_.done.clear();
      if (req->count == 0) return 0;
      req->count = std::clamp<uint32_t>(req->count, 2, 8);
      for (uint32_t k = 0; k < req->count; ++k) {
        Buffer b;
        b.memory = std::make_shared<std::vector<uint8_t>>(image_size());
        b.info.index = k;
        b.info.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
        b.info.memory = V4L2_MEMORY_MMAP;
        b.info.length = static_cast<uint32_t>(image_size());
        b.info.m.offset = k * kOffsetStride;
        s_.buffers.push_back(std::move(b));
      }
      return 0;
    }
    case VIDIOC_QUERYBUF:
    case VIDIOC_QBUF:
    case VIDIOC_DQBUF: {
      auto* b = static_cast<v4l2_buffer*>(arg);
      if (b->type != V4L2_BUF_TYPE_VIDEO_CAPTURE || b->memory != V4L2_MEMORY_MMAP) return fail(EINVAL);
      if (request == VIDIOC_DQBUF) {
        if (s_.done.empty()) return fail(EAGAIN);  // the descriptor is non-blocking
        const uint32_t k = s_.done.front();
        s_.done.pop_front();
        *b = s_.buffers[k].info;
        return 0;
      }
      if (b->index >= s_.buffers.size()) return fail(EINVAL);
      Buffer& buf = s_.buffers[b->index];
      if (request == VIDIOC_QUERYBUF) {
        *b = buf.info;
        return 0;
      }
      if (buf.queued) return fail(EINVAL);
      buf.queued = true;
      buf.info.flags = V4L2_BUF_FLAG_QUEUED;
      s_.queued.push_back(b->index);
      return 0;
    }
    case VIDIOC_STREAMON:
    case VIDIOC_STREAMOFF: {
      if (*static_cast<int*>(arg) != V4L2_BUF_TYPE_VIDEO_CAPTURE) return fail(EINVAL);
      if (request == VIDIOC_STREAMON) {
        if (s_.buffers.empty()) return fail(EINVAL);
        s_.streaming = true;
        s_.sequence = 0;
        s_.latched_exposure = s_.exposure;
      } else {
        s_.streaming = false;
        s_.queued.clear();
        s_.done.clear();
        for (auto& b : s_.buffers) b.queued = false;
      }
      cv_.notify_all();
      return 0;
    }
    default:
      return fail(ENOTTY);
  }
}

void FakeV4l2Device::fill(Buffer& b) {
  const int d = depth(s_.fourcc);
  const uint32_t mask = (1u << d) - 1u;
  const size_t line = bytes_per_line();
  std::vector<uint32_t> row(static_cast<size_t>(s_.width));
  for (int y = 0; y < s_.height; ++y) {
    for (int x = 0; x < s_.width; ++x)
      row[static_cast<size_t>(x)] =
          scene_dn(s_.fourcc, static_cast<int>(s_.crop.left) + x, static_cast<int>(s_.crop.top) + y, s_.sequence);
    if (y == 0) {
      row[0] = static_cast<uint32_t>(s_.latched_exposure) & mask;
      row[1] = s_.sequence & mask;
    }
    uint8_t* out = b.memory->data() + line * static_cast<size_t>(y);
    if (s_.fourcc == v4l2::kGrey) {
      for (int x = 0; x < s_.width; ++x) out[x] = static_cast<uint8_t>(row[static_cast<size_t>(x)]);
    } else if (s_.fourcc == v4l2::kY12P) {  // MIPI RAW12: two pixels' high bytes, then their low nibbles
      for (int x = 0; x < s_.width; x += 2) {
        const uint32_t p0 = row[static_cast<size_t>(x)], p1 = x + 1 < s_.width ? row[static_cast<size_t>(x) + 1] : 0;
        uint8_t* g = out + static_cast<size_t>(x / 2) * 3;
        g[0] = static_cast<uint8_t>(p0 >> 4);
        g[1] = static_cast<uint8_t>(p1 >> 4);
        g[2] = static_cast<uint8_t>((p0 & 0xf) | ((p1 & 0xf) << 4));
      }
    } else if (s_.fourcc == v4l2::kY10P) {  // MIPI RAW10: four high bytes, then the 2-bit remainders
      for (int x = 0; x < s_.width; x += 4) {
        uint8_t* g = out + static_cast<size_t>(x / 4) * 5;
        g[4] = 0;
        for (int k = 0; k < 4; ++k) {
          const uint32_t p = x + k < s_.width ? row[static_cast<size_t>(x + k)] : 0;
          g[k] = static_cast<uint8_t>(p >> 2);
          g[4] = static_cast<uint8_t>(g[4] | ((p & 0x3) << (2 * k)));
        }
      }
    } else {  // Y10 / Y12 / Y16: little-endian words
      const uint32_t dirt = o_.dirty_high_bits && d < 16 ? (0xffffu & ~mask) & 0xa5a5u : 0;
      for (int x = 0; x < s_.width; ++x) {
        const uint32_t v = row[static_cast<size_t>(x)] | dirt;
        out[2 * x] = static_cast<uint8_t>(v & 0xff);
        out[2 * x + 1] = static_cast<uint8_t>(v >> 8);
      }
    }
  }
  b.info.bytesused = static_cast<uint32_t>(image_size());
  b.info.sequence = s_.sequence;
  b.info.timestamp = monotonic_now();
  b.info.field = V4L2_FIELD_NONE;
  b.info.flags = V4L2_BUF_FLAG_DONE | V4L2_BUF_FLAG_TIMESTAMP_MONOTONIC;
}

void FakeV4l2Device::clock_loop() {
  std::unique_lock lock(m_);
  auto next = std::chrono::steady_clock::now();
  while (!stop_) {
    next += o_.frame_period;
    if (cv_.wait_until(lock, next, [this] { return stop_; })) break;
    if (!present_ || !s_.streaming) {
      next = std::chrono::steady_clock::now();
      continue;
    }
    if (!s_.queued.empty()) {
      const uint32_t k = s_.queued.front();
      s_.queued.pop_front();
      s_.buffers[k].queued = false;
      fill(s_.buffers[k]);
      s_.done.push_back(k);
      ++frames_filled_;
    }  // else: no buffer to fill, the frame is lost and its sequence number skipped
    ++s_.sequence;
    s_.latched_exposure = s_.exposure;  // what the frame exposed next is taken at
    cv_.notify_all();
  }
}

void FakeV4l2Device::unplug() {
  {
    std::lock_guard lock(m_);
    present_ = false;
  }
  cv_.notify_all();
}

void FakeV4l2Device::replug() {
  {
    std::lock_guard lock(m_);
    present_ = true;
    ++plug_generation_;
    power_on();  // buffers still mapped by the old descriptors stay alive in maps_
  }
  cv_.notify_all();
}

int FakeV4l2Device::open_descriptors() const {
  std::lock_guard lock(m_);
  return static_cast<int>(fds_.size());
}

size_t FakeV4l2Device::mapped_buffers() const {
  std::lock_guard lock(m_);
  return maps_.size();
}

bool FakeV4l2Device::streaming() const {
  std::lock_guard lock(m_);
  return s_.streaming && present_;
}

uint64_t FakeV4l2Device::frames_filled() const {
  std::lock_guard lock(m_);
  return frames_filled_;
}

int32_t FakeV4l2Device::exposure_units() const {
  std::lock_guard lock(m_);
  return s_.exposure;
}

int32_t FakeV4l2Device::exposure_auto() const {
  std::lock_guard lock(m_);
  return s_.exposure_auto;
}

}  // namespace sta::test
