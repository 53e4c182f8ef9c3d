// The one main of the project: dispatches to a tool by the name it was called with
// (sta-localize -> localize) or by its first argument (sta localize).
#include "server/tool_registry.hpp"

#include <cstdio>
#include <cstring>
#include <string>
#include <string_view>

int main(int argc, char** argv) {
  std::string_view self = argv[0];
  if (const auto slash = self.rfind('/'); slash != std::string_view::npos) self.remove_prefix(slash + 1);

  auto find = [](std::string_view name) -> const sta::ToolEntry* {
    for (const auto& t : sta::tools())
      if (t.name == name) return &t;
    return nullptr;
  };
  auto usage = [](FILE* out) {
    std::fprintf(out, "usage: sta TOOL [ARGS...]   (or call a tool as sta-TOOL)\n\ntools:\n");
    for (const auto& t : sta::tools())
      std::fprintf(out, "  %-12.*s %.*s\n", static_cast<int>(t.name.size()), t.name.data(),
                   static_cast<int>(t.summary.size()), t.summary.data());
  };

  if (self.starts_with("sta-")) {
    if (const auto* t = find(self.substr(4))) return t->main(argc, argv);
    std::fprintf(stderr, "sta: unknown tool name '%.*s'\n", static_cast<int>(self.size()), self.data());
    return 2;
  }
  if (argc < 2 || std::strcmp(argv[1], "--help") == 0 || std::strcmp(argv[1], "-h") == 0) {
    usage(argc < 2 ? stderr : stdout);
    return argc < 2 ? 2 : 0;
  }
  if (const auto* t = find(argv[1])) {
    std::string name = "sta-" + std::string(argv[1]);
    argv[1] = name.data();
    return t->main(argc - 1, argv + 1);
  }
  std::fprintf(stderr, "sta: unknown tool '%s' (try sta --help)\n", argv[1]);
  return 2;
}
