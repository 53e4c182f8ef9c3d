// C++ forms of the samples of protocol/dds/sta.idl, their topic names and QoS.
// The QoS of every topic is set here and nowhere else; docs/protocol.md justifies each.
#pragma once

#include "protocol/dds/dds.hpp"
#include "protocol/dds/sta.h"

#include <array>
#include <chrono>
#include <cstdint>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

namespace sta::dds {

// The IDL enums (sta.idl), in the IDL's order: a value converts to the generated C enum by
// its number (checked in messages.cpp). On the wire and in the consoles' JSON they are the
// names below.
enum class Outcome { succeeded, failed, aborted };
enum class ServerState { starting, idle, busy, shutting_down };
enum class ArmState { idle, moving, fault, estopped, disconnected };
enum class LocalizationStatus { ok, failed, alarm };

template <class E>
struct EnumNames;
template <>
struct EnumNames<Outcome> {
  static constexpr std::array<std::string_view, 3> names = {"succeeded", "failed", "aborted"};
};
template <>
struct EnumNames<ServerState> {
  static constexpr std::array<std::string_view, 4> names = {"starting", "idle", "busy", "shutting_down"};
};
template <>
struct EnumNames<ArmState> {
  static constexpr std::array<std::string_view, 5> names = {"idle", "moving", "fault", "estopped", "disconnected"};
};
template <>
struct EnumNames<LocalizationStatus> {
  static constexpr std::array<std::string_view, 3> names = {"ok", "failed", "alarm"};
};

// The value's name; "unknown(N)" for a number outside the enum (another vendor's sample).
template <class E>
  requires std::is_enum_v<E>
std::string to_string(E e) {
  const auto i = static_cast<size_t>(e);
  const auto& n = EnumNames<E>::names;
  return i < n.size() ? std::string(n[i]) : "unknown(" + std::to_string(static_cast<long long>(e)) + ")";
}
// The value of a name (nullopt when it names none).
template <class E>
  requires std::is_enum_v<E>
std::optional<E> from_string(std::string_view name) {
  const auto& n = EnumNames<E>::names;
  for (size_t i = 0; i < n.size(); ++i)
    if (n[i] == name) return static_cast<E>(i);
  return std::nullopt;
}

struct Command {
  std::string command_id, console_id, kind, params_json = "{}";
  int64_t sent_ns = 0;
  std::string server_id = {};  // empty: the only server on the domain (an initializer: aggregate inits without it stay valid)
};

struct CommandAck {
  std::string command_id, console_id, kind;
  bool accepted = false;
  std::string reason;
  int32_t queue_position = -1;
  bool duplicate = false;
  int64_t stamp_ns = 0;
  int64_t command_sent_ns = 0;  // the answered Command's sent_ns (echoed, on the console's clock)
};

struct CommandResult {
  std::string command_id, console_id, kind;
  Outcome outcome = Outcome::failed;
  std::string error;
  std::string result_json = "{}";
  std::string archive_path;
  bool duplicate = false;
  int64_t started_ns = 0, finished_ns = 0;
  int64_t command_sent_ns = 0;  // as in CommandAck
};

struct Progress {
  std::string command_id, stage;
  double fraction = 0.0;
  std::string message;
  int64_t stamp_ns = 0;
};

struct Status {
  std::string server_id;
  ServerState state = ServerState::starting;
  std::string active_command, active_kind;
  std::vector<std::string> queued_commands;
  std::string camera_health, arm_health, archive_health;
  ArmState arm_state = ArmState::disconnected;
  std::string config_digest, archive_dir;
  double uptime_s = 0.0;
  double heartbeat_s = 0.0;  // the periodic publication's period (0: none)
  uint64_t heartbeat_seq = 0, commands_executed = 0;
  bool periodic = false;  // the heartbeat publication (not a change): consoles time it
  int64_t stamp_ns = 0;
  std::string dds_security;  // "on: ..." or "off: ..." (docs/protocol.md, "Security")
};

struct Telemetry {
  std::string server_id;
  std::array<double, 16> T_base_flange{};
  ArmState arm_state = ArmState::disconnected;
  int32_t arm_fault_code = 0;
  double exposure_us = 0.0;
  bool temperature_valid = false;
  double temperature_c = 0.0;
  uint64_t seq = 0;
  int64_t stamp_ns = 0;
};

struct Localization {
  std::string server_id, command_id, target, viewpoint;
  LocalizationStatus localization_status = LocalizationStatus::failed;
  bool pose_valid = false;
  std::array<double, 16> T_cam_target{}, T_base_target{};  // row-major 4x4
  std::array<double, 36> covariance{};                     // row-major 6x6
  double crb_ratio = 0.0;
  std::string capture_path;
  int64_t stamp_ns = 0;
};

struct Event {
  std::string server_id;
  int32_t severity = 2;
  std::string source, text;
  uint64_t seq = 0;
  int64_t stamp_ns = 0;
};

struct Image {
  std::string server_id, command_id, encoding;
  uint32_t width = 0, height = 0;
  double exposure_us = 0.0;
  uint64_t frame_id = 0;
  int64_t stamp_ns = 0;
  std::vector<uint8_t> data;
};

// Depth of the answer histories kept for consoles that (re)connect late.
inline constexpr int kAnswerHistory = 256;
// How long a command may wait to be delivered (a link cut, a server restarting): the Command
// writer's history keeps it that long for a server that matches again (QoS lifespan), and a
// server refuses one older than that (by its sent_ns) as expired instead of running it late.
inline constexpr std::chrono::seconds kCommandLifespan{30};
inline constexpr int kEventHistory = 200;

// A C sample that points into the C++ message it was made from (valid while that lives).
template <class C>
struct CSample {
  C c{};
  std::vector<char*> strings;  // backing array for sequence<string>
};

#define STA_DDS_TOPIC_TRAITS(M)                                     \
  template <>                                                       \
  struct TopicTraits<M> {                                           \
    using C = sta_dds_##M;                                          \
    static constexpr const char* name = "sta_" #M;                  \
    static const dds_topic_descriptor_t* descriptor() { return &sta_dds_##M##_desc; } \
    static Qos qos();                                               \
    static Qos writer_qos(); /* the topic's QoS, except Image */   \
    static CSample<C> to_c(const M& m);                             \
    static M from_c(const C& c);                                    \
    static void from_c(const C& c, M& into); /* reuses into's buffers */ \
  };

STA_DDS_TOPIC_TRAITS(Command)
STA_DDS_TOPIC_TRAITS(CommandAck)
STA_DDS_TOPIC_TRAITS(CommandResult)
STA_DDS_TOPIC_TRAITS(Progress)
STA_DDS_TOPIC_TRAITS(Status)
STA_DDS_TOPIC_TRAITS(Telemetry)
STA_DDS_TOPIC_TRAITS(Localization)
STA_DDS_TOPIC_TRAITS(Event)
STA_DDS_TOPIC_TRAITS(Image)
#undef STA_DDS_TOPIC_TRAITS

}  // namespace sta::dds
