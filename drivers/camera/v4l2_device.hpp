// The system calls the V4L2 backend makes, behind one small interface with the shape of
// libv4l2's v4l2_open / v4l2_ioctl / v4l2_mmap (errno-style: -1 and errno on failure), so
// that a test replaces the kernel with a fake device speaking the same API.
#pragma once

#include <cstddef>
#include <memory>
#include <string>

#include <poll.h>
#include <sys/types.h>

namespace sta {

class V4l2Device {
 public:
  virtual ~V4l2Device() = default;
  virtual int open(const std::string& path, int flags) = 0;
  virtual int close(int fd) = 0;
  virtual int ioctl(int fd, unsigned long request, void* arg) = 0;
  virtual void* mmap(size_t length, int prot, int flags, int fd, off_t offset) = 0;  // MAP_FAILED on failure
  virtual int munmap(void* addr, size_t length) = 0;
  virtual int poll(pollfd* fds, nfds_t count, int timeout_ms) = 0;
};

// The real one: the kernel's calls, unchanged.
std::shared_ptr<V4l2Device> kernel_v4l2_device();

}  // namespace sta
