// The console's side of the protocol: send a command, collect its one ack and its one result.
#pragma once

#include "protocol/dds/messages.hpp"
#include "protocol/dds/roles.hpp"

#include <nlohmann/json.hpp>

#include <atomic>
#include <chrono>
#include <deque>
#include <map>
#include <optional>
#include <set>
#include <string>
#include <vector>

namespace sta::console {

// For every dump of JSON that holds text from the wire or the command line: invalid UTF-8 is
// replaced (U+FFFD) instead of thrown on, so one bad byte never loses a report or a line.
inline constexpr auto kReplaceInvalidUtf8 = nlohmann::json::error_handler_t::replace;

// Exit codes of sta-console (docs/daemon.md): scripts rely on them.
enum ExitCode : int {
  kSucceeded = 0,
  kFailed = 1,       // the command ran and failed, or a sequence step did not meet its expectation
  kUsage = 2,        // bad command line or sequence file
  kRejected = 3,     // the server refused the command (the reason says why)
  kAborted = 4,
  kTimeout = 5,      // no server, or no answer in time
  kDdsError = 6,
  kLost = 7,         // the server's heartbeat stopped while this console waited (the server died)
  kInterrupted = 130,  // SIGINT or SIGTERM while waiting: the command may still run (`result ID`)
};

// A DDS domain id as the console takes it (--domain, STA_DDS_DOMAIN): decimal digits only,
// 0-232 (the ids Cyclone can map to ports). nullopt for anything else ("abc", "64x", "-1").
std::optional<uint32_t> parse_domain_id(const std::string& text);

// A Status as the consoles show it (`sta console status --json`, the web console's servers).
nlohmann::json status_json(const dds::Status& s);

struct Outcome {
  std::string command_id;
  std::optional<dds::CommandAck> ack;
  std::optional<dds::CommandResult> result;
  bool timed_out = false;
  bool interrupted = false;  // the wait was cut short by the caller (a signal)
  // The server's heartbeat stopped while this console waited: it died, or its link did.
  std::optional<std::string> lost;
  // No server acknowledged the command before its lifespan (dds::kCommandLifespan) ran out:
  // it was never delivered, and no server will run it now (why, in words).
  std::optional<std::string> expired;
  double elapsed_s = 0.0;
  int64_t ack_received_ns = 0, result_received_ns = 0;  // wall clock when this console got them
  // The answers asked for are in: the ack, and unless only the ack was asked for (or it was a
  // rejection) the result.
  [[nodiscard]] bool answered(bool wait_result = true) const { return ack && (!ack->accepted || !wait_result || result); }
  // Nothing more will come for it: answered, lost with the server or expired undelivered.
  [[nodiscard]] bool settled(bool wait_result = true) const { return answered(wait_result) || lost || expired; }
  [[nodiscard]] int exit_code() const;
  [[nodiscard]] nlohmann::json to_json() const;
};

// The command parameters of `sta-console send KIND --key value ...` (also --key=value; dashes
// in keys become underscores). Sets `error` and returns what was parsed so far on bad input.
nlohmann::json params_from_extras(const std::vector<std::string>& extras, std::string& error);

class Client {
 public:
  // server_id: the server every command is for (Command.server_id); empty = the only one.
  // role: the role this console's DDS identity holds (docs/protocol.md, "Security"): its
  // commands go out in that role's partition. None: the default partition without DDS
  // Security; under DDS Security no Command writer at all (status and watch only). Observer:
  // no Command writer.
  Client(uint32_t domain, const std::string& dds_config, std::string server_id = "",
         std::optional<dds::Role> role = std::nullopt);

  // Whether this console can send commands at all (why not otherwise, for the usage error).
  [[nodiscard]] std::optional<std::string> cannot_command() const;

  [[nodiscard]] const std::string& console_id() const { return console_id_; }
  std::string next_command_id();

  // Waits until a server's Command reader matches (false on timeout); with a server_id, until
  // the addressed server's Status has arrived and a Command reader per server heard matches.
  bool wait_for_server(std::chrono::milliseconds timeout);
  // Sends (wait_for_server first) and returns the command id.
  std::string send(const std::string& kind, const nlohmann::json& params, const std::string& command_id = "");
  // Waits for the ack, then (when accepted and wait_result) for the result; returns early when
  // *interrupted becomes true, or when the server's heartbeat stops: kLostHeartbeats of the
  // periods its Status states (heartbeat_s) without a Status end the wait for an accepted
  // command as lost instead of waiting out the whole timeout. A command this console sent that
  // no server has acknowledged yet is not lost with a server: it waits in the Command writer's
  // history for a server to match again (a link back, a restart), so the wait goes on until
  // that history lets it go (its lifespan: `expired`) or the timeout.
  Outcome await(const std::string& command_id, std::chrono::milliseconds timeout, bool wait_result = true,
                const std::atomic<bool>* interrupted = nullptr);
  // await()'s one look, without waiting: takes what has arrived and says where command_id
  // stands (settled() or not). waiting_since: when the caller began waiting for it (the
  // heartbeat is judged from then on). For a caller that follows several commands at once (the
  // web console), with wait_for_answers() between looks; await() is this in a loop.
  Outcome poll(const std::string& command_id, std::chrono::steady_clock::time_point waiting_since, bool wait_result = true);
  // Sleeps until an ack, a result or a Status arrives, or the timeout. Safe beside send() in
  // another thread (it touches only the wait set); every other call wants one thread at a time.
  void wait_for_answers(std::chrono::nanoseconds timeout);
  static constexpr int kLostHeartbeats = 5;
  // The commands whose answers this console keeps (sent or awaited), newest; older ones are
  // forgotten, so a console that runs for weeks holds a bounded record.
  static constexpr size_t kTrackedCommands = 1024;

  std::optional<dds::Status> latest_status(std::chrono::milliseconds timeout);
  // Wall clock at which this console sent command_id (0 if it did not).
  [[nodiscard]] int64_t sent_ns(const std::string& command_id) const;
  [[nodiscard]] const dds::Participant& participant() const { return participant_; }

 private:
  void drain();
  // How long without a heartbeat means the server is gone (nullopt: no period known yet).
  [[nodiscard]] std::optional<std::chrono::nanoseconds> lost_after() const;
  void heard(const dds::Status& s);

  dds::Participant participant_;
  std::string console_id_;
  int64_t epoch_ns_;
  uint64_t counter_ = 0;
  std::optional<dds::Role> role_;
  std::optional<dds::Writer<dds::Command>> commands_;  // none for a console that may not command
  dds::Reader<dds::CommandAck> acks_;
  dds::Reader<dds::CommandResult> results_;
  dds::Reader<dds::Status> status_;
  dds::WaitSet answers_;  // wakes await() as soon as an ack or a result arrives
  template <class M>
  struct Received {
    M message;
    int64_t received_ns;
  };
  // A command this console sent or awaits, and its answers as they came. sent_ns: when this
  // console sent it (0: not sent by it, `result ID`); answers that echo another sent_ns (the
  // transient-local history of an earlier execution under the same id) are not its answers.
  // sent_at: the same moment by the steady clock, which the command's age is judged by, so
  // that a step of the wall clock (NTP, a VM resumed) does not expire it.
  struct Tracked {
    int64_t sent_ns = 0;
    std::chrono::steady_clock::time_point sent_at{};
    std::optional<Received<dds::CommandAck>> ack;
    std::optional<Received<dds::CommandResult>> result;
  };
  // Starts tracking (or refreshes) an id; forgets the oldest past kTrackedCommands.
  Tracked& track(const std::string& command_id);
  std::map<std::string, Tracked> tracked_;
  std::deque<std::string> tracked_order_;  // ids, oldest first
  std::optional<dds::Status> last_status_;
  std::string server_id_;
  std::set<std::string> servers_heard_;  // every server_id whose Status reached this console
  // The addressed server's Status: when this console last got one, and the period it states.
  std::chrono::steady_clock::time_point last_heartbeat_{};
  std::optional<std::chrono::nanoseconds> heartbeat_period_;
};

}  // namespace sta::console
