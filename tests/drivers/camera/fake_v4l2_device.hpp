// A V4L2 capture device in memory, speaking the kernel's API through V4l2Device, so that the
// real V4l2Camera code streams, sets exposure and reconnects without a /dev/video node:
// QUERYCAP, ENUM_FMT / G_FMT / S_FMT (grey formats of 8 to 16 bits, packed and not),
// G_SELECTION / S_SELECTION (crop, optional), QUERYCTRL / G_CTRL / S_CTRL (exposure, auto
// exposure, gain), REQBUFS / QUERYBUF / mmap / munmap with MMAP buffers, QBUF / DQBUF,
// STREAMON / STREAMOFF and poll. A frame clock fills the oldest queued buffer every period
// (no queued buffer: the frame is lost, its sequence number skipped). Each frame is exposed
// during the period before it is delivered, so a control change reaches the frame after the
// next one, as on sensors that read out frame k while exposing k+1. unplug() makes every
// call on an open descriptor fail with ENODEV and poll report POLLERR | POLLHUP; replug()
// brings the device back at its power-on defaults (old descriptors stay dead).
#pragma once

#include "drivers/camera/v4l2_device.hpp"
#include "drivers/camera/v4l2_format.hpp"

#include <linux/videodev2.h>

#include <condition_variable>
#include <deque>
#include <map>
#include <mutex>
#include <thread>
#include <vector>

namespace sta::test {

struct FakeV4l2Options {
  std::string path = "/dev/video-fake";
  int width = 64, height = 48;
  std::vector<uint32_t> formats = {v4l2::kGrey, v4l2::kY16, v4l2::kY12, v4l2::kY12P, v4l2::kY10, v4l2::kY10P};
  uint32_t initial_format = v4l2::kGrey;
  size_t line_padding = 0;      // bytes beyond the minimum bytesperline
  bool dirty_high_bits = false; // Y10 / Y12 words carry garbage above their depth
  bool crop = true;             // offers the crop selection (else the camera crops in software)
  bool gain = true;             // V4L2_CID_GAIN
  std::chrono::microseconds frame_period{4000};
  v4l2::ControlRange exposure{1, 5000, 1, 100};  // 100 us units: 100 us ... 0.5 s, 10 ms at power-on
  v4l2::ControlRange gain_range{0, 255, 1, 16};
  // S_FMT with a fourcc it does not offer: true answers a format it has (as drivers do),
  // false refuses with EINVAL.
  bool substitute_unknown_format = true;
  // Listed by ENUM_FMT but never taken by S_FMT (a driver whose list and format disagree).
  std::vector<uint32_t> unsettable;
};

// A device that offers one fourcc and starts in it.
inline FakeV4l2Options offering_only(uint32_t fourcc) {
  FakeV4l2Options o;
  o.formats = {fourcc};
  o.initial_format = fourcc;
  return o;
}

class FakeV4l2Device final : public V4l2Device {
 public:
  explicit FakeV4l2Device(FakeV4l2Options options = {});
  ~FakeV4l2Device() override;

  int open(const std::string& path, int flags) override;
  int close(int fd) override;
  int ioctl(int fd, unsigned long request, void* arg) override;
  void* mmap(size_t length, int prot, int flags, int fd, off_t offset) override;
  int munmap(void* addr, size_t length) override;
  int poll(pollfd* fds, nfds_t count, int timeout_ms) override;

  void unplug();
  void replug();

  // The DN the device writes at sensor pixel (x, y) of frame `sequence`, at the depth of the
  // fourcc (GREY 8 bits, Y10 10, Y12 12, Y16 16). Delivered pixels (0, 0) and (1, 0) carry the
  // exposure (100 us units) the frame was exposed at and the sequence number instead.
  static uint32_t scene_dn(uint32_t fourcc, int x, int y, uint32_t sequence);
  static int depth(uint32_t fourcc);

  [[nodiscard]] int open_descriptors() const;
  [[nodiscard]] size_t mapped_buffers() const;
  [[nodiscard]] bool streaming() const;
  [[nodiscard]] uint64_t frames_filled() const;  // since construction, all plug-ins together
  [[nodiscard]] int32_t exposure_units() const;   // the control's current value
  [[nodiscard]] int32_t exposure_auto() const;

 private:
  struct Buffer {
    std::shared_ptr<std::vector<uint8_t>> memory;
    v4l2_buffer info{};
    bool queued = false;
  };
  struct State {  // everything a replug resets
    uint32_t fourcc = 0;
    int width = 0, height = 0;
    v4l2_rect crop{};
    int32_t exposure = 0, exposure_auto = V4L2_EXPOSURE_APERTURE_PRIORITY, gain = 0;
    int32_t latched_exposure = 0;  // the value the frame being exposed now will carry
    std::vector<Buffer> buffers;
    std::deque<uint32_t> queued, done;  // buffer indices, in order
    bool streaming = false;
    uint32_t sequence = 0;
  };

  void power_on();
  [[nodiscard]] size_t bytes_per_line() const;
  [[nodiscard]] size_t image_size() const;
  int fail(int err);
  int check_fd(int fd) const;  // 0, or the errno the call fails with
  int do_ioctl(unsigned long request, void* arg);
  void set_format(v4l2_pix_format& pix);
  void clock_loop();
  void fill(Buffer& b);

  FakeV4l2Options o_;
  mutable std::mutex m_;
  std::condition_variable cv_;
  bool present_ = true;
  int plug_generation_ = 0;
  std::map<int, int> fds_;  // descriptor -> the plug generation it was opened in
  int next_fd_ = 1000;
  std::map<void*, std::shared_ptr<std::vector<uint8_t>>> maps_;  // alive until munmap, even unplugged
  State s_;
  uint64_t frames_filled_ = 0;
  bool stop_ = false;
  std::thread clock_;
};

}  // namespace sta::test
