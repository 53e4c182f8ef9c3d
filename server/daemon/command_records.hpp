// What the daemon remembers of the commands it answered, so that a command id seen before is
// answered from its record (duplicate: true) and never executed again. A bounded window:
// the newest `window` records are kept, older finished ones are forgotten (the server runs
// for months; a console retries an id within seconds). A command still in flight (accepted,
// no result yet) is never forgotten, so that a repeated id can never run it twice.
#pragma once

#include "protocol/dds/messages.hpp"

#include <cstddef>
#include <deque>
#include <map>
#include <optional>
#include <string>

namespace sta::daemon {

struct CommandRecord {
  dds::CommandAck ack;
  std::optional<dds::CommandResult> result;
  // Rejected, or accepted and answered: nothing more will be written to it.
  [[nodiscard]] bool finished() const { return !ack.accepted || result.has_value(); }
};

// Not thread safe: the daemon holds its mutex around every call.
class CommandRecords {
 public:
  explicit CommandRecords(size_t window);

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

  size_t window_;
  std::map<std::string, CommandRecord> records_;
  std::deque<std::string> order_;  // ids, oldest first
};

}  // namespace sta::daemon
