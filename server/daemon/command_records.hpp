// What the daemon remembers of the commands it answered, so that a command id seen before is
// answered from its record (duplicate: true) and never executed again. A bounded window:
// the newest `window` records are kept, older finished ones are forgotten (the server runs
// for months; a console retries an id within seconds). A command still in flight (accepted,
// no result yet) is never forgotten, so that a repeated id can never run it twice.
//
// Persisted with the archive (`file`, JSON lines): every ack and result is appended and
// fsynced before it goes out, and a restart loads them back, so that "never executed twice"
// survives kill -9. A command that was in flight when the server died is answered
// "lost with the server" (failed; it is not run again). The file is bounded: rewritten with
// the window's records when it holds more than 4 x window + 64 lines (a full
// window is 2 x window: ack and result), and after a load that
// quarantined lines (so that they are quarantined once, not at every restart).
#pragma once

#include "protocol/dds/messages.hpp"

#include <cstddef>
#include <nlohmann/json.hpp>

#include <deque>
#include <filesystem>
#include <functional>
#include <map>
#include <optional>
#include <string>
#include <vector>

namespace sta::daemon {

struct CommandRecord {
  dds::CommandAck ack;
  // ack.command_sent_ns: Command.sent_ns of the write answered (0: unknown). The same write
  // delivered again (a console's Command history after its reader matched again) has the
  // same; a console that re-sends the id writes a new one.
  std::optional<dds::CommandResult> result;
  // Rejected, or accepted and answered: nothing more will be written to it.
  [[nodiscard]] bool finished() const { return !ack.accepted || result.has_value(); }
};

// Not thread safe: the daemon holds its mutex around every call.
class CommandRecords {
 public:
  // on_error hears a record that could not be written (the archive disk full): the record
  // is still kept in memory, the command still answered.
  explicit CommandRecords(size_t window, std::filesystem::path file = {},
                          std::function<void(const std::string&)> on_error = {});

  // What loading an earlier run's records found.
  struct Loaded {
    size_t records = 0;                // ids known again
    std::vector<std::string> lost;     // in flight when that run died: answered as lost
    std::vector<std::string> skipped;  // "LINE: why" of lines that could not be read (kept in the file's quarantine)
  };
  [[nodiscard]] const Loaded& loaded() const { return loaded_; }
  // The newest n records, oldest first: the answer history republished after a restart.
  [[nodiscard]] std::vector<CommandRecord> newest(size_t n) const;

  [[nodiscard]] const CommandRecord* find(const std::string& command_id) const;
  // The ack of a new command (accepted or rejected); forgets the oldest finished records
  // beyond the window.
  void add(const dds::CommandAck& ack);
  // The result of a command added before (a result for an unknown id is recorded too).
  void set_result(const dds::CommandResult& result);

  [[nodiscard]] size_t size() const { return records_.size(); }
  [[nodiscard]] size_t window() const { return window_; }

 private:
  void forget_oldest();
  void load();
  void persist(const nlohmann::json& line);
  void rewrite();  // the file from the records kept (atomic)

  size_t window_;
  std::filesystem::path file_;
  std::function<void(const std::string&)> on_error_;
  size_t file_lines_ = 0;
  Loaded loaded_;
  std::map<std::string, CommandRecord> records_;
  std::deque<std::string> order_;  // ids, oldest first
};

}  // namespace sta::daemon
