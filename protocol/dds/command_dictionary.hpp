// The command dictionary: every Command.kind the server executes, with its parameters
// (JSON type, required or optional, range, default), its busy policy and its help text. One
// table, shared: sta-egsed validates every command against it before its own checks and binds
// each kind to one handler (server/daemon/daemon.cpp checks at compile time that every kind has
// exactly one); sta-console checks sequence files and prints `sta console kinds [--json |
// --markdown]` from it; docs/protocol.md's command table is generated from it
// (tests/protocol/dds/command_dictionary_test.cpp fails when the two differ).
//
// What only the running server knows (the configured targets, the ICD's viewpoints, the
// camera's exposure limits, the arm's speed limit and workspace) is named here and checked
// there: a Range may defer a bound to a RuntimeLimit the daemon supplies.
#pragma once

#include <nlohmann/json.hpp>

#include <array>
#include <optional>
#include <span>
#include <stdexcept>
#include <string>
#include <string_view>
#include <utility>

namespace sta::dds {

// A parameter error: the message starts with the parameter's name.
class ParamError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

enum class ParamType {
  number,      // a JSON number
  integer,     // a JSON integer (no fraction, no exponent form)
  target,      // a string: a target name of the server's configuration
  viewpoint,   // a string: a viewpoint name of the target in the ICD
  viewpoints,  // a non-empty list of viewpoint names
  pose,        // a row-major 4x4 rigid transform: [[r r r x], [r r r y], [r r r z], [0 0 0 1]]
  choice,      // a string, one of ParamSpec::choices
};

// A bound only the running server knows.
enum class RuntimeLimit {
  none,
  camera_exposure,  // [lo, hi] are the camera's exposure limits
  arm_max_speed,    // hi is the arm's maximum speed
};

struct Range {
  bool bounded = false;  // false: any finite number
  double lo = 0.0, hi = 0.0;
  RuntimeLimit runtime = RuntimeLimit::none;
};

struct ParamSpec {
  std::string_view name;
  ParamType type;
  bool required = false;
  std::string_view required_unless{};  // required unless this other parameter is given
  std::string_view excludes{};         // parameters (comma-separated) that may not be given with this one
  Range range{};
  std::string_view default_json{};     // the value used when absent, as JSON text, when fixed
  std::string_view default_text{};     // the default when the server decides it
  std::string_view choices{};          // choice: the values, '|'-separated
  std::string_view help{};
};

// immediate: answered at once by the server's intake thread, never queued (so that abort
// always gets through); queue / reject: a hardware job, one at a time, and what happens when
// one is running or queued (every command may override it with on_busy).
enum class BusyPolicy { immediate, queue, reject };

struct CommandSpec {
  std::string_view kind;
  BusyPolicy busy;
  std::span<const ParamSpec> params;
  std::string_view summary;  // what it does
  std::string_view result;   // what CommandResult.result_json holds
};

namespace dictionary_detail {
inline constexpr ParamSpec kExposure{.name = "exposure_us",
                                     .type = ParamType::number,
                                     .required = true,
                                     .range = {.bounded = true, .runtime = RuntimeLimit::camera_exposure},
                                     .help = "exposure time [us]"};
inline constexpr ParamSpec kTarget{.name = "target",
                                   .type = ParamType::target,
                                   .default_text = "the only configured target (required when several are)",
                                   .help = "target name (the server's configuration)"};
inline constexpr ParamSpec kSpeed{.name = "speed_m_s",
                                  .type = ParamType::number,
                                  .range = {.bounded = true, .lo = 1e-4, .runtime = RuntimeLimit::arm_max_speed},
                                  .default_text = "the configured arm.speed_m_s",
                                  .help = "flange speed [m/s]"};

// The OS slot served (targets/os_container.yaml numbers 30). Whether a target takes one is the
// server's to check (os_container requires it, the others refuse it).
inline constexpr ParamSpec kSlot{.name = "slot",
                                 .type = ParamType::integer,
                                 .range = {.bounded = true, .lo = 0, .hi = 29},
                                 .help = "os_container only, and required there: the slot being served "
                                         "(the viewpoints aim at it; the capture manifest names it)"};

inline constexpr ParamSpec kSetExposure[] = {kExposure};
inline constexpr ParamSpec kAcquire[] = {
    kTarget,
    kSlot,
    {.name = "exposure_us",
     .type = ParamType::number,
     .range = {.bounded = true, .runtime = RuntimeLimit::camera_exposure},
     .default_text = "the current exposure",
     .help = "exposure time [us], set before the frame"}};
inline constexpr ParamSpec kTargetSlot[] = {kTarget, kSlot};
inline constexpr ParamSpec kMove[] = {
    {.name = "target",
     .type = ParamType::target,
     .default_text = "the only configured target (required when several are)",
     .help = "target whose viewpoint to move to"},
    {.name = "viewpoint",
     .type = ParamType::viewpoint,
     .required = true,
     .required_unless = "T_base_flange",
     .help = "viewpoint of the target (ICD), placed at its teach point (for os_container rolled as approach rolls it)"},
    {.name = "T_base_flange",
     .type = ParamType::pose,
     .excludes = "target,viewpoint,slot",
     .help = "flange pose in the arm base frame"},
    kSpeed,
    kSlot};
inline constexpr ParamSpec kApproach[] = {kTarget,
                                          kSlot,
                                          {.name = "viewpoints",
                                           .type = ParamType::viewpoints,
                                           .default_text = "the target's ICD viewpoints, farthest first (far, intermediate, "
                                                           "close; os_lid and workbench: far, close)",
                                           .help = "viewpoints of the target (ICD), in order"},
                                          kSpeed};
inline constexpr ParamSpec kPickPlace[] = {
    {.name = "target",
     .type = ParamType::target,
     .default_text = "the only target with a placement configured",
     .help = "the target picked (os_lid): it is grasped where its newest estimate puts it"},
    kSpeed};
}  // namespace dictionary_detail

// Every command may carry on_busy; it is listed once, not in every kind.
inline constexpr ParamSpec kOnBusy{.name = "on_busy",
                                   .type = ParamType::choice,
                                   .default_text = "the kind's busy policy",
                                   .choices = "queue|reject",
                                   .help = "when a job is running or queued: queue behind it or reject"};

// Order: the order of `sta console kinds` and of docs/protocol.md's table. Motion is rejected by
// default while busy: a move queued behind other work would start from a pose the operator has
// not seen. Acquisitions and localizations queue.
inline constexpr std::array<CommandSpec, 11> kCommands = {{
    {"ping", BusyPolicy::immediate, {}, "liveness check", "`pong`, `server_id`, `server_time_ns`"},
    {"get_status", BusyPolicy::immediate, {}, "the server's state", "the status as JSON"},
    {"abort", BusyPolicy::immediate, {},
     "aborts the running job (the arm is stopped) and every queued one; each ends `aborted`", "`aborted`: the ids aborted"},
    {"shutdown", BusyPolicy::immediate, {}, "aborts like `abort`, then the server exits 0", "`aborted`: the ids aborted"},
    {"set_exposure", BusyPolicy::queue, dictionary_detail::kSetExposure, "sets the camera's exposure",
     "`exposure_us`: the exposure applied"},
    {"acquire", BusyPolicy::queue, dictionary_detail::kAcquire, "one frame at the current pose, archived",
     "`capture`, `exposures_us`, `T_base_flange`, `camera_retries` (0, or 1 when a camera timeout or loss had the "
     "frame retaken on a re-opened camera), `camera_stats` (the camera's counters: frames delivered and dropped, GigE "
     "packets missing and resent, reconnects)"},
    {"acquire_hdr", BusyPolicy::queue, dictionary_detail::kTargetSlot,
     "an auto-exposed bracket at the current pose (server/acquisition), archived",
     "`capture`, `exposures_us`, `T_base_flange`, `camera_retries` (0, or 1 when a camera timeout or loss had the "
     "bracket retaken from the start on a re-opened camera), `camera_stats` (as `acquire`)"},
    {"localize", BusyPolicy::queue, dictionary_detail::kTargetSlot,
     "a bracket at the current pose, archived and localized from exactly what the archive holds; the prior is the newest "
     "estimate of the target, else its teach point",
     "`capture`, `result` (sta-result/1), `T_base_flange`, `T_base_target_est`, `prior`, `timing_ms`, in simulation "
     "`truth`; a `sta_Localization` sample"},
    {"move", BusyPolicy::reject, dictionary_detail::kMove,
     "moves the flange to a target viewpoint or to a pose, and waits until it settles",
     "`T_base_flange` reached, `commanded_T_base_flange`"},
    {"approach", BusyPolicy::reject, dictionary_detail::kApproach,
     "moves to each viewpoint in turn and localizes there; each estimate places the next viewpoint; for os_container "
     "every viewpoint is rolled about the tool axis by the arm roll that keeps the most slots in view past the held "
     "tube (algorithms/os_container/arm_roll.hpp)",
     "`target`, `stages` (each as a localize result), `T_base_target_est`, for os_container `slot` and `roll_deg`, "
     "for os_lid `grasp`, for workbench `tube_rest` (docs/protocol.md, \"Tag boards\"); a `sta_Localization` sample per "
     "stage"},
    {"pick_place", BusyPolicy::reject, dictionary_detail::kPickPlace,
     "picks the target at the grasp pose of its newest estimate (hover above, grasp, lift) and sets it down on the "
     "configured seat (placement: in the configuration; the onto target's newest estimate if there is one): over it, "
     "then down; motion only (the arm interface has no gripper command)",
     "`target`, `onto`, `onto_pose_from`, `T_base_target_est`, `T_base_target_seat`, `moves` (each `name`, "
     "`commanded_T_base_flange`, `T_base_flange` reached)"},
}};

// nullptr when the kind is not in the dictionary.
const CommandSpec* find_command(std::string_view kind);
// "ping, get_status, ..." in dictionary order.
std::string known_kinds();
// The spec of a parameter of `spec` (on_busy included); nullptr when it has none of that name.
const ParamSpec* find_param(const CommandSpec& spec, std::string_view name);

// The bounds a RuntimeLimit stands for, from the running server; a bound left unknown is not
// checked (a console checking a sequence file knows none of them).
struct RuntimeLimits {
  std::optional<std::pair<double, double>> camera_exposure_us;
  std::optional<double> arm_max_speed_m_s;
};

// The dictionary's checks of one command's parameters, in this order: every key is a parameter
// of the kind or on_busy; required parameters are given; excluded pairs are not; each value has
// its type (a pose: 4x4 numbers; a choice: one of its values); numbers are finite and within
// their range. Throws ParamError naming the parameter. What needs the server's configuration
// (a target configured, a viewpoint in the ICD, a pose in the workspace) is the server's to check.
void check_params(const CommandSpec& spec, const nlohmann::json& params, const RuntimeLimits& limits);
// Only the type and range checks, of the keys that are parameters of the kind: what a console
// checks in a sequence file, leaving unknown and missing parameters to the server it runs
// against (which may be newer, or a test's stand-in).
void check_param_values(const CommandSpec& spec, const nlohmann::json& params, const RuntimeLimits& limits);

// The value of parameter `name`: the given one, else its default_json (null when it has none).
nlohmann::json value_or_default(const CommandSpec& spec, const nlohmann::json& params, std::string_view name);

// The busy policy of a command: its kind's, or on_busy's (checked by check_params).
BusyPolicy busy_policy(const CommandSpec& spec, const nlohmann::json& params);

std::string to_string(ParamType t);
std::string to_string(BusyPolicy p);

// The whole dictionary: as JSON (`sta console kinds --json`, for programs and web consoles),
// as the markdown table of docs/protocol.md (`--markdown`), and as text for the operator.
nlohmann::json dictionary_json();
std::string dictionary_markdown();
std::string dictionary_text();

}  // namespace sta::dds
