// Cartesian motion of the simulated arm: the flange moves on a straight line and its
// orientation by slerp, both driven by one path parameter s in [0, 1] with a trapezoidal
// velocity profile whose limits make neither the linear nor the angular speed and
// acceleration exceed theirs. Pure: time in, pose out.
#pragma once

#include "algorithms/model/icd_types.hpp"

namespace sta {

struct MotionLimits {
  double max_speed_m_s = 0.25;
  double max_accel_m_s2 = 1.0;
  double max_angular_speed_rad_s = 0.5;
  double max_angular_accel_rad_s2 = 2.0;
};

class CartesianMove {
 public:
  // speed_m_s further caps the linear speed (the commanded speed limit).
  CartesianMove(const Pose& from, const Pose& to, double speed_m_s, const MotionLimits& limits);

  [[nodiscard]] Pose pose_at(double t) const;  // t: seconds since the start of the move
  [[nodiscard]] double path_at(double t) const;  // s(t)
  [[nodiscard]] double path_rate_at(double t) const;  // ds/dt
  [[nodiscard]] double duration() const { return stopping_ ? stop_time_ + stop_duration_ : total_; }
  [[nodiscard]] double distance_m() const { return distance_; }
  [[nodiscard]] double angle_rad() const { return angle_; }
  [[nodiscard]] const Pose& from() const { return from_; }
  [[nodiscard]] const Pose& to() const { return to_; }
  // Peak path acceleration, for the controlled stop and the tests.
  [[nodiscard]] double path_accel() const { return accel_; }

  // Controlled stop from time t: decelerate along the path at the limits until at rest.
  void stop_at(double t);
  [[nodiscard]] bool stopping() const { return stopping_; }

 private:
  [[nodiscard]] double nominal_path(double t) const;
  [[nodiscard]] double nominal_rate(double t) const;
  [[nodiscard]] Pose interpolate(double s) const;

  Pose from_, to_;
  Eigen::Quaterniond q_from_, q_to_;
  double distance_ = 0, angle_ = 0;
  double accel_ = 0, peak_rate_ = 0, t_acc_ = 0, t_flat_ = 0, total_ = 0;
  bool stopping_ = false;
  double stop_time_ = 0, stop_s_ = 0, stop_rate_ = 0, stop_duration_ = 0;
};

}  // namespace sta
