// A lossy GigE Vision relay on loopback, written for the camera fault tests: it stands between
// `sta sim-gige` (the device, 127.0.0.1:3956) and the client (AravisCamera in `sta egsed`),
// which opens the relay's address (127.0.0.2) as if it were the camera.
//
// - GVCP (control, UDP 3956) is proxied both ways, one upstream socket per client endpoint
//   (so the device sees one controller). Register writes of the stream destination
//   (GevSCDA 0x0d18, GevSCPHostPort 0x0d00) are rewritten to the relay's stream socket and
//   the client's own destination is remembered.
// - GVSP (stream) packets from the device are forwarded to the client, each dropped with
//   probability `loss` and held back behind the next `reorder_depth` packets with
//   probability `reorder`, from a socket bound on the relay's address (Aravis's packet
//   filter checks the source address).
// - Packet resend: Aravis's fake camera neither offers nor serves PACKETRESEND_CMD; a real
//   GigE camera serves it from its frame memory. The relay plays that part (resend = true):
//   it sets the resend bit of the device's GVCP capability register (0x0934) as the client
//   reads it, keeps the last frames it saw from the device and re-sends the requested
//   packets, through the same lossy link. With resend = false the device is left as it is (no
//   resend), so a lost packet leaves its frame incomplete.
// - stall(true): the stream stops reaching the client (the control channel keeps answering).
#pragma once

#include <atomic>
#include <cstdint>
#include <deque>
#include <map>
#include <memory>
#include <mutex>
#include <random>
#include <string>
#include <thread>
#include <vector>

namespace sta::test {

struct GigeRelayOptions {
  std::string listen_address = "127.0.0.2";  // what the client opens as the camera
  std::string device_address = "127.0.0.1";  // the device behind the relay
  double loss = 0.0;                          // per stream packet, first sends and resends alike
  double reorder = 0.0;                       // per stream packet
  int reorder_depth = 3;
  bool resend = true;
  uint64_t seed = 1;
};

struct GigeRelayStats {
  uint64_t gvcp_requests = 0;       // client -> device, forwarded
  uint64_t stream_packets = 0;      // device -> relay
  uint64_t forwarded = 0;           // relay -> client, resends included
  uint64_t dropped = 0;             // lost on purpose
  uint64_t reordered = 0;           // held back behind later packets
  uint64_t stalled = 0;             // not forwarded while stalled
  uint64_t resend_requests = 0;     // PACKETRESEND_CMD from the client
  uint64_t resend_packets_asked = 0;
  uint64_t resent = 0;              // packets re-sent from the relay's frame memory (before loss)
  uint64_t resend_unavailable = 0;  // asked for packets no longer (or never) seen
  uint64_t upstream_lost = 0;       // device -> relay packets never seen (socket overflow; resend only)
  uint64_t destination_rewrites = 0;
  uint64_t capability_rewrites = 0;  // resend offered to the client
};

class GigeRelay {
 public:
  explicit GigeRelay(GigeRelayOptions options);
  ~GigeRelay();
  GigeRelay(const GigeRelay&) = delete;
  GigeRelay& operator=(const GigeRelay&) = delete;

  // Binds listen_address:3956 and the stream socket; throws std::runtime_error on failure.
  void start();
  void stop();
  void stall(bool on) { stalled_ = on; }
  void set_loss(double loss);
  [[nodiscard]] GigeRelayStats stats() const;

 private:
  struct Upstream {
    int fd = -1;
    uint32_t client_ip = 0;  // network order
    uint16_t client_port = 0;
    std::map<uint16_t, std::vector<size_t>> capability_reads;  // by GVCP id: value indices
  };
  struct Held {
    std::vector<uint8_t> bytes;
    int countdown = 0;
  };
  struct FrameMemory {
    uint16_t frame_id = 0;
    std::vector<std::vector<uint8_t>> packets;  // by packet id
  };

  void loop();
  void on_client_gvcp(const uint8_t* data, size_t n, uint32_t ip, uint16_t port);
  void on_device_gvcp(Upstream& up, const uint8_t* data, size_t n);
  void on_stream(const uint8_t* data, size_t n);
  void serve_resend(const uint8_t* data, size_t n);
  void send_lossy(const uint8_t* data, size_t n);  // mutex_ held
  void send_to_client(const uint8_t* data, size_t n);
  void flush_held();  // mutex_ held
  void remember(const uint8_t* data, size_t n);

  GigeRelayOptions options_;
  int listen_fd_ = -1, stream_fd_ = -1, wake_[2] = {-1, -1};
  uint32_t listen_ip_ = 0;  // network order
  uint16_t stream_port_ = 0;
  std::map<uint64_t, Upstream> upstream_;  // by client ip << 16 | port
  // The client's stream destination, as it wrote it (network order).
  std::atomic<uint32_t> dest_ip_{0};
  std::atomic<uint16_t> dest_port_{0};
  std::atomic<bool> stalled_{false}, stop_{false};

  mutable std::mutex mutex_;
  std::mt19937_64 rng_;
  std::deque<Held> held_;
  std::deque<FrameMemory> memory_;
  GigeRelayStats stats_;
  std::thread thread_;
};

}  // namespace sta::test
