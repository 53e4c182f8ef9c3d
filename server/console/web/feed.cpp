#include "server/console/web/feed.hpp"

#include "server/console/client.hpp"

#include <algorithm>
#include <cmath>

namespace sta::console::web {

using json = nlohmann::json;
using namespace std::chrono_literals;

uint64_t Journal::append(const std::string& type, const json& data) {
  uint64_t id = 0;
  {
    std::lock_guard lock(mutex_);
    id = next_id_++;
    entries_.push_back({id, type, data.dump(-1, ' ', false, kReplaceInvalidUtf8)});
    while (entries_.size() > capacity_) entries_.pop_front();
  }
  cv_.notify_all();
  return id;
}

Journal::Read Journal::read(uint64_t after, std::chrono::milliseconds timeout, size_t max) {
  std::unique_lock lock(mutex_);
  cv_.wait_for(lock, timeout, [&] { return closed_.load() || next_id_ - 1 > after; });
  Read r;
  if (entries_.empty()) return r;
  r.gap = entries_.front().id > after + 1;
  // Ids are consecutive: the first entry after `after` is at a computed index.
  const size_t first = after + 1 > entries_.front().id ? static_cast<size_t>(after + 1 - entries_.front().id) : 0;
  for (size_t i = first; i < entries_.size() && r.entries.size() < max; ++i) r.entries.push_back(entries_[i]);
  return r;
}

uint64_t Journal::last_id() const {
  std::lock_guard lock(mutex_);
  return next_id_ - 1;
}

void Journal::close() {
  {
    std::lock_guard lock(mutex_);  // a reader between its check and its wait must see it
    closed_.store(true);
  }
  cv_.notify_all();
}

json to_json(const dds::Localization& l) {
  // covariance: row-major 6x6 of the rotation vector [rad], then the translation [m].
  std::array<double, 3> sigma_rot_deg{}, sigma_mm{};
  for (int i = 0; i < 3; ++i) {
    sigma_rot_deg[i] = std::sqrt(l.covariance[static_cast<size_t>(i * 7)]) * 180.0 / M_PI;
    sigma_mm[i] = std::sqrt(l.covariance[static_cast<size_t>((i + 3) * 7)]) * 1000.0;
  }
  const auto& c = l.T_cam_target;
  return {{"server_id", l.server_id},
          {"command_id", l.command_id},
          {"target", l.target},
          {"viewpoint", l.viewpoint},
          {"status", dds::to_string(l.localization_status)},
          {"pose_valid", l.pose_valid},
          {"T_base_target", l.T_base_target},
          {"T_cam_target", l.T_cam_target},
          {"range_m", std::sqrt(c[3] * c[3] + c[7] * c[7] + c[11] * c[11])},
          {"sigma_rot_deg", sigma_rot_deg},
          {"sigma_mm", sigma_mm},
          {"crb_ratio", l.crb_ratio},
          {"capture_path", l.capture_path},
          {"stamp_ns", l.stamp_ns}};
}

json to_json(const dds::Event& e) {
  return {{"server_id", e.server_id}, {"severity", e.severity}, {"source", e.source},
          {"text", e.text},           {"seq", e.seq},           {"stamp_ns", e.stamp_ns}};
}

json to_json(const dds::Progress& p) {
  return {{"command_id", p.command_id}, {"stage", p.stage}, {"fraction", p.fraction}, {"message", p.message}, {"stamp_ns", p.stamp_ns}};
}

json to_json(const dds::CommandAck& a) {
  return {{"command_id", a.command_id}, {"console_id", a.console_id},         {"kind", a.kind},
          {"accepted", a.accepted},     {"reason", a.reason},                 {"queue_position", a.queue_position},
          {"duplicate", a.duplicate},   {"stamp_ns", a.stamp_ns}};
}

json to_json(const dds::CommandResult& r) {
  return {{"command_id", r.command_id},
          {"console_id", r.console_id},
          {"kind", r.kind},
          {"outcome", dds::to_string(r.outcome)},
          {"error", r.error},
          {"result", json::parse(r.result_json, nullptr, false)},  // discarded (shown as null) when not JSON
          {"archive_path", r.archive_path},
          {"duplicate", r.duplicate},
          {"server_s", static_cast<double>(r.finished_ns - r.started_ns) / 1e9},
          {"finished_ns", r.finished_ns}};
}

Feed::Feed(uint32_t domain, const std::string& dds_config, Journal& journal)
    : journal_(journal),
      participant_(domain, dds_config),
      status_(participant_),
      telemetry_(participant_),
      events_(participant_),
      progress_(participant_),
      acks_(participant_),
      results_(participant_),
      localizations_(participant_),
      waitset_(participant_),
      wake_(participant_) {
  dds_attach_t token = 1;
  for (const auto e : {status_.condition(), telemetry_.condition(), events_.condition(), progress_.condition(),
                       acks_.condition(), results_.condition(), localizations_.condition(), wake_.handle()})
    waitset_.attach(e, token++);
  thread_ = std::thread([this] { run(); });
}

Feed::~Feed() {
  stop_.store(true);
  wake_.trigger();
  thread_.join();
}

void Feed::keep(std::deque<json>& list, json j, size_t max) {
  list.push_back(std::move(j));
  while (list.size() > max) list.pop_front();
}

std::vector<std::string> Feed::server_ids() const {
  std::lock_guard lock(mutex_);
  std::vector<std::string> ids;
  for (const auto& [id, s] : servers_)
    if (s.status.is_object()) ids.push_back(id);  // heard by its Status (Telemetry may come first)
  return ids;
}

json Feed::server_json(const std::string& id, const Server& s) const {
  json t = s.telemetry;
  if (t.is_object()) {
    t["rate_hz"] = s.rate_hz;
    t["speed_m_s"] = s.speed_m_s;
  }
  return {{"server_id", id}, {"status", s.status}, {"telemetry", t}, {"alive", s.alive}};
}

json Feed::snapshot_locked() const {
  json servers = json::object();
  for (const auto& [id, s] : servers_) servers[id] = server_json(id, s);
  return {{"servers", servers},
          {"events", json(events_kept_)},
          {"localizations", json(localizations_kept_)},
          {"answers", json(answers_kept_)}};
}

void Feed::on_telemetry(const dds::Telemetry& t) {
  auto& s = servers_[t.server_id];
  const std::array<double, 3> p = {t.T_base_flange[3], t.T_base_flange[7], t.T_base_flange[11]};
  if (s.last_telemetry_stamp_ns != 0 && t.stamp_ns > s.last_telemetry_stamp_ns) {
    const double dt = static_cast<double>(t.stamp_ns - s.last_telemetry_stamp_ns) / 1e9;
    const double d = std::hypot(p[0] - s.last_position[0], p[1] - s.last_position[1], p[2] - s.last_position[2]);
    // Smoothed over about ten samples: one late sample does not make the rate jump.
    s.rate_hz = s.rate_hz == 0.0 ? 1.0 / dt : 0.9 * s.rate_hz + 0.1 / dt;
    s.speed_m_s = 0.7 * s.speed_m_s + 0.3 * d / dt;
  }
  s.last_telemetry_stamp_ns = t.stamp_ns;
  s.last_position = p;
  s.telemetry = {{"server_id", t.server_id},         {"T_base_flange", t.T_base_flange},
                 {"position_m", p},                   {"arm_state", dds::to_string(t.arm_state)},
                 {"arm_fault_code", t.arm_fault_code}, {"exposure_us", t.exposure_us},
                 {"temperature_c", t.temperature_valid ? json(t.temperature_c) : json()},
                 {"seq", t.seq},                      {"stamp_ns", t.stamp_ns}};
  const auto now = std::chrono::steady_clock::now();
  if (now - s.last_telemetry_sent >= std::chrono::duration<double>(1.0 / kTelemetryHz)) {
    s.last_telemetry_sent = now;
    journal_.append("telemetry", server_json(t.server_id, s)["telemetry"]);
  }
}

// A server whose heartbeat stops (Client::kLostHeartbeats periods, as the CLI judges it) is
// shown silent, and alive again with its next Status.
void Feed::check_alive() {
  const auto now = std::chrono::steady_clock::now();
  for (auto& [id, s] : servers_) {
    if (!s.alive || s.heartbeat_s <= 0.0) continue;
    const auto limit = std::max<std::chrono::duration<double>>(std::chrono::duration<double>(s.heartbeat_s * Client::kLostHeartbeats), 2s);
    if (now - s.last_status > limit) {
      s.alive = false;
      journal_.append("server", server_json(id, s));
    }
  }
}

void Feed::run() {
  while (!stop_.load()) {
    waitset_.wait(200ms);
    if (stop_.load()) break;
    const int64_t received_ns = dds::now_ns();
    std::lock_guard lock(mutex_);  // the journal is written under it: snapshot() sees a consistent position
    for (const auto& st : status_.take()) {
      auto& s = servers_[st.server_id];
      const bool was_alive = s.alive;
      s.status = status_json(st);
      s.status["received_ns"] = received_ns;
      s.last_status = std::chrono::steady_clock::now();
      s.heartbeat_s = st.heartbeat_s;
      s.alive = true;
      journal_.append("status", s.status);
      if (!was_alive) journal_.append("server", server_json(st.server_id, s));
    }
    for (const auto& t : telemetry_.take()) on_telemetry(t);
    for (const auto& e : events_.take()) {
      const json j = to_json(e);
      keep(events_kept_, j, kEvents);
      journal_.append("event", j);
    }
    for (const auto& p : progress_.take()) journal_.append("progress", to_json(p));
    for (const auto& a : acks_.take(256)) journal_.append("ack", to_json(a));
    for (const auto& r : results_.take(256)) {
      const json j = to_json(r);
      keep(answers_kept_, j, kAnswers);
      journal_.append("result", j);
    }
    for (const auto& l : localizations_.take(256)) {
      const json j = to_json(l);
      keep(localizations_kept_, j, kLocalizations);
      journal_.append("localization", j);
    }
    check_alive();
  }
}

}  // namespace sta::console::web
