// The Cartesian motion model: endpoints, speed and acceleration limits on position and on
// rotation angle, synchronised slerp, and the controlled stop.
#include "algorithms/geometry/pose.hpp"
#include "simulators/arm/motion_model.hpp"

#include <gtest/gtest.h>

namespace sta {
namespace {

struct Peaks {
  double v = 0, a = 0, w = 0, alpha = 0;
};

// Finite-difference peaks of linear/angular speed and acceleration over the move.
Peaks sample_peaks(const CartesianMove& m, double dt = 1e-3) {
  Peaks p;
  double prev_v = 0, prev_w = 0;
  for (double t = 0; t < m.duration() + 2 * dt; t += dt) {
    const Pose a = m.pose_at(t), b = m.pose_at(t + dt);
    const double v = (b.translation() - a.translation()).norm() / dt;
    const double w = Eigen::AngleAxisd(b.linear() * a.linear().transpose()).angle() / dt;
    p.v = std::max(p.v, v);
    p.w = std::max(p.w, w);
    p.a = std::max(p.a, std::abs(v - prev_v) / dt);
    p.alpha = std::max(p.alpha, std::abs(w - prev_w) / dt);
    prev_v = v;
    prev_w = w;
  }
  return p;
}

const MotionLimits kLimits{0.25, 1.0, deg2rad(30), deg2rad(120)};

TEST(MotionModel, StartsAndEndsAtTheEndpoints) {
  const Pose from = pose_from_rotvec({0.1, 0.2, 0.3}, {0.4, 0, 0.3});
  const Pose to = pose_from_rotvec({-0.2, 0.1, 0.5}, {0.6, 0.1, 0.2});
  const CartesianMove m(from, to, 0.2, kLimits);
  EXPECT_LT(pose_error(m.pose_at(0), from).translation_m.norm(), 1e-12);
  EXPECT_LT(pose_error(m.pose_at(m.duration()), to).translation_m.norm(), 1e-12);
  EXPECT_LT(pose_error(m.pose_at(m.duration() + 1), to).rotation_rad.norm(), 1e-9);
}

TEST(MotionModel, LongTranslationReachesButNeverExceedsTheCommandedSpeed) {
  const Pose from = pose_from_rotvec({0, 0, 0}, {0, 0, 0});
  const Pose to = pose_from_rotvec({0, 0, 0}, {0.5, 0, 0});
  const CartesianMove m(from, to, 0.1, kLimits);
  // Trapezoid: 0.1 s ramps at 1 m/s², cruise at 0.1 m/s for the rest: 0.5 / 0.1 + 0.1 s.
  EXPECT_NEAR(m.duration(), 5.1, 1e-9);
  const Peaks p = sample_peaks(m);
  EXPECT_NEAR(p.v, 0.1, 1e-3);
  EXPECT_LE(p.a, 1.0 * 1.02);
}

TEST(MotionModel, ShortMoveIsTriangular) {
  const CartesianMove m(Pose::Identity(), pose_from_rotvec({0, 0, 0}, {0.01, 0, 0}), 0.25, kLimits);
  EXPECT_NEAR(m.duration(), 2 * std::sqrt(0.01 / 1.0), 1e-9);  // accelerate half way, brake half way
  EXPECT_LT(sample_peaks(m).v, 0.25);
}

TEST(MotionModel, RotationDominatedMoveRespectsTheAngularLimitsAndSlerps) {
  const Pose from = Pose::Identity();
  const Pose to = pose_from_rotvec({0, 0, deg2rad(90)}, {0.01, 0, 0});
  const CartesianMove m(from, to, 0.25, kLimits);
  const Peaks p = sample_peaks(m);
  EXPECT_LE(p.w, deg2rad(30) * 1.001);
  EXPECT_GT(p.w, deg2rad(30) * 0.99);
  EXPECT_LE(p.alpha, deg2rad(120) * 1.05);
  EXPECT_LT(p.v, 0.25);  // the linear part is slowed to stay in step
  // Halfway in time (symmetric profile) is halfway along both: 45 deg about z and 5 mm.
  const Pose mid = m.pose_at(m.duration() / 2);
  EXPECT_NEAR(rad2deg(Eigen::AngleAxisd(mid.linear()).angle()), 45.0, 1e-6);
  EXPECT_NEAR(mid.translation().x(), 0.005, 1e-9);
}

TEST(MotionModel, ControlledStopDeceleratesAtTheLimitAndHolds) {
  const CartesianMove nominal(Pose::Identity(), pose_from_rotvec({0, 0, 0}, {0.5, 0, 0}), 0.2, kLimits);
  CartesianMove m = nominal;
  m.stop_at(1.0);  // cruising at 0.2 m/s
  EXPECT_NEAR(m.duration(), 1.2, 1e-9);  // 0.2 m/s at 1 m/s²
  const double x_stop = m.pose_at(1.0).translation().x();
  EXPECT_NEAR(m.pose_at(5).translation().x(), x_stop + 0.02, 1e-9);  // v²/2a = 2 cm
  EXPECT_LE(sample_peaks(m).a, 1.02);
}

TEST(MotionModel, NoMotionIsZeroDuration) {
  const CartesianMove m(Pose::Identity(), Pose::Identity(), 0.1, kLimits);
  EXPECT_EQ(m.duration(), 0.0);
  EXPECT_THROW(CartesianMove(Pose::Identity(), Pose::Identity(), 0.0, kLimits), std::invalid_argument);
}

}  // namespace
}  // namespace sta
