#include "server/console/client.hpp"

#include <fmt/core.h>
#include <unistd.h>

#include <algorithm>

namespace sta::console {

using namespace std::chrono_literals;

// --key value pairs: a value that parses as JSON (number, bool, list, object) is taken as such,
// anything else as a string.
nlohmann::json params_from_extras(const std::vector<std::string>& extras, std::string& error) {
  nlohmann::json p = nlohmann::json::object();
  for (size_t i = 0; i < extras.size(); ++i) {
    const auto& a = extras[i];
    if (a.rfind("--", 0) != 0 || a.size() < 3) {
      error = "unexpected argument '" + a + "' (parameters are --key value)";
      return p;
    }
    std::string key = a.substr(2), value;
    if (const auto eq = key.find('='); eq != std::string::npos) {
      value = key.substr(eq + 1);
      key = key.substr(0, eq);
      if (key.empty()) {
        error = "argument '" + a + "' names no parameter (parameters are --key value)";
        return p;
      }
    } else if (i + 1 < extras.size()) {
      value = extras[++i];
    } else {
      error = "parameter --" + key + " needs a value";
      return p;
    }
    for (auto& ch : key)
      if (ch == '-') ch = '_';
    nlohmann::json v = nlohmann::json::parse(value, nullptr, false);
    p[key] = v.is_discarded() ? nlohmann::json(value) : v;
  }
  return p;
}

std::optional<uint32_t> parse_domain_id(const std::string& text) {
  if (text.empty() || text.size() > 3) return std::nullopt;
  for (const char ch : text)
    if (ch < '0' || ch > '9') return std::nullopt;
  const int d = std::stoi(text);
  return d <= 232 ? std::optional<uint32_t>(static_cast<uint32_t>(d)) : std::nullopt;
}

nlohmann::json status_json(const dds::Status& s) {
  return {{"server_id", s.server_id},
          {"state", dds::to_string(s.state)},
          {"active_command", s.active_command},
          {"active_kind", s.active_kind},
          {"queued_commands", s.queued_commands},
          {"camera_health", s.camera_health},
          {"arm_health", s.arm_health},
          {"archive_health", s.archive_health},
          {"arm_state", dds::to_string(s.arm_state)},
          {"config_digest", s.config_digest},
          {"archive_dir", s.archive_dir},
          {"uptime_s", s.uptime_s},
          {"heartbeat_s", s.heartbeat_s},
          {"heartbeat_seq", s.heartbeat_seq},
          {"commands_executed", s.commands_executed},
          {"periodic", s.periodic},
          {"stamp_ns", s.stamp_ns},
          {"dds_security", s.dds_security}};
}

int Outcome::exit_code() const {
  if (interrupted) return kInterrupted;
  if (lost && !(ack && (!ack->accepted || result))) return kLost;
  if (expired || timed_out || !ack) return kTimeout;
  if (!ack->accepted) return kRejected;
  if (!result) return kSucceeded;  // only the ack was asked for
  if (result->outcome == dds::Outcome::succeeded) return kSucceeded;
  if (result->outcome == dds::Outcome::aborted) return kAborted;
  return kFailed;
}

nlohmann::json Outcome::to_json() const {
  nlohmann::json j = {{"command_id", command_id}, {"elapsed_s", elapsed_s}, {"timed_out", timed_out}};
  if (interrupted) j["interrupted"] = true;
  if (lost) j["lost"] = *lost;
  if (expired) j["expired"] = *expired;
  if (ack)
    j["ack"] = {{"accepted", ack->accepted}, {"reason", ack->reason}, {"queue_position", ack->queue_position},
                {"duplicate", ack->duplicate}};
  if (result) {
    j["outcome"] = dds::to_string(result->outcome);
    j["error"] = result->error;
    j["kind"] = result->kind;
    j["result"] = nlohmann::json::parse(result->result_json, nullptr, false);
    j["archive_path"] = result->archive_path;
    j["duplicate"] = result->duplicate;
    j["server_s"] = static_cast<double>(result->finished_ns - result->started_ns) / 1e9;
  } else if (ack && !ack->accepted) {
    j["outcome"] = "rejected";
    j["error"] = ack->reason;
  } else if (lost) {
    j["outcome"] = "lost";
    j["error"] = *lost;
  } else if (expired) {
    j["outcome"] = "expired";
    j["error"] = *expired;
  }
  return j;
}

namespace {
std::string host() {
  char buf[256] = {0};
  gethostname(buf, sizeof buf - 1);
  return buf;
}
}  // namespace

Client::Client(uint32_t domain, const std::string& dds_config, std::string server_id, std::optional<dds::Role> role)
    : participant_(domain, dds_config),
      console_id_(fmt::format("console-{}-{}", host(), ::getpid())),
      epoch_ns_(dds::now_ns()),
      role_(role),
      acks_(participant_),
      results_(participant_),
      status_(participant_),
      answers_(participant_),
      server_id_(std::move(server_id)) {
  if (!role_ && !participant_.secure()) role_ = dds::Role::development;
  if (role_ && *role_ != dds::Role::observer)
    commands_.emplace(participant_, dds::TopicTraits<dds::Command>::writer_qos().partition(dds::command_partition(*role_)));
  answers_.attach(acks_.condition(), 1);
  answers_.attach(results_.condition(), 2);
  answers_.attach(status_.condition(), 3);  // a heartbeat wakes await() to note it
}

void Client::heard(const dds::Status& s) {
  servers_heard_.insert(s.server_id);
  if (!server_id_.empty() && s.server_id != server_id_) return;
  last_status_ = s;
  last_heartbeat_ = std::chrono::steady_clock::now();  // any Status shows the server alive
  if (s.heartbeat_s > 0)
    heartbeat_period_ = std::chrono::duration_cast<std::chrono::nanoseconds>(std::chrono::duration<double>(s.heartbeat_s));
}

std::optional<std::chrono::nanoseconds> Client::lost_after() const {
  if (!heartbeat_period_) return std::nullopt;
  return std::max<std::chrono::nanoseconds>(*heartbeat_period_ * kLostHeartbeats, 2s);
}

std::optional<std::string> Client::cannot_command() const {
  if (commands_) return std::nullopt;
  if (role_ == dds::Role::observer) return "the observer role sends no commands";
  return "DDS Security is on: name the role this console's identity holds (--role operator|sequencer, or STA_DDS_ROLE)";
}

std::string Client::next_command_id() { return fmt::format("{}:{}:{}", console_id_, epoch_ns_, ++counter_); }

bool Client::wait_for_server(std::chrono::milliseconds timeout) {
  const auto deadline = std::chrono::steady_clock::now() + timeout;
  if (commands_ && !commands_->wait_for_readers(1, timeout)) return false;
  // Wait for the server's Status (transient-local: it comes as soon as the Status reader
  // matches, which it does on its own, after the Command reader): it states the heartbeat
  // period, without which a server that dies before one arrives is never noticed as lost.
  // Several servers may share the domain, and the Command reader that matched first may be
  // another's: a command written before the addressed server's reader matches is lost to it
  // (volatile). So with a named server, also wait for a Command reader per server heard.
  while (!last_status_) {
    const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(deadline - std::chrono::steady_clock::now());
    if (left <= 0ms) return false;
    for (auto& s : status_.wait_take(std::min<std::chrono::milliseconds>(left, 50ms))) heard(s);
  }
  if (!commands_) return true;  // a reading console: the Status is all it waits for
  if (!server_id_.empty()) {
    const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(deadline - std::chrono::steady_clock::now());
    if (!commands_->wait_for_readers(static_cast<uint32_t>(servers_heard_.size()), std::max(left, 0ms))) return false;
  }
  // The server's answer writers must match our readers too, or the first answer is lost.
  return dds::wait_for_publication_match(commands_->handle(), 1, timeout);
}

std::string Client::send(const std::string& kind, const nlohmann::json& params, const std::string& command_id) {
  dds::Command c;
  c.command_id = command_id.empty() ? next_command_id() : command_id;
  c.console_id = console_id_;
  c.kind = kind;
  c.params_json = params.dump(-1, ' ', false, kReplaceInvalidUtf8);
  c.sent_ns = dds::now_ns();
  c.server_id = server_id_;
  if (const auto why = cannot_command()) throw std::runtime_error("sta-console: " + *why);
  // A new send: earlier answers to the id are not its.
  track(c.command_id) = Tracked{c.sent_ns, std::chrono::steady_clock::now(), {}, {}};
  commands_->write(c);
  return c.command_id;
}

Client::Tracked& Client::track(const std::string& command_id) {
  auto [it, inserted] = tracked_.try_emplace(command_id);
  if (inserted) {
    tracked_order_.push_back(command_id);
    while (tracked_.size() > kTrackedCommands) {
      tracked_.erase(tracked_order_.front());
      tracked_order_.pop_front();
    }
  }
  return tracked_.at(command_id);
}

void Client::drain() {
  // Only answers to the commands tracked are kept (every console hears every answer on the
  // domain); the first that answers this send counts. The server echoes the send's sent_ns, so
  // an earlier execution's answers under a re-sent id are told apart without comparing this
  // host's clock with the server's. A duplicate is the record's answer to this send.
  auto answers_this_send = [](const Tracked& t, bool duplicate, int64_t command_sent_ns) {
    return t.sent_ns == 0 || duplicate || command_sent_ns == t.sent_ns;
  };
  const int64_t now = dds::now_ns();
  for (auto& a : acks_.take(256))
    if (const auto it = tracked_.find(a.command_id);
        it != tracked_.end() && !it->second.ack && answers_this_send(it->second, a.duplicate, a.command_sent_ns))
      it->second.ack = Received<dds::CommandAck>{a, now};
  for (auto& r : results_.take(256))
    if (const auto it = tracked_.find(r.command_id);
        it != tracked_.end() && !it->second.result && answers_this_send(it->second, r.duplicate, r.command_sent_ns))
      it->second.result = Received<dds::CommandResult>{r, now};
  for (auto& s : status_.take(16)) heard(s);
}

Outcome Client::poll(const std::string& command_id, std::chrono::steady_clock::time_point waiting_since, bool wait_result) {
  Outcome o;
  o.command_id = command_id;
  track(command_id);  // a `result ID` of a command this console did not send: its answers are kept from now
  drain();
  const Tracked& t = tracked_.at(command_id);
  if (t.ack) {
    o.ack = t.ack->message;
    o.ack_received_ns = t.ack->received_ns;
  }
  if (t.result) {
    o.result = t.result->message;
    o.result_received_ns = t.result->received_ns;
  }
  if (o.answered(wait_result)) return o;
  const auto now = std::chrono::steady_clock::now();
  // Sent by this console and not acknowledged: it waits in the writer's history, for a server
  // to match again, until its lifespan is over (and a little more: the server's clock decides).
  if (t.sent_ns != 0 && !o.ack) {
    const double age_s = std::chrono::duration<double>(now - t.sent_at).count();
    const double limit_s = static_cast<double>(dds::kCommandLifespan.count()) + 1.0;
    if (age_s > limit_s)
      o.expired = fmt::format("not delivered: no server acknowledged it in the {} s a command may wait to be delivered "
                              "(no heartbeat from {} for {:.1f} s); it will not run",
                              dds::kCommandLifespan.count(), last_status_ ? last_status_->server_id : std::string("a server"),
                              std::chrono::duration<double>(now - std::max(last_heartbeat_, waiting_since)).count());
  } else if (const auto limit = lost_after(); limit && now - std::max(last_heartbeat_, waiting_since) > *limit) {
    o.lost = fmt::format("lost with the server: no heartbeat from {} for {:.1f} s ({} periods of {:.1f} s); "
                         "the command's fate is unknown until it restarts (`sta-console result {}`)",
                         last_status_ ? last_status_->server_id : std::string("the server"),
                         std::chrono::duration<double>(now - std::max(last_heartbeat_, waiting_since)).count(),
                         kLostHeartbeats, std::chrono::duration<double>(*heartbeat_period_).count(), command_id);
  }
  return o;
}

void Client::wait_for_answers(std::chrono::nanoseconds timeout) { answers_.wait(timeout); }

Outcome Client::await(const std::string& command_id, std::chrono::milliseconds timeout, bool wait_result,
                      const std::atomic<bool>* interrupted) {
  const auto t0 = std::chrono::steady_clock::now();
  const auto deadline = t0 + timeout;
  Outcome o;
  for (;;) {
    o = poll(command_id, t0, wait_result);
    const auto now = std::chrono::steady_clock::now();
    if (o.settled(wait_result) || now >= deadline) break;
    if (interrupted && interrupted->load()) {
      o.interrupted = true;
      break;
    }
    // The read conditions stay triggered while samples wait in the cache, and drain() takes
    // them all, so this sleeps until the next answer arrives (bounded for the deadline).
    answers_.wait(std::min<std::chrono::nanoseconds>(deadline - now, 200ms));
  }
  o.timed_out = !o.answered(wait_result) && !o.interrupted && !o.lost && !o.expired;
  o.elapsed_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return o;
}

int64_t Client::sent_ns(const std::string& command_id) const {
  const auto it = tracked_.find(command_id);
  return it == tracked_.end() ? 0 : it->second.sent_ns;
}

std::optional<dds::Status> Client::latest_status(std::chrono::milliseconds timeout) {
  const auto deadline = std::chrono::steady_clock::now() + timeout;
  for (auto& s : status_.take(16)) heard(s);
  while (!last_status_ && std::chrono::steady_clock::now() < deadline)
    for (auto& s : status_.wait_take(50ms)) heard(s);
  return last_status_;
}

}  // namespace sta::console
