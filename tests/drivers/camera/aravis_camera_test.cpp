// The Aravis backend for real, against arv-fake-gv-camera-0.8 on 127.0.0.1, which every test
// starts itself (fresh process, so no setting leaks from one test to the next).
// The fake camera fills Mono8 pixels with ((x + y + frame_id) % 255) * (1 + log10(t / 10 ms)),
// so the mean brightness of a frame tells the exposure it was really taken at.
#include "drivers/camera/aravis_camera.hpp"
#include "tests/drivers/camera/fake_gige_camera.hpp"
#include "tests/support/wait.hpp"

#include <gtest/gtest.h>

#include <arv.h>

#include <atomic>
#include <cstdio>
#include <future>
#include <cmath>
#include <mutex>
#include <vector>

namespace sta {
namespace {

using namespace std::chrono_literals;

// Mean of the fake camera's Mono8 ramp for an exposure (truncation to integers costs 0.5 DN).
double fake_mean_mono8(double exposure_us) {
  const double scale = 1.0 + std::log10(exposure_us / 10000.0);
  return std::clamp(127.0 * scale - 0.5, 0.0, 255.0);
}

using test::wait_until;

// Mono12Packed on known bytes (GigE Vision 2.0 layout), an odd count with and without the
// padding byte, and a short buffer.
TEST(Mono12Packed, UnpacksTwoPixelsFromThreeBytes) {
  const std::vector<uint8_t> bytes = {0xAB, 0x3C, 0x12, 0xFF, 0x0F, 0x00, 0x45, 0x06};
  cv::Mat out(1, 4, CV_16UC1);
  ASSERT_TRUE(unpack_mono12_packed(bytes.data(), 6, out));
  EXPECT_EQ(out.at<uint16_t>(0), 0xABC);
  EXPECT_EQ(out.at<uint16_t>(1), 0x123);
  EXPECT_EQ(out.at<uint16_t>(2), 0xFFF);
  EXPECT_EQ(out.at<uint16_t>(3), 0x000);
  cv::Mat odd(1, 5, CV_16UC1);
  ASSERT_TRUE(unpack_mono12_packed(bytes.data(), 8, odd));
  EXPECT_EQ(odd.at<uint16_t>(4), 0x456);
  ASSERT_TRUE(unpack_mono12_packed(bytes.data(), 7, odd));
  EXPECT_EQ(odd.at<uint16_t>(4), 0x450) << "without the padding byte only the 8 MSBs arrive";
  EXPECT_FALSE(unpack_mono12_packed(bytes.data(), 5, out));
  cv::Mat rows(2, 3, CV_16UC1);  // pixels run on across rows
  const std::vector<uint8_t> two_rows = {0x01, 0x21, 0x03, 0x04, 0x43, 0x05, 0x06, 0x65, 0x07};
  ASSERT_TRUE(unpack_mono12_packed(two_rows.data(), 9, rows));
  EXPECT_EQ(rows.at<uint16_t>(0, 2), 0x043);
  EXPECT_EQ(rows.at<uint16_t>(1, 0), 0x054);
  EXPECT_EQ(rows.at<uint16_t>(1, 2), 0x076);
}

struct AravisFakeCamera : ::testing::Test {
  test::FakeGigeCamera fake;
};

TEST_F(AravisFakeCamera, OpensByAddressAndReportsDeviceInfo) {
  AravisCamera cam(test::FakeGigeCamera::kAddress);
  cam.open();
  ASSERT_TRUE(cam.is_open());
  const CameraInfo i = cam.info();
  EXPECT_EQ(i.backend, "aravis");
  EXPECT_EQ(i.vendor, "Aravis");
  EXPECT_EQ(i.model, "Fake");
  EXPECT_FALSE(i.serial.empty());
  EXPECT_EQ(i.sensor_width, 2048);
  EXPECT_EQ(i.sensor_height, 2048);
  EXPECT_EQ(i.pixel_formats, (std::vector<PixelFormat>{PixelFormat::mono8, PixelFormat::mono16}));
  EXPECT_EQ(i.exposure_min_us, 10.0);
  EXPECT_EQ(i.exposure_max_us, 1e7);
  // The fake camera predates the SFNC names: AravisCamera falls back to the old ones (the
  // simulated GigE camera, tests/simulators/gige, serves the SFNC names).
  const AravisFeatureNames names = cam.feature_names();
  EXPECT_EQ(names.exposure, "ExposureTimeAbs");
  EXPECT_EQ(names.gain, "GainRaw");
  EXPECT_EQ(names.serial, "DeviceID");
  EXPECT_EQ(cam.set_gain(3), 3.0);  // GainRaw is an Integer feature
  EXPECT_EQ(cam.set_gain(0), 0.0);
  try {
    cam.set_pixel_format(PixelFormat::mono12);  // the fake camera has no Mono12
    FAIL() << "Mono12 accepted";
  } catch (const CameraError& e) {
    EXPECT_EQ(e.kind(), CameraErrorKind::invalid_parameter);
    EXPECT_NE(std::string(e.what()).find("Mono12"), std::string::npos);
  }
  EXPECT_THROW(cam.set_roi({2000, 0, 100, 100}), CameraError);
  EXPECT_THROW(cam.set_exposure_us(0.0), CameraError);
}

TEST_F(AravisFakeCamera, OpeningAnAbsentCameraIsATypedError) {
  AravisCamera cam("127.0.0.2");  // nothing answers there
  try {
    cam.open();
    FAIL() << "opened a camera that does not exist";
  } catch (const CameraError& e) {
    EXPECT_EQ(e.kind(), CameraErrorKind::disconnected);
    EXPECT_NE(std::string(e.what()).find("127.0.0.2"), std::string::npos);
  }
}

TEST_F(AravisFakeCamera, BrightnessFollowsExposure) {
  AravisCamera cam(test::FakeGigeCamera::kAddress);
  cam.open();
  cam.set_pixel_format(PixelFormat::mono8);
  cam.set_roi({0, 0, 256, 256});
  double previous = -1;
  for (double t : {2000.0, 5000.0, 10000.0}) {
    EXPECT_NEAR(cam.set_exposure_us(t), t, 1.0);
    const Frame f = cam.grab(test::kGenerous);
    ASSERT_EQ(f.image.type(), CV_8UC1);
    EXPECT_EQ(f.image.cols, 256);
    EXPECT_NEAR(f.exposure_us, t, 1.0);
    const double mean = cv::mean(f.image)[0];
    EXPECT_NEAR(mean, fake_mean_mono8(t), 3.0) << "exposure " << t;
    EXPECT_GT(mean, previous + 20);
    previous = mean;
  }
}

TEST_F(AravisFakeCamera, DeliversMono8AndMono16) {
  AravisCamera cam(test::FakeGigeCamera::kAddress);
  cam.open();
  cam.set_roi({0, 0, 128, 64});
  cam.set_pixel_format(PixelFormat::mono16);
  const Frame f16 = cam.grab(test::kGenerous);
  EXPECT_EQ(f16.format, PixelFormat::mono16);
  EXPECT_EQ(f16.image.type(), CV_16UC1);
  EXPECT_EQ(f16.image.cols, 128);
  EXPECT_EQ(f16.image.rows, 64);
  cam.set_pixel_format(PixelFormat::mono8);
  const Frame f8 = cam.grab(test::kGenerous);
  EXPECT_EQ(f8.format, PixelFormat::mono8);
  EXPECT_EQ(f8.image.type(), CV_8UC1);
  EXPECT_GT(cv::mean(f8.image)[0], 50.0);
}

TEST_F(AravisFakeCamera, Streams100FramesWithoutLoss) {
  AravisCamera cam(test::FakeGigeCamera::kAddress);
  cam.open();
  cam.set_pixel_format(PixelFormat::mono8);
  cam.set_roi({0, 0, 512, 512});
  cam.set_frame_rate(100);
  std::mutex m;
  std::vector<uint64_t> ids;
  std::vector<uint64_t> stamps;
  cam.start_streaming(8, [&](Frame&& f) {
    std::lock_guard lock(m);
    ids.push_back(f.frame_id);
    stamps.push_back(f.device_timestamp_ns);
  });
  EXPECT_TRUE(wait_until([&] { std::lock_guard lock(m); return ids.size() >= 100; }));
  cam.stop_streaming();
  ASSERT_GE(ids.size(), 100u);
  for (size_t k = 1; k < ids.size(); ++k) {
    EXPECT_EQ(ids[k], ids[k - 1] + 1) << "frame " << k;
    EXPECT_GT(stamps[k], stamps[k - 1]);
  }
  const CameraStats s = cam.stats();
  EXPECT_EQ(s.frames_dropped, 0u);
  EXPECT_EQ(s.missing_packets, 0u);
  EXPECT_GE(s.frames_delivered, ids.size());
}

TEST_F(AravisFakeCamera, FrameIdsUnwrapAcrossThe16BitWrap) {
  // The fake camera's counter starts at 65000: 700 frames cross the 16-bit wrap.
  AravisCamera cam(test::FakeGigeCamera::kAddress);
  cam.open();
  cam.set_roi({0, 0, 32, 32});
  cam.set_frame_rate(1000);
  std::mutex m;
  std::vector<uint64_t> ids;
  cam.start_streaming(16, [&](Frame&& f) {
    std::lock_guard lock(m);
    ids.push_back(f.frame_id);
  });
  EXPECT_TRUE(wait_until([&] { std::lock_guard lock(m); return ids.size() >= 700; }));
  cam.stop_streaming();
  ASSERT_GE(ids.size(), 700u);
  EXPECT_LT(ids.front(), 65536u);
  EXPECT_GT(ids.back(), 65536u);
  for (size_t k = 1; k < ids.size(); ++k) ASSERT_EQ(ids[k], ids[k - 1] + 1) << "frame " << k;
  EXPECT_EQ(cam.stats().frames_dropped, 0u);
}

TEST_F(AravisFakeCamera, FramesAfterAnExposureChangeWereTakenAtTheNewExposure) {
  AravisCamera cam(test::FakeGigeCamera::kAddress);
  cam.open();
  cam.set_pixel_format(PixelFormat::mono8);
  cam.set_roi({0, 0, 256, 256});
  cam.set_frame_rate(100);
  cam.set_exposure_us(2000);
  std::atomic<int> frames{0}, wrong{0};
  std::mutex m;
  std::string first_wrong;
  cam.start_streaming(8, [&](Frame&& f) {
    ++frames;
    const double mean = cv::mean(f.image)[0];
    if (std::abs(mean - fake_mean_mono8(f.exposure_us)) > 3.0) {
      ++wrong;
      std::lock_guard lock(m);
      if (first_wrong.empty())
        first_wrong = "frame " + std::to_string(f.frame_id) + " reported " + std::to_string(f.exposure_us) +
                      " us but has mean " + std::to_string(mean);
    }
  });
  // Eight good frames before each change and after the last: every setting is exercised.
  const auto eight_more = [&] {
    const int before = frames;
    return wait_until([&] { return frames >= before + 8; });
  };
  for (double t : {10000.0, 2000.0, 5000.0, 10000.0, 2000.0}) {
    ASSERT_TRUE(eight_more()) << "frames stopped before the change to " << t << " us";
    cam.set_exposure_us(t);
  }
  ASSERT_TRUE(eight_more()) << "frames stopped after the last change";
  cam.stop_streaming();
  EXPECT_GE(frames, 48);
  EXPECT_EQ(wrong, 0) << first_wrong;
  EXPECT_GE(cam.stats().stale_frames_discarded, 5u);  // at least the margin frame per change
}

TEST_F(AravisFakeCamera, KilledCameraIsDisconnectedAndReconnectResumesStreaming) {
  AravisCamera cam(test::FakeGigeCamera::kAddress);
  cam.open();
  cam.set_pixel_format(PixelFormat::mono8);
  cam.set_roi({0, 0, 256, 256});  // x + y spans 0..510: the ramp covers 0..254 evenly
  cam.set_frame_rate(50);
  cam.set_exposure_us(5000);
  std::atomic<int> frames{0}, disconnects{0};
  std::mutex m;
  std::string message;
  cam.set_stream_error_handler([&](const CameraError& e) {
    if (e.kind() == CameraErrorKind::disconnected) ++disconnects;
    std::lock_guard lock(m);
    message = e.what();
  });
  std::atomic<double> last_mean{0};
  cam.start_streaming(4, [&](Frame&& f) {
    ++frames;
    last_mean = cv::mean(f.image)[0];
  });
  ASSERT_TRUE(wait_until([&] { return frames >= 10; }));
  fake.kill_now();
  ASSERT_TRUE(wait_until([&] { return disconnects > 0; })) << "no disconnection reported";
  EXPECT_EQ(disconnects, 1);
  EXPECT_NE(message.find("127.0.0.1"), std::string::npos) << message;
  EXPECT_FALSE(cam.is_open());
  try {
    cam.set_exposure_us(1000);
    FAIL() << "a disconnected camera accepted a setting";
  } catch (const CameraError& e) {
    EXPECT_EQ(e.kind(), CameraErrorKind::disconnected);
  }
  EXPECT_FALSE(cam.reconnect());  // nothing there yet

  fake.start();  // a fresh process with factory settings
  ASSERT_TRUE(cam.reconnect());
  const int before = frames;
  ASSERT_TRUE(wait_until([&] { return frames >= before + 10; })) << "frames did not flow again";
  cam.stop_streaming();
  EXPECT_TRUE(cam.is_open());
  EXPECT_EQ(cam.stats().reconnects, 1u);
  // Settings were restored on the new process: ROI, format, exposure.
  const Frame f = cam.grab(test::kGenerous);
  EXPECT_EQ(f.image.cols, 256);
  EXPECT_EQ(f.format, PixelFormat::mono8);
  EXPECT_NEAR(f.exposure_us, 5000.0, 1.0);
  EXPECT_NEAR(cv::mean(f.image)[0], fake_mean_mono8(5000), 3.0);
}

// A grab waits for frames with a long timeout (60 s on the bench); the camera dies meanwhile:
// the grab ends `disconnected` within the stall and heartbeat checks (seconds), not when its
// timeout is up. The fake camera waits for software triggers here, so no frame ever comes.
TEST_F(AravisFakeCamera, AGrabEndsDisconnectedSoonAfterTheCameraDiesNotAtItsTimeout) {
  {
    // Settings persist in the fake camera between connections.
    GError* error = nullptr;
    ArvCamera* c = arv_camera_new(test::FakeGigeCamera::kAddress, &error);
    ASSERT_NE(c, nullptr) << (error ? error->message : "");
    arv_camera_set_string(c, "TriggerSelector", "FrameStart", nullptr);
    arv_camera_set_string(c, "TriggerSource", "Software", nullptr);
    arv_camera_set_string(c, "TriggerMode", "On", &error);
    ASSERT_EQ(error, nullptr) << error->message;
    g_object_unref(c);
  }
  AravisCamera cam(test::FakeGigeCamera::kAddress);
  cam.open();
  constexpr auto kGrabTimeout = 60s;
  const auto t0 = std::chrono::steady_clock::now();
  auto grab = std::async(std::launch::async, [&] {
    try {
      cam.grab(kGrabTimeout);
      return std::string("a frame");
    } catch (const CameraError& e) {
      return std::string(to_string(e.kind()));
    }
  });
  // The grab is under way (its stream started) or about to be: either way it must end soon.
  EXPECT_EQ(grab.wait_for(1s), std::future_status::timeout) << "a frame arrived without a trigger";
  fake.kill_now();
  const auto t_kill = std::chrono::steady_clock::now();
  ASSERT_EQ(grab.wait_for(kGrabTimeout), std::future_status::ready);
  const double after_kill_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t_kill).count();
  EXPECT_EQ(grab.get(), "disconnected");
  // Stall check 1.5 s + one control read (5 x 500 ms), or the heartbeat (about 5 s); far below
  // the 60 s timeout, with room for a loaded machine.
  EXPECT_LT(after_kill_s, 30.0);
  std::printf("grab ended disconnected %.1f s after the camera died (grab timeout %lld s, started %.1f s before)\n",
              after_kill_s, static_cast<long long>(kGrabTimeout.count()),
              std::chrono::duration<double>(t_kill - t0).count());
}

}  // namespace
}  // namespace sta
