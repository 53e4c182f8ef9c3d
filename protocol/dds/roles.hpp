// Command roles under DDS Security (docs/protocol.md, "Security"). DDS access control works
// per topic and partition, not per sample, so each commanding role writes sta_Command in its
// own partition, and only that role's signed permissions allow writing there: the partition a
// command arrives in is the role of the identity that sent it. The server reads each role
// partition with its own reader and refuses a kind the role may not send. The observer role
// has no partition: its permissions allow writing nothing.
#pragma once

#include <optional>
#include <string>
#include <string_view>

namespace sta::dds {

enum class Role {
  development,  // the default partition: only read by a server without DDS Security
  operator_,    // every kind
  sequencer,    // the kinds the server's configuration allows it (dds.sequencer_kinds)
  observer,     // reads only: writes no Command
};

// "operator", "sequencer", "observer" ("development" for the default partition).
std::string_view role_name(Role r);
std::optional<Role> parse_role(std::string_view name);
// The partition a role writes its commands in: "sta.operator", "sta.sequencer"; "" for
// development (the default partition). Observer has none (throws std::logic_error).
std::string command_partition(Role r);

}  // namespace sta::dds
