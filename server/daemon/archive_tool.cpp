// `sta archive verify DIR [--json]`: proves a capture archive whole (server/daemon/archive_verify.hpp).
// Exit status: 0 every capture whole and indexed, 1 a problem found (each printed, naming the
// capture, file or line), 2 a usage error or a folder that cannot be read.
#include "server/daemon/archive_verify.hpp"
#include "server/tools.hpp"

#include <CLI/CLI.hpp>
#include <fmt/core.h>
#include <nlohmann/json.hpp>

namespace sta {

int archive_tool_main(int argc, char** argv) {
  CLI::App app{"The capture archive: sta archive verify DIR proves every capture whole and indexed"};
  app.require_subcommand(1);
  auto* verify = app.add_subcommand("verify", "check every capture, the index and commands.jsonl (read only)");
  std::string dir;
  bool as_json = false;
  verify->add_option("DIR", dir, "the archive folder (archive_dir of the server configuration)")->required();
  verify->add_flag("--json", as_json, "print the report as one JSON object");
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e) == 0 ? 0 : 2;  // --help is 0; every usage error is 2
  }

  daemon::ArchiveVerifyReport r;
  try {
    r = daemon::verify_archive(dir);
  } catch (const std::exception& e) {
    fmt::print(stderr, "sta archive verify: {}\n", e.what());
    return 2;
  }
  if (as_json) {
    fmt::print("{}\n", nlohmann::json{{"archive", dir},
                                      {"whole", r.whole()},
                                      {"captures", r.captures},
                                      {"files", r.files},
                                      {"bytes", r.bytes},
                                      {"index_lines", r.index_lines},
                                      {"command_lines", r.command_lines},
                                      {"problems", r.problems},
                                      {"notes", r.notes}}
                           .dump());
  } else {
    for (const auto& p : r.problems) fmt::print("PROBLEM {}\n", p);
    for (const auto& n : r.notes) fmt::print("note    {}\n", n);
    fmt::print("{}: {} captures, {} files ({} bytes) checked against their manifests, {} index lines, {} command records: {}\n",
               dir, r.captures, r.files, r.bytes, r.index_lines, r.command_lines,
               r.whole() ? "whole" : fmt::format("{} problem(s)", r.problems.size()));
  }
  return r.whole() ? 0 : 1;
}

}  // namespace sta
