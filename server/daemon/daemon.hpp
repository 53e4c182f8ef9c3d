// sta-egsed's core: takes commands from the DDS Command topic, answers each with exactly one
// CommandAck and (when accepted) exactly one CommandResult, runs hardware jobs one at a time
// with a bounded queue behind them, and publishes Status, Telemetry, Progress, Event and Image.
//
// Threads: the intake thread (run()) parses, validates and answers at once what needs no
// hardware (ping, get_status, abort, shutdown), so that abort is never queued behind a job;
// the worker thread runs hardware jobs; the status and telemetry threads publish periodically.
#pragma once

#include "algorithms/model/icd_types.hpp"
#include "protocol/dds/command_dictionary.hpp"
#include "protocol/dds/messages.hpp"
#include "protocol/dds/roles.hpp"
#include "server/daemon/archive.hpp"
#include "server/daemon/command_records.hpp"
#include "server/daemon/config.hpp"
#include "server/daemon/hardware.hpp"
#include "server/daemon/peers.hpp"
#include "server/daemon/tag_board_tasks.hpp"

#include <nlohmann/json.hpp>
#include <spdlog/logger.h>

#include <atomic>
#include <condition_variable>
#include <deque>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <thread>

namespace sta::daemon {

using dds::ParamError;

class Daemon {
 public:
  // archive_faults: fault injection into the archive writer (fault tests only; empty: none).
  Daemon(DaemonConfig config, Icd icd, Hardware hardware, ArchiveFaultHooks archive_faults = {});
  ~Daemon();
  Daemon(const Daemon&) = delete;
  Daemon& operator=(const Daemon&) = delete;

  // Serves until a shutdown command or until `stop` becomes true (SIGTERM); then aborts the
  // running job, answers everything still queued, and returns.
  void run(const std::atomic<bool>& stop);

  [[nodiscard]] spdlog::logger& log() { return *log_; }

 private:
  struct Job {
    dds::Command command;
    nlohmann::json params;
    std::shared_ptr<std::atomic<bool>> abort = std::make_shared<std::atomic<bool>>(false);
    int64_t accepted_ns = 0;
  };
  struct JobOutput {
    nlohmann::json result = nlohmann::json::object();
    std::vector<std::string> archive_paths;
    bool stop_server = false;  // shutdown: stop serving once it is answered
  };
  struct JobContext {
    Job* job;
    JobOutput partial;  // stages completed so far, reported with a failed or aborted result
    ProgressFn progress;
    void check_abort() const;
  };
  // A localization at the arm's current pose: archived capture, result, the simulator's truth.
  struct LocalizeOutput {
    nlohmann::json json;
    std::string capture;
    std::optional<Pose> T_base_target_est;
    nlohmann::json board;  // tag_board_outputs of the estimate (null when none)
  };

  void handle(const dds::Command& c, dds::Role role);
  // Why `role` may not send `kind` ("role: ..."), or nothing when it may.
  [[nodiscard]] std::optional<std::string> refused_by_role(dds::Role role, const std::string& kind) const;
  void open_command_readers();
  // Status.dds_security: which the server runs, said in words.
  [[nodiscard]] std::string security_text() const;
  void answer_duplicate(const CommandRecord& r);
  void reject(const dds::Command& c, const std::string& reason);
  dds::CommandAck accept(const dds::Command& c, int32_t position);
  void finish(const dds::Command& c, dds::Outcome outcome, const std::string& error, const JobOutput& out,
              int64_t started_ns);
  void abort_all(const std::string& by, std::vector<std::string>& aborted);
  void worker_loop();
  void status_loop();
  void telemetry_loop();
  void publish_status(bool periodic = false);
  // Takes the other participants' Status samples (peers_); a conflict seen for the first time
  // stops this server commanding the hardware (aborts, rejects queued kinds), said in Event
  // and Status. (sta-egsed refuses to start on one: find_live_twin, before the hardware.)
  std::optional<std::string> poll_peers();

  // Each kind of the dictionary (protocol/dds/command_dictionary.hpp) bound to its handler:
  // `check` (may be null) adds what needs the configuration, the ICD or the hardware to the
  // dictionary's own checks (intake thread; throws ParamError); an immediate kind has `answer`
  // (intake thread), a queued one `job` (worker thread). bindings() lists them in the
  // dictionary's order, which a static_assert in daemon.cpp holds it to.
  struct Binding {
    std::string_view kind;
    void (*check)(const Daemon&, const nlohmann::json&);
    JobOutput (*answer)(Daemon&, const dds::Command&);
    JobOutput (*job)(Daemon&, JobContext&);
  };
  static constexpr std::array<Binding, dds::kCommands.size()> bindings();
  static constexpr bool bindings_match_dictionary();
  static const Binding& binding(std::string_view kind);
  [[nodiscard]] dds::RuntimeLimits runtime_limits(const dds::CommandSpec& spec, const nlohmann::json& params) const;
  void check_localizable(const nlohmann::json& p) const;
  void check_approach(const nlohmann::json& p) const;
  // The viewpoints an approach runs: the given ones, else the target's ICD viewpoints farthest first.
  std::vector<std::string> approach_viewpoints(const nlohmann::json& p, const std::string& target) const;
  // pick_place: the target picked (one with a placement configured) and its motion plan from
  // the newest estimates, every pose checked against the workspace (ParamError).
  std::string pick_target(const nlohmann::json& p) const;
  struct PickPlace {
    std::string target;
    Pose T_base_target_est;
    std::string onto_pose_from;  // "estimate" or "configuration"
    PickPlacePlan plan;
  };
  PickPlace plan_pick_place(const nlohmann::json& p) const;
  JobOutput do_set_exposure(JobContext& ctx);
  JobOutput do_acquire(JobContext& ctx, bool hdr);
  JobOutput do_move(JobContext& ctx);
  JobOutput do_localize(JobContext& ctx);
  JobOutput do_approach(JobContext& ctx);
  JobOutput do_pick_place(JobContext& ctx);
  // What a tag board's estimate gives beside its pose (docs/protocol.md, "Tag boards"): os_lid
  // the grasp pose, workbench the tube rest point in the base frame with its covariance; null
  // for the other targets.
  nlohmann::json tag_board_outputs(const std::string& target, const Pose& T_base_cam, const LocalizationResult& r) const;
  void move_and_settle(JobContext& ctx, const Pose& T_base_flange, double speed, double f0, double f1);
  // An arm error during a move: stops the arm when the controller did not halt it itself,
  // logs it (Event), and throws it again with what was done and when.
  [[noreturn]] void stop_after_arm_error(const ArmError& e, std::chrono::steady_clock::time_point move_started);
  LocalizeOutput localize_here(JobContext& ctx, const std::string& target, std::optional<int> slot,
                               const std::string& label, const Pose& prior_T_base_target, double f0, double f1);
  // camera_ms: the camera's own time in it (TimedCamera).
  // A bracket (or frame) lost to a camera `disconnected` or `timeout`, or whose frames say an
  // exposure was not applied, is retaken from the start once, on a re-opened camera (a
  // bracket never mixes frames of two connections);
  // camera_retries: how many times.
  std::vector<FrameToArchive> acquire_frames(JobContext& ctx, bool hdr, double f0, double f1, double* camera_ms = nullptr,
                                             int* camera_retries = nullptr);
  // Worker thread only (the camera's one user): re-opens a camera that reported
  // `disconnected`; true when it is open. The worker also calls it every heartbeat while idle.
  bool reconnect_camera(bool force = false);
  // reconnect_camera, or CameraError `disconnected` naming the camera.
  void require_camera(bool force = false);
  void note_camera_error(const CameraError& e);
  // Worker thread only (the arm's one commander): the arm's heartbeat is heard again after a
  // loss (the telemetry thread noticed). Clears the latch the loss left - the emergency stop
  // this server sent because it lost the controller, or the controller's own link-loss fault -
  // and nothing else (a collision fault or someone else's e-stop stays for the operator), then
  // says what it found and did (Event, Status). Called while idle and before every move.
  void resync_arm();
  // arm_health_, arm_lost_at_, arm_back_ and a failed transport (arm_link_) from a look at the
  // arm's telemetry and transport (mutex_ held): the telemetry thread's every period, and
  // resync_arm's and reopen_arm's when they are done.
  void note_arm_locked(const ArmTelemetry& tel, const std::string& transport_error);
  // Worker thread only: re-opens the arm's transport after it failed (read or write error,
  // peer closed), each try after a back-off (kArmReopenFirst, doubling to kArmReopenMax);
  // `now` tries at once. True when the link works.
  bool reopen_arm(bool now = false);
  // reopen_arm(true), or ArmError `transport` saying the link is down and being re-opened.
  void require_arm_link();
  void log_retake(JobContext& ctx, bool hdr, double f0, const std::string& why);
  void publish_image(const std::string& command_id, const FrameToArchive& f);
  // The typed sta_Localization sample beside the JSON result (never fails a command).
  void publish_localization(const std::string& command_id, const std::string& viewpoint, const std::string& capture,
                            const LocalizationResult& result, const std::optional<Pose>& T_base_target);
  void image_loop();

  std::string target_param(const nlohmann::json& p) const;
  // The OS slot served: required for a target whose viewpoints aim at a slot (os_container),
  // refused for the others (ParamError naming `slot`).
  std::optional<int> slot_param(const nlohmann::json& p, const std::string& target) const;
  void check_target_and_slot(const nlohmann::json& p) const;
  // The roll added to every viewpoint of `target` serving `slot` (os_container: the arm roll
  // that keeps the most slots visible past the held tube; 0 otherwise), computed once per slot.
  double arm_roll_deg(const std::string& target, std::optional<int> slot) const;
  Pose viewpoint_T_base_flange(const Pose& T_base_target, const std::string& target, const std::string& viewpoint,
                               std::optional<int> slot) const;
  Pose move_pose(const nlohmann::json& p) const;
  double speed_param(const nlohmann::json& p) const;
  [[nodiscard]] nlohmann::json status_json() const;
  // In simulation the camera's true pose; otherwise the telemetry's.
  [[nodiscard]] Pose true_T_base_cam(const Pose& telemetry_T_base_cam) const;

  DaemonConfig config_;
  Icd icd_;
  std::chrono::steady_clock::time_point started_;
  dds::Participant participant_;  // before the logger: its Event sink writes through it
  std::shared_ptr<spdlog::logger> log_;
  Hardware hw_;
  Archive archive_;
  // One Command reader per role partition (the role is the partition a command came in);
  // the default partition only without DDS Security. Woken together by one waitset.
  struct RoleReader {
    dds::Role role;
    dds::Reader<dds::Command> reader;
  };
  std::vector<RoleReader> command_readers_;
  dds::WaitSet command_waitset_;
  dds::Writer<dds::CommandAck> acks_;
  dds::Writer<dds::CommandResult> results_;
  dds::Writer<dds::Progress> progress_;
  dds::Writer<dds::Status> status_;
  dds::Writer<dds::Telemetry> telemetry_;
  dds::Writer<dds::Image> images_;
  dds::Writer<dds::Localization> localizations_;
  dds::Reader<dds::Status> peer_status_;  // other participants' Status only (ignore_local)

  mutable std::mutex mutex_;  // guards everything below
  std::condition_variable cv_;
  std::deque<Job> queue_;
  std::optional<Job> active_;
  // Enough for duplicate-id answers: 4x the consoles' answer history (keep-last 256).
  // Persisted as <archive>/commands.jsonl.
  static constexpr size_t kCommandRecordWindow = 1024;
  CommandRecords records_;
  ServerPeers peers_;
  std::string conflict_;  // non-empty: another server has this server_id; no hardware commands
  std::map<std::string, Pose> estimated_T_base_target_;  // newest successful estimate per target
  mutable std::map<int, double> arm_roll_deg_;           // by slot, filled on first use
  dds::ServerState state_ = dds::ServerState::starting;
  bool stopping_ = false;
  uint64_t heartbeat_seq_ = 0;
  uint64_t executed_ = 0;
  double exposure_us_ = 0.0;
  std::string camera_health_ = "ok", arm_health_ = "ok";
  std::optional<std::chrono::steady_clock::time_point> camera_lost_at_;  // worker thread
  // The arm link: when the controller's heartbeat stopped (the telemetry thread sets it), whether
  // it is heard again and awaits resync_arm(), and whether the server latched an emergency stop
  // because of it (stop_after_arm_error).
  std::optional<std::chrono::steady_clock::time_point> arm_lost_at_;
  bool arm_back_ = false;
  bool arm_estop_by_server_ = false;
  // A failed arm transport (the telemetry thread notices it; the worker re-opens it).
  static constexpr std::chrono::milliseconds kArmReopenFirst{100}, kArmReopenMax{2000};
  struct ArmLinkFailure {
    std::chrono::steady_clock::time_point since, next_try;
    std::chrono::milliseconds backoff = kArmReopenFirst;
    std::string error, last_try_error;
    int tries = 0;
  };
  std::optional<ArmLinkFailure> arm_link_;

  // Live frames go out from their own thread: a slow display throttles the Image writer,
  // never a job. A newer frame replaces one still waiting (the display wants the newest).
  std::mutex image_mutex_;
  std::condition_variable image_cv_;
  std::optional<dds::Image> pending_image_;
  bool image_stop_ = false;
  uint64_t image_frame_id_ = 0;

  std::thread worker_, status_thread_, telemetry_thread_, image_thread_;
};

}  // namespace sta::daemon
