// C++ forms of the samples of protocol/dds/sta.idl, their topic names and QoS.
// The QoS of every topic is set here and nowhere else; docs/protocol.md justifies each.
#pragma once

#include "protocol/dds/dds.hpp"
#include "protocol/dds/sta.h"

#include <array>
#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

namespace sta::dds {

struct Command {
  std::string command_id, console_id, kind, params_json = "{}";
  int64_t sent_ns = 0;
};

struct CommandAck {
  std::string command_id, console_id, kind;
  bool accepted = false;
  std::string reason;
  int32_t queue_position = -1;
  bool duplicate = false;
  int64_t stamp_ns = 0;
};

struct CommandResult {
  std::string command_id, console_id, kind;
  std::string outcome;  // succeeded | failed | aborted
  std::string error;
  std::string result_json = "{}";
  std::string archive_path;
  bool duplicate = false;
  int64_t started_ns = 0, finished_ns = 0;
};

struct Progress {
  std::string command_id, stage;
  double fraction = 0.0;
  std::string message;
  int64_t stamp_ns = 0;
};

struct Status {
  std::string server_id, state, active_command, active_kind;
  std::vector<std::string> queued_commands;
  std::string camera_health, arm_health, arm_state, config_digest, archive_dir;
  double uptime_s = 0.0;
  uint64_t heartbeat_seq = 0, commands_executed = 0;
  bool periodic = false;  // the heartbeat publication (not a change): consoles time it
  int64_t stamp_ns = 0;
};

struct Telemetry {
  std::string server_id;
  std::array<double, 16> T_base_flange{};
  std::string arm_state;
  int32_t arm_fault_code = 0;
  double exposure_us = 0.0;
  bool temperature_valid = false;
  double temperature_c = 0.0;
  uint64_t seq = 0;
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
inline constexpr int kEventHistory = 200;

// Command.kind values the server executes (sta.idl): sta-console checks sequence files against
// this list, and the daemon's command table must name the same kinds in this order.
inline constexpr std::array<std::string_view, 10> kCommandKinds = {
    "ping", "get_status", "abort", "shutdown", "set_exposure", "acquire", "acquire_hdr", "localize", "move", "approach"};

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
STA_DDS_TOPIC_TRAITS(Event)
STA_DDS_TOPIC_TRAITS(Image)
#undef STA_DDS_TOPIC_TRAITS

}  // namespace sta::dds
