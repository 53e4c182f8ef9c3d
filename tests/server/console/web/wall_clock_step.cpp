// LD_PRELOAD shim for the web console's clock test: steps a process's wall clock. Every
// CLOCK_REALTIME reading (std::chrono::system_clock, Cyclone DDS's stamps) gets the offset in
// nanoseconds that the int64 in $STA_TEST_WALL_OFFSET_FILE holds at that moment (the file is
// mapped shared, so the test steps the clock by rewriting it); the steady clock is untouched.
#include <dlfcn.h>
#include <fcntl.h>
#include <sys/mman.h>
#include <time.h>
#include <unistd.h>

#include <cstdint>
#include <cstdlib>

namespace {
using ClockGettime = int (*)(clockid_t, timespec*);
ClockGettime real_clock_gettime = nullptr;
const volatile int64_t* offset_ns = nullptr;

// Looked up on first use: a library's constructor may read the clock before this one's runs.
ClockGettime real() {
  if (!real_clock_gettime) real_clock_gettime = reinterpret_cast<ClockGettime>(dlsym(RTLD_NEXT, "clock_gettime"));
  return real_clock_gettime;
}

__attribute__((constructor)) void map_offset() {
  const char* file = std::getenv("STA_TEST_WALL_OFFSET_FILE");
  const int fd = file ? ::open(file, O_RDONLY) : -1;
  if (fd < 0) return;
  void* p = ::mmap(nullptr, sizeof(int64_t), PROT_READ, MAP_SHARED, fd, 0);
  ::close(fd);
  if (p != MAP_FAILED) offset_ns = static_cast<const volatile int64_t*>(p);
}
}  // namespace

extern "C" int clock_gettime(clockid_t id, timespec* ts) {
  const int r = real()(id, ts);
  if (r != 0 || !offset_ns || (id != CLOCK_REALTIME && id != CLOCK_REALTIME_COARSE)) return r;
  const int64_t ns = static_cast<int64_t>(ts->tv_sec) * 1000000000 + ts->tv_nsec + *offset_ns;
  ts->tv_sec = ns / 1000000000;
  ts->tv_nsec = ns % 1000000000;
  return 0;
}
