#include "simulators/arm/motion_model.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>

namespace sta {

CartesianMove::CartesianMove(const Pose& from, const Pose& to, double speed_m_s, const MotionLimits& limits)
    : from_(from), to_(to), q_from_(from.linear()), q_to_(to.linear()) {
  if (!(speed_m_s > 0) || !(limits.max_speed_m_s > 0) || !(limits.max_accel_m_s2 > 0) ||
      !(limits.max_angular_speed_rad_s > 0) || !(limits.max_angular_accel_rad_s2 > 0))
    throw std::invalid_argument("CartesianMove: speeds and accelerations must be positive");
  q_from_.normalize();
  q_to_.normalize();
  if (q_from_.dot(q_to_) < 0) q_to_.coeffs() = -q_to_.coeffs();  // the short way round
  distance_ = (to.translation() - from.translation()).norm();
  angle_ = q_from_.angularDistance(q_to_);
  constexpr double inf = std::numeric_limits<double>::infinity();
  const double v_lin = std::min(speed_m_s, limits.max_speed_m_s);
  // Limits on s: each physical limit divided by the length it scales.
  const double rate = std::min(distance_ > 0 ? v_lin / distance_ : inf, angle_ > 0 ? limits.max_angular_speed_rad_s / angle_ : inf);
  accel_ = std::min(distance_ > 0 ? limits.max_accel_m_s2 / distance_ : inf,
                    angle_ > 0 ? limits.max_angular_accel_rad_s2 / angle_ : inf);
  if (!std::isfinite(rate)) {  // no motion at all
    accel_ = 1.0;
    return;
  }
  t_acc_ = rate / accel_;
  if (rate * t_acc_ >= 1.0) {  // triangular: never reaches the speed limit
    t_acc_ = std::sqrt(1.0 / accel_);
    peak_rate_ = accel_ * t_acc_;
    t_flat_ = 0;
  } else {
    peak_rate_ = rate;
    t_flat_ = (1.0 - rate * t_acc_) / rate;
  }
  total_ = 2 * t_acc_ + t_flat_;
}

double CartesianMove::nominal_path(double t) const {
  if (t <= 0) return 0;
  if (t >= total_) return 1;
  if (t < t_acc_) return 0.5 * accel_ * t * t;
  if (t < t_acc_ + t_flat_) return 0.5 * accel_ * t_acc_ * t_acc_ + peak_rate_ * (t - t_acc_);
  const double left = total_ - t;
  return 1.0 - 0.5 * accel_ * left * left;
}

double CartesianMove::nominal_rate(double t) const {
  if (t <= 0 || t >= total_) return 0;
  if (t < t_acc_) return accel_ * t;
  if (t < t_acc_ + t_flat_) return peak_rate_;
  return accel_ * (total_ - t);
}

double CartesianMove::path_at(double t) const {
  if (!stopping_ || t <= stop_time_) return nominal_path(t);
  const double tau = std::min(t - stop_time_, stop_duration_);
  return std::min(1.0, stop_s_ + stop_rate_ * tau - 0.5 * accel_ * tau * tau);
}

double CartesianMove::path_rate_at(double t) const {
  if (!stopping_ || t <= stop_time_) return nominal_rate(t);
  const double tau = std::min(t - stop_time_, stop_duration_);
  return std::max(0.0, stop_rate_ - accel_ * tau);
}

void CartesianMove::stop_at(double t) {
  if (stopping_ && t >= stop_time_) return;
  stop_s_ = nominal_path(t);
  stop_rate_ = nominal_rate(t);
  stop_time_ = std::max(0.0, t);
  stop_duration_ = stop_rate_ / accel_;
  stopping_ = true;
}

Pose CartesianMove::interpolate(double s) const {
  Pose T = Pose::Identity();
  T.translation() = from_.translation() + s * (to_.translation() - from_.translation());
  T.linear() = q_from_.slerp(s, q_to_).normalized().toRotationMatrix();
  return T;
}

Pose CartesianMove::pose_at(double t) const { return interpolate(path_at(t)); }

}  // namespace sta
