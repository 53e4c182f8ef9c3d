// `sta-bench SUBCOMMAND [ARGS]`: the project's benchmark front door. `preprocess` is
// implemented here; any other NAME runs the registered tool "bench-NAME" (bench-camera,
// bench-can, bench-render, ...), so every benchmark is reachable from one place.
#include "server/bench/preprocess_bench.hpp"
#include "server/tool_registry.hpp"
#include "server/tools.hpp"

#include <cstdio>
#include <cstring>
#include <string>
#include <string_view>

namespace sta {

namespace {
void print_usage(FILE* out) {
  std::fprintf(out,
               "usage: sta-bench SUBCOMMAND [ARGS...]   (SUBCOMMAND --help for its options)\n\n"
               "subcommands:\n  %-12s %s\n",
               "preprocess", "flat-field + HDR merge + tonemap + undistort of a 4-frame 2448x2048 bracket vs OpenCV");
  for (const auto& t : tools()) {
    if (!t.name.starts_with("bench-")) continue;
    const std::string_view sub = t.name.substr(6);
    std::fprintf(out, "  %-12.*s %.*s\n", static_cast<int>(sub.size()), sub.data(), static_cast<int>(t.summary.size()),
                 t.summary.data());
  }
}
}  // namespace

int bench_tool_main(int argc, char** argv) {
  if (argc < 2 || std::strcmp(argv[1], "--help") == 0 || std::strcmp(argv[1], "-h") == 0) {
    print_usage(argc < 2 ? stderr : stdout);
    return argc < 2 ? 2 : 0;
  }
  const std::string_view sub = argv[1];
  if (sub == "preprocess") return preprocess_bench_main(argc - 1, argv + 1);
  const std::string wanted = "bench-" + std::string(sub);
  for (const auto& t : tools()) {
    if (t.name != wanted) continue;
    std::string self = "sta-" + wanted;  // the tool sees the name it would have as a symlink
    argv[1] = self.data();
    return t.main(argc - 1, argv + 1);
  }
  std::fprintf(stderr, "sta-bench: unknown benchmark '%s' (no tool named '%s'; try sta-bench --help)\n", argv[1],
               wanted.c_str());
  return 2;
}

}  // namespace sta
