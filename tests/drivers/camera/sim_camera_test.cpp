#include "drivers/camera/sim_camera.hpp"
#include "drivers/camera/test_pattern_source.hpp"
#include "tests/support/wait.hpp"
#include "tests/test_support.hpp"

#include <gtest/gtest.h>

#include <atomic>
#include <cmath>
#include <mutex>
#include <thread>
#include <vector>

namespace sta {
namespace {

using namespace std::chrono_literals;

// A source whose every pixel encodes the request it was rendered for, so a frame's
// metadata can be checked against what really produced its pixels.
class EchoSource final : public FrameSource {
 public:
  cv::Mat render(const FrameRequest& r) override {
    {
      std::lock_guard lock(mutex);
      last = r;
    }
    ++renders;
    const int w = r.roi_width > 0 ? r.roi_width : width();
    const int h = r.roi_height > 0 ? r.roi_height : height();
    cv::Mat m(h, w, CV_16UC1);
    for (int y = 0; y < h; ++y)
      for (int x = 0; x < w; ++x) m.at<uint16_t>(y, x) = static_cast<uint16_t>((x * 37 + y * 11) % 4096);
    m.at<uint16_t>(0, 0) = static_cast<uint16_t>(std::lround(r.exposure_us) % 4096);
    return m;
  }
  int width() const override { return 64; }
  int height() const override { return 48; }
  std::mutex mutex;
  FrameRequest last;
  std::atomic<int> renders{0};
};

CameraErrorKind error_kind(const std::function<void()>& f) {
  try {
    f();
  } catch (const CameraError& e) {
    return e.kind();
  }
  ADD_FAILURE() << "no CameraError thrown";
  return CameraErrorKind::device_error;
}

struct SimCameraTest : ::testing::Test {
  std::shared_ptr<EchoSource> source = std::make_shared<EchoSource>();
  SimCameraOptions options() {
    SimCameraOptions o;
    o.frame_rate_hz = 200;
    return o;
  }
};

TEST_F(SimCameraTest, InfoReportsSensorFormatsAndIcdExposureRange) {
  SimCamera cam(source, test::icd().camera, options());
  cam.open();
  EXPECT_TRUE(cam.is_open());
  const CameraInfo i = cam.info();
  EXPECT_EQ(i.backend, "sim");
  EXPECT_EQ(i.sensor_width, 64);
  EXPECT_EQ(i.sensor_height, 48);
  EXPECT_EQ(i.pixel_formats.size(), 3u);
  EXPECT_EQ(i.exposure_min_us, test::icd().camera.exposure_min_us);
  EXPECT_EQ(i.exposure_max_us, test::icd().camera.exposure_max_us);
  cam.close();
  EXPECT_FALSE(cam.is_open());
  EXPECT_EQ(error_kind([&] { cam.grab(100ms); }), CameraErrorKind::device_error);
}

TEST_F(SimCameraTest, ExposureIsClampedToIcdLimitsAndReported) {
  SimCamera cam(source, test::icd().camera, options());
  cam.open();
  EXPECT_EQ(cam.set_exposure_us(1.0), 10.0);
  EXPECT_EQ(cam.set_exposure_us(5e6), 2e6);
  EXPECT_EQ(cam.set_exposure_us(1234.0), 1234.0);
  EXPECT_EQ(error_kind([&] { cam.set_exposure_us(0.0); }), CameraErrorKind::invalid_parameter);
  EXPECT_EQ(error_kind([&] { cam.set_exposure_us(-5.0); }), CameraErrorKind::invalid_parameter);
  EXPECT_EQ(error_kind([&] { cam.set_exposure_us(std::nan("")); }), CameraErrorKind::invalid_parameter);
  const Frame f = cam.grab(test::kGenerous);
  EXPECT_EQ(f.exposure_us, 1234.0);
  EXPECT_EQ(source->last.exposure_us, 1234.0);
  EXPECT_EQ(f.image.at<uint16_t>(0, 0), 1234);
  EXPECT_EQ(cam.set_gain(2.5), 2.5);
  EXPECT_EQ(cam.set_gain(100.0), 16.0);
  EXPECT_EQ(error_kind([&] { cam.set_gain(0.0); }), CameraErrorKind::invalid_parameter);
  EXPECT_EQ(cam.grab(test::kGenerous).gain, 16.0);
}

TEST_F(SimCameraTest, PixelFormatsConvertTwelveBitDn) {
  SimCamera cam(source, test::icd().camera, options());
  cam.open();
  cam.set_pixel_format(PixelFormat::mono16);
  const Frame f16 = cam.grab(test::kGenerous);
  cam.set_pixel_format(PixelFormat::mono12);
  const Frame f12 = cam.grab(test::kGenerous);
  cam.set_pixel_format(PixelFormat::mono8);
  const Frame f8 = cam.grab(test::kGenerous);
  ASSERT_EQ(f16.image.type(), CV_16UC1);
  ASSERT_EQ(f12.image.type(), CV_16UC1);
  ASSERT_EQ(f8.image.type(), CV_8UC1);
  EXPECT_EQ(f8.format, PixelFormat::mono8);
  EXPECT_EQ(cv::norm(f16.image, f12.image, cv::NORM_INF), 0.0);
  for (int y = 0; y < 48; ++y)
    for (int x = 0; x < 64; ++x) ASSERT_EQ(f8.image.at<uint8_t>(y, x), f16.image.at<uint16_t>(y, x) >> 4);
}

TEST_F(SimCameraTest, RoiIsAppliedAndCheckedAgainstTheSensor) {
  SimCamera cam(source, test::icd().camera, options());
  cam.open();
  cam.set_roi({8, 4, 32, 16});
  const Frame f = cam.grab(test::kGenerous);
  EXPECT_EQ(f.image.cols, 32);
  EXPECT_EQ(f.image.rows, 16);
  EXPECT_EQ(f.roi.x, 8);
  EXPECT_EQ(source->last.roi_y, 4);
  EXPECT_EQ(error_kind([&] { cam.set_roi({40, 0, 32, 16}); }), CameraErrorKind::invalid_parameter);
  EXPECT_EQ(error_kind([&] { cam.set_roi({-1, 0, 8, 8}); }), CameraErrorKind::invalid_parameter);
  cam.set_roi({});  // 0 width/height = full sensor
  EXPECT_EQ(cam.grab(test::kGenerous).image.cols, 64);
}

TEST_F(SimCameraTest, FrameIdsAndTimestampsIncrease) {
  SimCamera cam(source, test::icd().camera, options());
  cam.open();
  cam.set_exposure_us(1000);
  Frame prev = cam.grab(test::kGenerous);
  for (int i = 0; i < 3; ++i) {
    Frame f = cam.grab(test::kGenerous);
    EXPECT_EQ(f.frame_id, prev.frame_id + 1);
    EXPECT_GE(f.device_timestamp_ns, prev.device_timestamp_ns + 1'000'000);  // >= one exposure apart
    EXPECT_GT(f.host_timestamp, prev.host_timestamp);
    prev = std::move(f);
  }
}

TEST_F(SimCameraTest, GrabTimesOutWhenExposureExceedsTimeout) {
  SimCamera cam(source, test::icd().camera, options());
  cam.open();
  cam.set_exposure_us(300000);
  const auto t0 = std::chrono::steady_clock::now();
  EXPECT_EQ(error_kind([&] { cam.grab(50ms); }), CameraErrorKind::timeout);
  EXPECT_GE(std::chrono::steady_clock::now() - t0, 50ms);
}

TEST_F(SimCameraTest, StreamsWithIncreasingIdsAndNoLoss) {
  SimCamera cam(source, test::icd().camera, options());
  cam.open();
  cam.set_exposure_us(500);
  std::mutex m;
  std::vector<uint64_t> ids;
  cam.start_streaming(4, [&](Frame&& f) {
    std::lock_guard lock(m);
    ids.push_back(f.frame_id);
  });
  EXPECT_EQ(error_kind([&] { cam.grab(100ms); }), CameraErrorKind::invalid_parameter);
  test::wait_until([&] {
    std::lock_guard lock(m);
    return ids.size() >= 20;
  });
  cam.stop_streaming();
  ASSERT_GE(ids.size(), 20u);
  for (size_t i = 1; i < ids.size(); ++i) EXPECT_EQ(ids[i], ids[i - 1] + 1);
  EXPECT_EQ(cam.stats().frames_dropped, 0u);
  EXPECT_EQ(cam.stats().frames_delivered, ids.size());
}

TEST_F(SimCameraTest, FramesInFlightAtAnExposureChangeAreDiscarded) {
  SimCameraOptions o = options();
  o.real_time = false;  // the producer fills every buffer while the consumer is slow
  SimCamera cam(source, test::icd().camera, o);
  cam.open();
  cam.set_exposure_us(100);
  std::atomic<bool> changed{false};
  std::atomic<int> after_change{0}, mislabelled{0}, old_after_change{0};
  cam.start_streaming(4, [&](Frame&& f) {
    if (f.image.at<uint16_t>(0, 0) != std::lround(f.exposure_us)) ++mislabelled;
    if (changed) {
      ++after_change;
      if (f.exposure_us != 700.0) ++old_after_change;
      return;
    }
    test::wait_until([&] { return changed.load(); });  // the consumer holds its first frame
  });
  // The first frame is held in the callback, four more fill the queue and a sixth waits for a
  // buffer: all six rendered at 100 us.
  ASSERT_TRUE(test::wait_until([&] { return source->renders >= 6; }));
  EXPECT_EQ(cam.set_exposure_us(700), 700.0);
  changed = true;
  EXPECT_TRUE(test::wait_until([&] { return after_change > 3; }));
  cam.stop_streaming();
  EXPECT_EQ(mislabelled, 0);
  EXPECT_EQ(old_after_change, 0);  // the frame under way at the change was the held one
  EXPECT_GE(cam.stats().stale_frames_discarded, 5u);  // the four queued and the waiting one
}

TEST_F(SimCameraTest, SlowConsumerLosesFramesAndTheyAreCounted) {
  SimCameraOptions o = options();
  o.frame_rate_hz = 500;
  SimCamera cam(source, test::icd().camera, o);
  cam.open();
  cam.set_exposure_us(100);
  std::atomic<bool> release{false};
  // The consumer holds its first frame; at 500 Hz both buffers fill and the next frame is lost.
  cam.start_streaming(2, [&](Frame&&) { test::wait_until([&] { return release.load(); }); });
  EXPECT_TRUE(test::wait_until([&] { return cam.stats().frames_dropped > 0; }));
  release = true;
  cam.stop_streaming();
  EXPECT_GT(cam.stats().frames_dropped, 0u);
}

TEST_F(SimCameraTest, DisconnectIsTypedAndReconnectResumesStreaming) {
  SimCamera cam(source, test::icd().camera, options());
  cam.open();
  cam.set_exposure_us(200);
  std::atomic<int> frames{0};
  std::atomic<int> disconnects{0};
  cam.set_stream_error_handler([&](const CameraError& e) {
    if (e.kind() == CameraErrorKind::disconnected) ++disconnects;
  });
  cam.start_streaming(3, [&](Frame&&) { ++frames; });
  ASSERT_TRUE(test::wait_until([&] { return frames > 0; })) << "the stream never started";
  cam.simulate_disconnect();
  ASSERT_TRUE(test::wait_until([&] { return disconnects > 0; }));
  EXPECT_EQ(disconnects, 1);
  EXPECT_FALSE(cam.is_open());
  EXPECT_EQ(error_kind([&] { cam.set_exposure_us(300); }), CameraErrorKind::disconnected);
  ASSERT_TRUE(cam.reconnect());
  const int before = frames;
  EXPECT_TRUE(test::wait_until([&] { return frames > before; }));  // the cut stream resumed by itself
  cam.stop_streaming();
  EXPECT_EQ(cam.stats().reconnects, 1u);
  EXPECT_EQ(cam.grab(test::kGenerous).exposure_us, 200.0);  // settings survived
}

TEST(SimCameraWithTestPattern, ReportsKnownRadianceThroughTheCamera) {
  TestPatternOptions po;
  po.width = 120;
  po.height = 80;
  auto pattern = std::make_shared<TestPatternSource>(test::icd().camera, po);
  SimCamera cam(pattern, test::icd().camera);
  cam.open();
  cam.set_exposure_us(2000);
  const Frame f = cam.grab(test::kGenerous);
  const cv::Rect r = pattern->patch_rect(10);
  const double expected = pattern->expected_dn(pattern->patch_rate(10), 2000, 1.0);
  EXPECT_NEAR(cv::mean(f.image(r))[0], expected, 0.03 * expected);
}

}  // namespace
}  // namespace sta
