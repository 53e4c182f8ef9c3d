// The archive disk full, for real: the server's archive on a size-limited tmpfs mounted by the
// test, filled to the last byte while the server runs. The capture fails cleanly, nothing
// archived before is lost (`sta archive verify`), the server stays up and says why in Status,
// and archiving resumes once space is freed. Where mounting is not permitted the test skips;
// the same failure is injected with RLIMIT_FSIZE by Archive.AFailedWriteIsItsHealthUntilACaptureGoesIn.
#include "tests/server/daemon/egsed_server.hpp"

#include <fcntl.h>
#include <sys/mount.h>
#include <sys/statvfs.h>
#include <unistd.h>

#include <cerrno>
#include <chrono>
#include <cstring>

namespace sta::test {
namespace {

struct TmpfsMount {
  fs::path dir;
  int error = 0;
  TmpfsMount(fs::path where, const std::string& size) : dir(std::move(where)) {
    fs::create_directories(dir);
    if (::mount("tmpfs", dir.c_str(), "tmpfs", MS_NOSUID | MS_NODEV, ("size=" + size).c_str()) != 0) error = errno;
  }
  ~TmpfsMount() {
    if (error == 0) ::umount2(dir.c_str(), MNT_DETACH);
  }
};

uint64_t free_bytes(const fs::path& dir) {
  struct statvfs v {};
  return ::statvfs(dir.c_str(), &v) == 0 ? static_cast<uint64_t>(v.f_bavail) * v.f_frsize : 0;
}

// Writes `file` until the disk refuses (ENOSPC); returns the bytes written.
uint64_t fill(const fs::path& file) {
  const int fd = ::open(file.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (fd < 0) return 0;
  std::vector<char> block(64 * 1024, 'x');
  uint64_t total = 0;
  for (size_t size = block.size(); size > 0;) {
    const ssize_t n = ::write(fd, block.data(), size);
    if (n > 0) {
      total += static_cast<uint64_t>(n);
    } else if (n < 0 && errno == ENOSPC) {
      size /= 2;  // the last partial pages
    } else if (n < 0 && errno != EINTR) {
      break;
    }
  }
  ::close(fd);
  return total;
}

std::string archive_health(const Server& s) { return console(s, {"status"}).j.value("archive_health", ""); }

TEST(StorageFaults, ArchiveDiskFullFailsTheCaptureCleanlyAndArchivingResumesWhenFreed) {
  Server s("disk-full", 215);
  TmpfsMount disk(s.archive, "24m");
  if (disk.error != 0)
    GTEST_SKIP() << "cannot mount a size-limited tmpfs here (" << std::strerror(disk.error)
                 << "): the disk-full failure is injected with RLIMIT_FSIZE by Archive.AFailedWriteIsItsHealthUntilACaptureGoesIn";
  s.start();
  const auto first = console(s, {"send", "acquire_hdr", "--id", "full:0"});
  ASSERT_EQ(first.code, 0) << first.out << first.err << s.log();
  ASSERT_EQ(archive_verify(s.archive, s.dir).code, 0);

  // The disk fills up under the running server (another writer, a forgotten copy).
  const uint64_t filled = fill(s.archive / "filler.bin");
  const uint64_t left = free_bytes(s.archive);
  const auto t0 = Clock::now();
  const auto full = console(s, {"send", "acquire_hdr", "--id", "full:1"});
  const double fail_s = std::chrono::duration<double>(Clock::now() - t0).count();
  EXPECT_EQ(full.code, 1) << full.out << full.err << s.log();
  EXPECT_NE(full.j.value("error", "").find("No space left on device"), std::string::npos) << full.j.dump();
  EXPECT_TRUE(s.proc->running()) << s.log();
  EXPECT_EQ(console(s, {"send", "ping"}).code, 0);
  std::string health;
  EXPECT_TRUE(wait_until([&] { return (health = archive_health(s)).find("No space left on device") != std::string::npos; }, 60s,
                         0ms))
      << health;
  // Nothing written before is lost, and no half capture is left.
  const auto during = archive_verify(s.archive, s.dir);
  EXPECT_EQ(during.code, 0) << during.out;
  EXPECT_EQ(during.report.value("captures", -1), 1) << during.out;

  // Space freed: the next capture goes in whole, and Status says the archive is fine again.
  fs::remove(s.archive / "filler.bin");
  const auto t1 = Clock::now();
  const auto resumed = console(s, {"send", "acquire_hdr", "--id", "full:2"});
  const double resume_s = std::chrono::duration<double>(Clock::now() - t1).count();
  ASSERT_EQ(resumed.code, 0) << resumed.out << resumed.err << s.log();
  EXPECT_TRUE(wait_until([&] { return (health = archive_health(s)) == "ok"; }, 60s, 0ms)) << health;
  const auto after = archive_verify(s.archive, s.dir);
  EXPECT_EQ(after.code, 0) << after.out;
  EXPECT_EQ(after.report.value("captures", -1), 2) << after.out;
  std::printf("FIGURE archive disk full (tmpfs 24 MiB, filled with %.1f MiB, %ju bytes left): the HDR capture failed "
              "cleanly in %.1f s (ENOSPC named to the console and in Status); 1 earlier capture verified whole; "
              "after freeing, the next capture archived in %.1f s, Status ok, 2 captures verified whole\n",
              static_cast<double>(filled) / (1 << 20), static_cast<uintmax_t>(left), fail_s, resume_s);
  RecordProperty("fail_ms", static_cast<int>(fail_s * 1e3));
}

}  // namespace
}  // namespace sta::test
