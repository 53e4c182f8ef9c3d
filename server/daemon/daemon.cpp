#include "server/daemon/daemon.hpp"

#include "algorithms/common/clock.hpp"
#include "algorithms/geometry/pose.hpp"
#include "algorithms/geometry/viewpoint.hpp"
#include "algorithms/os_container/arm_roll.hpp"
#include "drivers/camera/timed_camera.hpp"
#include "server/acquisition/exposure_sequencer.hpp"
#include "server/daemon/event_log.hpp"

#include <fmt/core.h>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>
#include <future>
#include <limits>

namespace sta::daemon {

using json = nlohmann::json;
using namespace std::chrono_literals;

namespace {

dds::ArmState to_dds(ArmState s) {
  switch (s) {
    case ArmState::idle: return dds::ArmState::idle;
    case ArmState::moving: return dds::ArmState::moving;
    case ArmState::fault: return dds::ArmState::fault;
    case ArmState::estopped: return dds::ArmState::estopped;
    case ArmState::disconnected: return dds::ArmState::disconnected;
  }
  return dds::ArmState::disconnected;
}

// An Eigen matrix into a DDS array, row by row (the IDL's layout for poses and covariances).
template <class M, class A>
void row_major(const M& m, A& to) {
  for (Eigen::Index r = 0; r < m.rows(); ++r)
    for (Eigen::Index c = 0; c < m.cols(); ++c) to[static_cast<size_t>(r * m.cols() + c)] = m(r, c);
}

std::string ns_text(int64_t ns) { return fmt::format("{:.1f} ms", static_cast<double>(ns) / 1e6); }

}  // namespace

Pose Daemon::true_T_base_cam(const Pose& telemetry_T_base_cam) const {
  return hw_.true_T_base_flange ? Pose(hw_.true_T_base_flange() * hw_.hand_eye.T_flange_cam) : telemetry_T_base_cam;
}

void Daemon::JobContext::check_abort() const {
  if (job->abort->load()) throw Aborted("aborted");
}

Daemon::Daemon(DaemonConfig config, Icd icd, Hardware hardware, ArchiveFaultHooks archive_faults)
    : config_(std::move(config)),
      icd_(std::move(icd)),
      started_(std::chrono::steady_clock::now()),
      participant_(config_.dds_domain, config_.dds_config.string()),
      log_(make_event_logger(participant_, config_.server_id)),
      hw_(std::move(hardware)),
      archive_(config_.archive_dir, [this](const std::string& notice) { log_->warn("{}", notice); }),
      command_waitset_(participant_),
      acks_(participant_),
      results_(participant_),
      progress_(participant_),
      status_(participant_),
      telemetry_(participant_),
      images_(participant_),
      localizations_(participant_),
      peer_status_(participant_, dds::TopicTraits<dds::Status>::qos().ignore_local()),
      records_(kCommandRecordWindow, config_.archive_dir / "commands.jsonl",
               [this](const std::string& e) { log_->error("{}", e); }),
      peers_(config_.server_id, dds::now_ns(),
             std::chrono::duration_cast<std::chrono::steady_clock::duration>(
                 std::chrono::duration<double>(3 * config_.heartbeat_s + 1.0))) {
  archive_.set_fault_hooks(std::move(archive_faults));
  open_command_readers();
  const auto& rec = archive_.recovery();
  if (rec.created) log_->warn("{}", archive_.health());
  if (rec.removed_partial + rec.indexed_missing + rec.dropped_stale > 0)
    log_->warn("archive {}: removed {} interrupted capture(s), indexed {} unindexed capture(s), dropped {} index line(s) "
               "into index.quarantine.jsonl",
               archive_.dir().string(), rec.removed_partial, rec.indexed_missing, rec.dropped_stale);
  for (const auto& note : rec.notes) log_->warn("archive {}: quarantined {}", archive_.dir().string(), note);
  // The answer history of the run before (and "lost with the server" for what it was running)
  // for consoles that collect an answer after the restart.
  const auto& loaded = records_.loaded();
  for (const auto& line : loaded.skipped) log_->warn("command records: skipped {}", line);
  for (const auto& id : loaded.lost) log_->warn("command {} was in flight when the server stopped: answered as lost", id);
  if (loaded.records > 0) log_->info("command records: {} id(s) of earlier runs known again", loaded.records);
  for (const auto& r : records_.newest(dds::kAnswerHistory)) {
    if (!r.ack.command_id.empty()) acks_.write(r.ack);
    if (r.result) results_.write(*r.result);
  }
  exposure_us_ = hw_.camera->set_exposure_us(config_.acquisition.exposure_us);
  {
    std::lock_guard lock(mutex_);
    state_ = dds::ServerState::idle;
  }
  log_->info("sta-egsed {} up: domain {}, camera {}, arm {}, archive {}, config digest {}", config_.server_id,
             config_.dds_domain, config_.camera.backend, config_.arm.backend, archive_.dir().string(), config_.digest);
  worker_ = std::thread([this] { worker_loop(); });
  status_thread_ = std::thread([this] { status_loop(); });
  telemetry_thread_ = std::thread([this] { telemetry_loop(); });
  image_thread_ = std::thread([this] { image_loop(); });
  publish_status();
}

Daemon::~Daemon() {
  {
    std::lock_guard lock(mutex_);
    stopping_ = true;
    if (active_) active_->abort->store(true);
  }
  cv_.notify_all();
  {
    std::lock_guard lock(image_mutex_);
    image_stop_ = true;
  }
  image_cv_.notify_all();
  for (auto* t : {&worker_, &status_thread_, &telemetry_thread_, &image_thread_})
    if (t->joinable()) t->join();
}

void Daemon::run(const std::atomic<bool>& stop) {
  for (;;) {
    {
      std::lock_guard lock(mutex_);
      if (stopping_) break;
    }
    if (stop.load()) {
      log_->info("termination requested: aborting the running job and shutting down");
      std::vector<std::string> aborted;
      abort_all("SIGTERM", aborted);
      std::lock_guard lock(mutex_);
      stopping_ = true;
      break;
    }
    command_waitset_.wait(100ms);
    for (auto& rr : command_readers_)
      for (const auto& c : rr.reader.take()) {
        try {
          handle(c, rr.role);
        } catch (const std::exception& e) {
          // A bug in handling one command must not take the server down.
          log_->error("command {} ({}): internal error: {}", c.command_id, c.kind, e.what());
        }
      }
  }
  {
    std::lock_guard lock(mutex_);
    state_ = dds::ServerState::shutting_down;
  }
  publish_status();
  cv_.notify_all();
  if (worker_.joinable()) worker_.join();
  if (hw_.arm) {
    try {
      hw_.arm->stop();
    } catch (const std::exception& e) {
      log_->warn("arm stop at shutdown: {}", e.what());
    }
  }
  log_->info("sta-egsed {} stopped", config_.server_id);
}

std::string Daemon::security_text() const {
  if (participant_.secure())
    return "on: authenticated participants only; commands by role partition (operator: every kind; sequencer: " +
           std::to_string(config_.sequencer_kinds.size()) + " kinds; observers write nothing)";
  return "off: any participant on domain " + std::to_string(config_.dds_domain) +
         " may command this server (development configuration)";
}

void Daemon::open_command_readers() {
  std::vector<dds::Role> roles = {dds::Role::operator_, dds::Role::sequencer};
  // Without DDS Security nobody is authenticated, so the default partition (every console
  // that names no role) is served as before; the role partitions still limit their kinds.
  if (!participant_.secure()) roles.insert(roles.begin(), dds::Role::development);
  for (const dds::Role r : roles) {
    command_readers_.push_back(
        {r, dds::Reader<dds::Command>(participant_, dds::TopicTraits<dds::Command>::qos().partition(dds::command_partition(r)))});
    command_waitset_.attach(command_readers_.back().reader.condition(), static_cast<dds_attach_t>(r));
  }
  if (participant_.secure())
    log_->info("DDS SECURITY ON ({}): {}", config_.dds_config.string(), security_text());
  else
    log_->warn("DDS SECURITY OFF ({}): {}", config_.dds_config.string(), security_text());
}

std::optional<std::string> Daemon::refused_by_role(dds::Role role, const std::string& kind) const {
  if (role != dds::Role::sequencer) return std::nullopt;  // operator and development: every kind
  const auto& allowed = config_.sequencer_kinds;
  if (std::find(allowed.begin(), allowed.end(), kind) != allowed.end()) return std::nullopt;
  std::string list;
  for (const auto& k : allowed) list += (list.empty() ? "" : ", ") + k;
  return "role: the sequencer role may not send " + kind + " (dds.sequencer_kinds: " + list + ")";
}

void Daemon::handle(const dds::Command& c, dds::Role role) {
  if (!c.server_id.empty() && c.server_id != config_.server_id) return;  // another server's: not ours to answer
  {
    std::unique_lock lock(mutex_);
    if (const CommandRecord* rec = records_.find(c.command_id); rec && c.sent_ns != 0 && rec->ack.command_sent_ns == c.sent_ns) {
      // The same write again: the console's Command history, delivered when our reader matched
      // it again (a link back, a restart). It was answered, and the answers are in their own
      // history: nothing to run or to say.
      lock.unlock();
      log_->info("command {} from {}: the same write delivered again (the console's history after a new match): "
                 "answered before, ignored",
                 c.command_id, c.console_id);
      return;
    }
  }
  log_->info("command {} from {} ({}): {} {}", c.command_id, c.console_id, dds::role_name(role), c.kind, c.params_json);
  if (c.command_id.empty()) {
    log_->warn("command without command_id from '{}' ignored: nothing can answer it", c.console_id);
    return;
  }
  {
    std::unique_lock lock(mutex_);
    if (const CommandRecord* rec = records_.find(c.command_id)) {
      const CommandRecord r = *rec;
      lock.unlock();
      answer_duplicate(r);
      return;
    }
  }
  // A command that waited longer than its lifespan to arrive (a console whose clock is behind,
  // a DDS without lifespan QoS) is refused, not run late.
  if (const int64_t age_ns = dds::now_ns() - c.sent_ns; c.sent_ns > 0 && age_ns > std::chrono::nanoseconds(dds::kCommandLifespan).count())
    return reject(c, fmt::format("expired: written {:.1f} s ago by the console's clock, past the {} s a command may wait to be "
                                 "delivered; not run (send it again to run it)",
                                 static_cast<double>(age_ns) / 1e9, dds::kCommandLifespan.count()));
  const dds::CommandSpec* spec = dds::find_command(c.kind);
  if (spec == nullptr) return reject(c, "unknown command kind '" + c.kind + "' (known: " + dds::known_kinds() + ")");
  if (const auto why = refused_by_role(role, c.kind)) return reject(c, *why);
  json params = json::parse(c.params_json.empty() ? "{}" : c.params_json, nullptr, false);
  if (params.is_discarded() || !params.is_object()) return reject(c, "params_json: expected a JSON object");
  const Binding& bound = binding(c.kind);
  try {
    dds::check_params(*spec, params, runtime_limits(*spec, params));
    if (bound.check) bound.check(*this, params);
  } catch (const std::exception& e) {
    return reject(c, c.kind + ": " + e.what());
  }
  const dds::BusyPolicy policy = dds::busy_policy(*spec, params);
  {
    std::unique_lock lock(mutex_);
    const std::string conflict = conflict_;
    const auto others = peers_.others(std::chrono::steady_clock::now());
    lock.unlock();
    if (!conflict.empty() && policy != dds::BusyPolicy::immediate)
      return reject(c, "this server no longer commands the hardware: " + conflict);
    if (c.server_id.empty() && !others.empty()) {
      std::string list;
      for (const auto& id : others) list += (list.empty() ? "" : ", ") + id;
      return reject(c, fmt::format("server_id: the command names no server, and other servers share DDS domain {} ({}): "
                                   "name one (sta-console --server ID); this is {}",
                                   config_.dds_domain, list, config_.server_id));
    }
  }

  const int64_t t0 = dds::now_ns();
  if (policy == dds::BusyPolicy::immediate) {
    accept(c, 0);
    const JobOutput out = bound.answer(*this, c);
    finish(c, dds::Outcome::succeeded, "", out, t0);
    if (out.stop_server) {
      std::lock_guard lock(mutex_);
      stopping_ = true;
    }
    return;
  }

  std::unique_lock lock(mutex_);
  if (stopping_) {
    lock.unlock();
    return reject(c, "server is shutting down");
  }
  const bool busy = active_.has_value() || !queue_.empty();
  if (busy && policy == dds::BusyPolicy::reject) {
    const std::string running = active_ ? active_->command.command_id + " (" + active_->command.kind + ")" : "queued work";
    lock.unlock();
    return reject(c, "busy: running " + running + "; " + c.kind + " is not queued (on_busy=reject)");
  }
  if (busy && static_cast<int>(queue_.size()) >= config_.queue_depth) {
    lock.unlock();
    return reject(c, fmt::format("busy: the queue is full ({} waiting)", config_.queue_depth));
  }
  const auto position = static_cast<int32_t>(queue_.size() + (active_ ? 1 : 0));
  Job job{c, params};
  job.accepted_ns = t0;
  // The ack goes out before the worker can see the job, so that it precedes the result.
  lock.unlock();
  accept(c, position);
  lock.lock();
  queue_.push_back(std::move(job));
  lock.unlock();
  cv_.notify_all();
  publish_status();
}

void Daemon::answer_duplicate(const CommandRecord& r) {
  log_->warn("command {} seen before: answered from the record, not executed again", r.ack.command_id);
  auto ack = r.ack;
  ack.duplicate = true;
  acks_.write(ack);
  if (r.result) {
    auto res = *r.result;
    res.duplicate = true;
    results_.write(res);
  }
}

void Daemon::reject(const dds::Command& c, const std::string& reason) {
  const dds::CommandAck ack{c.command_id, c.console_id, c.kind, false, reason, -1, false, dds::now_ns(), c.sent_ns};
  {
    std::lock_guard lock(mutex_);
    if (!c.command_id.empty()) records_.add(ack);
  }
  log_->warn("command {} rejected: {}", c.command_id, reason);
  acks_.write(ack);
}

dds::CommandAck Daemon::accept(const dds::Command& c, int32_t position) {
  const dds::CommandAck ack{c.command_id, c.console_id, c.kind, true, "", position, false, dds::now_ns(), c.sent_ns};
  {
    std::lock_guard lock(mutex_);
    records_.add(ack);
  }
  acks_.write(ack);
  return ack;
}

void Daemon::finish(const dds::Command& c, dds::Outcome outcome, const std::string& error, const JobOutput& out,
                    int64_t started_ns) {
  dds::CommandResult r;
  r.command_id = c.command_id;
  r.console_id = c.console_id;
  r.kind = c.kind;
  r.outcome = outcome;
  r.error = error;
  r.result_json = out.result.dump();
  for (const auto& p : out.archive_paths) r.archive_path += (r.archive_path.empty() ? "" : ";") + p;
  r.started_ns = started_ns;
  r.finished_ns = dds::now_ns();
  r.command_sent_ns = c.sent_ns;
  {
    std::lock_guard lock(mutex_);
    records_.set_result(r);
  }
  results_.write(r);
  if (outcome == dds::Outcome::succeeded)
    log_->info("command {} ({}) succeeded in {}", c.command_id, c.kind, ns_text(r.finished_ns - started_ns));
  else
    log_->warn("command {} ({}) {}: {}", c.command_id, c.kind, dds::to_string(outcome), error);
}

void Daemon::abort_all(const std::string& by, std::vector<std::string>& aborted) {
  std::deque<Job> dropped;
  {
    std::lock_guard lock(mutex_);
    if (active_) {
      active_->abort->store(true);
      aborted.push_back(active_->command.command_id);
    }
    dropped.swap(queue_);
  }
  // Stop the arm at once from this thread: the worker may be blocked waiting for a move.
  if (hw_.arm) {
    try {
      hw_.arm->stop();
    } catch (const std::exception& e) {
      log_->error("abort: arm stop failed: {}", e.what());
    }
  }
  for (const auto& j : dropped) {
    aborted.push_back(j.command.command_id);
    finish(j.command, dds::Outcome::aborted, "aborted by " + by + " before it started", {}, j.accepted_ns);
  }
  if (!aborted.empty()) log_->warn("abort by {}: {} command(s) aborted", by, aborted.size());
  publish_status();
}

void Daemon::worker_loop() {
  for (;;) {
    Job job;
    {
      std::unique_lock lock(mutex_);
      // While idle, a lost camera is re-opened every heartbeat: Status says when it is back.
      // An arm heard again after a loss is resynchronised at once; a failed arm transport is
      // re-opened at its back-off.
      const auto period = std::chrono::duration_cast<std::chrono::steady_clock::duration>(
          std::chrono::duration<double>(config_.heartbeat_s));
      for (;;) {
        const auto now = std::chrono::steady_clock::now();
        const auto until = arm_link_ ? std::min(now + period, arm_link_->next_try) : now + period;
        const auto reopen_due = [&] { return arm_link_ && std::chrono::steady_clock::now() >= arm_link_->next_try; };
        const bool woken = cv_.wait_until(lock, until, [&] { return stopping_ || !queue_.empty() || arm_back_ || reopen_due(); });
        if (const bool reopen = reopen_due(); !stopping_ && (arm_back_ || reopen)) {
          lock.unlock();
          if (reopen) reopen_arm();
          else resync_arm();
          lock.lock();
          continue;
        }
        if (woken) break;
        if (camera_lost_at_) {
          lock.unlock();
          reconnect_camera();
          lock.lock();
        }
      }
      if (queue_.empty()) return;  // stopping with nothing left
      active_ = std::move(queue_.front());
      queue_.pop_front();
      job = *active_;
      state_ = dds::ServerState::busy;
    }
    publish_status();
    const int64_t started = dds::now_ns();
    JobContext ctx{&job, {}, [&](const std::string& stage, double fraction, const std::string& message) {
                     progress_.write({job.command.command_id, stage, fraction, message, dds::now_ns()});
                   }};
    dds::Outcome outcome = dds::Outcome::succeeded;
    std::string error;
    JobOutput out;
    try {
      ctx.check_abort();
      out = binding(job.command.kind).job(*this, ctx);
    } catch (const Aborted&) {
      outcome = dds::Outcome::aborted;
      error = "aborted during " + job.command.kind;
      out = ctx.partial;
    } catch (const std::exception& e) {
      // An abort that surfaces as a driver error (a stopped move) is still an abort.
      outcome = job.abort->load() ? dds::Outcome::aborted : dds::Outcome::failed;
      error = e.what();
      out = ctx.partial;
    }
    finish(job.command, outcome, error, out, started);
    {
      std::lock_guard lock(mutex_);
      active_.reset();
      ++executed_;
      state_ = stopping_ ? dds::ServerState::shutting_down
                         : (queue_.empty() ? dds::ServerState::idle : dds::ServerState::busy);
    }
    publish_status();
  }
}

void Daemon::status_loop() {
  const auto period = std::chrono::duration_cast<std::chrono::steady_clock::duration>(
      std::chrono::duration<double>(config_.heartbeat_s));
  auto next = std::chrono::steady_clock::now() + period;
  std::unique_lock lock(mutex_);
  while (!cv_.wait_until(lock, next, [&] { return stopping_; })) {
    lock.unlock();
    poll_peers();
    publish_status(true);
    lock.lock();
    next += period;
  }
}

void Daemon::telemetry_loop() {
  const auto period = std::chrono::duration_cast<std::chrono::steady_clock::duration>(
      std::chrono::duration<double>(1.0 / config_.telemetry_hz));
  auto next = std::chrono::steady_clock::now();
  uint64_t seq = 0;
  std::unique_lock lock(mutex_);
  for (;;) {
    next += period;
    if (cv_.wait_until(lock, next, [&] { return stopping_; })) return;
    const double exposure = exposure_us_;
    lock.unlock();
    dds::Telemetry t;
    t.server_id = config_.server_id;
    const auto tel = hw_.arm->telemetry();
    row_major(tel.T_base_flange.matrix(), t.T_base_flange);
    t.arm_state = to_dds(tel.state);
    t.arm_fault_code = tel.fault_code;
    t.exposure_us = exposure;
    t.seq = ++seq;
    t.stamp_ns = dds::now_ns();
    telemetry_.write(t);
    lock.lock();
    // Read under the lock: a re-open the worker finished is never undone by a stale look.
    note_arm_locked(tel, hw_.arm->transport_error());
  }
}

void Daemon::note_arm_locked(const ArmTelemetry& tel, const std::string& transport_error) {
  const auto now = std::chrono::steady_clock::now();
  if (!transport_error.empty() && !arm_link_) {
    arm_link_ = ArmLinkFailure{now, now + kArmReopenFirst, kArmReopenFirst, transport_error, {}, 0};
    log_->error("arm: the link to the controller failed: {}; serving on without the arm, re-opening the link "
                "(first try in {} ms, then backing off to every {} ms)",
                transport_error, kArmReopenFirst.count(), kArmReopenMax.count());
    cv_.notify_all();  // the worker re-opens it
  }
  const auto since = [&](auto t) { return std::chrono::duration<double>(now - t).count(); };
  if (tel.state == ArmState::disconnected) {
    if (!arm_lost_at_) arm_lost_at_ = now;
  } else if (arm_lost_at_ && !arm_back_) {
    arm_back_ = true;  // heard again: the worker resynchronises
    cv_.notify_all();
  }
  if (arm_link_)
    arm_health_ = fmt::format("disconnected: the link to the arm controller failed {:.1f} s ago ({}); re-opening it, "
                              "{} tries so far{}",
                              since(arm_link_->since), arm_link_->error, arm_link_->tries,
                              arm_link_->last_try_error.empty() ? "" : " (last: " + arm_link_->last_try_error + ")");
  else if (tel.state == ArmState::disconnected)
    arm_health_ = fmt::format("disconnected: no heartbeat from the arm controller for {:.1f} s", since(*arm_lost_at_));
  else if (tel.state == ArmState::fault || tel.state == ArmState::estopped)
    arm_health_ = fmt::format("{} (fault code {})", to_string(tel.state), tel.fault_code);
  else
    arm_health_ = "ok";
}

void Daemon::publish_status(bool periodic) {
  dds::Status s;
  s.periodic = periodic;
  {
    std::lock_guard lock(mutex_);
    s.server_id = config_.server_id;
    s.state = state_;
    if (active_) {
      s.active_command = active_->command.command_id;
      s.active_kind = active_->command.kind;
    }
    for (const auto& j : queue_) s.queued_commands.push_back(j.command.command_id);
    s.camera_health = conflict_.empty() ? camera_health_ : "not commanded: " + conflict_;
    s.arm_health = conflict_.empty() ? arm_health_ : "not commanded: " + conflict_;
    s.config_digest = config_.digest;
    s.archive_dir = archive_.dir().string();
    s.heartbeat_seq = ++heartbeat_seq_;
    s.commands_executed = executed_;
  }
  s.dds_security = security_text();
  s.archive_health = archive_.health();
  s.heartbeat_s = config_.heartbeat_s;
  s.arm_state = to_dds(hw_.arm->telemetry().state);
  s.uptime_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - started_).count();
  s.stamp_ns = dds::now_ns();
  status_.write(s);
}

std::optional<std::string> Daemon::poll_peers() {
  const auto seen = peer_status_.take();
  std::unique_lock lock(mutex_);
  for (const auto& s : seen) peers_.observe(s, std::chrono::steady_clock::now());
  const auto conflict = peers_.conflict();
  if (!conflict || !conflict_.empty()) return conflict;
  conflict_ = *conflict;
  lock.unlock();
  log_->error("{}: this server stops commanding the hardware (running and queued commands aborted, new ones rejected); "
              "stop one of the two servers",
              *conflict);
  std::vector<std::string> aborted;
  abort_all("server_id conflict", aborted);
  return conflict;
}

json Daemon::status_json() const {
  std::lock_guard lock(mutex_);
  json q = json::array();
  for (const auto& j : queue_) q.push_back(j.command.command_id);
  return {{"server_id", config_.server_id},
          {"state", dds::to_string(state_)},
          {"active_command", active_ ? active_->command.command_id : ""},
          {"queued_commands", q},
          {"camera", {{"backend", config_.camera.backend}, {"health", camera_health_}, {"exposure_us", exposure_us_}}},
          {"arm", {{"backend", config_.arm.backend}, {"health", arm_health_}}},
          {"archive_dir", archive_.dir().string()},
          {"archive_health", archive_.health()},
          {"server_id_conflict", conflict_},
          {"config_digest", config_.digest},
          {"dds_security", security_text()},
          {"commands_executed", executed_},
          {"uptime_s", std::chrono::duration<double>(std::chrono::steady_clock::now() - started_).count()}};
}

// ---- parameters -------------------------------------------------------------------------

std::string Daemon::target_param(const json& p) const {
  std::string target;
  if (!p.contains("target")) {
    if (config_.taught_T_base_target.size() != 1)
      throw ParamError("target: missing required parameter (several targets are configured)");
    return config_.taught_T_base_target.begin()->first;
  }
  if (!p["target"].is_string()) throw ParamError("target: expected a target name");
  target = p["target"].get<std::string>();
  if (!config_.taught_T_base_target.count(target)) {
    std::string list;
    for (const auto& [name, pose] : config_.taught_T_base_target) list += (list.empty() ? "" : ", ") + name;
    throw ParamError("target: '" + target + "' is not configured (configured: " + list + ")");
  }
  return target;
}

std::optional<int> Daemon::slot_param(const json& p, const std::string& target) const {
  const auto vps = icd_.viewpoints.targets.find(target);
  const bool aims_at_slot = vps != icd_.viewpoints.targets.end() && vps->second.aim == "slot";
  if (!aims_at_slot) {
    if (p.contains("slot")) throw ParamError("slot: only os_container takes a slot, not target '" + target + "'");
    return std::nullopt;
  }
  const int n = icd_.os_container.slot_count();
  if (!p.contains("slot"))
    throw ParamError(fmt::format("slot: missing required parameter for target {} (the slot being served, 0-{})", target, n - 1));
  // The dictionary has checked that it is an integer in its range; the ICD's count is the authority.
  const int slot = p["slot"].get<int>();
  if (slot < 0 || slot >= n)
    throw ParamError(fmt::format("slot: {} is out of range: {} has slots 0-{}", slot, target, n - 1));
  return slot;
}

void Daemon::check_target_and_slot(const json& p) const { (void)slot_param(p, target_param(p)); }

double Daemon::arm_roll_deg(const std::string& target, std::optional<int> slot) const {
  if (target != "os_container" || !slot) return 0.0;
  {
    std::lock_guard lock(mutex_);
    if (auto it = arm_roll_deg_.find(*slot); it != arm_roll_deg_.end()) return it->second;
  }
  const double roll = os_container::choose_arm_roll(icd_, *slot).roll_deg;  // pure: computed outside the lock
  std::lock_guard lock(mutex_);
  arm_roll_deg_[*slot] = roll;
  return roll;
}

Pose Daemon::viewpoint_T_base_flange(const Pose& T_base_target, const std::string& target, const std::string& viewpoint,
                                     std::optional<int> slot) const {
  return T_base_target * viewpoint_T_target_flange(icd_, target, viewpoint, slot, arm_roll_deg(target, slot));
}

// The dictionary has checked its range against runtime_limits().
double Daemon::speed_param(const json& p) const { return p.value("speed_m_s", config_.arm.speed_m_s); }

// The dictionary has checked that exactly one of T_base_flange and viewpoint is given.
Pose Daemon::move_pose(const json& p) const {
  Pose T;
  if (p.contains("T_base_flange")) {
    try {
      T = pose_from_json(p["T_base_flange"], "T_base_flange");
    } catch (const CaptureError& e) {
      throw ParamError(e.what());
    }
  } else {
    const auto target = target_param(p);
    const auto slot = slot_param(p, target);
    const auto vp = p["viewpoint"].get<std::string>();
    try {
      T = viewpoint_T_base_flange(config_.taught_T_base_target.at(target), target, vp, slot);
    } catch (const std::invalid_argument& e) {
      throw ParamError(std::string("viewpoint: ") + e.what());
    }
  }
  // Checked along the straight path from where the arm is now: motion is refused while busy,
  // so this is where the move will start.
  if (const auto why = path_violation(hw_.arm->limits(), hw_.arm->telemetry().T_base_flange.translation(), T); !why.empty())
    throw ParamError("the pose is outside the arm workspace: " + why);
  return T;
}

// Only the limits of the parameters given: a ping never asks the camera (which the worker may
// be using) for anything.
dds::RuntimeLimits Daemon::runtime_limits(const dds::CommandSpec& spec, const json& params) const {
  dds::RuntimeLimits limits;
  for (const auto& p : spec.params) {
    if (!params.contains(std::string(p.name))) continue;
    if (p.range.runtime == dds::RuntimeLimit::camera_exposure && !limits.camera_exposure_us) {
      const auto info = hw_.camera->info();
      limits.camera_exposure_us = std::pair{info.exposure_min_us, info.exposure_max_us};
    }
    if (p.range.runtime == dds::RuntimeLimit::arm_max_speed) limits.arm_max_speed_m_s = hw_.arm->limits().max_speed_m_s;
  }
  return limits;
}

void Daemon::check_localizable(const json& p) const {
  const auto target = target_param(p);
  if (!hw_.localizers.count(target)) throw ParamError("target: no localizer for '" + target + "' in this build");
  (void)slot_param(p, target);
}

void Daemon::check_approach(const json& p) const {
  check_localizable(p);
  const auto target = target_param(p);
  const auto& named = icd_.viewpoints.targets.at(target).named;
  const auto viewpoints = approach_viewpoints(p, target);
  for (const auto& v : viewpoints)
    if (!named.count(v)) {
      std::string list;
      for (const auto& n : approach_viewpoints(json::object(), target)) list += (list.empty() ? "" : ", ") + n;
      throw ParamError("viewpoints: '" + v + "' is not a viewpoint of " + target + " (its viewpoints: " + list + ")");
    }
  // The first viewpoint comes from the taught pose: it must be reachable.
  json first = {{"target", target}, {"viewpoint", viewpoints[0]}};
  if (p.contains("slot")) first["slot"] = p["slot"];
  (void)move_pose(first);
}

std::vector<std::string> Daemon::approach_viewpoints(const json& p, const std::string& target) const {
  std::vector<std::string> out;
  const json given = dds::value_or_default(*dds::find_command("approach"), p, "viewpoints");
  if (!given.is_null()) {
    for (const auto& v : given) out.push_back(v.get<std::string>());
    return out;
  }
  // The ICD's own: the Bit Carousel and the OS have three, the tag boards two.
  const auto& named = icd_.viewpoints.targets.at(target).named;
  for (const auto& [name, vp] : named) out.push_back(name);
  std::stable_sort(out.begin(), out.end(),
                   [&](const std::string& a, const std::string& b) { return named.at(a).distance_m > named.at(b).distance_m; });
  return out;
}

std::string Daemon::pick_target(const json& p) const {
  const std::string target = target_param(p.contains("target") || config_.placements.size() != 1
                                              ? p
                                              : json{{"target", config_.placements.begin()->first}});
  if (!config_.placements.count(target))
    throw ParamError("target: no placement configured for '" + target + "' (placement: in the configuration" +
                     (config_.placements.empty() ? ", none configured)" : ")"));
  return target;
}

Daemon::PickPlace Daemon::plan_pick_place(const json& p) const {
  PickPlace pp;
  pp.target = pick_target(p);
  const PlacementConfig& pl = config_.placements.at(pp.target);
  Pose T_base_onto = pl.T_base_onto;
  pp.onto_pose_from = "configuration";
  {
    std::lock_guard lock(mutex_);
    const auto it = estimated_T_base_target_.find(pp.target);
    if (it == estimated_T_base_target_.end())
      throw ParamError("target: no estimate of " + pp.target + " yet: localize or approach it first");
    pp.T_base_target_est = it->second;
    if (auto o = estimated_T_base_target_.find(pl.onto); o != estimated_T_base_target_.end()) {
      T_base_onto = o->second;
      pp.onto_pose_from = "estimate";
    }
  }
  pp.plan = daemon::plan_pick_place(icd_.hand_eye, pp.T_base_target_est, T_base_onto, pl.T_onto_target, pl.hover_m);
  // The legs in the order do_pick_place moves them, each along its straight path.
  const std::pair<const char*, const Pose*> moves[] = {{"pre_grasp", &pp.plan.pre_grasp}, {"grasp", &pp.plan.grasp},
                                                       {"lift", &pp.plan.lift},           {"over", &pp.plan.over},
                                                       {"place", &pp.plan.place}};
  Eigen::Vector3d from = hw_.arm->telemetry().T_base_flange.translation();
  for (const auto& [name, T] : moves) {
    if (const auto why = path_violation(hw_.arm->limits(), from, *T); !why.empty())
      throw ParamError(fmt::format("target: the {} pose of {} is outside the arm workspace: {}", name, pp.target, why));
    from = T->translation();
  }
  return pp;
}

json Daemon::tag_board_outputs(const std::string& target, const Pose& T_base_cam, const LocalizationResult& r) const {
  if (r.status != "ok" || !r.T_cam_target) return nullptr;
  const Pose T_base_target = T_base_cam * *r.T_cam_target;
  if (target == "os_lid") {
    const Pose T_base_flange = T_base_target * grasp_T_target_flange(icd_.hand_eye);
    const Pose T_base_tool = T_base_flange * icd_.hand_eye.tools.at(kGraspTool).T_flange_tool;
    return {{"grasp", {{"tool", kGraspTool}, {"T_base_tool", pose_to_json(T_base_tool)}, {"T_base_flange", pose_to_json(T_base_flange)}}}};
  }
  if (target == "workbench" && icd_.workbench.tube_rest_center_m) {
    const Eigen::Vector3d& rest = *icd_.workbench.tube_rest_center_m;
    const Eigen::Matrix<double, 6, 6> cov = r.covariance_6x6 ? *r.covariance_6x6 : Eigen::Matrix<double, 6, 6>::Zero();
    const PointInBase pt = target_point_in_base(T_base_cam, *r.T_cam_target, cov, rest);
    json c = json::array();
    for (int i = 0; i < 3; ++i) c.push_back({pt.covariance_base(i, 0), pt.covariance_base(i, 1), pt.covariance_base(i, 2)});
    const Eigen::Vector3d sigma_mm = pt.covariance_base.diagonal().cwiseMax(0.0).cwiseSqrt() * 1000.0;
    json t = {{"point_target_m", {rest.x(), rest.y(), rest.z()}},
              {"point_base_m", {pt.p_base.x(), pt.p_base.y(), pt.p_base.z()}},
              {"covariance_base_m2", c},
              {"sigma_base_mm", {sigma_mm.x(), sigma_mm.y(), sigma_mm.z()}}};
    if (!r.covariance_6x6) t["note"] = "the localizer gave no covariance";
    return {{"tube_rest", t}};
  }
  return nullptr;
}

// ---- the dictionary's kinds, bound to their handlers ------------------------------------

constexpr std::array<Daemon::Binding, dds::kCommands.size()> Daemon::bindings() {
  using C = const dds::Command&;
  using J = JobContext&;
  const auto target = [](const Daemon& d, const json& p) { d.check_target_and_slot(p); };
  return {{
      {"ping", nullptr,
       [](Daemon& d, C) -> JobOutput {
         return {{{"pong", true}, {"server_id", d.config_.server_id}, {"server_time_ns", dds::now_ns()}}, {}};
       },
       nullptr},
      {"get_status", nullptr, [](Daemon& d, C) -> JobOutput { return {d.status_json(), {}}; }, nullptr},
      {"abort", nullptr,
       [](Daemon& d, C c) -> JobOutput {
         std::vector<std::string> aborted;
         d.abort_all(c.command_id, aborted);
         return {{{"aborted", aborted}}, {}};
       },
       nullptr},
      {"shutdown", nullptr,
       [](Daemon& d, C c) -> JobOutput {
         std::vector<std::string> aborted;
         d.abort_all(c.command_id, aborted);
         return {{{"aborted", aborted}}, {}, true};
       },
       nullptr},
      {"set_exposure", nullptr, nullptr, [](Daemon& d, J ctx) { return d.do_set_exposure(ctx); }},
      {"acquire", target, nullptr, [](Daemon& d, J ctx) { return d.do_acquire(ctx, false); }},
      {"acquire_hdr", target, nullptr, [](Daemon& d, J ctx) { return d.do_acquire(ctx, true); }},
      {"localize", [](const Daemon& d, const json& p) { d.check_localizable(p); }, nullptr,
       [](Daemon& d, J ctx) { return d.do_localize(ctx); }},
      {"move", [](const Daemon& d, const json& p) { (void)d.move_pose(p); }, nullptr,
       [](Daemon& d, J ctx) { return d.do_move(ctx); }},
      {"approach", [](const Daemon& d, const json& p) { d.check_approach(p); }, nullptr,
       [](Daemon& d, J ctx) { return d.do_approach(ctx); }},
      {"pick_place", [](const Daemon& d, const json& p) { (void)d.plan_pick_place(p); }, nullptr,
       [](Daemon& d, J ctx) { return d.do_pick_place(ctx); }},
  }};
}

// Every kind of the dictionary, in its order, exactly once, with the handler its busy policy
// needs: a kind added to the dictionary without a handler does not compile.
constexpr bool Daemon::bindings_match_dictionary() {
  constexpr auto b = bindings();
  for (size_t i = 0; i < dds::kCommands.size(); ++i) {
    const bool immediate = dds::kCommands[i].busy == dds::BusyPolicy::immediate;
    if (b[i].kind != dds::kCommands[i].kind) return false;
    if (immediate != (b[i].answer != nullptr) || immediate == (b[i].job != nullptr)) return false;
  }
  return true;
}

const Daemon::Binding& Daemon::binding(std::string_view kind) {
  static_assert(bindings_match_dictionary(), "Daemon::bindings() must bind every kind of dds::kCommands, in its order, "
                                             "to an answer (immediate kinds) or a job (queued kinds)");
  static constexpr auto kBindings = bindings();
  for (const auto& b : kBindings)
    if (b.kind == kind) return b;
  throw std::logic_error("no handler for command kind '" + std::string(kind) + "'");  // bindings_match_dictionary
}

Daemon::JobOutput Daemon::do_set_exposure(JobContext& ctx) {
  require_camera();
  const double applied = hw_.camera->set_exposure_us(ctx.job->params["exposure_us"].get<double>());
  {
    std::lock_guard lock(mutex_);
    exposure_us_ = applied;
  }
  return {{{"exposure_us", applied}}, {}};
}

namespace {
// The camera's counters since it was opened (resent and missing packets: GigE only).
nlohmann::json camera_stats_json(const CameraStats& s) {
  return {{"frames_delivered", s.frames_delivered}, {"frames_dropped", s.frames_dropped},
          {"missing_packets", s.missing_packets},   {"resent_packets", s.resent_packets},
          {"stale_frames_discarded", s.stale_frames_discarded}, {"reconnects", s.reconnects}};
}
}  // namespace

void Daemon::note_camera_error(const CameraError& e) {
  std::lock_guard lock(mutex_);
  camera_health_ = e.what();
  if (e.kind() == CameraErrorKind::disconnected && !camera_lost_at_) camera_lost_at_ = std::chrono::steady_clock::now();
}

bool Daemon::reconnect_camera(bool force) {
  if (!force && hw_.camera->is_open()) return true;
  const auto t0 = std::chrono::steady_clock::now();
  const bool back = hw_.camera->reconnect();
  std::lock_guard lock(mutex_);
  if (!back) {
    if (!camera_lost_at_) camera_lost_at_ = t0;
    camera_health_ = "disconnected: " + config_.camera.backend + " does not answer (reconnecting every heartbeat)";
    return false;
  }
  const double lost_s =
      camera_lost_at_ ? std::chrono::duration<double>(std::chrono::steady_clock::now() - *camera_lost_at_).count() : 0.0;
  log_->info("camera {} reconnected in {:.0f} ms ({:.1f} s after it was lost)", config_.camera.backend, ms_since(t0), lost_s);
  camera_lost_at_.reset();
  camera_health_ = "ok";
  return true;
}

void Daemon::log_retake(JobContext& ctx, bool hdr, double f0, const std::string& why) {
  log_->warn("command {}: {} failed ({}); re-opening the camera and taking it again from the start",
             ctx.job->command.command_id, hdr ? "bracket" : "frame", why);
  ctx.progress("acquire", f0, "camera: " + why.substr(0, why.find(':')) + ": retaking");
}

void Daemon::require_camera(bool force) {
  if (!reconnect_camera(force))
    throw CameraError(CameraErrorKind::disconnected, "camera " + config_.camera.backend + " is lost and does not answer");
}

std::vector<FrameToArchive> Daemon::acquire_frames(JobContext& ctx, bool hdr, double f0, double f1, double* camera_ms,
                                                   int* camera_retries) {
  constexpr int kRetakes = 1;
  std::vector<FrameToArchive> frames;
  for (int attempt = 0;; ++attempt) {
    TimedCamera camera(*hw_.camera);
    try {
      require_camera(attempt > 0);
      if (hdr) {
        AcquisitionRequest req{&config_.acquisition, ctx.job->abort.get(),
                               [&](const std::string& stage, double f, const std::string& m) {
                                 ctx.progress(stage, f0 + (f1 - f0) * f, m);
                               }};
        frames = hw_.bracket(camera, req);
      } else {
        ctx.progress("acquire", f0, "one frame");
        const auto frame = camera.grab(std::chrono::milliseconds(static_cast<int>(config_.acquisition.frame_timeout_s * 1000)));
        frames.push_back({frame.image, frame.exposure_us});
      }
      if (camera_ms) *camera_ms = camera.grab_ms();
      if (camera_retries) *camera_retries = attempt;
      std::lock_guard lock(mutex_);
      camera_health_ = "ok";
      break;
    } catch (const CameraError& e) {
      note_camera_error(e);
      const bool transient = e.kind() == CameraErrorKind::disconnected || e.kind() == CameraErrorKind::timeout;
      if (!transient || ctx.job->abort->load()) throw;
      if (attempt >= kRetakes) {
        // The kind stays the camera's; the message says the retake failed too.
        const std::string prefix = std::string(to_string(e.kind())) + ": ";
        const std::string what = e.what();
        throw CameraError(e.kind(), (what.rfind(prefix, 0) == 0 ? what.substr(prefix.size()) : what) + " (after " +
                                        std::to_string(attempt) + " retake on a re-opened camera)");
      }
      log_retake(ctx, hdr, f0, e.what());
    } catch (const acquisition::ExposureNotApplied& e) {
      // Re-opening re-applies every setting: a camera that missed one may take it then.
      {
        std::lock_guard lock(mutex_);
        camera_health_ = e.what();
      }
      if (ctx.job->abort->load()) throw;
      if (attempt >= kRetakes)
        throw acquisition::ExposureNotApplied(std::string(e.what()).substr(std::string("exposure not applied: ").size()) +
                                              " (after " + std::to_string(attempt) + " retake on a re-opened camera)");
      log_retake(ctx, hdr, f0, e.what());
    }
    frames.clear();
  }
  ctx.check_abort();
  for (const auto& f : frames)
    if (f.image.type() != CV_16UC1) throw std::runtime_error("camera delivered a frame that is not 16-bit; set Mono16/Mono12");
  return frames;
}

void Daemon::publish_image(const std::string& command_id, const FrameToArchive& f) {
  if (!config_.publish_images || f.image.empty()) return;
  cv::Mat small = f.image;
  if (config_.image_downscale > 1)
    cv::resize(f.image, small, cv::Size(f.image.cols / config_.image_downscale, f.image.rows / config_.image_downscale), 0, 0,
               cv::INTER_AREA);
  dds::Image img;
  img.server_id = config_.server_id;
  img.command_id = command_id;
  img.encoding = "mono16";
  img.width = static_cast<uint32_t>(small.cols);
  img.height = static_cast<uint32_t>(small.rows);
  img.exposure_us = f.exposure_us;
  img.stamp_ns = dds::now_ns();
  const cv::Mat cont = small.isContinuous() ? small : small.clone();
  img.data.assign(cont.datastart, cont.dataend);
  {
    std::lock_guard lock(image_mutex_);
    img.frame_id = ++image_frame_id_;
    pending_image_ = std::move(img);
  }
  image_cv_.notify_one();
}

void Daemon::publish_localization(const std::string& command_id, const std::string& viewpoint, const std::string& capture,
                                  const LocalizationResult& result, const std::optional<Pose>& T_base_target) {
  constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
  dds::Localization l;
  l.server_id = config_.server_id;
  l.command_id = command_id;
  l.target = result.target;
  l.viewpoint = viewpoint;
  l.localization_status = dds::from_string<dds::LocalizationStatus>(result.status).value_or(dds::LocalizationStatus::failed);
  l.T_cam_target.fill(kNaN);
  l.T_base_target.fill(kNaN);
  l.covariance.fill(kNaN);
  l.crb_ratio = worst_sigma_over_crb(result).value_or(kNaN);
  if (result.T_cam_target) row_major(result.T_cam_target->matrix(), l.T_cam_target);
  if (T_base_target) row_major(T_base_target->matrix(), l.T_base_target);
  l.pose_valid = result.T_cam_target && T_base_target;
  if (result.covariance_6x6) row_major(*result.covariance_6x6, l.covariance);
  l.capture_path = capture;
  l.stamp_ns = dds::now_ns();
  try {
    localizations_.write(l);
  } catch (const dds::DdsError& e) {
    log_->warn("localization not published: {}", e.what());  // the CommandResult carries it too
  }
}

void Daemon::image_loop() {
  std::unique_lock lock(image_mutex_);
  for (;;) {
    image_cv_.wait(lock, [&] { return image_stop_ || pending_image_.has_value(); });
    if (image_stop_) return;
    const dds::Image img = std::move(*pending_image_);
    pending_image_.reset();
    lock.unlock();
    try {
      images_.write(img);
    } catch (const dds::DdsError& e) {
      log_->warn("image not published: {}", e.what());  // live display only: never fails a command
    }
    lock.lock();
  }
}

Daemon::JobOutput Daemon::do_acquire(JobContext& ctx, bool hdr) {
  const auto& p = ctx.job->params;
  const auto target = target_param(p);
  const auto slot = slot_param(p, target);
  if (!hdr && p.contains("exposure_us")) {
    require_camera();
    const double applied = hw_.camera->set_exposure_us(p["exposure_us"].get<double>());
    std::lock_guard lock(mutex_);
    exposure_us_ = applied;
  }
  const auto tel = hw_.arm->telemetry();
  const Pose T_base_cam = tel.T_base_flange * hw_.hand_eye.T_flange_cam;
  int camera_retries = 0;
  auto frames = acquire_frames(ctx, hdr, 0.0, 0.8, nullptr, &camera_retries);
  CaptureToArchive c;
  c.target = target;
  c.slot = slot;
  c.label = hdr ? "hdr" : "frame";
  c.command_id = ctx.job->command.command_id;
  c.camera = hw_.camera_model;
  c.flat_field = hw_.flat_field;
  c.frames = frames;
  c.T_base_flange = tel.T_base_flange;
  c.prior_T_cam_target = T_base_cam.inverse() * config_.taught_T_base_target.at(target);
  if (hw_.truth)
    if (auto t = hw_.truth(target)) {
      c.truth = *t;
      c.truth["T_cam_target"] = pose_to_json(true_T_base_cam(T_base_cam).inverse() * pose_from_json((*t)["T_base_target"], "truth"));
    }
  ctx.progress("archive", 0.9, "writing the capture");
  const auto pending = archive_.begin(c);
  const auto path = archive_.commit(pending);
  publish_image(ctx.job->command.command_id, frames.back());
  json exposures = json::array();
  for (const auto& f : frames) exposures.push_back(f.exposure_us);
  return {{{"capture", path.string()},
           {"exposures_us", exposures},
           {"T_base_flange", pose_to_json(tel.T_base_flange)},
           {"camera_retries", camera_retries},
           {"camera_stats", camera_stats_json(hw_.camera->stats())}},
          {path.string()}};
}

void Daemon::resync_arm() {
  std::optional<std::chrono::steady_clock::time_point> lost_at;
  bool estop_by_server = false;
  {
    std::lock_guard lock(mutex_);
    if (!arm_back_) return;
    lost_at = arm_lost_at_;
    estop_by_server = arm_estop_by_server_;
  }
  const auto t0 = std::chrono::steady_clock::now();
  // The state and pose of a telemetry sample sent since the link came back, not the last one
  // before the silence (the heartbeat is heard first; a sample follows within a period).
  const ArmTelemetry tel = hw_.arm->telemetry_since(t0, 2000ms);
  if (tel.state == ArmState::disconnected || tel.received < t0) {  // silent again: noticed again when it is back
    std::lock_guard lock(mutex_);
    arm_back_ = false;
    return;
  }
  const double silent_s = lost_at ? std::chrono::duration<double>(t0 - *lost_at).count() : 0.0;
  const bool latched_by_loss = (tel.state == ArmState::estopped && estop_by_server) ||
                               (tel.state == ArmState::fault && hw_.arm->link_loss_fault(tel.fault_code));
  const std::string found = fmt::format("{}{}", to_string(tel.state),
                                        tel.fault_code != 0 ? fmt::format(" (fault code {})", tel.fault_code) : "");
  std::string done = "nothing to reset";
  bool cleared = false;
  if (latched_by_loss) {
    try {
      hw_.arm->reset_fault();
      cleared = hw_.arm->telemetry().state == ArmState::idle;
      done = fmt::format("{} reset: {}",
                         tel.state == ArmState::estopped ? "the emergency stop this server sent when it lost the link"
                                                         : "the controller's link-loss fault",
                         to_string(hw_.arm->telemetry().state));
    } catch (const std::exception& e) {
      done = std::string("resetting the latch the lost link left failed: ") + e.what();
    }
  } else if (tel.state == ArmState::fault || tel.state == ArmState::estopped) {
    done = "not reset by the server: the lost link did not cause it";
  }
  {
    const ArmTelemetry now = hw_.arm->telemetry();
    std::lock_guard lock(mutex_);
    arm_back_ = false;
    arm_lost_at_.reset();
    if (cleared) arm_estop_by_server_ = false;
    note_arm_locked(now, hw_.arm->transport_error());  // the Status below says what the arm is now, not the telemetry thread's last look
  }
  const Eigen::Vector3d at = tel.T_base_flange.translation();
  log_->warn("arm: the controller is back after {:.1f} s without its heartbeat; resynchronised in {:.0f} ms: found {}, {}; "
             "flange at [{:.4f}, {:.4f}, {:.4f}] m",
             silent_s, ms_since(t0), found, done, at.x(), at.y(), at.z());
  publish_status();
}

bool Daemon::reopen_arm(bool now) {
  {
    std::lock_guard lock(mutex_);
    if (!arm_link_) return true;
    if (!now && std::chrono::steady_clock::now() < arm_link_->next_try) return false;
    ++arm_link_->tries;
  }
  const auto t0 = std::chrono::steady_clock::now();
  try {
    hw_.arm->reopen();
  } catch (const std::exception& e) {
    std::lock_guard lock(mutex_);
    arm_link_->last_try_error = e.what();
    arm_link_->next_try = std::chrono::steady_clock::now() + arm_link_->backoff;
    arm_link_->backoff = std::min(arm_link_->backoff * 2, kArmReopenMax);
    note_arm_locked(hw_.arm->telemetry(), hw_.arm->transport_error());
    return false;
  }
  // Status from a sample of the new connection, not the state the failed one left.
  const ArmTelemetry tel = hw_.arm->telemetry_since(std::chrono::steady_clock::now(), 2000ms);
  {
    std::lock_guard lock(mutex_);
    log_->warn("arm: the link to the controller re-opened {:.1f} s after it failed ({}), on try {} ({:.0f} ms)",
               std::chrono::duration<double>(std::chrono::steady_clock::now() - arm_link_->since).count(), arm_link_->error,
               arm_link_->tries, ms_since(t0));
    arm_link_.reset();
    note_arm_locked(tel, hw_.arm->transport_error());  // heard again: resync_arm() follows
  }
  publish_status();
  return true;
}

void Daemon::require_arm_link() {
  if (reopen_arm(true)) return;
  std::lock_guard lock(mutex_);
  throw ArmError(ArmErrorKind::transport,
                 fmt::format("the link to the arm controller is down since {:.1f} s ({}); re-opening it failed ({})",
                             std::chrono::duration<double>(std::chrono::steady_clock::now() - arm_link_->since).count(),
                             arm_link_->error, arm_link_->last_try_error));
}

void Daemon::move_and_settle(JobContext& ctx, const Pose& T_base_flange, double speed, double f0, double f1) {
  ctx.check_abort();
  require_arm_link();  // a failed link is tried again now, not at its back-off
  resync_arm();  // the link came back while this job waited: clear what its loss left first
  const Eigen::Vector3d from = hw_.arm->telemetry().T_base_flange.translation();
  const double distance = (T_base_flange.translation() - from).norm();
  ctx.progress("move", f0, fmt::format("moving {:.3f} m at {:.3f} m/s", distance, speed));
  const auto started = std::chrono::steady_clock::now();
  try {
    hw_.arm->move_to(T_base_flange, speed);
  } catch (const ArmError& e) {
    // Unanswered, the move may have been taken all the same (a lost ack): stop it.
    if (e.kind() != ArmErrorKind::timeout && e.kind() != ArmErrorKind::transport) throw;
    stop_after_arm_error(e, started);
  }
  const auto deadline = started + std::chrono::milliseconds(static_cast<int>(config_.arm.settle_timeout_s * 1000));
  for (;;) {
    ctx.check_abort();
    try {
      // Short waits so that an abort is noticed while the arm moves (abort also stops the arm).
      hw_.arm->wait_until_settled(200ms);
      break;
    } catch (const ArmError& e) {
      if (ctx.job->abort->load()) throw Aborted("aborted during the move");
      if (e.kind() != ArmErrorKind::timeout || std::chrono::steady_clock::now() > deadline) stop_after_arm_error(e, started);
    }
    const double left = (T_base_flange.translation() - hw_.arm->telemetry().T_base_flange.translation()).norm();
    ctx.progress("move", f0 + (f1 - f0) * std::clamp(1.0 - left / std::max(distance, 1e-9), 0.0, 1.0),
                 fmt::format("{:.3f} m to go", left));
  }
  ctx.check_abort();
  ctx.progress("move", f1, "settled");
}

void Daemon::stop_after_arm_error(const ArmError& e, std::chrono::steady_clock::time_point move_started) {
  const auto detected = std::chrono::steady_clock::now();
  std::string after;
  switch (e.kind()) {
    case ArmErrorKind::fault:
    case ArmErrorKind::estop:
      after = "the controller halted the arm itself";
      break;
    case ArmErrorKind::final_pose_mismatch:
      after = "the arm is at rest";
      break;
    default:
      // Silent or unreachable controller, or no settle in time: a stop, then an emergency stop
      // (resent until acknowledged) when the stop is not acknowledged.
      try {
        hw_.arm->stop();
        after = "the arm was stopped";
      } catch (const std::exception& stop_error) {
        {
          std::lock_guard lock(mutex_);
          arm_estop_by_server_ = true;  // latched by this server: resync_arm() may clear it
        }
        try {
          hw_.arm->emergency_stop();
          after = std::string("stop failed (") + stop_error.what() + "): emergency stop acknowledged";
        } catch (const std::exception& estop_error) {
          after = std::string("stop and emergency stop sent, neither acknowledged (") + estop_error.what() + ")";
        }
      }
  }
  const auto ms = [](auto d) { return std::chrono::duration<double, std::milli>(d).count(); };
  const std::string what = fmt::format("{}; {} ({:.0f} ms after the move began, stop handling {:.0f} ms)", e.what(), after,
                                       ms(detected - move_started), ms(std::chrono::steady_clock::now() - detected));
  log_->error("arm: the move failed: {}", what);
  throw ArmError(e.kind(), what.substr(std::string(to_string(e.kind())).size() + 2), e.fault_code());
}

Daemon::JobOutput Daemon::do_move(JobContext& ctx) {
  const auto& p = ctx.job->params;
  const Pose T = move_pose(p);
  move_and_settle(ctx, T, speed_param(p), 0.0, 1.0);
  const auto tel = hw_.arm->telemetry();
  json r = {{"T_base_flange", pose_to_json(tel.T_base_flange)}, {"commanded_T_base_flange", pose_to_json(T)}};
  if (p.contains("viewpoint")) r["viewpoint"] = p["viewpoint"];
  if (p.contains("slot")) {
    r["slot"] = p["slot"];
    r["roll_deg"] = arm_roll_deg(target_param(p), p["slot"].get<int>());
  }
  return {r, {}};
}

Daemon::LocalizeOutput Daemon::localize_here(JobContext& ctx, const std::string& target, std::optional<int> slot,
                                             const std::string& label, const Pose& prior_T_base_target, double f0,
                                             double f1) {
  const auto t_command = std::chrono::steady_clock::now();
  const auto tel = hw_.arm->telemetry();
  const Pose T_base_cam = tel.T_base_flange * hw_.hand_eye.T_flange_cam;
  const auto t_acq = std::chrono::steady_clock::now();
  double camera_ms = 0.0;
  auto frames = acquire_frames(ctx, true, f0, f0 + (f1 - f0) * 0.6, &camera_ms);
  const double acquisition_ms = ms_since(t_acq);

  CaptureToArchive c;
  c.target = target;
  c.slot = slot;  // in the manifest: the localizer reads the slot served from there
  c.label = label;
  c.command_id = ctx.job->command.command_id;
  c.camera = hw_.camera_model;
  c.flat_field = hw_.flat_field;
  c.frames = frames;
  c.T_base_flange = tel.T_base_flange;
  c.prior_T_cam_target = T_base_cam.inverse() * prior_T_base_target;
  std::optional<Pose> truth_T_cam_target;
  if (hw_.truth)
    if (auto t = hw_.truth(target)) {
      c.truth = *t;
      truth_T_cam_target =
          true_T_base_cam(T_base_cam).inverse() * pose_from_json((*t)["T_base_target"], "truth.T_base_target");
      c.truth["T_cam_target"] = pose_to_json(*truth_T_cam_target);
    }
  ctx.progress("archive", f0 + (f1 - f0) * 0.65, "writing frames");
  const StagedCapture staged = archive_.stage(c);
  // The frames are written and fsynced on another thread while this one localizes the very
  // images they encode; the capture is committed (result, overlay, rename, index) only when
  // both are done, so it is never half-written and the result goes out after it.
  double archive_ms = 0.0;
  auto writing = std::async(std::launch::async, [&] {
    const auto t0 = std::chrono::steady_clock::now();
    archive_.write(staged);
    archive_ms = ms_since(t0);
  });
  std::exception_ptr write_error;
  const auto wait_for_write = [&] {
    try {
      writing.get();
    } catch (...) {
      write_error = std::current_exception();
    }
  };
  LocalizationResult result;
  LocalizationTiming timing;
  cv::Mat overlay;
  try {
    ctx.check_abort();
    ctx.progress("localize", f0 + (f1 - f0) * 0.7, "localizing " + target);
    CaptureImages images{staged.frames, {}, staged.flat};
    for (const auto& f : staged.capture.manifest.views.at(0).frames) images.exposures_us.push_back(f.exposure_us);
    result = hw_.localizers.at(target)(staged.capture, images, timing, overlay);
  } catch (...) {
    // Localization failed or was aborted: the frames are still archived, without a result,
    // and named in the failed command's answer. A failed write has removed its folder.
    wait_for_write();
    try {
      if (write_error) std::rethrow_exception(write_error);
      ctx.partial.archive_paths.push_back(archive_.commit(staged.pending).string());
    } catch (const std::exception& e) {
      log_->error("capture {} not archived: {}", staged.pending.name, e.what());
    }
    throw;
  }
  // result.json and overlay.png go into the folder while the frames may still be written.
  const auto t_result = std::chrono::steady_clock::now();
  std::exception_ptr result_error;
  try {
    archive_.add_result(staged.pending, result, overlay);
  } catch (...) {
    result_error = std::current_exception();
  }
  const double result_write_ms = ms_since(t_result);
  const auto t_wait = std::chrono::steady_clock::now();
  wait_for_write();
  const double archive_wait_ms = ms_since(t_wait);
  if (write_error) std::rethrow_exception(write_error);  // the capture is not archived: the command fails
  if (result_error) {
    // The frames are kept (without a result); the command fails: its result is not archived.
    ctx.partial.archive_paths.push_back(archive_.commit(staged.pending).string());
    std::rethrow_exception(result_error);
  }
  const auto t_commit = std::chrono::steady_clock::now();
  const auto path = archive_.commit(staged.pending, result.status);
  const double commit_ms = ms_since(t_commit);
  publish_image(ctx.job->command.command_id, frames.back());

  LocalizeOutput out;
  out.capture = path.string();
  out.json = {{"viewpoint", label},
              {"capture", path.string()},
              {"result", result_to_json(result)},
              {"T_base_flange", pose_to_json(tel.T_base_flange)}};
  if (result.status == "ok" && result.T_cam_target) {
    out.T_base_target_est = T_base_cam * *result.T_cam_target;
    out.json["T_base_target_est"] = pose_to_json(*out.T_base_target_est);
    out.board = tag_board_outputs(target, T_base_cam, result);
    if (out.board.is_object()) out.json.update(out.board);
    std::lock_guard lock(mutex_);
    estimated_T_base_target_[target] = *out.T_base_target_est;
  }
  if (truth_T_cam_target) {
    // Passed through for the consoles, which grade against it; the server computes no error.
    json truth = {{"note", "simulation ground truth, never given to the localizer"},
                  {"T_cam_target", pose_to_json(*truth_T_cam_target)}};
    if (c.truth.contains("glove_offset_mm")) truth["glove_offset_mm"] = c.truth["glove_offset_mm"];
    out.json["truth"] = truth;
  }
  // acquisition includes camera (the camera's own grab time); archive (the frames) ran
  // beside preprocessing, localization, overlay and result_write (result.json and the
  // overlay PNG); archive_wait is what this thread waited for it after; commit is the rename
  // and the index line.
  out.json["timing_ms"] = {{"acquisition", acquisition_ms},
                           {"camera", camera_ms},
                           {"archive", archive_ms},
                           {"archive_wait", archive_wait_ms},
                           {"preprocessing", timing.preprocessing_ms},
                           {"tables", timing.tables_ms},
                           {"localization", timing.localization_ms},
                           {"overlay", timing.overlay_ms},
                           {"result_write", result_write_ms},
                           {"commit", commit_ms},
                           {"total", ms_since(t_command)}};
  publish_localization(ctx.job->command.command_id, label, out.capture, result, out.T_base_target_est);
  ctx.progress("localize", f1, fmt::format("{}: {}", label, result.status));
  return out;
}

Daemon::JobOutput Daemon::do_localize(JobContext& ctx) {
  const auto target = target_param(ctx.job->params);
  const auto slot = slot_param(ctx.job->params, target);
  // The best prior is the newest estimate of this target (an approach before this), else
  // the teach point: close up, the teach point can be off by more than the field of view.
  std::optional<Pose> estimate;
  {
    std::lock_guard lock(mutex_);
    if (auto it = estimated_T_base_target_.find(target); it != estimated_T_base_target_.end()) estimate = it->second;
  }
  auto out =
      localize_here(ctx, target, slot, "here", estimate.value_or(config_.taught_T_base_target.at(target)), 0.0, 1.0);
  out.json["prior"] = estimate ? "last estimate" : "teach point";
  return {out.json, {out.capture}};
}

Daemon::JobOutput Daemon::do_approach(JobContext& ctx) {
  const auto& p = ctx.job->params;
  const auto target = target_param(p);
  const auto slot = slot_param(p, target);
  const std::vector<std::string> stages = approach_viewpoints(p, target);
  const double speed = speed_param(p);
  Pose best_T_base_target = config_.taught_T_base_target.at(target);  // the teach point, then each estimate
  JobOutput& out = ctx.partial;  // what is done so far goes with a failed or aborted result
  out.result["target"] = target;
  if (slot) {
    out.result["slot"] = *slot;
    out.result["roll_deg"] = arm_roll_deg(target, slot);
  }
  out.result["stages"] = json::array();
  json board;  // the tag board outputs of the newest estimate
  const double per = 1.0 / static_cast<double>(stages.size());
  for (size_t i = 0; i < stages.size(); ++i) {
    const double f0 = per * static_cast<double>(i);
    const Pose T_base_flange = viewpoint_T_base_flange(best_T_base_target, target, stages[i], slot);
    if (const auto why = path_violation(hw_.arm->limits(), hw_.arm->telemetry().T_base_flange.translation(), T_base_flange);
        !why.empty())
      throw std::runtime_error(stages[i] + " viewpoint placed by the previous estimate is outside the workspace: " + why);
    move_and_settle(ctx, T_base_flange, speed, f0, f0 + per * 0.3);
    auto stage = localize_here(ctx, target, slot, stages[i], best_T_base_target, f0 + per * 0.3, f0 + per);
    out.archive_paths.push_back(stage.capture);
    out.result["stages"].push_back(stage.json);
    if (!stage.T_base_target_est) {
      throw std::runtime_error(fmt::format("{} localization {}: {}", stages[i], stage.json["result"].value("status", "?"),
                                           stage.json["result"].value("error", "")));
    }
    best_T_base_target = *stage.T_base_target_est;
    board = stage.board;
  }
  out.result["T_base_target_est"] = pose_to_json(best_T_base_target);
  if (board.is_object()) out.result.update(board);  // from the last (closest) estimate
  return out;
}

Daemon::JobOutput Daemon::do_pick_place(JobContext& ctx) {
  const double speed = speed_param(ctx.job->params);
  const PickPlace pp = plan_pick_place(ctx.job->params);  // the estimates as they are now
  JobOutput& out = ctx.partial;
  out.result = {{"target", pp.target},
                {"onto", config_.placements.at(pp.target).onto},
                {"onto_pose_from", pp.onto_pose_from},
                {"T_base_target_est", pose_to_json(pp.T_base_target_est)},
                {"T_base_target_seat", pose_to_json(pp.plan.T_base_target_seat)},
                {"moves", json::array()}};
  const std::pair<const char*, const Pose*> moves[] = {{"pre_grasp", &pp.plan.pre_grasp}, {"grasp", &pp.plan.grasp},
                                                       {"lift", &pp.plan.lift},           {"over", &pp.plan.over},
                                                       {"place", &pp.plan.place}};
  const double per = 1.0 / static_cast<double>(std::size(moves));
  std::optional<Pose> true_grasp;  // simulation: where the flange really was at the grasp
  for (size_t i = 0; i < std::size(moves); ++i) {
    const auto& [name, T] = moves[i];
    move_and_settle(ctx, *T, speed, per * static_cast<double>(i), per * static_cast<double>(i + 1));
    out.result["moves"].push_back({{"name", name},
                                   {"commanded_T_base_flange", pose_to_json(*T)},
                                   {"T_base_flange", pose_to_json(hw_.arm->telemetry().T_base_flange)}});
    if (std::string_view(name) == "grasp" && hw_.true_T_base_flange) true_grasp = hw_.true_T_base_flange();
  }
  // In simulation, where the lid really lands: held as it truly was at the grasp, carried to
  // the true place pose; and where the seat really is. Passed through for the consoles, which
  // grade against it; the server computes no error.
  if (hw_.truth && true_grasp && hw_.true_T_base_flange) {
    const auto lid = hw_.truth(pp.target);
    const auto onto = hw_.truth(config_.placements.at(pp.target).onto);
    if (lid && onto) {
      const Pose T_base_lid = pose_from_json((*lid)["T_base_target"], "truth.T_base_target");
      const Pose T_base_onto = pose_from_json((*onto)["T_base_target"], "truth.T_base_target");
      out.result["truth"] = {
          {"note", "simulation ground truth, never given to the localizer"},
          {"T_base_target", pose_to_json(T_base_lid)},
          {"T_base_target_landed", pose_to_json(hw_.true_T_base_flange() * true_grasp->inverse() * T_base_lid)},
          {"T_base_target_seat", pose_to_json(T_base_onto * config_.placements.at(pp.target).T_onto_target)}};
    }
  }
  return out;
}

}  // namespace sta::daemon
