#include "tests/fuzz/targets.hpp"

#include <cstring>
#include <stdexcept>
#include <string>

namespace sta::fuzz {

void expect_clear_message(const char* what, std::string_view must_contain) {
  const std::string_view msg(what == nullptr ? "" : what);
  // "name: " and at least a word of what is wrong.
  if (msg.size() < must_contain.size() + 4) throw std::logic_error("rejection without a message: '" + std::string(msg) + "'");
  if (!must_contain.empty() && msg.find(must_contain) == std::string_view::npos)
    throw std::logic_error("rejection that does not name '" + std::string(must_contain) + "': " + std::string(msg));
}

}  // namespace sta::fuzz
