#include "drivers/arm/can_arm.hpp"

#include "algorithms/geometry/pose.hpp"

#include <fmt/core.h>

#include <cmath>

namespace sta {

namespace {

using std::chrono::milliseconds;

ArmState arm_state(can::WireState s) {
  switch (s) {
    case can::WireState::idle: return ArmState::idle;
    case can::WireState::moving: return ArmState::moving;
    case can::WireState::fault: return ArmState::fault;
    case can::WireState::estopped: return ArmState::estopped;
  }
  return ArmState::disconnected;
}

std::string fault_text(int code) {
  return fmt::format("0x{:02x} ({})", code, can::fault_code_name(static_cast<uint8_t>(code)));
}

}  // namespace

CanArm::CanArm(std::unique_ptr<can::CanTransport> transport, CanArmOptions options, TransportOpener open_again)
    : transport_(std::move(transport)), options_(std::move(options)), open_again_(std::move(open_again)) {
  if (!transport_) throw std::invalid_argument("CanArm needs a transport");
}

CanArm::~CanArm() { disconnect(); }

void CanArm::connect() {
  {
    std::lock_guard lock(mutex_);
    if (running_) return;
    running_ = true;
    transport_error_.clear();
    last_heartbeat_.reset();
    connected_at_ = Clock::now();
  }
  // Our first heartbeat goes out before anything else, so that the controller counts us
  // alive before it can see a command from us.
  try {
    const can_frame hb = can::encode(can::Heartbeat{}, can::kIdClientHeartbeat);
    send_frames(&hb, 1);
  } catch (const can::TransportError& e) {
    std::lock_guard lock(mutex_);
    running_ = false;
    throw ArmError(ArmErrorKind::transport, e.what());
  }
  rx_thread_ = std::thread([this] { receive_loop(); });
  hb_thread_ = std::thread([this] { heartbeat_loop(); });
  std::unique_lock lock(mutex_);
  const bool heard = cv_.wait_for(lock, options_.connect_timeout,
                                  [this] { return last_heartbeat_.has_value() || !transport_error_.empty(); });
  if (heard && transport_error_.empty()) return;
  const std::string why = transport_error_.empty()
                              ? fmt::format("no heartbeat from the arm controller on {} within {} ms",
                                            transport_->describe(), options_.connect_timeout.count())
                              : transport_error_;
  const bool transport_failed = !transport_error_.empty();
  lock.unlock();
  disconnect();
  lock.lock();
  transport_error_ = why;  // transport_error() says why the link is down until a connect succeeds
  lock.unlock();
  throw ArmError(transport_failed ? ArmErrorKind::transport : ArmErrorKind::heartbeat_lost, why);
}

void CanArm::reopen() {
  std::string failed;
  {
    std::lock_guard lock(mutex_);
    failed = transport_->describe();
  }
  if (!open_again_) throw ArmError(ArmErrorKind::transport, "the link " + failed + " cannot be re-opened (a socket pair)");
  disconnect();  // joins the threads of the failed connection
  std::unique_ptr<can::CanTransport> fresh;
  try {
    fresh = open_again_();
  } catch (const can::TransportError& e) {
    std::lock_guard lock(mutex_);
    transport_error_ = e.what();
    throw ArmError(ArmErrorKind::transport, e.what());
  }
  {
    // No thread uses the transport now but a stop() or emergency_stop() from another one,
    // which sends under send_mutex_; describe() is read under mutex_.
    std::scoped_lock lock(send_mutex_, mutex_);
    transport_.swap(fresh);
    last_seq8_.reset();  // a restarted controller counts its telemetry anew
    acks_.clear();
  }
  fresh.reset();
  connect();
}

void CanArm::disconnect() {
  {
    std::lock_guard lock(mutex_);
    running_ = false;
  }
  cv_.notify_all();
  if (rx_thread_.joinable()) rx_thread_.join();
  if (hb_thread_.joinable()) hb_thread_.join();
  std::lock_guard lock(mutex_);
  latest_.state = ArmState::disconnected;
  move_target_.reset();
}

ArmTelemetry CanArm::telemetry_locked(Clock::time_point now) const {
  ArmTelemetry t = latest_;
  if (link_down_locked(now)) t.state = ArmState::disconnected;
  return t;
}

ArmTelemetry CanArm::telemetry() const {
  std::lock_guard lock(mutex_);
  return telemetry_locked(Clock::now());
}

ArmTelemetry CanArm::telemetry_since(Clock::time_point since, milliseconds timeout) {
  std::unique_lock lock(mutex_);
  // cv_ hears every frame handled, and the receive loop's every slice (20 ms) when none comes.
  cv_.wait_for(lock, timeout, [&] { return latest_.received >= since || link_down_locked(Clock::now()); });
  return telemetry_locked(Clock::now());
}

std::string CanArm::transport_error() const {
  std::lock_guard lock(mutex_);
  if (!transport_error_.empty() || running_) return transport_error_;
  return "not connected to the arm controller on " + transport_->describe();
}

int CanArm::advertised_telemetry_rate_hz() const {
  std::lock_guard lock(mutex_);
  return advertised_rate_hz_;
}

CanArmStats CanArm::stats() const {
  std::lock_guard lock(mutex_);
  CanArmStats s = stats_;
  s.torn_transfers = telemetry_rx_.torn_count() + joints_rx_.torn_count();
  return s;
}

bool CanArm::link_down_locked(Clock::time_point now) const {
  return !running_ || !transport_error_.empty() || heartbeat_lost_locked(now);
}

bool CanArm::heartbeat_lost_locked(Clock::time_point now) const {
  const auto since = last_heartbeat_.value_or(connected_at_);
  return now - since > options_.heartbeat_timeout;
}

std::string CanArm::heartbeat_lost_message_locked(Clock::time_point now) const {
  const auto since = last_heartbeat_.value_or(connected_at_);
  return fmt::format("no heartbeat from the arm controller on {} for {} ms (limit {} ms)", transport_->describe(),
                     std::chrono::duration_cast<milliseconds>(now - since).count(), options_.heartbeat_timeout.count());
}

// ---- threads --------------------------------------------------------------------------

void CanArm::receive_loop() {
  for (;;) {
    {
      std::lock_guard lock(mutex_);
      if (!running_) return;
    }
    try {
      if (const auto f = transport_->receive(milliseconds(20))) handle(*f);
    } catch (const can::TransportError& e) {
      std::lock_guard lock(mutex_);
      transport_error_ = e.what();
      latest_.state = ArmState::disconnected;
      cv_.notify_all();
      return;
    }
    // Wakes waiters so that they notice a lost heartbeat even when nothing arrives.
    cv_.notify_all();
  }
}

void CanArm::heartbeat_loop() {
  uint8_t counter = 0;
  std::unique_lock lock(mutex_);
  while (running_) {
    lock.unlock();
    try {
      const can_frame f = can::encode(can::Heartbeat{counter++, can::WireState::idle, 0, 0}, can::kIdClientHeartbeat);
      send_frames(&f, 1);
    } catch (const can::TransportBusy&) {
      // The controller is momentarily not reading; the next beat tries again.
    } catch (const can::TransportError& e) {
      lock.lock();
      transport_error_ = e.what();
      cv_.notify_all();
      return;
    }
    lock.lock();
    cv_.wait_for(lock, options_.heartbeat_period, [this] { return !running_; });
  }
}

void CanArm::send_frames(const can_frame* frames, size_t count) {
  std::lock_guard lock(send_mutex_);
  for (size_t i = 0; i < count; ++i) transport_->send(frames[i]);
}

void CanArm::handle(const can_frame& f) {
  const auto now = Clock::now();
  std::lock_guard lock(mutex_);
  ++stats_.frames_received;
  try {
    switch (f.can_id) {
      case can::kIdTelemetry: {
        const auto r = telemetry_rx_.feed(f);
        if (r.torn_txn) stats_.last_protocol_error = r.error;
        if (!r.complete) return;
        const auto t = can::decode_telemetry(*r.complete);
        const uint64_t step = last_seq8_ ? static_cast<uint8_t>(t.seq - *last_seq8_) : 0;
        last_seq8_ = t.seq;
        latest_.sequence += step;
        latest_.T_base_flange = t.T_base_flange;
        latest_.state = arm_state(t.state);
        latest_.fault_code = t.fault;
        latest_.received = now;
        ++telemetry_count_;
        ++stats_.telemetry_received;
        break;
      }
      case can::kIdJoints: {
        const auto r = joints_rx_.feed(f);
        if (r.torn_txn) stats_.last_protocol_error = r.error;
        if (r.complete) latest_.joints_rad = can::decode_joints(*r.complete).joints_rad;
        break;
      }
      case can::kIdAck: {
        const auto a = *can::decode_ack(f);
        if (a.opcode == can::Opcode::move && a.result == can::AckResult::accepted) move_baseline_ = telemetry_count_;
        // The ack carries the controller's state after the command: newer than the last telemetry.
        latest_.state = arm_state(a.state);
        latest_.fault_code = a.fault;
        if (acks_.size() > 64) acks_.clear();  // acks nobody waits for any more (timed out)
        acks_[{a.opcode, a.txn}] = a;
        break;
      }
      case can::kIdFault: {
        const auto e = *can::decode_fault(f);
        latest_.state = arm_state(e.state);
        latest_.fault_code = e.fault;
        break;
      }
      case can::kIdControllerHeartbeat: {
        const auto h = *can::decode_heartbeat(f, can::kIdControllerHeartbeat);
        last_heartbeat_ = now;
        advertised_rate_hz_ = h.telemetry_rate_hz;
        ++stats_.heartbeats_received;
        break;
      }
      default:
        return;  // our own frames or other nodes on the bus
    }
  } catch (const can::ProtocolError& e) {
    ++stats_.malformed_frames;
    stats_.last_protocol_error = e.what();
    return;
  }
  cv_.notify_all();
}

// ---- commands -------------------------------------------------------------------------

can::Ack CanArm::await_ack(can::Opcode op, uint8_t txn, const std::function<void()>& send, milliseconds resend) {
  const auto start = Clock::now();
  const auto deadline = start + options_.ack_timeout;
  auto next_send = start;
  std::unique_lock lock(mutex_);
  for (;;) {
    if (!transport_error_.empty()) throw ArmError(ArmErrorKind::transport, transport_error_);
    if (!running_) throw ArmError(ArmErrorKind::transport, "not connected to the arm controller");
    if (const auto it = acks_.find({op, txn}); it != acks_.end()) {
      const can::Ack a = it->second;
      acks_.erase(it);
      return a;
    }
    const auto now = Clock::now();
    if (now >= deadline)
      throw ArmError(ArmErrorKind::timeout, fmt::format("no reply from the arm controller to {} (txn {}) within {} ms",
                                                        can::to_string(op), txn, options_.ack_timeout.count()));
    if (now >= next_send) {
      lock.unlock();
      try {
        send();
      } catch (const can::TransportError& e) {
        throw ArmError(ArmErrorKind::transport, e.what());
      }
      lock.lock();
      next_send = resend.count() > 0 ? now + resend : deadline;
      continue;
    }
    cv_.wait_until(lock, std::min(deadline, next_send));
  }
}

void CanArm::throw_if_rejected(const can::Ack& ack, const std::string& what) const {
  using can::AckResult;
  if (ack.result == AckResult::accepted) return;
  const std::string msg = fmt::format("the arm controller rejected {}: {} (state {}, fault {})", what,
                                      can::to_string(ack.result), can::to_string(ack.state), fault_text(ack.fault));
  switch (ack.result) {
    case AckResult::estopped: throw ArmError(ArmErrorKind::estop, msg);
    case AckResult::faulted: throw ArmError(ArmErrorKind::fault, msg, ack.fault);
    case AckResult::out_of_reach:
    case AckResult::bad_speed: throw ArmError(ArmErrorKind::workspace_violation, msg);
    case AckResult::no_heartbeat: throw ArmError(ArmErrorKind::heartbeat_lost, msg);
    case AckResult::busy: throw ArmError(ArmErrorKind::rejected, msg);
    default: throw ArmError(ArmErrorKind::transport, msg);
  }
}

void CanArm::move_to(const Pose& T_base_flange, double speed_m_s) {
  if (const auto why = workspace_violation(options_.limits, T_base_flange); !why.empty())
    throw ArmError(ArmErrorKind::workspace_violation, "move refused: " + why);
  if (!options_.limits.keep_out.empty()) {
    // The path starts where the telemetry last put the flange; without telemetry it is unknown.
    std::optional<Eigen::Vector3d> from;
    {
      std::lock_guard lock(mutex_);
      if (telemetry_count_ > 0) from = latest_.T_base_flange.translation();
    }
    if (!from)
      throw ArmError(ArmErrorKind::workspace_violation,
                     "move refused: no telemetry yet, so the path cannot be checked against the keep-out zones");
    if (const auto why = path_violation(options_.limits, *from, T_base_flange); !why.empty())
      throw ArmError(ArmErrorKind::workspace_violation, "move refused: " + why);
  }
  if (!std::isfinite(speed_m_s) || speed_m_s <= 0.0)
    throw ArmError(ArmErrorKind::workspace_violation, fmt::format("move refused: speed {} m/s must be positive", speed_m_s));
  if (speed_m_s > options_.limits.max_speed_m_s)
    throw ArmError(ArmErrorKind::workspace_violation,
                   fmt::format("move refused: speed {:.4f} m/s is above the workspace limit max_speed_m_s = {:.4f} m/s",
                               speed_m_s, options_.limits.max_speed_m_s));
  {
    std::lock_guard lock(mutex_);
    if (running_ && transport_error_.empty() && heartbeat_lost_locked(Clock::now()))
      throw ArmError(ArmErrorKind::heartbeat_lost, "move not sent: " + heartbeat_lost_message_locked(Clock::now()));
  }
  const uint8_t txn = next_txn();
  const auto frames = can::encode(can::MoveCommand{txn, T_base_flange, speed_m_s});
  const auto ack = await_ack(can::Opcode::move, txn, [&] { send_frames(frames.data(), frames.size()); }, milliseconds(0));
  throw_if_rejected(ack, "the move");
  std::lock_guard lock(mutex_);
  move_target_ = T_base_flange;
}

ArmTelemetry CanArm::wait_until_settled(milliseconds timeout) {
  const auto deadline = Clock::now() + timeout;
  std::unique_lock lock(mutex_);
  const std::optional<Pose> target = move_target_;
  const uint64_t baseline = target ? move_baseline_ : telemetry_count_;
  // The target is kept across a wait that times out, so that a caller waiting in short slices
  // (the daemon, to notice an abort) still has the settled pose checked against it.
  bool keep_target = false;
  struct ForgetTarget {
    std::optional<Pose>& target;
    const bool& keep;
    ~ForgetTarget() {
      if (!keep) target.reset();
    }
  } forget{move_target_, keep_target};
  for (;;) {
    const auto now = Clock::now();
    if (!transport_error_.empty()) throw ArmError(ArmErrorKind::transport, transport_error_);
    if (!running_) throw ArmError(ArmErrorKind::transport, "not connected to the arm controller");
    if (heartbeat_lost_locked(now)) throw ArmError(ArmErrorKind::heartbeat_lost, heartbeat_lost_message_locked(now));
    // A fault event frame updates the state before the next telemetry does.
    if (latest_.state == ArmState::fault && (telemetry_count_ > baseline || latest_.fault_code != 0))
      throw ArmError(ArmErrorKind::fault, "the arm controller reported fault " + fault_text(latest_.fault_code),
                     latest_.fault_code);
    if (latest_.state == ArmState::estopped && telemetry_count_ > baseline)
      throw ArmError(ArmErrorKind::estop, "emergency stop active: the arm is halted");
    if (telemetry_count_ > baseline && latest_.state == ArmState::idle) {
      if (target) {
        const PoseError e = pose_error(latest_.T_base_flange, *target);
        const double dt = e.translation_m.norm();
        const double dr = rad2deg(e.rotation_rad.norm());
        if (dt > options_.position_tolerance_m || dr > options_.rotation_tolerance_deg)
          throw ArmError(ArmErrorKind::final_pose_mismatch,
                         fmt::format("the arm settled {:.3f} mm and {:.4f} deg from the commanded pose "
                                     "(tolerance {:.3f} mm, {:.4f} deg)",
                                     dt * 1e3, dr, options_.position_tolerance_m * 1e3, options_.rotation_tolerance_deg));
      }
      return latest_;
    }
    if (now >= deadline) {
      keep_target = true;
      throw ArmError(ArmErrorKind::timeout, fmt::format("the arm did not settle within {} ms (state {}, {} telemetry frames since the move)",
                                                        timeout.count(), to_string(latest_.state), telemetry_count_ - baseline));
    }
    cv_.wait_until(lock, std::min(deadline, now + milliseconds(20)));
  }
}

void CanArm::stop() {
  const uint8_t txn = next_txn();
  const can_frame f = can::encode(can::SimpleCommand{can::Opcode::stop, txn});
  throw_if_rejected(await_ack(can::Opcode::stop, txn, [&] { send_frames(&f, 1); }, milliseconds(0)), "stop");
  // The move will not reach its target now: settling means coming to rest.
  std::lock_guard lock(mutex_);
  move_target_.reset();
}

void CanArm::emergency_stop() {
  const uint8_t txn = next_txn();
  const can_frame f = can::encode(can::EstopCommand{txn});
  // Resent until acknowledged: one lost frame must not leave the arm moving.
  const auto ack = await_ack(can::Opcode::estop, txn, [&] { send_frames(&f, 1); }, options_.ack_timeout / 4);
  throw_if_rejected(ack, "the emergency stop");
  std::lock_guard lock(mutex_);
  move_target_.reset();
}

void CanArm::reset_fault() {
  const uint8_t txn = next_txn();
  const can_frame f = can::encode(can::SimpleCommand{can::Opcode::reset_fault, txn});
  const auto ack = await_ack(can::Opcode::reset_fault, txn, [&] { send_frames(&f, 1); }, milliseconds(0));
  if (ack.result != can::AckResult::not_faulted) throw_if_rejected(ack, "reset_fault");
}

std::chrono::nanoseconds CanArm::ping() {
  const uint8_t txn = next_txn();
  const can_frame f = can::encode(can::SimpleCommand{can::Opcode::ping, txn});
  const auto t0 = Clock::now();
  throw_if_rejected(await_ack(can::Opcode::ping, txn, [&] { send_frames(&f, 1); }, milliseconds(0)), "ping");
  return Clock::now() - t0;
}

}  // namespace sta
