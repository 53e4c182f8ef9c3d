// Runs against a real V4L2 capture device when the machine has one.
#include "drivers/camera/v4l2_camera.hpp"

#include <gtest/gtest.h>

#include <filesystem>

namespace sta {
namespace {

std::string first_video_device() {
  std::error_code ec;
  for (const auto& e : std::filesystem::directory_iterator("/dev", ec))
    if (e.path().filename().string().starts_with("video")) return e.path().string();
  return {};
}

TEST(V4l2Device, OpensAndGrabsFromARealDevice) {
  const std::string dev = first_video_device();
  if (dev.empty()) GTEST_SKIP() << "no /dev/video* device on this machine";
  V4l2Camera cam(dev);
  try {
    cam.open();
  } catch (const CameraError& e) {
    // Many /dev/video* nodes are metadata or output nodes of the same camera.
    if (e.kind() == CameraErrorKind::invalid_parameter) GTEST_SKIP() << dev << " is not a capture node: " << e.what();
    throw;
  }
  const CameraInfo i = cam.info();
  EXPECT_EQ(i.backend, "v4l2");
  EXPECT_GT(i.sensor_width, 0);
  if (i.pixel_formats.empty()) GTEST_SKIP() << dev << " offers none of GREY/Y10/Y12/Y16 (colour camera?)";
  cam.set_pixel_format(i.pixel_formats.front());
  if (i.exposure_max_us > 0) {
    const double applied = cam.set_exposure_us(10000);
    EXPECT_GE(applied, i.exposure_min_us);
    EXPECT_LE(applied, i.exposure_max_us);
  }
  const Frame f = cam.grab(std::chrono::seconds(3));
  EXPECT_FALSE(f.image.empty());
  EXPECT_EQ(f.format, i.pixel_formats.front());
}

}  // namespace
}  // namespace sta
