#include "server/daemon/peers.hpp"

#include <fmt/core.h>

namespace sta::daemon {

ServerPeers::ServerPeers(std::string own_id, int64_t started_ns, Clock::duration live_for)
    : own_id_(std::move(own_id)), started_ns_(started_ns), live_for_(live_for) {}

void ServerPeers::observe(const dds::Status& s, Clock::time_point now) {
  if (s.server_id != own_id_) {
    heard_[s.server_id] = now;
    // Bounded by the servers live now: one gone (or restarted under another id) is forgotten,
    // so a server that runs for months among benches that come and go keeps no trail of them.
    std::erase_if(heard_, [&](const auto& h) { return now - h.second > live_for_; });
    return;
  }
  if (s.stamp_ns <= started_ns_ || conflict_) return;
  conflict_ = fmt::format("another server publishes server_id '{}' on this DDS domain (its archive {}, config digest {}, "
                          "up {:.0f} s): two servers with one id are two clients of one arm",
                          s.server_id, s.archive_dir, s.config_digest, s.uptime_s);
}

std::vector<std::string> ServerPeers::others(Clock::time_point now) const {
  std::vector<std::string> out;
  for (const auto& [id, when] : heard_)
    if (now - when <= live_for_) out.push_back(id);
  return out;
}

std::optional<std::string> find_live_twin(const DaemonConfig& config, std::chrono::nanoseconds window) {
  ServerPeers peers(config.server_id, dds::now_ns(), window);
  dds::Participant participant(config.dds_domain, config.dds_config.string());
  dds::Reader<dds::Status> status(participant, dds::TopicTraits<dds::Status>::qos());
  using Clock = ServerPeers::Clock;
  const auto deadline = Clock::now() + window;
  for (;;) {
    for (const auto& s : status.take()) peers.observe(s, Clock::now());
    if (peers.conflict() || Clock::now() >= deadline) return peers.conflict();
    status.wait(std::chrono::milliseconds(50));
  }
}

}  // namespace sta::daemon
