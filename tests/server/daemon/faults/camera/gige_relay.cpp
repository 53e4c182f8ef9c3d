#include "tests/server/daemon/faults/camera/gige_relay.hpp"

#include <arpa/inet.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <stdexcept>

namespace sta::test {
namespace {

constexpr uint16_t kGvcpPort = 3956;
// GVCP commands and bootstrap registers (GigE Vision 2.0; Aravis keeps them private).
constexpr uint16_t kPacketResendCmd = 0x0040, kReadRegisterCmd = 0x0080, kReadRegisterAck = 0x0081,
                   kWriteRegisterCmd = 0x0082, kWriteMemoryCmd = 0x0086;
constexpr uint32_t kGvcpCapabilityRegister = 0x0934, kCapabilityPacketResend = 1u << 2;
constexpr uint32_t kStreamPortRegister = 0x0d00, kStreamAddressRegister = 0x0d18;
constexpr size_t kGvcpHeader = 8;
constexpr size_t kFramesKept = 3;  // the device's "frame memory" for resends

uint16_t be16(const uint8_t* p) { return static_cast<uint16_t>(p[0] << 8 | p[1]); }
uint32_t be32(const uint8_t* p) { return uint32_t(p[0]) << 24 | uint32_t(p[1]) << 16 | uint32_t(p[2]) << 8 | p[3]; }
void put_be32(uint8_t* p, uint32_t v) {
  p[0] = static_cast<uint8_t>(v >> 24);
  p[1] = static_cast<uint8_t>(v >> 16);
  p[2] = static_cast<uint8_t>(v >> 8);
  p[3] = static_cast<uint8_t>(v);
}

uint32_t parse_ip(const std::string& s) {
  in_addr a{};
  if (inet_pton(AF_INET, s.c_str(), &a) != 1) throw std::runtime_error("gige relay: bad IPv4 address '" + s + "'");
  return a.s_addr;
}

int udp_socket(uint32_t ip, uint16_t port, uint16_t* bound_port = nullptr) {
  const int fd = ::socket(AF_INET, SOCK_DGRAM | SOCK_NONBLOCK | SOCK_CLOEXEC, 0);
  if (fd < 0) throw std::runtime_error(std::string("gige relay: socket: ") + std::strerror(errno));
  // Room for a burst of a whole frame while the loop is busy elsewhere.
  // (FORCE: past rmem_max where the test may, as root; else the plain request).
  const int size = 16 << 20;
  if (::setsockopt(fd, SOL_SOCKET, SO_RCVBUFFORCE, &size, sizeof size) != 0)
    ::setsockopt(fd, SOL_SOCKET, SO_RCVBUF, &size, sizeof size);
  ::setsockopt(fd, SOL_SOCKET, SO_SNDBUF, &size, sizeof size);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_addr.s_addr = ip;
  a.sin_port = htons(port);
  if (::bind(fd, reinterpret_cast<sockaddr*>(&a), sizeof a) != 0) {
    const std::string why = std::strerror(errno);
    ::close(fd);
    throw std::runtime_error("gige relay: bind port " + std::to_string(port) + ": " + why);
  }
  if (bound_port) {
    socklen_t len = sizeof a;
    ::getsockname(fd, reinterpret_cast<sockaddr*>(&a), &len);
    *bound_port = ntohs(a.sin_port);
  }
  return fd;
}

void send_udp(int fd, const uint8_t* data, size_t n, uint32_t ip, uint16_t port) {
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_addr.s_addr = ip;
  a.sin_port = htons(port);
  ::sendto(fd, data, n, 0, reinterpret_cast<sockaddr*>(&a), sizeof a);
}

}  // namespace

GigeRelay::GigeRelay(GigeRelayOptions options) : options_(std::move(options)), rng_(options_.seed) {}

GigeRelay::~GigeRelay() { stop(); }

void GigeRelay::start() {
  listen_ip_ = parse_ip(options_.listen_address);
  parse_ip(options_.device_address);
  listen_fd_ = udp_socket(listen_ip_, kGvcpPort);
  stream_fd_ = udp_socket(listen_ip_, 0, &stream_port_);
  if (::pipe2(wake_, O_CLOEXEC | O_NONBLOCK) != 0) throw std::runtime_error("gige relay: pipe");
  stop_ = false;
  thread_ = std::thread([this] { loop(); });
}

void GigeRelay::stop() {
  if (thread_.joinable()) {
    stop_ = true;
    const char c = 0;
    (void)!::write(wake_[1], &c, 1);
    thread_.join();
  }
  for (int* fd : {&listen_fd_, &stream_fd_, &wake_[0], &wake_[1]})
    if (*fd >= 0) {
      ::close(*fd);
      *fd = -1;
    }
  for (auto& [k, up] : upstream_) ::close(up.fd);
  upstream_.clear();
}

void GigeRelay::set_loss(double loss) {
  std::lock_guard lock(mutex_);
  options_.loss = loss;
}

GigeRelayStats GigeRelay::stats() const {
  std::lock_guard lock(mutex_);
  return stats_;
}

void GigeRelay::loop() {
  std::vector<uint8_t> buf(65536);
  while (!stop_) {
    std::vector<pollfd> fds = {{wake_[0], POLLIN, 0}, {listen_fd_, POLLIN, 0}, {stream_fd_, POLLIN, 0}};
    std::vector<Upstream*> ups;
    for (auto& [k, up] : upstream_) {
      fds.push_back({up.fd, POLLIN, 0});
      ups.push_back(&up);
    }
    // A packet held back is sent within a few ms even when nothing follows it (a trailer).
    const int n_ready = ::poll(fds.data(), fds.size(), 3);
    if (n_ready == 0) {
      std::lock_guard lock(mutex_);
      flush_held();
      continue;
    }
    if (n_ready < 0) continue;
    if (fds[1].revents & POLLIN)
      for (;;) {
        sockaddr_in from{};
        socklen_t len = sizeof from;
        const ssize_t n = ::recvfrom(listen_fd_, buf.data(), buf.size(), 0, reinterpret_cast<sockaddr*>(&from), &len);
        if (n <= 0) break;
        on_client_gvcp(buf.data(), static_cast<size_t>(n), from.sin_addr.s_addr, ntohs(from.sin_port));
      }
    // Stream packets in bursts, but not forever: control replies must not starve.
    if (fds[2].revents & POLLIN)
      for (int k = 0; k < 4096; ++k) {
        const ssize_t n = ::recv(stream_fd_, buf.data(), buf.size(), 0);
        if (n <= 0) break;
        on_stream(buf.data(), static_cast<size_t>(n));
      }
    for (size_t i = 0; i < ups.size(); ++i)
      if (fds[3 + i].revents & POLLIN)
        for (;;) {
          const ssize_t n = ::recv(ups[i]->fd, buf.data(), buf.size(), 0);
          if (n <= 0) break;
          on_device_gvcp(*ups[i], buf.data(), static_cast<size_t>(n));
        }
  }
}

void GigeRelay::on_client_gvcp(const uint8_t* data, size_t n, uint32_t ip, uint16_t port) {
  if (n < kGvcpHeader) return;
  const uint16_t command = be16(data + 2);
  if (command == kPacketResendCmd) {
    serve_resend(data, n);
    return;
  }
  std::vector<uint8_t> p(data, data + n);
  uint64_t rewrites = 0;
  const auto rewrite = [&](uint32_t address, uint8_t* value) {
    if (address == kStreamAddressRegister) {
      uint32_t dest = 0;
      std::memcpy(&dest, value, 4);  // the IPv4 address, network order
      dest_ip_ = dest;
      std::memcpy(value, &listen_ip_, 4);
      ++rewrites;
    } else if (address == kStreamPortRegister) {
      const uint32_t v = be32(value);
      dest_port_ = static_cast<uint16_t>(v & 0xffff);
      put_be32(value, (v & 0xffff0000u) | stream_port_);
      ++rewrites;
    }
  };
  if (command == kWriteRegisterCmd) {
    for (size_t off = kGvcpHeader; off + 8 <= n; off += 8) rewrite(be32(&p[off]), &p[off + 4]);
  } else if (command == kWriteMemoryCmd && n >= kGvcpHeader + 4) {
    const uint32_t base = be32(&p[kGvcpHeader]);
    for (uint32_t reg : {kStreamPortRegister, kStreamAddressRegister})
      if (reg >= base && reg + 4 <= base + (n - kGvcpHeader - 4)) rewrite(reg, &p[kGvcpHeader + 4 + (reg - base)]);
  }
  const uint64_t key = uint64_t(ip) << 16 | port;
  auto it = upstream_.find(key);
  if (it == upstream_.end()) {
    Upstream up;
    up.fd = udp_socket(listen_ip_, 0);
    up.client_ip = ip;
    up.client_port = port;
    it = upstream_.emplace(key, up).first;
  }
  if (command == kReadRegisterCmd && options_.resend) {
    std::vector<size_t> at;
    for (size_t off = kGvcpHeader, k = 0; off + 4 <= n; off += 4, ++k)
      if (be32(&p[off]) == kGvcpCapabilityRegister) at.push_back(k);
    if (!at.empty()) it->second.capability_reads[be16(&p[6])] = at;
  }
  send_udp(it->second.fd, p.data(), p.size(), parse_ip(options_.device_address), kGvcpPort);
  std::lock_guard lock(mutex_);
  ++stats_.gvcp_requests;
  stats_.destination_rewrites += rewrites;
}

void GigeRelay::on_device_gvcp(Upstream& up, const uint8_t* data, size_t n) {
  if (n >= kGvcpHeader && be16(data + 2) == kReadRegisterAck) {
    const auto it = up.capability_reads.find(be16(data + 6));
    if (it != up.capability_reads.end()) {
      std::vector<uint8_t> p(data, data + n);
      for (size_t k : it->second)
        if (kGvcpHeader + 4 * k + 4 <= n) {
          uint8_t* v = &p[kGvcpHeader + 4 * k];
          put_be32(v, be32(v) | kCapabilityPacketResend);
        }
      up.capability_reads.erase(it);
      send_udp(listen_fd_, p.data(), p.size(), up.client_ip, up.client_port);
      std::lock_guard lock(mutex_);
      ++stats_.capability_rewrites;
      return;
    }
  }
  send_udp(listen_fd_, data, n, up.client_ip, up.client_port);
}

void GigeRelay::send_to_client(const uint8_t* data, size_t n) {
  const uint32_t ip = dest_ip_;
  const uint16_t port = dest_port_;
  if (ip == 0 || port == 0) return;
  send_udp(stream_fd_, data, n, ip, port);
  ++stats_.forwarded;
}

void GigeRelay::flush_held() {
  while (!held_.empty()) {
    send_to_client(held_.front().bytes.data(), held_.front().bytes.size());
    held_.pop_front();
  }
}

void GigeRelay::send_lossy(const uint8_t* data, size_t n) {
  std::uniform_real_distribution<double> u(0.0, 1.0);
  if (u(rng_) < options_.loss) {
    ++stats_.dropped;
    return;
  }
  if (options_.reorder > 0 && u(rng_) < options_.reorder) {
    held_.push_back({std::vector<uint8_t>(data, data + n), options_.reorder_depth});
    ++stats_.reordered;
    return;
  }
  send_to_client(data, n);
  // Packets held back go out once `reorder_depth` later ones have passed them.
  for (auto& h : held_) --h.countdown;
  while (!held_.empty() && held_.front().countdown <= 0) {
    send_to_client(held_.front().bytes.data(), held_.front().bytes.size());
    held_.pop_front();
  }
}

// GVSP header (standard ids): status (2), block id (2), content type (8 bits) and packet id
// (24 bits). Extended-id packets (bit 7 of the content byte) are not kept: the device here
// never sends them.
void GigeRelay::remember(const uint8_t* data, size_t n) {
  if (n < 8 || (data[4] & 0x80) != 0) return;
  const uint16_t frame_id = be16(data + 2);
  const uint32_t packet_id = be32(data + 4) & 0x00ffffffu;
  if (memory_.empty() || memory_.back().frame_id != frame_id) {
    if (!memory_.empty())
      for (const auto& packet : memory_.back().packets) stats_.upstream_lost += packet.empty() ? 1 : 0;
    memory_.push_back({frame_id, {}});
    if (memory_.size() > kFramesKept) memory_.pop_front();
  }
  auto& packets = memory_.back().packets;
  if (packet_id >= packets.size()) packets.resize(packet_id + 1);
  packets[packet_id].assign(data, data + n);
}

void GigeRelay::on_stream(const uint8_t* data, size_t n) {
  std::lock_guard lock(mutex_);
  ++stats_.stream_packets;
  if (options_.resend) remember(data, n);
  if (stalled_) {
    ++stats_.stalled;
    return;
  }
  send_lossy(data, n);
}

// PACKETRESEND_CMD, standard ids: block id (32 bits, low 16 used), first and last packet id.
void GigeRelay::serve_resend(const uint8_t* data, size_t n) {
  std::lock_guard lock(mutex_);
  ++stats_.resend_requests;
  if (n < kGvcpHeader + 12) return;
  const auto frame_id = static_cast<uint16_t>(be32(data + kGvcpHeader));
  const uint32_t first = be32(data + kGvcpHeader + 4) & 0x00ffffffu, last = be32(data + kGvcpHeader + 8) & 0x00ffffffu;
  if (last < first) return;
  stats_.resend_packets_asked += last - first + 1;
  if (!options_.resend || stalled_ || (data[1] & 0x10) != 0) {  // 0x10: extended ids
    stats_.resend_unavailable += last - first + 1;
    return;
  }
  const FrameMemory* frame = nullptr;
  for (const auto& f : memory_)
    if (f.frame_id == frame_id) frame = &f;
  for (uint32_t id = first; id <= last; ++id) {
    if (!frame || id >= frame->packets.size() || frame->packets[id].empty()) {
      ++stats_.resend_unavailable;
      continue;
    }
    ++stats_.resent;
    send_lossy(frame->packets[id].data(), frame->packets[id].size());
  }
}

}  // namespace sta::test
