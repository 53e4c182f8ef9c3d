#include "protocol/dds/roles.hpp"

#include <stdexcept>

namespace sta::dds {

std::string_view role_name(Role r) {
  switch (r) {
    case Role::development: return "development";
    case Role::operator_: return "operator";
    case Role::sequencer: return "sequencer";
    case Role::observer: return "observer";
  }
  return "?";
}

std::optional<Role> parse_role(std::string_view name) {
  for (const Role r : {Role::operator_, Role::sequencer, Role::observer})
    if (name == role_name(r)) return r;
  return std::nullopt;
}

std::string command_partition(Role r) {
  switch (r) {
    case Role::development: return "";
    case Role::operator_:
    case Role::sequencer: return "sta." + std::string(role_name(r));
    case Role::observer: break;
  }
  throw std::logic_error("the observer role writes no command");
}

}  // namespace sta::dds
