#include "drivers/arm/can_transport.hpp"

#include <linux/can/raw.h>
#include <net/if.h>
#include <poll.h>
#include <sys/ioctl.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/un.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>

namespace sta::can {

namespace {

std::string errno_text(int err) { return std::string(std::strerror(err)) + " (errno " + std::to_string(err) + ")"; }

// Waits for `events` on fd; false on timeout. Retries on EINTR with the remaining time.
bool wait_fd(int fd, short events, std::chrono::milliseconds timeout, const std::string& what) {
  const auto deadline = std::chrono::steady_clock::now() + timeout;
  for (;;) {
    const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(deadline - std::chrono::steady_clock::now());
    pollfd p{fd, events, 0};
    const int n = ::poll(&p, 1, static_cast<int>(std::max<std::chrono::milliseconds::rep>(0, left.count())));
    if (n > 0) return true;
    if (n == 0) return false;
    if (errno != EINTR) throw TransportError(what + ": poll failed: " + errno_text(errno));
  }
}

sockaddr_un unix_address(const std::string& path) {
  sockaddr_un addr{};
  addr.sun_family = AF_UNIX;
  if (path.empty() || path.size() >= sizeof(addr.sun_path))
    throw TransportError("Unix socket path '" + path + "' is empty or longer than " +
                         std::to_string(sizeof(addr.sun_path) - 1) + " bytes");
  std::memcpy(addr.sun_path, path.c_str(), path.size() + 1);
  return addr;
}

}  // namespace

// ---- SocketCAN ------------------------------------------------------------------------

SocketCanTransport::SocketCanTransport(const std::string& interface_name) : name_(interface_name) {
  if (interface_name.empty() || interface_name.size() >= IFNAMSIZ)
    throw TransportError("SocketCAN interface name '" + interface_name + "' is empty or too long");
  fd_ = ::socket(PF_CAN, SOCK_RAW | SOCK_CLOEXEC, CAN_RAW);
  if (fd_ < 0) {
    const int err = errno;
    if (err == EAFNOSUPPORT)
      throw TransportError("cannot open SocketCAN interface '" + interface_name +
                           "': AF_CAN is unavailable on this kernel (socket(PF_CAN, SOCK_RAW, CAN_RAW): " +
                           errno_text(err) + "); use the socket-pair transport to reach the arm simulator");
    throw TransportError("cannot open SocketCAN interface '" + interface_name + "': socket(PF_CAN): " + errno_text(err));
  }
  ifreq ifr{};
  std::memcpy(ifr.ifr_name, interface_name.c_str(), interface_name.size() + 1);
  if (::ioctl(fd_, SIOCGIFINDEX, &ifr) < 0) {
    const int err = errno;
    ::close(fd_);
    throw TransportError("SocketCAN interface '" + interface_name + "' not found (SIOCGIFINDEX): " + errno_text(err));
  }
  sockaddr_can addr{};
  addr.can_family = AF_CAN;
  addr.can_ifindex = ifr.ifr_ifindex;
  if (::bind(fd_, reinterpret_cast<sockaddr*>(&addr), sizeof addr) < 0) {
    const int err = errno;
    ::close(fd_);
    throw TransportError("cannot bind to SocketCAN interface '" + interface_name + "': " + errno_text(err));
  }
}

SocketCanTransport::~SocketCanTransport() {
  if (fd_ >= 0) ::close(fd_);
}

void SocketCanTransport::send(const can_frame& frame) {
  for (;;) {
    const ssize_t n = ::write(fd_, &frame, sizeof frame);
    if (n == static_cast<ssize_t>(sizeof frame)) return;
    if (n < 0 && errno == EINTR) continue;
    throw TransportError(describe() + ": write failed: " + (n < 0 ? errno_text(errno) : "short write"));
  }
}

std::optional<can_frame> SocketCanTransport::receive(std::chrono::milliseconds timeout) {
  if (!wait_fd(fd_, POLLIN, timeout, describe())) return std::nullopt;
  can_frame f{};
  const ssize_t n = ::read(fd_, &f, sizeof f);
  if (n < 0 && (errno == EINTR || errno == EAGAIN)) return std::nullopt;
  if (n != static_cast<ssize_t>(sizeof f))
    throw TransportError(describe() + ": read failed: " + (n < 0 ? errno_text(errno) : "short frame of " + std::to_string(n) + " bytes"));
  return f;
}

// ---- SOCK_SEQPACKET -------------------------------------------------------------------

SeqPacketTransport::SeqPacketTransport(int fd, std::string description) : fd_(fd), description_(std::move(description)) {}

SeqPacketTransport::~SeqPacketTransport() {
  if (fd_ >= 0) ::close(fd_);
}

std::pair<std::unique_ptr<SeqPacketTransport>, std::unique_ptr<SeqPacketTransport>> SeqPacketTransport::make_pair() {
  int fds[2];
  if (::socketpair(AF_UNIX, SOCK_SEQPACKET | SOCK_CLOEXEC, 0, fds) < 0)
    throw TransportError("socketpair(AF_UNIX, SOCK_SEQPACKET) failed: " + errno_text(errno));
  return {std::make_unique<SeqPacketTransport>(fds[0], "socketpair:a"),
          std::make_unique<SeqPacketTransport>(fds[1], "socketpair:b")};
}

std::unique_ptr<SeqPacketTransport> SeqPacketTransport::connect(const std::string& socket_path) {
  const sockaddr_un addr = unix_address(socket_path);
  const int fd = ::socket(AF_UNIX, SOCK_SEQPACKET | SOCK_CLOEXEC, 0);
  if (fd < 0) throw TransportError("socket(AF_UNIX, SOCK_SEQPACKET) failed: " + errno_text(errno));
  if (::connect(fd, reinterpret_cast<const sockaddr*>(&addr), sizeof addr) < 0) {
    const int err = errno;
    ::close(fd);
    throw TransportError("cannot connect to the arm controller socket '" + socket_path + "': " + errno_text(err));
  }
  return std::make_unique<SeqPacketTransport>(fd, "unix:" + socket_path);
}

void SeqPacketTransport::send(const can_frame& frame) {
  for (;;) {
    const ssize_t n = ::send(fd_, &frame, sizeof frame, MSG_NOSIGNAL | MSG_DONTWAIT);
    if (n == static_cast<ssize_t>(sizeof frame)) return;
    if (n < 0 && errno == EINTR) continue;
    if (n < 0 && (errno == EAGAIN || errno == EWOULDBLOCK)) {
      if (send_timeout_.count() > 0 && wait_fd(fd_, POLLOUT, send_timeout_, describe())) continue;
      throw TransportBusy(describe() + ": peer is not reading (send buffer full for " +
                          std::to_string(send_timeout_.count()) + " ms)");
    }
    if (n < 0 && (errno == EPIPE || errno == ECONNRESET || errno == ENOTCONN))
      throw TransportError(describe() + ": peer closed the connection");
    throw TransportError(describe() + ": send failed: " + (n < 0 ? errno_text(errno) : "short send"));
  }
}

std::optional<can_frame> SeqPacketTransport::receive(std::chrono::milliseconds timeout) {
  if (!wait_fd(fd_, POLLIN, timeout, describe())) return std::nullopt;
  // MSG_TRUNC returns the datagram's real length: SOCK_SEQPACKET truncates silently otherwise.
  unsigned char buf[sizeof(can_frame)];
  const ssize_t n = ::recv(fd_, buf, sizeof buf, MSG_DONTWAIT | MSG_TRUNC);
  if (n < 0 && (errno == EINTR || errno == EAGAIN || errno == EWOULDBLOCK)) return std::nullopt;
  if (n == 0) throw TransportError(describe() + ": peer closed the connection");
  if (n < 0) throw TransportError(describe() + ": recv failed: " + errno_text(errno));
  if (n != static_cast<ssize_t>(sizeof(can_frame)))
    throw TransportError(describe() + ": datagram of " + std::to_string(n) + " bytes, expected a " +
                         std::to_string(sizeof(can_frame)) + "-byte struct can_frame");
  can_frame f;
  std::memcpy(&f, buf, sizeof f);
  if (f.len > CAN_MAX_DLEN) throw TransportError(describe() + ": frame with DLC " + std::to_string(f.len) + " > 8");
  return f;
}

// ---- listener -------------------------------------------------------------------------

SeqPacketListener::SeqPacketListener(std::string socket_path) : path_(std::move(socket_path)) {
  const sockaddr_un addr = unix_address(path_);
  struct stat st{};
  if (::lstat(path_.c_str(), &st) == 0) {
    // Only a socket is replaced: never delete a regular file named by mistake.
    if (!S_ISSOCK(st.st_mode)) throw TransportError("'" + path_ + "' exists and is not a socket; refusing to replace it");
    ::unlink(path_.c_str());
  }
  fd_ = ::socket(AF_UNIX, SOCK_SEQPACKET | SOCK_CLOEXEC | SOCK_NONBLOCK, 0);
  if (fd_ < 0) throw TransportError("socket(AF_UNIX, SOCK_SEQPACKET) failed: " + errno_text(errno));
  if (::bind(fd_, reinterpret_cast<const sockaddr*>(&addr), sizeof addr) < 0 || ::listen(fd_, 8) < 0) {
    const int err = errno;
    ::close(fd_);
    throw TransportError("cannot listen on '" + path_ + "': " + errno_text(err));
  }
}

SeqPacketListener::~SeqPacketListener() {
  ::close(fd_);
  ::unlink(path_.c_str());
}

std::unique_ptr<SeqPacketTransport> SeqPacketListener::accept() {
  const int fd = ::accept4(fd_, nullptr, nullptr, SOCK_CLOEXEC);
  if (fd < 0) {
    if (errno == EAGAIN || errno == EWOULDBLOCK || errno == EINTR || errno == ECONNABORTED) return nullptr;
    throw TransportError("accept on '" + path_ + "' failed: " + errno_text(errno));
  }
  return std::make_unique<SeqPacketTransport>(fd, "unix:" + path_ + "#" + std::to_string(++accepted_));
}

}  // namespace sta::can
