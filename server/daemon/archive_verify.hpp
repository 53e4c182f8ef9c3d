// `sta archive verify DIR`: proves an archive whole after a crash, a full disk or a copy.
// Every capture folder reads as a capture (read_capture: manifest, frames, camera model), each
// file its manifest's `files` names has the size and CRC-32 stated there, every frame is
// among them, result.json (when present) parses; the index and the folders name the same
// captures, once each, with the same target and command id; no temporary folder of an
// interrupted capture is left; commands.jsonl holds only whole lines (or lines the server
// quarantined), no command is answered twice, and every capture a succeeded command archived is in
// the archive. Read only: it never changes the archive.
#pragma once

#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

namespace sta::daemon {

struct ArchiveVerifyReport {
  int captures = 0;       // folders checked
  int files = 0;          // files checked against their stated size and CRC-32
  uint64_t bytes = 0;     // bytes of those files
  int index_lines = 0;
  int command_lines = 0;
  std::vector<std::string> problems;  // each names the capture, file or line at fault
  std::vector<std::string> notes;     // facts that are not faults (quarantined lines, unanswered commands)
  [[nodiscard]] bool whole() const { return problems.empty(); }
};

// Throws std::runtime_error when `dir` is not a folder that can be read.
ArchiveVerifyReport verify_archive(const std::filesystem::path& dir);

}  // namespace sta::daemon
