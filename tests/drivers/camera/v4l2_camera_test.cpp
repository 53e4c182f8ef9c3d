// The V4L2 backend end to end against FakeV4l2Device: the real V4l2Camera code (its ioctls,
// mmap buffers, poll, the base's streaming thread, stale rule and reconnect) on a device that
// speaks the kernel's API from memory.
#include "drivers/camera/v4l2_camera.hpp"
#include "tests/drivers/camera/fake_v4l2_device.hpp"
#include "tests/support/wait.hpp"

#include <gtest/gtest.h>

#include <atomic>
#include <mutex>
#include <vector>

namespace sta {
namespace {

using namespace std::chrono_literals;
using test::FakeV4l2Device;
using test::FakeV4l2Options;
using test::offering_only;

// A camera opened on a fresh fake device.
struct Rig {
  explicit Rig(const FakeV4l2Options& o = {}) : dev(std::make_shared<FakeV4l2Device>(o)), cam(o.path, dev) { cam.open(); }
  std::shared_ptr<FakeV4l2Device> dev;
  V4l2Camera cam;
};

CameraError error_of(const std::function<void()>& f) {
  try {
    f();
  } catch (const CameraError& e) {
    return e;
  }
  ADD_FAILURE() << "no CameraError thrown";
  return CameraError(CameraErrorKind::device_error, "none");
}

// Frames delivered to a callback, for the test thread to look at.
struct Collector {
  std::mutex m;
  std::vector<Frame> frames;
  std::function<void(Frame&&)> callback() {
    return [this](Frame&& f) {
      std::lock_guard lock(m);
      frames.push_back(std::move(f));
    };
  }
  size_t size() {
    std::lock_guard lock(m);
    return frames.size();
  }
  std::vector<Frame> copy() {
    std::lock_guard lock(m);
    return frames;
  }
};

uint32_t pixel(const Frame& f, int x, int y) {
  return f.image.type() == CV_8UC1 ? f.image.at<uint8_t>(y, x) : f.image.at<uint16_t>(y, x);
}
uint32_t exposure_units_in_pixels(const Frame& f) { return pixel(f, 0, 0); }
uint32_t sequence_in_pixels(const Frame& f) { return pixel(f, 1, 0); }

// Every pixel of a frame is the device's scene at its sensor position, but the two that
// carry the exposure and the sequence (delivered (0, 0) and (1, 0)).
::testing::AssertionResult holds_the_scene(const Frame& f, uint32_t fourcc, int x0, int y0) {
  const uint32_t seq = sequence_in_pixels(f);
  for (int y = 0; y < f.image.rows; ++y)
    for (int x = 0; x < f.image.cols; ++x) {
      if (y == 0 && x < 2) continue;
      const uint32_t want = FakeV4l2Device::scene_dn(fourcc, x0 + x, y0 + y, seq);
      if (pixel(f, x, y) != want)
        return ::testing::AssertionFailure() << "pixel (" << x << ", " << y << ") is " << pixel(f, x, y) << ", the device wrote "
                                             << want;
    }
  return ::testing::AssertionSuccess();
}

TEST(V4l2CameraFake, OpenReportsWhatTheDeviceOffersAndSelectsManualExposure) {
  auto dev = std::make_shared<FakeV4l2Device>();
  V4l2Camera cam("/dev/video-fake", dev);
  EXPECT_FALSE(cam.is_open());
  cam.open();
  ASSERT_TRUE(cam.is_open());
  const CameraInfo i = cam.info();
  EXPECT_EQ(i.backend, "v4l2");
  EXPECT_EQ(i.vendor, "fake-v4l2");
  EXPECT_EQ(i.model, "Fake Grey Camera");
  EXPECT_EQ(i.serial, "usb-fake-1.2");
  EXPECT_EQ(i.sensor_width, 64);
  EXPECT_EQ(i.sensor_height, 48);
  EXPECT_EQ(i.pixel_formats, (std::vector<PixelFormat>{PixelFormat::mono8, PixelFormat::mono12, PixelFormat::mono16}));
  EXPECT_EQ(i.exposure_min_us, 100.0);
  EXPECT_EQ(i.exposure_max_us, 500000.0);
  EXPECT_EQ(i.gain_min, 0.0);
  EXPECT_EQ(i.gain_max, 255.0);
  EXPECT_EQ(dev->exposure_auto(), V4L2_EXPOSURE_MANUAL);
  EXPECT_EQ(dev->open_descriptors(), 1);
  cam.close();
  EXPECT_FALSE(cam.is_open());
  EXPECT_EQ(dev->open_descriptors(), 0);
  EXPECT_EQ(error_of([&] { cam.grab(100ms); }).kind(), CameraErrorKind::device_error);
}

TEST(V4l2CameraFake, MissingDeviceIsDisconnectedAndNamed) {
  auto dev = std::make_shared<FakeV4l2Device>();
  V4l2Camera cam("/dev/video-elsewhere", dev);
  const CameraError e = error_of([&] { cam.open(); });
  EXPECT_EQ(e.kind(), CameraErrorKind::disconnected);
  EXPECT_NE(std::string(e.what()).find("/dev/video-elsewhere"), std::string::npos) << e.what();
}

// One case per fourcc the backend reads: the delivered image is the device's pixels, DN for DN.
class V4l2CameraFormats : public ::testing::TestWithParam<uint32_t> {};

TEST_P(V4l2CameraFormats, StreamingDeliversTheDevicesPixelsAndMetadata) {
  const uint32_t fourcc = GetParam();
  FakeV4l2Options o = offering_only(fourcc);
  o.line_padding = 6;        // bytesperline beyond the pixels
  o.dirty_high_bits = true;  // Y10 / Y12 words with bits set above their depth
  Rig rig(o);
  auto& [dev, cam] = rig;
  const PixelFormat format = *v4l2::delivered_format(fourcc);
  cam.set_pixel_format(format);
  EXPECT_EQ(cam.set_exposure_us(1000), 1000.0);
  Collector got;
  cam.start_streaming(4, got.callback());
  ASSERT_TRUE(test::wait_until([&] { return got.size() >= 12; })) << "frames: " << got.size();
  cam.stop_streaming();
  EXPECT_FALSE(dev->streaming());
  EXPECT_EQ(dev->mapped_buffers(), 0u) << "buffers left mapped after stop_streaming";
  const auto frames = got.copy();
  for (size_t k = 0; k < frames.size(); ++k) {
    const Frame& f = frames[k];
    SCOPED_TRACE("frame " + std::to_string(k) + " of " + v4l2::fourcc_name(fourcc));
    ASSERT_EQ(f.image.type(), format == PixelFormat::mono8 ? CV_8UC1 : CV_16UC1);
    ASSERT_EQ(f.image.cols, 64);
    ASSERT_EQ(f.image.rows, 48);
    EXPECT_EQ(f.format, format);
    EXPECT_EQ(f.exposure_us, 1000.0);
    EXPECT_EQ(exposure_units_in_pixels(f), 10u);  // what the device exposed this frame at
    EXPECT_TRUE(holds_the_scene(f, fourcc, 0, 0));
    EXPECT_EQ(f.roi.width, 64);
    EXPECT_EQ(f.roi.height, 48);
    if (k > 0) {
      const Frame& p = frames[k - 1];
      const uint32_t mask = (1u << FakeV4l2Device::depth(fourcc)) - 1u;
      EXPECT_GT(f.frame_id, p.frame_id);
      // Frame ids follow the device's sequence (a gap is a frame the device lost).
      EXPECT_EQ((sequence_in_pixels(f) - sequence_in_pixels(p)) & mask, (f.frame_id - p.frame_id) & mask);
      EXPECT_GT(f.device_timestamp_ns, p.device_timestamp_ns);
      EXPECT_GT(f.host_timestamp, p.host_timestamp);
    }
  }
  const CameraStats s = cam.stats();
  EXPECT_EQ(s.frames_delivered, frames.size());
  cam.close();
  EXPECT_EQ(dev->open_descriptors(), 0);
}

INSTANTIATE_TEST_SUITE_P(AllGreyFourccs, V4l2CameraFormats,
                         ::testing::Values(v4l2::kGrey, v4l2::kY10, v4l2::kY10P, v4l2::kY12, v4l2::kY12P, v4l2::kY16),
                         [](const auto& p) { return v4l2::fourcc_name(p.param); });

TEST(V4l2CameraFake, ExposureAndGainAreSnappedClampedAndReadBack) {
  Rig rig;
  auto& [dev, cam] = rig;
  EXPECT_EQ(cam.set_exposure_us(1234), 1200.0);  // 100 us units
  EXPECT_EQ(dev->exposure_units(), 12);
  EXPECT_EQ(cam.set_exposure_us(1e9), 500000.0);
  EXPECT_EQ(cam.set_exposure_us(10), 100.0);
  EXPECT_EQ(error_of([&] { cam.set_exposure_us(0); }).kind(), CameraErrorKind::invalid_parameter);
  EXPECT_EQ(error_of([&] { cam.set_exposure_us(std::nan("")); }).kind(), CameraErrorKind::invalid_parameter);
  EXPECT_EQ(cam.set_gain(20.4), 20.0);
  EXPECT_EQ(cam.set_gain(1000), 255.0);
  cam.set_pixel_format(PixelFormat::mono16);
  cam.set_exposure_us(700);
  const Frame f = cam.grab(test::kGenerous);
  EXPECT_EQ(f.exposure_us, 700.0);
  EXPECT_EQ(f.gain, 255.0);
  EXPECT_EQ(exposure_units_in_pixels(f), 7u);
  EXPECT_EQ(dev->mapped_buffers(), 0u);  // a grab's buffers are gone after it
}

// Drivers restart `sequence` at every STREAMON: a grab after a stream (or another grab) must
// take the first frame of its own stream, not wait until the sequence passes the old one.
TEST(V4l2CameraFake, AGrabAfterAStreamTakesTheFirstFrameOfItsOwnStream) {
  Rig rig(offering_only(v4l2::kY16));
  auto& cam = rig.cam;
  cam.set_exposure_us(500);
  Collector got;
  cam.start_streaming(4, got.callback());
  ASSERT_TRUE(test::wait_until([&] { return got.size() >= 30; }));
  cam.stop_streaming();
  const uint64_t last_streamed = got.copy().back().frame_id;
  const Frame a = cam.grab(test::kGenerous);
  const Frame b = cam.grab(test::kGenerous);
  EXPECT_EQ(sequence_in_pixels(a), 0u);
  EXPECT_EQ(sequence_in_pixels(b), 0u);
  EXPECT_GT(a.frame_id, last_streamed);  // ids still increase
  EXPECT_GT(b.frame_id, a.frame_id);
}

TEST(V4l2CameraFake, DeviceWithoutGainSaysSo) {
  FakeV4l2Options o;
  o.gain = false;
  Rig rig(o);
  auto& cam = rig.cam;
  const CameraError e = error_of([&] { cam.set_gain(2); });
  EXPECT_EQ(e.kind(), CameraErrorKind::invalid_parameter);
  EXPECT_NE(std::string(e.what()).find("no gain control"), std::string::npos) << e.what();
}

// The device applies a change one frame late (it exposes frame k+1 while delivering frame k):
// every frame delivered across the changes was exposed at the exposure it reports.
TEST(V4l2CameraFake, EveryFrameAcrossExposureChangesWasTakenAtTheExposureItReports) {
  Rig rig(offering_only(v4l2::kY16));
  auto& [dev, cam] = rig;
  cam.set_exposure_us(1000);
  Collector got;
  cam.start_streaming(4, got.callback());
  ASSERT_TRUE(test::wait_until([&] { return got.size() >= 3; }));
  for (double us : {3000.0, 500.0, 2000.0, 800.0, 1500.0}) {
    cam.set_exposure_us(us);
    ASSERT_TRUE(test::wait_until([&] {
      const auto frames = got.copy();
      int at_new = 0;
      for (const auto& f : frames) at_new += f.exposure_us == us;
      return at_new >= 3;
    })) << "no frames at " << us << " us";
  }
  cam.stop_streaming();
  const auto frames = got.copy();
  int wrong = 0;
  for (const auto& f : frames)
    if (exposure_units_in_pixels(f) * 100.0 != f.exposure_us) ++wrong;
  EXPECT_EQ(wrong, 0) << "of " << frames.size() << " frames";
  EXPECT_GE(cam.stats().stale_frames_discarded, 5u);  // at least the late frame of each change
}

TEST(V4l2CameraFake, RoiUsesTheCropSelectionAsTheDriverAlignsIt) {
  Rig rig(offering_only(v4l2::kY16));
  auto& [dev, cam] = rig;
  Collector got;
  cam.start_streaming(3, got.callback());
  ASSERT_TRUE(test::wait_until([&] { return got.size() >= 2; }));
  cam.set_roi({11, 5, 33, 20});  // mid-stream: the buffers are re-made for the new size
  const size_t at_change = got.size();
  ASSERT_TRUE(test::wait_until([&] { return got.size() >= at_change + 5; }));
  cam.stop_streaming();
  const auto frames = got.copy();
  bool seen_new = false;
  for (size_t k = 0; k < frames.size(); ++k) {
    const Frame& f = frames[k];
    if (f.image.cols == 64) {
      EXPECT_FALSE(seen_new) << "a full frame after the cropped ones";
      continue;
    }
    seen_new = true;
    // The fake crops on even columns and widths and reports the rectangle it applied.
    EXPECT_EQ(f.roi.x, 10);
    EXPECT_EQ(f.roi.y, 5);
    EXPECT_EQ(f.roi.width, 32);
    EXPECT_EQ(f.roi.height, 20);
    ASSERT_EQ(f.image.cols, 32);
    ASSERT_EQ(f.image.rows, 20);
    EXPECT_TRUE(holds_the_scene(f, v4l2::kY16, 10, 5));
  }
  EXPECT_TRUE(seen_new);
  const CameraError e = error_of([&] { cam.set_roi({60, 0, 8, 8}); });
  EXPECT_EQ(e.kind(), CameraErrorKind::invalid_parameter);
  EXPECT_NE(std::string(e.what()).find("ROI"), std::string::npos) << e.what();
}

TEST(V4l2CameraFake, WithoutACropSelectionTheRoiIsCutInSoftware) {
  FakeV4l2Options o = offering_only(v4l2::kY12);
  o.crop = false;
  Rig rig(o);
  auto& cam = rig.cam;
  cam.set_roi({11, 5, 33, 20});
  const Frame f = cam.grab(test::kGenerous);
  EXPECT_EQ(f.roi.x, 11);
  EXPECT_EQ(f.roi.width, 33);
  ASSERT_EQ(f.image.cols, 33);
  ASSERT_EQ(f.image.rows, 20);
  // The cut leaves out the sequence pixels: the frame must be the scene of one early sequence.
  auto is_scene_of = [&](uint32_t seq) {
    for (int y = 0; y < f.image.rows; ++y)
      for (int x = 0; x < f.image.cols; ++x)
        if (pixel(f, x, y) != FakeV4l2Device::scene_dn(v4l2::kY12, 11 + x, 5 + y, seq)) return false;
    return true;
  };
  bool found = false;
  for (uint32_t seq = 0; seq < 1000 && !found; ++seq) found = is_scene_of(seq);
  EXPECT_TRUE(found) << "the frame is not the device's pixels at (11, 5)";
}

TEST(V4l2CameraFake, FormatsTheDeviceCannotDeliverAreRefusedClearly) {
  {
    FakeV4l2Options o;
    o.formats = {v4l2::kGrey, v4l2::fourcc('Y', 'U', 'Y', 'V')};
    Rig rig(o);
    auto& cam = rig.cam;
    EXPECT_EQ(cam.info().pixel_formats, std::vector<PixelFormat>{PixelFormat::mono8});
    const CameraError e = error_of([&] { cam.set_pixel_format(PixelFormat::mono16); });
    EXPECT_EQ(e.kind(), CameraErrorKind::invalid_parameter);
    EXPECT_NE(std::string(e.what()).find("Mono16"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find(o.path), std::string::npos) << e.what();
  }
  {
    // The driver lists Y16 but answers S_FMT with what it has: named, not streamed as Y16.
    FakeV4l2Options o;
    o.formats = {v4l2::kGrey, v4l2::kY16};
    o.unsettable = {v4l2::kY16};
    Rig rig(o);
    auto& cam = rig.cam;
    const CameraError e = error_of([&] { cam.set_pixel_format(PixelFormat::mono16); });
    EXPECT_EQ(e.kind(), CameraErrorKind::device_error);
    EXPECT_NE(std::string(e.what()).find("answered GREY for Y16"), std::string::npos) << e.what();
  }
}

TEST(V4l2CameraFake, UnplugIsDisconnectedWithoutStaleFramesAndReconnectResumesWithTheSettings) {
  Rig rig(offering_only(v4l2::kY16));
  auto& [dev, cam] = rig;
  cam.set_exposure_us(2500);  // the device powers on at 10 ms: a replug forgets this
  std::atomic<int> disconnects{0};
  std::atomic<uint64_t> delivered_at_loss{0};
  cam.set_stream_error_handler([&](const CameraError& e) {
    if (e.kind() != CameraErrorKind::disconnected) return;
    delivered_at_loss = cam.stats().frames_delivered;
    ++disconnects;
  });
  Collector got;
  cam.start_streaming(4, got.callback());
  ASSERT_TRUE(test::wait_until([&] { return got.size() >= 5; }));

  dev->unplug();
  ASSERT_TRUE(test::wait_until([&] { return disconnects > 0; })) << "the loss was not reported";
  EXPECT_EQ(disconnects, 1);
  EXPECT_FALSE(cam.is_open());
  const size_t before = got.size();
  EXPECT_EQ(before, delivered_at_loss.load());  // nothing delivered after the loss was seen
  const Frame last = got.copy().back();
  // Nothing old comes back as new: every call is a typed loss until reconnect().
  EXPECT_EQ(error_of([&] { cam.grab(200ms); }).kind(), CameraErrorKind::disconnected);
  EXPECT_EQ(error_of([&] { cam.set_exposure_us(1000); }).kind(), CameraErrorKind::disconnected);
  EXPECT_EQ(error_of([&] { (void)cam.info(); }).kind(), CameraErrorKind::disconnected);
  EXPECT_FALSE(cam.reconnect());  // still unplugged
  EXPECT_EQ(got.size(), before);

  dev->replug();
  ASSERT_TRUE(cam.reconnect());
  EXPECT_TRUE(cam.is_open());
  ASSERT_TRUE(test::wait_until([&] { return got.size() >= before + 5; })) << "the stream did not resume";
  cam.stop_streaming();
  const auto frames = got.copy();
  for (size_t k = before; k < frames.size(); ++k) {
    const Frame& f = frames[k];
    EXPECT_EQ(f.exposure_us, 2500.0);
    EXPECT_EQ(exposure_units_in_pixels(f), 25u);  // restored before the stream restarted
    EXPECT_GT(f.frame_id, k == before ? last.frame_id : frames[k - 1].frame_id);  // ids go on increasing
  }
  EXPECT_EQ(cam.stats().reconnects, 1u);
  EXPECT_EQ(dev->open_descriptors(), 1);  // the dead descriptor was closed
  cam.close();
  EXPECT_EQ(dev->open_descriptors(), 0);
  EXPECT_EQ(dev->mapped_buffers(), 0u);
}

}  // namespace
}  // namespace sta
