// The project ships one executable, `sta`, with one main. Each tool is a subcommand
// (`sta localize DIR`) and is also reachable by the symlink names the ICD and the issues
// use (`sta-localize DIR`), busybox-style.
#pragma once

#include <span>
#include <string_view>

namespace sta {

// A tool gets its own argv: argv[0] is the tool name ("sta-localize").
using ToolMain = int (*)(int argc, char** argv);

struct ToolEntry {
  std::string_view name;     // subcommand, e.g. "localize"; symlink is "sta-" + name
  std::string_view summary;  // one line for `sta --help`
  ToolMain main;
};

std::span<const ToolEntry> tools();

}  // namespace sta
