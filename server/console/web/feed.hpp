// The web console's view of a DDS domain: every server's Status and Telemetry and the Events,
// Progress, answers and Localizations on the domain, as JSON, written into a bounded journal
// that the browsers' event streams read (and replay from after a reconnect: no sample is lost
// to a browser that drops its connection, as long as it comes back within the journal's span).
#pragma once

#include "protocol/dds/messages.hpp"

#include <nlohmann/json.hpp>

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <deque>
#include <map>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

namespace sta::console::web {

struct JournalEntry {
  uint64_t id = 0;
  std::string type;  // the SSE event name: status, telemetry, event, progress, ack, result, localization, command, server
  std::string data;  // one line of JSON
};

// Sequence-numbered, bounded, thread-safe: producers append, every event stream reads from
// its own position. The oldest entries go past `capacity`.
class Journal {
 public:
  explicit Journal(size_t capacity) : capacity_(capacity) {}
  uint64_t append(const std::string& type, const nlohmann::json& data);
  struct Read {
    std::vector<JournalEntry> entries;
    bool gap = false;  // entries after `after` were dropped already: the reader must resync
  };
  // The entries after `after` (at most max); waits up to `timeout` when there are none yet.
  Read read(uint64_t after, std::chrono::milliseconds timeout, size_t max = 256);
  [[nodiscard]] uint64_t last_id() const;
  void close();  // wakes every reader for good (shutdown)
  [[nodiscard]] bool closed() const { return closed_.load(); }

 private:
  size_t capacity_;
  mutable std::mutex mutex_;
  std::condition_variable cv_;
  std::deque<JournalEntry> entries_;
  uint64_t next_id_ = 1;
  std::atomic<bool> closed_{false};
};

// The JSON forms the web console shows (docs/consoles.md, "The web console"); a Status is
// console::status_json's.
nlohmann::json to_json(const dds::Localization& l);
nlohmann::json to_json(const dds::Event& e);
nlohmann::json to_json(const dds::Progress& p);
nlohmann::json to_json(const dds::CommandAck& a);
nlohmann::json to_json(const dds::CommandResult& r);

// Reads the domain on its own participant (read-only: it writes nothing) and a thread.
class Feed {
 public:
  Feed(uint32_t domain, const std::string& dds_config, Journal& journal);
  ~Feed();
  Feed(const Feed&) = delete;
  Feed& operator=(const Feed&) = delete;

  // Every server whose Status was heard, in id order.
  [[nodiscard]] std::vector<std::string> server_ids() const;
  // The current picture: servers (status, telemetry, alive), recent events, localizations and
  // answers; `last_id` the journal position it includes. The lock is held across `also` so a
  // caller can add to the same consistent picture.
  template <class F>
  nlohmann::json snapshot(F&& also) const {
    std::lock_guard lock(mutex_);
    nlohmann::json j = snapshot_locked();
    also(j);
    j["last_id"] = journal_.last_id();
    return j;
  }
  [[nodiscard]] bool secure() const { return participant_.secure(); }

  static constexpr size_t kEvents = 200, kLocalizations = 64, kAnswers = 128;
  // Telemetry comes at 20 Hz per server; the browsers get at most this many a second.
  static constexpr double kTelemetryHz = 5.0;

 private:
  struct Server {
    nlohmann::json status, telemetry;
    std::chrono::steady_clock::time_point last_status{};
    double heartbeat_s = 0.0;
    bool alive = true;
    // Telemetry rate and flange speed, from successive samples.
    int64_t last_telemetry_stamp_ns = 0;
    std::array<double, 3> last_position{};
    double rate_hz = 0.0, speed_m_s = 0.0;
    std::chrono::steady_clock::time_point last_telemetry_sent{};
  };
  void run();
  void on_telemetry(const dds::Telemetry& t);
  void check_alive();
  [[nodiscard]] nlohmann::json snapshot_locked() const;
  [[nodiscard]] nlohmann::json server_json(const std::string& id, const Server& s) const;
  static void keep(std::deque<nlohmann::json>& list, nlohmann::json j, size_t max);

  Journal& journal_;
  dds::Participant participant_;
  dds::Reader<dds::Status> status_;
  dds::Reader<dds::Telemetry> telemetry_;
  dds::Reader<dds::Event> events_;
  dds::Reader<dds::Progress> progress_;
  dds::Reader<dds::CommandAck> acks_;
  dds::Reader<dds::CommandResult> results_;
  dds::Reader<dds::Localization> localizations_;
  dds::WaitSet waitset_;
  dds::GuardCondition wake_;
  mutable std::mutex mutex_;
  std::map<std::string, Server> servers_;
  std::deque<nlohmann::json> events_kept_, localizations_kept_, answers_kept_;
  std::atomic<bool> stop_{false};
  std::thread thread_;
};

}  // namespace sta::console::web
