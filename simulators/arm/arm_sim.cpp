#include "simulators/arm/arm_sim.hpp"

#include "algorithms/geometry/pose.hpp"
#include "protocol/icd/yaml_reader.hpp"

#include <poll.h>

#include <algorithm>
#include <cmath>

namespace sta {

using can::AckResult;
using can::Opcode;
using can::WireState;

Pose ArmSimConfig::default_home() {
  Eigen::Matrix3d R;
  // Columns: flange x = -base y, flange y = -base z, flange z = +base x.
  R << 0, 0, 1, -1, 0, 0, 0, -1, 0;
  return make_pose(R, Eigen::Vector3d(0.4, 0.0, 0.3));
}

ArmSimConfig parse_arm_sim_config(const YamlNode& node) {
  reject_unknown_keys(node, {"max_speed_m_s", "max_accel_m_s2", "max_angular_speed_deg_s", "max_angular_accel_deg_s2",
                             "settle_time_constant_s", "settle_overshoot_m", "settle_overshoot_deg", "settle_tolerance_m",
                             "telemetry_rate_hz", "heartbeat_period_s", "heartbeat_timeout_s", "noise_position_m",
                             "noise_rotation_deg", "seed", "reach_m", "initial_pose"});
  ArmSimConfig c;
  auto positive = [&](const char* key, double fallback) { return node.has(key) ? node[key].as_positive() : fallback; };
  auto non_negative = [&](const char* key, double fallback) {
    return node.has(key) ? node[key].as_non_negative() : fallback;
  };
  c.motion.max_speed_m_s = positive("max_speed_m_s", c.motion.max_speed_m_s);
  c.motion.max_accel_m_s2 = positive("max_accel_m_s2", c.motion.max_accel_m_s2);
  c.motion.max_angular_speed_rad_s = deg2rad(positive("max_angular_speed_deg_s", rad2deg(c.motion.max_angular_speed_rad_s)));
  c.motion.max_angular_accel_rad_s2 =
      deg2rad(positive("max_angular_accel_deg_s2", rad2deg(c.motion.max_angular_accel_rad_s2)));
  c.settle_time_constant_s = positive("settle_time_constant_s", c.settle_time_constant_s);
  c.settle_overshoot_m = non_negative("settle_overshoot_m", c.settle_overshoot_m);
  c.settle_overshoot_deg = non_negative("settle_overshoot_deg", c.settle_overshoot_deg);
  c.settle_tolerance_m = positive("settle_tolerance_m", c.settle_tolerance_m);
  c.telemetry_rate_hz = positive("telemetry_rate_hz", c.telemetry_rate_hz);
  if (c.telemetry_rate_hz > 1000.0) node["telemetry_rate_hz"].fail("at most 1000 Hz (the bus carries 5 frames per sample)");
  c.heartbeat_period_s = positive("heartbeat_period_s", c.heartbeat_period_s);
  c.heartbeat_timeout_s = positive("heartbeat_timeout_s", c.heartbeat_timeout_s);
  if (c.heartbeat_timeout_s <= 2 * c.heartbeat_period_s)
    node[node.has("heartbeat_timeout_s") ? "heartbeat_timeout_s" : "heartbeat_period_s"].fail(
        "heartbeat_timeout_s must exceed two heartbeat periods");
  c.noise_position_m = non_negative("noise_position_m", c.noise_position_m);
  c.noise_rotation_deg = non_negative("noise_rotation_deg", c.noise_rotation_deg);
  if (node.has("seed")) {
    const int seed = node["seed"].as_int();
    if (seed < 0) node["seed"].fail("expected a non-negative integer");
    c.seed = static_cast<uint64_t>(seed);
  }
  c.reach_m = positive("reach_m", c.reach_m);
  if (node.has("initial_pose")) {
    const auto p = node["initial_pose"];
    reject_unknown_keys(p, {"translation_m", "rotation"});
    c.initial_T_base_flange = p.as_pose();
  }
  return c;
}

void apply_fault_spec(ArmSimFaults& faults, const std::string& spec) {
  auto bad = [&](const std::string& why) {
    throw std::invalid_argument("fault '" + spec + "': " + why +
                                " (expected no-reply, fault:CODE, heartbeat-loss or wrong-pose[:MM])");
  };
  if (spec == "no-reply") {
    faults.no_reply = true;
  } else if (spec == "heartbeat-loss") {
    faults.heartbeat_loss = true;
  } else if (spec.rfind("fault:", 0) == 0) {
    size_t used = 0;
    long code = 0;
    try {
      code = std::stol(spec.substr(6), &used, 0);
    } catch (const std::exception&) {
      bad("CODE is not a number");
    }
    if (used != spec.size() - 6 || code < 1 || code > 255) bad("CODE must be 1..255");
    faults.fault_code = static_cast<uint8_t>(code);
  } else if (spec == "wrong-pose" || spec.rfind("wrong-pose:", 0) == 0) {
    double mm = 5.0;
    if (spec.size() > 10) {
      size_t used = 0;
      try {
        mm = std::stod(spec.substr(11), &used);
      } catch (const std::exception&) {
        bad("MM is not a number");
      }
      if (used != spec.size() - 11 || !(mm > 0)) bad("MM must be a positive number");
    }
    faults.final_offset_m = Eigen::Vector3d(mm * 1e-3, 0, 0);
  } else {
    bad("unknown fault");
  }
}

// ---- the controller -------------------------------------------------------------------

ArmSimCore::ArmSimCore(ArmSimConfig config)
    : config_(std::move(config)), rng_(config_.seed), rest_pose_(config_.initial_T_base_flange) {}

Pose ArmSimCore::true_pose(double t) const {
  if (!move_) return rest_pose_;
  const double tm = t - move_start_;
  Pose T = move_->pose_at(tm);
  if (tm > move_->duration() && !move_->stopping()) {  // settling: the overshoot decays exponentially
    const double k = std::exp(-(tm - move_->duration()) / config_.settle_time_constant_s);
    T.translation() += k * overshoot_m_;
    T.linear() = (Eigen::AngleAxisd(k * overshoot_rotvec_.norm(),
                                    overshoot_rotvec_.norm() > 0 ? overshoot_rotvec_.normalized() : Eigen::Vector3d::UnitZ())
                      .toRotationMatrix() *
                  T.linear());
  }
  return T;
}

void ArmSimCore::emit(std::vector<can_frame>& out, const can_frame& f) {
  if (!status_.silent) out.push_back(f);
}

void ArmSimCore::ack(Opcode op, uint8_t txn, AckResult r, std::vector<can_frame>& out) {
  emit(out, can::encode(can::Ack{op, txn, r, status_.state, status_.fault}));
}

void ArmSimCore::halt(double t) {
  rest_pose_ = true_pose(t);
  move_.reset();
}

void ArmSimCore::enter_fault(uint8_t code, double t, std::vector<can_frame>& out) {
  halt(t);
  status_.state = WireState::fault;
  status_.fault = code;
  emit(out, can::encode(can::FaultEvent{code, WireState::fault, telemetry_seq_}));
}

void ArmSimCore::restore_link() {
  faults_.heartbeat_loss = false;
  status_.silent = false;
}

void ArmSimCore::on_frame(const can_frame& f, double t, std::vector<can_frame>& out) {
  step(t, out);
  try {
    if (f.can_id == can::kIdClientHeartbeat) {
      can::decode_heartbeat(f, can::kIdClientHeartbeat);
      last_client_heartbeat_ = t;
      status_.client_alive = true;
      return;
    }
    if (const auto e = can::decode_estop(f)) {
      if (faults_.no_reply) return;
      // Immediate halt wherever the arm is; latched until reset_fault.
      halt(t);
      status_.state = WireState::estopped;
      ack(Opcode::estop, e->txn, AckResult::accepted, out);
      return;
    }
    if (const auto c = can::decode_command(f)) {
      if (faults_.no_reply) return;
      switch (c->opcode) {
        case Opcode::stop:
          if (move_) move_->stop_at(t - move_start_);
          ack(Opcode::stop, c->txn, AckResult::accepted, out);
          return;
        case Opcode::reset_fault:
          if (status_.state == WireState::fault || status_.state == WireState::estopped) {
            status_.state = WireState::idle;
            status_.fault = 0;
            ack(Opcode::reset_fault, c->txn, AckResult::accepted, out);
          } else {
            ack(Opcode::reset_fault, c->txn, AckResult::not_faulted, out);
          }
          return;
        default:
          ack(c->opcode, c->txn, AckResult::accepted, out);
          return;
      }
    }
    if (f.can_id == can::kIdMove) {
      const auto r = move_rx_.feed(f);
      if (r.torn_txn) {
        ++status_.torn_transfers;
        ++status_.moves_rejected;
        if (!faults_.no_reply) ack(Opcode::move, *r.torn_txn, AckResult::malformed, out);
      }
      if (r.complete) handle_move(can::decode_move(*r.complete), t, out);
    }
    // Anything else is another node's traffic.
  } catch (const can::ProtocolError&) {
    ++status_.malformed_frames;  // dropped: the client sees a timeout
  }
}

void ArmSimCore::handle_move(const can::MoveCommand& m, double t, std::vector<can_frame>& out) {
  if (faults_.no_reply) return;
  auto reject = [&](AckResult r) {
    ++status_.moves_rejected;
    ack(Opcode::move, m.txn, r, out);
  };
  if (status_.state == WireState::estopped) return reject(AckResult::estopped);
  if (status_.state == WireState::fault) return reject(AckResult::faulted);
  if (status_.state == WireState::moving) return reject(AckResult::busy);
  if (!status_.client_alive) return reject(AckResult::no_heartbeat);
  if (!(m.speed_m_s > 0)) return reject(AckResult::bad_speed);
  if (m.T_base_flange.translation().norm() > config_.reach_m) return reject(AckResult::out_of_reach);

  Pose target = m.T_base_flange;
  target.translation() += faults_.final_offset_m;
  target.linear() = target.linear() * rot_z(deg2rad(faults_.final_offset_deg));
  const Pose from = true_pose(t);
  move_.emplace(from, target, m.speed_m_s, config_.motion);
  move_start_ = t;
  // The servo overshoots along the direction of motion, then settles.
  const Eigen::Vector3d dir = target.translation() - from.translation();
  overshoot_m_ = dir.norm() > 1e-9 ? Eigen::Vector3d(dir.normalized() * config_.settle_overshoot_m) : Eigen::Vector3d::Zero();
  const Eigen::Vector3d drot = rotvec(target.linear() * from.linear().transpose());
  overshoot_rotvec_ = drot.norm() > 1e-9 ? Eigen::Vector3d(drot.normalized() * deg2rad(config_.settle_overshoot_deg))
                                         : Eigen::Vector3d::Zero();
  const double residual = overshoot_m_.norm();
  settle_duration_ = residual > config_.settle_tolerance_m
                         ? config_.settle_time_constant_s * std::log(residual / config_.settle_tolerance_m)
                         : 0.0;
  move_faults_ = faults_.fault_code != 0;
  status_.state = WireState::moving;
  ++status_.moves_accepted;
  ack(Opcode::move, m.txn, AckResult::accepted, out);
  if (faults_.heartbeat_loss) status_.silent = true;
}

void ArmSimCore::step(double t, std::vector<can_frame>& out) {
  // Supervision of the client's heartbeat.
  if (last_client_heartbeat_ && t - *last_client_heartbeat_ > config_.heartbeat_timeout_s && status_.client_alive) {
    status_.client_alive = false;
    if (status_.state == WireState::moving) {
      // Controlled stop, then fault: motion resumes only after an explicit reset_fault.
      move_->stop_at(t - move_start_);
      status_.state = WireState::fault;
      status_.fault = can::fault_code::heartbeat_lost;
      emit(out, can::encode(can::FaultEvent{status_.fault, WireState::fault, telemetry_seq_}));
    }
  }
  if (move_) {
    const double tm = t - move_start_;
    if (move_faults_ && status_.state == WireState::moving && tm >= faults_.fault_after_s) {
      enter_fault(faults_.fault_code, t, out);
    } else if (tm >= move_->duration() + (move_->stopping() ? 0.0 : settle_duration_)) {
      rest_pose_ = move_->stopping() ? move_->pose_at(tm) : move_->to();
      move_.reset();
      if (status_.state == WireState::moving) status_.state = WireState::idle;
    }
  }
  if (t >= next_telemetry_) {
    const double period = 1.0 / config_.telemetry_rate_hz;
    next_telemetry_ = std::max(next_telemetry_ + period, t - period);  // no burst after a stall
    const auto frames = can::encode(can::Telemetry{telemetry_seq_++, noisy(true_pose(t)), status_.state, status_.fault});
    for (const auto& f : frames) emit(out, f);
    if (!status_.silent) ++status_.telemetry_sent;
  }
  if (t >= next_heartbeat_) {
    next_heartbeat_ = std::max(next_heartbeat_ + config_.heartbeat_period_s, t - config_.heartbeat_period_s);
    emit(out, can::encode(can::Heartbeat{heartbeat_counter_++, status_.state, status_.fault,
                                         static_cast<uint16_t>(std::lround(config_.telemetry_rate_hz))},
                          can::kIdControllerHeartbeat));
  }
}

double ArmSimCore::next_deadline() const {
  double d = std::min(next_telemetry_, next_heartbeat_);
  if (last_client_heartbeat_ && status_.client_alive) d = std::min(d, *last_client_heartbeat_ + config_.heartbeat_timeout_s);
  if (move_) {
    const double fault_at = move_faults_ ? move_start_ + faults_.fault_after_s : d;
    d = std::min({d, fault_at, move_start_ + move_->duration() + (move_->stopping() ? 0.0 : settle_duration_)});
  }
  return d;
}

Pose ArmSimCore::noisy(const Pose& T) {
  std::normal_distribution<double> n(0.0, 1.0);
  Pose out = T;
  if (config_.noise_position_m > 0)
    out.translation() += config_.noise_position_m * Eigen::Vector3d(n(rng_), n(rng_), n(rng_));
  if (config_.noise_rotation_deg > 0) {
    const Eigen::Vector3d r = deg2rad(config_.noise_rotation_deg) * Eigen::Vector3d(n(rng_), n(rng_), n(rng_));
    out.linear() = pose_from_rotvec(r, Eigen::Vector3d::Zero()).linear() * T.linear();
  }
  return out;
}

// ---- the runner -----------------------------------------------------------------------

ArmSimulator::ArmSimulator(ArmSimConfig config) : core_(std::move(config)), epoch_(std::chrono::steady_clock::now()) {}

ArmSimulator::~ArmSimulator() { stop(); }

double ArmSimulator::now() const {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - epoch_).count();
}

void ArmSimulator::add_port(std::unique_ptr<can::CanTransport> port) {
  // A listener that stops reading must not stall the controller: drop its frames instead.
  if (auto* sp = dynamic_cast<can::SeqPacketTransport*>(port.get())) sp->set_send_timeout(std::chrono::milliseconds(0));
  std::lock_guard lock(mutex_);
  pending_ports_.push_back(std::move(port));
}

void ArmSimulator::listen(const std::string& socket_path) {
  if (running_) throw std::logic_error("ArmSimulator::listen after start");
  listener_ = std::make_unique<can::SeqPacketListener>(socket_path);
}

void ArmSimulator::start() {
  if (running_.exchange(true)) return;
  thread_ = std::thread([this] { run(); });
}

void ArmSimulator::stop() {
  running_ = false;
  if (thread_.joinable()) thread_.join();
}

void ArmSimulator::set_faults(const ArmSimFaults& f) {
  std::lock_guard lock(mutex_);
  core_.set_faults(f);
}

void ArmSimulator::restore_link() {
  std::lock_guard lock(mutex_);
  core_.restore_link();
}

Pose ArmSimulator::T_base_flange() const {
  std::lock_guard lock(mutex_);
  return core_.true_pose(now());
}

ArmSimStatus ArmSimulator::status() const {
  std::lock_guard lock(mutex_);
  return core_.status();
}

size_t ArmSimulator::port_count() const {
  std::lock_guard lock(mutex_);
  return active_ports_ + pending_ports_.size();
}

void ArmSimulator::run() {
  std::vector<std::unique_ptr<can::CanTransport>> ports;
  std::vector<can_frame> out;
  std::vector<pollfd> fds;
  while (running_) {
    double wait_s = 0;
    {
      std::lock_guard lock(mutex_);
      for (auto& p : pending_ports_) ports.push_back(std::move(p));
      pending_ports_.clear();
      active_ports_ = ports.size();
      wait_s = core_.next_deadline() - now();
    }
    // Short polls keep stop() prompt.
    const int wait_ms = static_cast<int>(std::clamp(std::ceil(wait_s * 1e3), 0.0, 10.0));
    fds.clear();
    for (const auto& p : ports) fds.push_back({p->poll_fd(), POLLIN, 0});
    if (listener_) fds.push_back({listener_->poll_fd(), POLLIN, 0});
    ::poll(fds.data(), fds.size(), wait_ms);

    if (listener_ && (fds.back().revents & POLLIN))
      while (auto c = listener_->accept()) {
        c->set_send_timeout(std::chrono::milliseconds(0));
        ports.push_back(std::move(c));
      }
    std::vector<bool> dead(ports.size(), false);
    {
      std::lock_guard lock(mutex_);
      for (size_t i = 0; i < ports.size() && i < fds.size(); ++i) {
        if (!(fds[i].revents & (POLLIN | POLLHUP | POLLERR))) continue;
        try {
          // Drain what is queued, bounded so that one chatty client cannot starve the others.
          for (int n = 0; n < 64; ++n) {
            const auto f = ports[i]->receive(std::chrono::milliseconds(0));
            if (!f) break;
            core_.on_frame(*f, now(), out);
          }
        } catch (const can::TransportError&) {
          dead[i] = true;
        }
      }
      core_.step(now(), out);
    }
    for (size_t i = 0; i < ports.size(); ++i) {
      if (dead[i]) continue;
      for (const auto& f : out) {
        try {
          ports[i]->send(f);
        } catch (const can::TransportBusy&) {
          ++dropped_;
        } catch (const can::TransportError&) {
          dead[i] = true;
          break;
        }
      }
    }
    out.clear();
    for (size_t i = ports.size(); i-- > 0;)
      if (dead[i]) ports.erase(ports.begin() + static_cast<std::ptrdiff_t>(i));
  }
}

}  // namespace sta
