#include "server/daemon/command_records.hpp"

#include "protocol/capture/capture_format.hpp"
#include "server/daemon/archive.hpp"

#include <fmt/core.h>

#include <fstream>
#include <stdexcept>

namespace sta::daemon {

using json = nlohmann::json;

namespace {

json ack_json(const dds::CommandAck& a) {
  return {{"command_id", a.command_id}, {"console_id", a.console_id}, {"kind", a.kind},         {"accepted", a.accepted},
          {"reason", a.reason},         {"queue_position", a.queue_position}, {"stamp_ns", a.stamp_ns}};
}

dds::CommandAck ack_from(const json& j) {
  dds::CommandAck a;
  a.command_id = j.at("command_id").get<std::string>();
  a.console_id = j.at("console_id").get<std::string>();
  a.kind = j.at("kind").get<std::string>();
  a.accepted = j.at("accepted").get<bool>();
  a.reason = j.at("reason").get<std::string>();
  a.queue_position = j.at("queue_position").get<int32_t>();
  a.stamp_ns = j.at("stamp_ns").get<int64_t>();
  return a;
}

json result_json(const dds::CommandResult& r) {
  return {{"command_id", r.command_id},   {"console_id", r.console_id},   {"kind", r.kind},
          {"outcome", dds::to_string(r.outcome)}, {"error", r.error},     {"result_json", r.result_json},
          {"archive_path", r.archive_path}, {"started_ns", r.started_ns}, {"finished_ns", r.finished_ns},
          {"command_sent_ns", r.command_sent_ns}};
}

dds::CommandResult result_from(const json& j) {
  dds::CommandResult r;
  r.command_id = j.at("command_id").get<std::string>();
  r.console_id = j.at("console_id").get<std::string>();
  r.kind = j.at("kind").get<std::string>();
  const auto outcome = dds::from_string<dds::Outcome>(j.at("outcome").get<std::string>());
  if (!outcome) throw std::invalid_argument("outcome: unknown");
  r.outcome = *outcome;
  r.error = j.at("error").get<std::string>();
  r.result_json = j.at("result_json").get<std::string>();
  r.archive_path = j.at("archive_path").get<std::string>();
  r.started_ns = j.at("started_ns").get<int64_t>();
  r.finished_ns = j.at("finished_ns").get<int64_t>();
  r.command_sent_ns = j.value("command_sent_ns", int64_t{0});  // absent in records written before the echo
  return r;
}

// The echoed sent_ns stays beside the ack, where records written before the echo have it.
json ack_line(const dds::CommandAck& a) { return {{"ack", ack_json(a)}, {"command_sent_ns", a.command_sent_ns}}; }

std::string line_text(const json& j) { return j.dump(-1, ' ', false, json::error_handler_t::replace) + "\n"; }

}  // namespace

CommandRecords::CommandRecords(size_t window, std::filesystem::path file, std::function<void(const std::string&)> on_error)
    : window_(window), file_(std::move(file)), on_error_(std::move(on_error)) {
  if (window_ == 0) throw std::invalid_argument("CommandRecords: the window must hold at least one record");
  if (!file_.empty()) load();
}

void CommandRecords::load() {
  std::ifstream in(file_);
  std::string line, quarantine;
  for (size_t number = 1; in && std::getline(in, line); ++number) {
    if (line.empty()) continue;
    ++file_lines_;
    const json j = json::parse(line, nullptr, false);
    try {
      if (j.is_discarded() || !j.is_object()) throw std::invalid_argument("not a JSON object (a torn or corrupt line)");
      if (j.contains("ack")) {
        auto a = ack_from(j["ack"]);
        a.command_sent_ns = j.value("command_sent_ns", int64_t{0});
        auto [it, inserted] = records_.try_emplace(a.command_id);
        it->second.ack = a;
        if (inserted) order_.push_back(a.command_id);
      } else if (j.contains("result")) {
        const auto r = result_from(j["result"]);
        auto [it, inserted] = records_.try_emplace(r.command_id);
        it->second.result = r;
        if (inserted) order_.push_back(r.command_id);
      } else {
        throw std::invalid_argument("neither an ack nor a result");
      }
    } catch (const std::exception& e) {
      loaded_.skipped.push_back(fmt::format("{} line {}: {}", file_.string(), number, e.what()));
      quarantine += line_text({{"file", file_.filename().string()}, {"line", number}, {"reason", e.what()}, {"text", line}});
    }
  }
  try {
    // A line torn by a crash ends the file without its newline: end it, or the next record
    // appended would join it and be lost with it.
    if (std::ifstream tail(file_, std::ios::ate | std::ios::binary); tail && tail.tellg() > 0) {
      tail.seekg(-1, std::ios::end);
      if (tail.get() != '\n') append_file_synced(file_, "\n");
    }
  } catch (const std::exception& e) {
    if (on_error_) on_error_(e.what());
  }
  if (!quarantine.empty()) {
    try {
      append_file_synced(file_.parent_path() / (file_.stem().string() + ".quarantine.jsonl"), quarantine);
    } catch (const std::exception& e) {
      if (on_error_) on_error_(e.what());
    }
  }
  // Accepted but never answered: that run died with it. The answer says so, and the id stays
  // known, so that a console re-sending it gets this answer instead of a second execution.
  for (auto& [id, rec] : records_) {
    if (rec.result && rec.result->command_sent_ns == 0) rec.result->command_sent_ns = rec.ack.command_sent_ns;  // an older file's
    if (rec.finished()) continue;
    dds::CommandResult r;
    r.command_id = id;
    r.console_id = rec.ack.console_id;
    r.kind = rec.ack.kind;
    r.outcome = dds::Outcome::failed;
    r.error = "lost with the server: sta-egsed stopped (crash, kill or power loss) while this command was queued or ran; "
              "it is not run again (send it under a new id to run it)";
    r.started_ns = rec.ack.stamp_ns;
    r.finished_ns = dds::now_ns();
    r.command_sent_ns = rec.ack.command_sent_ns;
    loaded_.lost.push_back(id);
    set_result(r);
  }
  loaded_.records = records_.size();
  forget_oldest();
  // Quarantined lines leave the file (they are kept in the quarantine file), or every restart
  // would quarantine them again and the quarantine file would grow by them each time.
  if (!quarantine.empty()) {
    try {
      rewrite();
    } catch (const std::exception& e) {
      if (on_error_) on_error_(std::string("command records not rewritten without the quarantined lines: ") + e.what());
    }
  }
}

const CommandRecord* CommandRecords::find(const std::string& command_id) const {
  const auto it = records_.find(command_id);
  return it == records_.end() ? nullptr : &it->second;
}

void CommandRecords::add(const dds::CommandAck& ack) {
  persist(ack_line(ack));
  auto [it, inserted] = records_.try_emplace(ack.command_id);
  it->second.ack = ack;
  if (inserted) order_.push_back(ack.command_id);
  forget_oldest();
}

void CommandRecords::set_result(const dds::CommandResult& result) {
  persist({{"result", result_json(result)}});
  auto [it, inserted] = records_.try_emplace(result.command_id);
  it->second.result = result;
  if (inserted) order_.push_back(result.command_id);
  forget_oldest();
}

std::vector<CommandRecord> CommandRecords::newest(size_t n) const {
  std::vector<CommandRecord> out;
  for (auto it = order_.rbegin(); it != order_.rend() && out.size() < n; ++it)
    if (const auto r = records_.find(*it); r != records_.end()) out.push_back(r->second);
  return {out.rbegin(), out.rend()};
}

void CommandRecords::persist(const json& line) {
  if (file_.empty()) return;
  try {
    // A full window is 2 lines a record (ack, result): rewrite once about a window of commands
    // more has been appended. At 2 x window + 64 lines it was rewritten every 32 commands, each
    // time the whole window, fsynced: about 30 rewrites per 1000 commands, now about 1.
    if (file_lines_ + 1 > 4 * window_ + 64) rewrite();
    append_file_synced(file_, line_text(line));
    ++file_lines_;
  } catch (const std::exception& e) {
    if (on_error_) on_error_(std::string("command record not persisted: ") + e.what());
  }
}

void CommandRecords::rewrite() {
  // The records kept, rewritten atomically (a crash leaves the old file or this).
  std::string text;
  for (const auto& id : order_) {
    const auto it = records_.find(id);
    if (it == records_.end()) continue;
    text += line_text(ack_line(it->second.ack));
    if (it->second.result) text += line_text({{"result", result_json(*it->second.result)}});
  }
  write_file_atomic(file_, text);
  file_lines_ = 0;
  for (const char ch : text) file_lines_ += ch == '\n';
}

void CommandRecords::forget_oldest() {
  // In-flight records go to the back and are looked at again later; there are at most
  // queue_depth + 1 of them, so one pass over the order finds every finished one.
  for (size_t passed = 0; records_.size() > window_ && passed < order_.size();) {
    std::string id = std::move(order_.front());
    order_.pop_front();
    const auto it = records_.find(id);
    if (it == records_.end()) continue;
    if (it->second.finished()) {
      records_.erase(it);
    } else {
      order_.push_back(std::move(id));
      ++passed;
    }
  }
}

}  // namespace sta::daemon
