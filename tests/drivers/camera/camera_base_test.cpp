// The stale-frame rule alone; the base's streaming, screening and reconnect are exercised
// through each backend (sim_camera_test, v4l2_camera_test, aravis_camera_test).
#include "drivers/camera/camera_base.hpp"

#include <gtest/gtest.h>

namespace sta {
namespace {

TEST(StaleFrameRule, ArrivalStampedFramesSettleOneExposureAndOneFrameMore) {
  StaleFrameRule rule(StaleFrameParams{true, 1});
  EXPECT_FALSE(rule.stale(5));  // nothing changed yet
  rule.settings_changed(1'000'000, 2.0);  // at 1 ms, 2 us exposure in force
  EXPECT_TRUE(rule.stale(999'999));       // reached the host before the change
  EXPECT_TRUE(rule.stale(1'001'999));     // before the change plus one exposure
  EXPECT_TRUE(rule.stale(1'002'000));     // the one frame more
  EXPECT_FALSE(rule.stale(1'002'000));
  EXPECT_FALSE(rule.stale(1'500'000));
}

TEST(StaleFrameRule, ExposureStartStampedFramesAreStaleOnlyBeforeTheChange) {
  StaleFrameRule rule(StaleFrameParams{false, 0});
  rule.settings_changed(1000, 5000.0);
  EXPECT_TRUE(rule.stale(999));
  EXPECT_FALSE(rule.stale(1000));
  EXPECT_FALSE(rule.stale(1001));
}

TEST(StaleFrameRule, AFreshAcquisitionClearsIt) {
  StaleFrameRule rule(StaleFrameParams{true, 2});
  rule.settings_changed(1000, 1.0);
  rule.clear();
  EXPECT_FALSE(rule.stale(0));
}

}  // namespace
}  // namespace sta
