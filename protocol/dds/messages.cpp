#include "protocol/dds/messages.hpp"

#include <cstring>
#include <tuple>

namespace sta::dds {

namespace {

// Each topic lists its fields once, as (C++ member, generated C member) pairs; to_c and from_c
// are both derived from that list, so a field added to the IDL and the message cannot be
// converted in one direction only.
template <class MM, class CM>
struct Field {
  MM m;
  CM c;
};
template <class MM, class CM>
constexpr Field<MM, CM> field(MM m, CM c) {
  return {m, c};
}

// C++ -> C. dds_write only reads the sample, so the C pointers point into the C++ message.
template <class C>
void put(char*& c, const std::string& m, CSample<C>&) {
  c = const_cast<char*>(m.c_str());
}
template <class C>
void put(dds_sequence_string& c, const std::vector<std::string>& m, CSample<C>& s) {
  for (const auto& q : m) s.strings.push_back(const_cast<char*>(q.c_str()));
  c._length = c._maximum = static_cast<uint32_t>(s.strings.size());
  c._buffer = s.strings.data();
  c._release = false;
}
template <class C>
void put(dds_sequence_octet& c, const std::vector<uint8_t>& m, CSample<C>&) {
  c._length = c._maximum = static_cast<uint32_t>(m.size());
  c._buffer = const_cast<uint8_t*>(m.data());
  c._release = false;
}
template <class C, size_t N>
void put(double (&c)[N], const std::array<double, N>& m, CSample<C>&) {
  std::memcpy(c, m.data(), sizeof c);
}
template <class C, class TC, class TM>
  requires(std::is_arithmetic_v<TC> || std::is_enum_v<TC>) && (std::is_arithmetic_v<TM> || std::is_enum_v<TM>)
void put(TC& c, const TM& m, CSample<C>&) {
  c = static_cast<TC>(m);
}

// C -> C++.
// Assignments into the existing members, so that a message converted into again keeps its buffers.
void get(std::string& m, const char* c) {
  if (c == nullptr) m.clear();
  else m.assign(c);
}
void get(std::vector<std::string>& m, const dds_sequence_string& c) {
  m.resize(c._length);
  for (uint32_t i = 0; i < c._length; ++i) get(m[i], c._buffer[i]);
}
void get(std::vector<uint8_t>& m, const dds_sequence_octet& c) { m.assign(c._buffer, c._buffer + c._length); }
template <size_t N>
void get(std::array<double, N>& m, const double (&c)[N]) {
  std::memcpy(m.data(), c, sizeof c);
}
template <class TM, class TC>
  requires(std::is_arithmetic_v<TC> || std::is_enum_v<TC>) && (std::is_arithmetic_v<TM> || std::is_enum_v<TM>)
void get(TM& m, const TC& c) {
  m = static_cast<TM>(c);
}

// The C++ enums convert to the generated ones by number: same count, same order.
template <class E, class C>
constexpr bool same_enum(std::initializer_list<C> c) {
  size_t i = 0;
  for (const C v : c)
    if (static_cast<size_t>(v) != i++) return false;
  return i == EnumNames<E>::names.size();
}
static_assert(same_enum<Outcome>({sta_dds_OUTCOME_SUCCEEDED, sta_dds_OUTCOME_FAILED, sta_dds_OUTCOME_ABORTED}));
static_assert(same_enum<ServerState>({sta_dds_SERVER_STARTING, sta_dds_SERVER_IDLE, sta_dds_SERVER_BUSY, sta_dds_SERVER_SHUTTING_DOWN}));
static_assert(same_enum<ArmState>({sta_dds_ARM_IDLE, sta_dds_ARM_MOVING, sta_dds_ARM_FAULT, sta_dds_ARM_ESTOPPED, sta_dds_ARM_DISCONNECTED}));
static_assert(same_enum<LocalizationStatus>({sta_dds_LOCALIZATION_OK, sta_dds_LOCALIZATION_FAILED, sta_dds_LOCALIZATION_ALARM}));

template <class M>
constexpr auto fields();

template <class M>
CSample<typename TopicTraits<M>::C> to_c_fields(const M& m) {
  CSample<typename TopicTraits<M>::C> s;
  std::apply([&](const auto&... f) { (put(s.c.*(f.c), m.*(f.m), s), ...); }, fields<M>());
  return s;
}
template <class M>
void from_c_fields(const typename TopicTraits<M>::C& c, M& m) {
  std::apply([&](const auto&... f) { (get(m.*(f.m), c.*(f.c)), ...); }, fields<M>());
}

#define STA_F(M, name) field(&M::name, &sta_dds_##M::name)

template <>
constexpr auto fields<Command>() {
  return std::tuple{STA_F(Command, command_id), STA_F(Command, console_id), STA_F(Command, kind),
                    STA_F(Command, params_json), STA_F(Command, sent_ns),    STA_F(Command, server_id)};
}
template <>
constexpr auto fields<CommandAck>() {
  return std::tuple{STA_F(CommandAck, command_id), STA_F(CommandAck, console_id), STA_F(CommandAck, kind),
                    STA_F(CommandAck, accepted),   STA_F(CommandAck, reason),     STA_F(CommandAck, queue_position),
                    STA_F(CommandAck, duplicate),  STA_F(CommandAck, stamp_ns),   STA_F(CommandAck, command_sent_ns)};
}
template <>
constexpr auto fields<CommandResult>() {
  return std::tuple{STA_F(CommandResult, command_id),  STA_F(CommandResult, console_id),  STA_F(CommandResult, kind),
                    STA_F(CommandResult, outcome),     STA_F(CommandResult, error),       STA_F(CommandResult, result_json),
                    STA_F(CommandResult, archive_path), STA_F(CommandResult, duplicate), STA_F(CommandResult, started_ns),
                    STA_F(CommandResult, finished_ns), STA_F(CommandResult, command_sent_ns)};
}
template <>
constexpr auto fields<Progress>() {
  return std::tuple{STA_F(Progress, command_id), STA_F(Progress, stage), STA_F(Progress, fraction),
                    STA_F(Progress, message), STA_F(Progress, stamp_ns)};
}
template <>
constexpr auto fields<Status>() {
  return std::tuple{STA_F(Status, server_id),     STA_F(Status, state),           STA_F(Status, active_command),
                    STA_F(Status, active_kind),   STA_F(Status, queued_commands), STA_F(Status, camera_health),
                    STA_F(Status, arm_health),    STA_F(Status, archive_health), STA_F(Status, arm_state),       STA_F(Status, config_digest),
                    STA_F(Status, archive_dir),   STA_F(Status, uptime_s),        STA_F(Status, heartbeat_s),   STA_F(Status, heartbeat_seq),
                    STA_F(Status, commands_executed), STA_F(Status, periodic),    STA_F(Status, stamp_ns),
                    STA_F(Status, dds_security)};
}
template <>
constexpr auto fields<Telemetry>() {
  return std::tuple{STA_F(Telemetry, server_id),   STA_F(Telemetry, T_base_flange), STA_F(Telemetry, arm_state),
                    STA_F(Telemetry, arm_fault_code), STA_F(Telemetry, exposure_us), STA_F(Telemetry, temperature_valid),
                    STA_F(Telemetry, temperature_c), STA_F(Telemetry, seq),        STA_F(Telemetry, stamp_ns)};
}
template <>
constexpr auto fields<Localization>() {
  return std::tuple{STA_F(Localization, server_id),   STA_F(Localization, command_id),    STA_F(Localization, target),
                    STA_F(Localization, viewpoint),   STA_F(Localization, localization_status), STA_F(Localization, pose_valid),
                    STA_F(Localization, T_cam_target), STA_F(Localization, T_base_target), STA_F(Localization, covariance),
                    STA_F(Localization, crb_ratio),   STA_F(Localization, capture_path),  STA_F(Localization, stamp_ns)};
}
template <>
constexpr auto fields<Event>() {
  return std::tuple{STA_F(Event, server_id), STA_F(Event, severity), STA_F(Event, source),
                    STA_F(Event, text),      STA_F(Event, seq),      STA_F(Event, stamp_ns)};
}
template <>
constexpr auto fields<Image>() {
  return std::tuple{STA_F(Image, server_id), STA_F(Image, command_id), STA_F(Image, encoding),
                    STA_F(Image, width),     STA_F(Image, height),     STA_F(Image, exposure_us),
                    STA_F(Image, frame_id),  STA_F(Image, stamp_ns),   STA_F(Image, data)};
}
#undef STA_F

}  // namespace

#define STA_DDS_CONVERSIONS(M)                                                                          \
  CSample<TopicTraits<M>::C> TopicTraits<M>::to_c(const M& m) { return to_c_fields<M>(m); }            \
  void TopicTraits<M>::from_c(const C& c, M& into) { from_c_fields<M>(c, into); }                     \
  M TopicTraits<M>::from_c(const C& c) {                                                               \
    M m;                                                                                                \
    from_c(c, m);                                                                                       \
    return m;                                                                                           \
  }

STA_DDS_CONVERSIONS(Command)
STA_DDS_CONVERSIONS(CommandAck)
STA_DDS_CONVERSIONS(CommandResult)
STA_DDS_CONVERSIONS(Progress)
STA_DDS_CONVERSIONS(Status)
STA_DDS_CONVERSIONS(Telemetry)
STA_DDS_CONVERSIONS(Localization)
STA_DDS_CONVERSIONS(Event)
STA_DDS_CONVERSIONS(Image)
#undef STA_DDS_CONVERSIONS

// ---- QoS (docs/protocol.md) ---------------------------------------------------------------

// Command: reliable so no command is lost; transient-local with a bounded history (keep-last
// 64, which also absorbs a burst from many consoles) and a lifespan, so that a command written
// while the link to the server was cut past the participant lease (the server's reader gone
// from the writer's matches) is delivered when the server matches again, and a command older
// than kCommandLifespan never reaches a server that joins late. The server deduplicates ids
// (persisted) and ignores the same write delivered again (its sent_ns), so it runs once.
Qos TopicTraits<Command>::qos() {
  return std::move(Qos().reliable().transient_local().keep_last(64).lifespan(kCommandLifespan));
}

// Answers: reliable + transient-local with a deep keep-last history, so a console that
// starts (or restarts) after its command was answered still collects the answer.
Qos TopicTraits<CommandAck>::qos() { return std::move(Qos().reliable().transient_local().keep_last(kAnswerHistory)); }
Qos TopicTraits<CommandResult>::qos() { return std::move(Qos().reliable().transient_local().keep_last(kAnswerHistory)); }

// Progress: reliable so a console sees every stage in order; volatile: stale progress of a
// finished command is noise for a late joiner (its result carries the outcome).
Qos TopicTraits<Progress>::qos() { return std::move(Qos().reliable().volatile_durability().keep_last(32)); }

// Status: one instance per server, the newest value is the only one that matters, and a
// late joiner must get it at once: reliable, transient-local, keep-last 1.
Qos TopicTraits<Status>::qos() { return std::move(Qos().reliable().transient_local().keep_last(1)); }

// Telemetry: periodic and superseded by the next sample within 50 ms: best effort,
// volatile, keep-last 1 (a repair of an old pose is worth less than the next one).
Qos TopicTraits<Telemetry>::qos() { return std::move(Qos().best_effort().volatile_durability().keep_last(1)); }

// Localization: as the results it accompanies (reliable, transient-local, the answer
// history), so a recorder or console that joins late still gets the recent poses.
Qos TopicTraits<Localization>::qos() { return std::move(Qos().reliable().transient_local().keep_last(kAnswerHistory)); }

// Event: reliable (a log with holes misleads), transient-local keep-last 200 so a console
// that joins sees the recent log.
Qos TopicTraits<Event>::qos() { return std::move(Qos().reliable().transient_local().keep_last(kEventHistory)); }

// Image: 10 MB samples, reliable, because best effort loses the whole sample with any one of
// its ~165 fragments. Readers keep the last 2 (a slow display gets the newest frames and
// never holds samples back); the writer keeps all it has not delivered, so Cyclone's
// write throttling (WhcHigh) paces it to what the readers take instead of replacing a
// sample in the middle of its transfer (keep-last 2 on the writer delivered about a third
// of ddsperf's rate, most samples lost half-sent). A writer blocked longer than 2 s gets a
// timeout; the server publishes from its own thread, so that never delays a job.
Qos TopicTraits<Image>::qos() { return std::move(Qos().reliable(std::chrono::milliseconds(2000)).volatile_durability().keep_last(2)); }
// Every other writer uses its topic's QoS.
#define STA_DDS_SAME_WRITER_QOS(M) \
  Qos TopicTraits<M>::writer_qos() { return qos(); }
STA_DDS_SAME_WRITER_QOS(Command)
STA_DDS_SAME_WRITER_QOS(CommandAck)
STA_DDS_SAME_WRITER_QOS(CommandResult)
STA_DDS_SAME_WRITER_QOS(Progress)
STA_DDS_SAME_WRITER_QOS(Status)
STA_DDS_SAME_WRITER_QOS(Telemetry)
STA_DDS_SAME_WRITER_QOS(Localization)
STA_DDS_SAME_WRITER_QOS(Event)
#undef STA_DDS_SAME_WRITER_QOS
Qos TopicTraits<Image>::writer_qos() { return std::move(Qos().reliable(std::chrono::milliseconds(2000)).volatile_durability().keep_all()); }

}  // namespace sta::dds
