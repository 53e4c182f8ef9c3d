#include "server/daemon/archive_verify.hpp"

#include "protocol/capture/capture_format.hpp"
#include "server/daemon/archive.hpp"

#include <fmt/core.h>
#include <nlohmann/json.hpp>

#include <fstream>
#include <iterator>
#include <map>
#include <set>

namespace sta::daemon {

namespace fs = std::filesystem;
using json = nlohmann::json;

namespace {

std::vector<std::string> read_lines(const fs::path& file) {
  std::vector<std::string> lines;
  std::ifstream in(file);
  for (std::string line; std::getline(in, line);) lines.push_back(line);
  return lines;
}

// The text of every line a server moved to a quarantine file (kept verbatim under "text").
std::set<std::string> quarantined_texts(const fs::path& file) {
  std::set<std::string> out;
  for (const auto& line : read_lines(file)) {
    const json j = json::parse(line, nullptr, false);
    if (j.is_object() && j.contains("text") && j["text"].is_string()) out.insert(j["text"].get<std::string>());
  }
  return out;
}

void verify_capture(const fs::path& dir, const json& index_line, ArchiveVerifyReport& r) {
  const std::string name = dir.filename().string();
  const auto problem = [&](const std::string& what) { r.problems.push_back(name + ": " + what); };
  Capture cap;
  try {
    cap = read_capture(dir);
  } catch (const std::exception& e) {
    problem(std::string("not a readable capture: ") + e.what());
    return;
  }
  if (index_line.is_object()) {
    if (index_line.contains("target") && index_line["target"] != cap.manifest.target)
      problem(fmt::format("index.jsonl says target {}, capture.json says {}", index_line["target"].dump(), cap.manifest.target));
    if (index_line.contains("command_id") && index_line["command_id"] != cap.manifest.extra.value("command_id", ""))
      problem(fmt::format("index.jsonl says command_id {}, capture.json says \"{}\"", index_line["command_id"].dump(),
                          cap.manifest.extra.value("command_id", "")));
  }
  if (!cap.manifest.extra.contains("files") || !cap.manifest.extra["files"].is_object()) {
    problem("capture.json states no files (sizes and CRC-32): it cannot be proved whole");
    return;
  }
  const json& files = cap.manifest.extra["files"];
  std::set<std::string> needed;
  for (const auto& v : cap.manifest.views)
    for (const auto& f : v.frames) needed.insert(f.file);
  if (cap.manifest.camera_file) needed.insert(*cap.manifest.camera_file);
  if (cap.manifest.flat_field_file) needed.insert(*cap.manifest.flat_field_file);
  for (const auto& n : needed)
    if (!files.contains(n)) problem(n + ": named by the manifest but missing from its files (no size or CRC-32 to check)");
  for (const auto& [file, stated] : files.items()) {
    if (file.empty() || file.find('/') != std::string::npos || file[0] == '.') {
      problem("files: '" + file + "' is not a file name inside the capture folder");
      continue;
    }
    std::ifstream in(dir / file, std::ios::binary);
    if (!in) {
      problem(file + ": missing");
      continue;
    }
    const std::vector<uint8_t> bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    const json actual = file_record(bytes);
    ++r.files;
    r.bytes += bytes.size();
    if (!stated.is_object() || stated.value("bytes", json()) != actual["bytes"])
      problem(fmt::format("{}: {} bytes, the manifest states {}", file, bytes.size(),
                          stated.is_object() ? stated.value("bytes", json()).dump() : stated.dump()));
    else if (stated.value("crc32", "") != actual["crc32"])
      problem(fmt::format("{}: CRC-32 {}, the manifest states {}", file, actual["crc32"].get<std::string>(),
                          stated.value("crc32", json()).dump()));
  }
  if (fs::exists(dir / "result.json")) {
    try {
      std::ifstream in(dir / "result.json");
      (void)parse_result(json::parse(in), (dir / "result.json").string());
    } catch (const std::exception& e) {
      problem(std::string("result.json: ") + e.what());
    }
  }
}

// commands.jsonl: whole lines (or lines the server quarantined), one result per command, and every capture a succeeded command archived present.
void verify_commands(const fs::path& archive, const std::set<std::string>& folders, ArchiveVerifyReport& r) {
  const fs::path file = archive / "commands.jsonl";
  if (!fs::exists(file)) return;
  const auto quarantined = quarantined_texts(archive / "commands.quarantine.jsonl");
  std::map<std::string, bool> accepted;  // by id: the ack's verdict
  std::set<std::string> answered;
  size_t number = 0;
  for (const auto& line : read_lines(file)) {
    ++number;
    if (line.empty()) continue;
    ++r.command_lines;
    const std::string where = fmt::format("commands.jsonl line {}", number);
    const json j = json::parse(line, nullptr, false);
    const bool whole = j.is_object() && ((j.contains("ack") && j["ack"].is_object() && j["ack"].contains("command_id")) ||
                                         (j.contains("result") && j["result"].is_object() && j["result"].contains("command_id")));
    if (!whole) {
      if (quarantined.count(line))
        r.notes.push_back(where + ": unreadable, quarantined by the server in commands.quarantine.jsonl");
      else
        r.problems.push_back(where + ": not a whole ack or result record (torn or corrupt), and not quarantined");
      continue;
    }
    if (j.contains("ack")) {
      const std::string id = j["ack"]["command_id"].get<std::string>();
      accepted[id] = j["ack"].value("accepted", false);
      continue;
    }
    const json& res = j["result"];
    const std::string id = res["command_id"].get<std::string>();
    // The server loads such a record as answered (its ack was not persisted: a full disk).
    if (!accepted.count(id)) r.notes.push_back(where + ": result of " + id + " without its ack before it");
    if (!answered.insert(id).second) r.problems.push_back(where + ": " + id + " answered a second time");
    if (res.value("outcome", "") != "succeeded") continue;
    const std::string paths = res.value("archive_path", "");
    for (size_t start = 0; start < paths.size();) {
      const size_t end = std::min(paths.find(';', start), paths.size());
      const std::string name = fs::path(paths.substr(start, end - start)).filename().string();
      if (!name.empty() && !folders.count(name))
        r.problems.push_back(where + ": " + id + " succeeded with capture " + name + ", which is not in the archive");
      start = end + 1;
    }
  }
  int unanswered = 0;
  for (const auto& [id, ok] : accepted) unanswered += ok && !answered.count(id);
  if (unanswered > 0)
    r.notes.push_back(fmt::format("commands.jsonl: {} accepted command(s) without a result (running or queued when the "
                                  "server stopped; a restart answers them \"lost with the server\")",
                                  unanswered));
}

}  // namespace

ArchiveVerifyReport verify_archive(const fs::path& dir) {
  std::error_code ec;
  if (!fs::is_directory(dir, ec)) throw std::runtime_error("'" + dir.string() + "' is not a folder");
  ArchiveVerifyReport r;
  std::set<std::string> folders;
  for (const auto& e : fs::directory_iterator(dir)) {
    if (!e.is_directory()) continue;
    const std::string name = e.path().filename().string();
    if (name.rfind(".tmp-", 0) == 0)
      r.problems.push_back(name + ": temporary folder of an interrupted capture (a starting server removes it)");
    else if (name[0] != '.')
      folders.insert(name);
  }
  // The index: one line per capture folder, each naming one.
  std::map<std::string, json> indexed;
  const fs::path index = dir / "index.jsonl";
  const auto quarantined = quarantined_texts(dir / "index.quarantine.jsonl");
  if (!quarantined.empty())
    r.notes.push_back(fmt::format("index.quarantine.jsonl: {} line(s) a server could not use, kept verbatim", quarantined.size()));
  if (!fs::exists(index) && !folders.empty()) r.problems.push_back("index.jsonl: missing, and the archive holds captures");
  size_t number = 0;
  for (const auto& line : read_lines(index)) {
    ++number;
    if (line.empty()) continue;
    ++r.index_lines;
    const std::string where = fmt::format("index.jsonl line {}", number);
    const json j = json::parse(line, nullptr, false);
    if (!j.is_object() || !j.contains("capture") || !j["capture"].is_string()) {
      r.problems.push_back(where + ": not an index record (expected {\"capture\": NAME, ...})");
      continue;
    }
    const std::string name = j["capture"].get<std::string>();
    if (!folders.count(name))
      r.problems.push_back(where + ": capture " + name + " has no folder");
    else if (indexed.count(name))
      r.problems.push_back(where + ": capture " + name + " indexed a second time");
    else
      indexed[name] = j;
  }
  for (const auto& name : folders) {
    const auto it = indexed.find(name);
    if (it == indexed.end()) r.problems.push_back(name + ": capture folder not in index.jsonl");
    verify_capture(dir / name, it == indexed.end() ? json() : it->second, r);
    ++r.captures;
  }
  verify_commands(dir, folders, r);
  return r;
}

}  // namespace sta::daemon
