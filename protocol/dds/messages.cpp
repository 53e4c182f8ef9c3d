#include "protocol/dds/messages.hpp"

#include <cstring>

namespace sta::dds {

namespace {

// dds_write only reads the sample, so pointing the C strings at the C++ ones is safe.
char* cstr(const std::string& s) { return const_cast<char*>(s.c_str()); }
std::string str(const char* s) { return s == nullptr ? std::string() : std::string(s); }

}  // namespace

// Command: reliable so no command is lost; volatile because a command sent before the
// server exists must not run when it starts later; keep-last 64 absorbs a burst from
// many consoles while the server's reader thread drains it within milliseconds.
Qos TopicTraits<Command>::qos() { return std::move(Qos().reliable().volatile_durability().keep_last(64)); }
CSample<sta_dds_Command> TopicTraits<Command>::to_c(const Command& m) {
  CSample<C> s;
  s.c.command_id = cstr(m.command_id);
  s.c.console_id = cstr(m.console_id);
  s.c.kind = cstr(m.kind);
  s.c.params_json = cstr(m.params_json);
  s.c.sent_ns = m.sent_ns;
  return s;
}
Command TopicTraits<Command>::from_c(const C& c) {
  return {str(c.command_id), str(c.console_id), str(c.kind), str(c.params_json), c.sent_ns};
}

// Answers: reliable + transient-local with a deep keep-last history, so a console that
// starts (or restarts) after its command was answered still collects the answer.
Qos TopicTraits<CommandAck>::qos() { return std::move(Qos().reliable().transient_local().keep_last(kAnswerHistory)); }
CSample<sta_dds_CommandAck> TopicTraits<CommandAck>::to_c(const CommandAck& m) {
  CSample<C> s;
  s.c.command_id = cstr(m.command_id);
  s.c.console_id = cstr(m.console_id);
  s.c.kind = cstr(m.kind);
  s.c.accepted = m.accepted;
  s.c.reason = cstr(m.reason);
  s.c.queue_position = m.queue_position;
  s.c.duplicate = m.duplicate;
  s.c.stamp_ns = m.stamp_ns;
  return s;
}
CommandAck TopicTraits<CommandAck>::from_c(const C& c) {
  return {str(c.command_id), str(c.console_id), str(c.kind), c.accepted, str(c.reason), c.queue_position, c.duplicate,
          c.stamp_ns};
}

Qos TopicTraits<CommandResult>::qos() { return std::move(Qos().reliable().transient_local().keep_last(kAnswerHistory)); }
CSample<sta_dds_CommandResult> TopicTraits<CommandResult>::to_c(const CommandResult& m) {
  CSample<C> s;
  s.c.command_id = cstr(m.command_id);
  s.c.console_id = cstr(m.console_id);
  s.c.kind = cstr(m.kind);
  s.c.outcome = cstr(m.outcome);
  s.c.error = cstr(m.error);
  s.c.result_json = cstr(m.result_json);
  s.c.archive_path = cstr(m.archive_path);
  s.c.duplicate = m.duplicate;
  s.c.started_ns = m.started_ns;
  s.c.finished_ns = m.finished_ns;
  return s;
}
CommandResult TopicTraits<CommandResult>::from_c(const C& c) {
  return {str(c.command_id), str(c.console_id), str(c.kind),        str(c.outcome), str(c.error),
          str(c.result_json), str(c.archive_path), c.duplicate, c.started_ns,  c.finished_ns};
}

// Progress: reliable so a console sees every stage in order; volatile: stale progress of a
// finished command is noise for a late joiner (its result carries the outcome).
Qos TopicTraits<Progress>::qos() { return std::move(Qos().reliable().volatile_durability().keep_last(32)); }
CSample<sta_dds_Progress> TopicTraits<Progress>::to_c(const Progress& m) {
  CSample<C> s;
  s.c.command_id = cstr(m.command_id);
  s.c.stage = cstr(m.stage);
  s.c.fraction = m.fraction;
  s.c.message = cstr(m.message);
  s.c.stamp_ns = m.stamp_ns;
  return s;
}
Progress TopicTraits<Progress>::from_c(const C& c) {
  return {str(c.command_id), str(c.stage), c.fraction, str(c.message), c.stamp_ns};
}

// Status: one instance per server, the newest value is the only one that matters, and a
// late joiner must get it at once: reliable, transient-local, keep-last 1.
Qos TopicTraits<Status>::qos() { return std::move(Qos().reliable().transient_local().keep_last(1)); }
CSample<sta_dds_Status> TopicTraits<Status>::to_c(const Status& m) {
  CSample<C> s;
  s.c.server_id = cstr(m.server_id);
  s.c.state = cstr(m.state);
  s.c.active_command = cstr(m.active_command);
  s.c.active_kind = cstr(m.active_kind);
  for (const auto& q : m.queued_commands) s.strings.push_back(cstr(q));
  s.c.queued_commands._length = static_cast<uint32_t>(s.strings.size());
  s.c.queued_commands._maximum = s.c.queued_commands._length;
  s.c.queued_commands._buffer = s.strings.data();
  s.c.queued_commands._release = false;
  s.c.camera_health = cstr(m.camera_health);
  s.c.arm_health = cstr(m.arm_health);
  s.c.arm_state = cstr(m.arm_state);
  s.c.config_digest = cstr(m.config_digest);
  s.c.archive_dir = cstr(m.archive_dir);
  s.c.uptime_s = m.uptime_s;
  s.c.heartbeat_seq = m.heartbeat_seq;
  s.c.commands_executed = m.commands_executed;
  s.c.periodic = m.periodic;
  s.c.stamp_ns = m.stamp_ns;
  return s;
}
Status TopicTraits<Status>::from_c(const C& c) {
  Status m;
  m.server_id = str(c.server_id);
  m.state = str(c.state);
  m.active_command = str(c.active_command);
  m.active_kind = str(c.active_kind);
  for (uint32_t i = 0; i < c.queued_commands._length; ++i) m.queued_commands.push_back(str(c.queued_commands._buffer[i]));
  m.camera_health = str(c.camera_health);
  m.arm_health = str(c.arm_health);
  m.arm_state = str(c.arm_state);
  m.config_digest = str(c.config_digest);
  m.archive_dir = str(c.archive_dir);
  m.uptime_s = c.uptime_s;
  m.heartbeat_seq = c.heartbeat_seq;
  m.commands_executed = c.commands_executed;
  m.periodic = c.periodic;
  m.stamp_ns = c.stamp_ns;
  return m;
}

// Telemetry: periodic and superseded by the next sample within 50 ms: best effort,
// volatile, keep-last 1 (a repair of an old pose is worth less than the next one).
Qos TopicTraits<Telemetry>::qos() { return std::move(Qos().best_effort().volatile_durability().keep_last(1)); }
CSample<sta_dds_Telemetry> TopicTraits<Telemetry>::to_c(const Telemetry& m) {
  CSample<C> s;
  s.c.server_id = cstr(m.server_id);
  std::memcpy(s.c.T_base_flange, m.T_base_flange.data(), sizeof(s.c.T_base_flange));
  s.c.arm_state = cstr(m.arm_state);
  s.c.arm_fault_code = m.arm_fault_code;
  s.c.exposure_us = m.exposure_us;
  s.c.temperature_valid = m.temperature_valid;
  s.c.temperature_c = m.temperature_c;
  s.c.seq = m.seq;
  s.c.stamp_ns = m.stamp_ns;
  return s;
}
Telemetry TopicTraits<Telemetry>::from_c(const C& c) {
  Telemetry m;
  m.server_id = str(c.server_id);
  std::memcpy(m.T_base_flange.data(), c.T_base_flange, sizeof(c.T_base_flange));
  m.arm_state = str(c.arm_state);
  m.arm_fault_code = c.arm_fault_code;
  m.exposure_us = c.exposure_us;
  m.temperature_valid = c.temperature_valid;
  m.temperature_c = c.temperature_c;
  m.seq = c.seq;
  m.stamp_ns = c.stamp_ns;
  return m;
}

// Event: reliable (a log with holes misleads), transient-local keep-last 200 so a console
// that joins sees the recent log.
Qos TopicTraits<Event>::qos() { return std::move(Qos().reliable().transient_local().keep_last(kEventHistory)); }
CSample<sta_dds_Event> TopicTraits<Event>::to_c(const Event& m) {
  CSample<C> s;
  s.c.server_id = cstr(m.server_id);
  s.c.severity = m.severity;
  s.c.source = cstr(m.source);
  s.c.text = cstr(m.text);
  s.c.seq = m.seq;
  s.c.stamp_ns = m.stamp_ns;
  return s;
}
Event TopicTraits<Event>::from_c(const C& c) {
  return {str(c.server_id), c.severity, str(c.source), str(c.text), c.seq, c.stamp_ns};
}

// Image: 10 MB samples. Reliable, because best effort loses the whole sample with any one
// of its ~170 fragments; keep-last 2 so a slow display gets the newest frames instead of
// stalling the server behind a backlog; volatile: an old frame is not state.
Qos TopicTraits<Image>::qos() { return std::move(Qos().reliable(std::chrono::milliseconds(2000)).volatile_durability().keep_last(2)); }
CSample<sta_dds_Image> TopicTraits<Image>::to_c(const Image& m) {
  CSample<C> s;
  s.c.server_id = cstr(m.server_id);
  s.c.command_id = cstr(m.command_id);
  s.c.encoding = cstr(m.encoding);
  s.c.width = m.width;
  s.c.height = m.height;
  s.c.exposure_us = m.exposure_us;
  s.c.frame_id = m.frame_id;
  s.c.stamp_ns = m.stamp_ns;
  s.c.data._length = static_cast<uint32_t>(m.data.size());
  s.c.data._maximum = s.c.data._length;
  s.c.data._buffer = const_cast<uint8_t*>(m.data.data());
  s.c.data._release = false;
  return s;
}
Image TopicTraits<Image>::from_c(const C& c) {
  Image m;
  m.server_id = str(c.server_id);
  m.command_id = str(c.command_id);
  m.encoding = str(c.encoding);
  m.width = c.width;
  m.height = c.height;
  m.exposure_us = c.exposure_us;
  m.frame_id = c.frame_id;
  m.stamp_ns = c.stamp_ns;
  m.data.assign(c.data._buffer, c.data._buffer + c.data._length);
  return m;
}

}  // namespace sta::dds
