#include "drivers/camera/timed_camera.hpp"
#include "drivers/camera/sim_camera.hpp"
#include "drivers/camera/test_pattern_source.hpp"
#include "tests/support/wait.hpp"
#include "tests/test_support.hpp"

#include <gtest/gtest.h>

namespace sta {
namespace {

TEST(TimedCamera, AddsUpTheCamerasOwnGrabTimeAndPassesEverythingThrough) {
  TestPatternOptions po;
  po.width = 32;
  po.height = 24;
  SimCamera sim(std::make_shared<TestPatternSource>(test::icd().camera, po), test::icd().camera);
  TimedCamera cam(sim);
  cam.open();
  EXPECT_TRUE(sim.is_open());
  EXPECT_EQ(cam.info().sensor_width, 32);
  EXPECT_EQ(cam.set_exposure_us(20000), 20000.0);
  EXPECT_EQ(cam.grab_ms(), 0.0);
  const Frame f = cam.grab(test::kGenerous);
  EXPECT_EQ(f.exposure_us, 20000.0);
  EXPECT_GE(cam.grab_ms(), 20.0);  // a real-time simulated grab lasts its exposure
  const double one = cam.grab_ms();
  EXPECT_THROW(cam.grab(std::chrono::milliseconds(1)), CameraError);  // a timeout is camera time too
  EXPECT_GT(cam.grab_ms(), one);
  EXPECT_EQ(cam.stats().frames_delivered, sim.stats().frames_delivered);
  cam.close();
  EXPECT_FALSE(sim.is_open());
}

}  // namespace
}  // namespace sta
