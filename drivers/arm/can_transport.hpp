// Transports for classic CAN frames. SocketCAN is the real bus; a Unix-domain SOCK_SEQPACKET
// socket carries the very same 16-byte `struct can_frame` records, one frame per datagram,
// between the client and the arm simulator (tests, and hosts without AF_CAN like this one).
#pragma once

#include <linux/can.h>

#include <chrono>
#include <memory>
#include <optional>
#include <stdexcept>
#include <string>
#include <utility>

namespace sta::can {

// A transport failure: the message names the interface or socket and the system error.
class TransportError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};
// The peer is alive but not reading: its receive buffer stayed full for the send timeout.
class TransportBusy : public TransportError {
 public:
  using TransportError::TransportError;
};

class CanTransport {
 public:
  virtual ~CanTransport() = default;
  CanTransport() = default;
  CanTransport(const CanTransport&) = delete;
  CanTransport& operator=(const CanTransport&) = delete;

  // Thread-safe: one thread may receive while others send.
  virtual void send(const can_frame& frame) = 0;
  // A frame, or nullopt when none arrived within timeout. Throws TransportError when the
  // peer has gone (closed socket) or on a socket error.
  virtual std::optional<can_frame> receive(std::chrono::milliseconds timeout) = 0;
  // The file descriptor to poll() for readability (the simulator serves several at once).
  [[nodiscard]] virtual int poll_fd() const = 0;
  [[nodiscard]] virtual std::string describe() const = 0;
};

// PF_CAN / SOCK_RAW / CAN_RAW bound to a named interface ("can0"). On a kernel without
// AF_CAN the constructor throws a TransportError saying that AF_CAN is unavailable.
class SocketCanTransport final : public CanTransport {
 public:
  explicit SocketCanTransport(const std::string& interface_name);
  ~SocketCanTransport() override;
  void send(const can_frame& frame) override;
  std::optional<can_frame> receive(std::chrono::milliseconds timeout) override;
  [[nodiscard]] int poll_fd() const override { return fd_; }
  [[nodiscard]] std::string describe() const override { return "socketcan:" + name_; }

 private:
  std::string name_;
  int fd_ = -1;
};

// One end of a SOCK_SEQPACKET connection carrying struct can_frame records.
class SeqPacketTransport final : public CanTransport {
 public:
  // Takes ownership of a connected SOCK_SEQPACKET socket.
  SeqPacketTransport(int fd, std::string description);
  ~SeqPacketTransport() override;

  // Two connected ends (socketpair(AF_UNIX, SOCK_SEQPACKET)).
  static std::pair<std::unique_ptr<SeqPacketTransport>, std::unique_ptr<SeqPacketTransport>> make_pair();
  // Connects to a listening simulator at a Unix socket path.
  static std::unique_ptr<SeqPacketTransport> connect(const std::string& socket_path);

  // How long send() waits for room in a full socket buffer before TransportBusy (the
  // simulator uses 0 so that a stalled listener cannot stall the controller).
  void set_send_timeout(std::chrono::milliseconds t) { send_timeout_ = t; }

  void send(const can_frame& frame) override;
  std::optional<can_frame> receive(std::chrono::milliseconds timeout) override;
  [[nodiscard]] int poll_fd() const override { return fd_; }
  [[nodiscard]] std::string describe() const override { return description_; }

 private:
  int fd_;
  std::string description_;
  std::chrono::milliseconds send_timeout_{200};
};

// A listening Unix SOCK_SEQPACKET socket (the simulator's side of `--socket PATH`).
// Removes a stale socket file first; unlinks the path when destroyed.
class SeqPacketListener {
 public:
  explicit SeqPacketListener(std::string socket_path);
  ~SeqPacketListener();
  SeqPacketListener(const SeqPacketListener&) = delete;
  SeqPacketListener& operator=(const SeqPacketListener&) = delete;

  // A new connection, or nullptr when none is pending (the socket is non-blocking).
  std::unique_ptr<SeqPacketTransport> accept();
  [[nodiscard]] int poll_fd() const { return fd_; }
  [[nodiscard]] const std::string& path() const { return path_; }

 private:
  std::string path_;
  int fd_ = -1;
  int accepted_ = 0;
};

}  // namespace sta::can
