// An in-process stand-in for sta-egsed on DDS, for testing the console side: it answers each
// command as the command's `stand_in` parameter says - succeed (default), fail, reject, silent
// (no answer at all) - with the result `outcome` and `result` parameters when given, after
// `delay_ms`; it publishes Status "idle".
#pragma once

#include "protocol/dds/messages.hpp"

#include <nlohmann/json.hpp>

#include <atomic>
#include <chrono>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

namespace sta::test {

inline const std::string kStandInDdsConfig = std::string(STA_SOURCE_DIR) + "/config/dds/loopback.xml";

class StandInServer {
 public:
  explicit StandInServer(uint32_t domain)
      : participant_(domain, kStandInDdsConfig), commands_(participant_), acks_(participant_), results_(participant_),
        status_(participant_) {
    publish_status();
    thread_ = std::thread([this] { loop(); });
  }
  ~StandInServer() {
    stop_ = true;
    thread_.join();
  }
  StandInServer(const StandInServer&) = delete;
  StandInServer& operator=(const StandInServer&) = delete;

  // Kind of every command received, in order.
  std::vector<std::string> received() {
    std::lock_guard lock(mutex_);
    return received_;
  }

 private:
  struct Pending {
    std::chrono::steady_clock::time_point due;
    dds::CommandResult result;
  };

  void publish_status() {
    dds::Status s;
    s.server_id = "stand-in";
    s.state = dds::ServerState::idle;
    s.stamp_ns = dds::now_ns();
    status_.write(s);
  }

  void loop() {
    while (!stop_) {
      for (const auto& c : commands_.wait_take(std::chrono::milliseconds(20))) handle(c);
      const auto now = std::chrono::steady_clock::now();
      for (auto it = pending_.begin(); it != pending_.end();) {
        if (it->due > now) {
          ++it;
          continue;
        }
        it->result.finished_ns = dds::now_ns();
        results_.write(it->result);
        it = pending_.erase(it);
      }
    }
  }

  void handle(const dds::Command& c) {
    {
      std::lock_guard lock(mutex_);
      received_.push_back(c.kind);
    }
    const nlohmann::json p = nlohmann::json::parse(c.params_json);
    const std::string how = p.value("stand_in", "succeed");
    if (how == "silent") return;
    dds::CommandAck a;
    a.command_id = c.command_id;
    a.console_id = c.console_id;
    a.kind = c.kind;
    a.accepted = how != "reject";
    a.reason = a.accepted ? "" : "stand-in rejects " + c.kind;
    a.queue_position = 0;
    a.stamp_ns = dds::now_ns();
    a.command_sent_ns = c.sent_ns;
    acks_.write(a);
    if (!a.accepted) return;
    dds::CommandResult r;
    r.command_id = c.command_id;
    r.console_id = c.console_id;
    r.kind = c.kind;
    const std::string outcome = p.value("outcome", how == "fail" ? "failed" : "succeeded");
    r.outcome = dds::from_string<dds::Outcome>(outcome).value();
    r.error = outcome == "succeeded" ? "" : "stand-in " + outcome;
    r.result_json = p.value("result", nlohmann::json::object()).dump();
    r.started_ns = dds::now_ns();
    r.command_sent_ns = c.sent_ns;
    const auto delay = std::chrono::milliseconds(p.value("delay_ms", 0));
    pending_.push_back({std::chrono::steady_clock::now() + delay, r});
  }

  dds::Participant participant_;
  dds::Reader<dds::Command> commands_;
  dds::Writer<dds::CommandAck> acks_;
  dds::Writer<dds::CommandResult> results_;
  dds::Writer<dds::Status> status_;
  std::vector<Pending> pending_;  // loop thread only
  std::mutex mutex_;
  std::vector<std::string> received_;
  std::atomic<bool> stop_{false};
  std::thread thread_;
};

}  // namespace sta::test
