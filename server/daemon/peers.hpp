// The other servers on this server's DDS domain, as their Status samples show them (read by a
// reader that ignores this server's own participant). Two servers with one server_id are two
// clients of one arm: the second refuses to start, and one that sees another later stops
// commanding the hardware. Commands without a server_id are only for the only server.
#pragma once

#include "protocol/dds/messages.hpp"
#include "server/daemon/config.hpp"

#include <chrono>
#include <map>
#include <optional>
#include <string>
#include <vector>

namespace sta::daemon {

class ServerPeers {
 public:
  using Clock = std::chrono::steady_clock;
  // own_id: this server's server_id; started_ns: its start (wall clock, as Status.stamp_ns);
  // live_for: a server not heard for this long is gone.
  ServerPeers(std::string own_id, int64_t started_ns, Clock::duration live_for);

  // One Status from another participant. A sample with this server's id counts only when it
  // was stamped after this server started: the transient-local Status a server killed a moment
  // ago leaves behind (its lease not yet expired) must not keep its restart from starting.
  void observe(const dds::Status& s, Clock::time_point now);
  // What another live participant publishing this server's id looks like, if one does.
  [[nodiscard]] const std::optional<std::string>& conflict() const { return conflict_; }
  // The other server ids heard within live_for of `now`.
  [[nodiscard]] std::vector<std::string> others(Clock::time_point now) const;
  // Ids remembered: those heard within live_for of the newest sample (bounded by the live ones).
  [[nodiscard]] size_t remembered() const { return heard_.size(); }

 private:
  std::string own_id_;
  int64_t started_ns_;
  Clock::duration live_for_;
  std::map<std::string, Clock::time_point> heard_;
  std::optional<std::string> conflict_;
};

// Listens on the configured domain's Status for `window` (a live server publishes its
// heartbeat every heartbeat_s) before this server opens its hardware or its archive: the
// conflict, when another live participant publishes config's server_id.
std::optional<std::string> find_live_twin(const DaemonConfig& config, std::chrono::nanoseconds window);

}  // namespace sta::daemon
