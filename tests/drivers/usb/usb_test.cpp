// USB hot-plug without devices: descriptor classification, the supervisor driven by a
// fake event stream, and the watcher starting and stopping cleanly whatever libusb can do.
#include "drivers/camera/sim_camera.hpp"
#include "drivers/camera/test_pattern_source.hpp"
#include "drivers/camera/v4l2_camera.hpp"
#include "drivers/usb/camera_supervisor.hpp"
#include "drivers/usb/usb_device_class.hpp"
#include "drivers/usb/usb_watcher.hpp"
#include "tests/drivers/camera/fake_v4l2_device.hpp"
#include "tests/support/wait.hpp"
#include "tests/test_support.hpp"

#include <gtest/gtest.h>

#include <atomic>

namespace sta {
namespace {

using namespace std::chrono_literals;

UsbDescriptorSummary u3v_camera() {
  // A USB3 Vision camera as the U3V spec lays it out: IAD device triple, then the
  // control (0), event (1) and streaming (2) interfaces of class 0xEF, subclass 0x05.
  return {0x2676, 0xba02, 0xEF, 0x02, 0x01, {{0xEF, 0x05, 0x00}, {0xEF, 0x05, 0x01}, {0xEF, 0x05, 0x02}}};
}

UsbDescriptorSummary uvc_webcam() {
  // Video control + streaming (with alternate settings) and an audio function.
  return {0x046d, 0x0825, 0xEF, 0x02, 0x01, {{0x0E, 0x01, 0x00}, {0x0E, 0x02, 0x00}, {0x0E, 0x02, 0x00}, {0x01, 0x01, 0x00}}};
}

TEST(UsbDeviceClass, RecognisesUsb3VisionAndUvc) {
  EXPECT_EQ(classify_usb_device(u3v_camera()), UsbCameraKind::usb3_vision);
  EXPECT_EQ(classify_usb_device(uvc_webcam()), UsbCameraKind::uvc);
  UsbDescriptorSummary class0_u3v = u3v_camera();
  class0_u3v.device_class = class0_u3v.device_subclass = class0_u3v.device_protocol = 0;
  EXPECT_EQ(classify_usb_device(class0_u3v), UsbCameraKind::usb3_vision);
  EXPECT_STREQ(to_string(UsbCameraKind::usb3_vision), "USB3 Vision");
}

TEST(UsbDeviceClass, OtherDevicesAreNotCameras) {
  const UsbDescriptorSummary storage{0x0781, 0x5581, 0x00, 0x00, 0x00, {{0x08, 0x06, 0x50}}};
  const UsbDescriptorSummary keyboard{0x046d, 0xc31c, 0x00, 0x00, 0x00, {{0x03, 0x01, 0x01}}};
  // Misc class with a subclass other than U3V (e.g. 0x04 RNDIS) and a video
  // interface-collection subclass are not cameras.
  const UsbDescriptorSummary rndis{0x1234, 0x0001, 0xEF, 0x02, 0x01, {{0xEF, 0x04, 0x01}}};
  const UsbDescriptorSummary collection{0x1234, 0x0002, 0xEF, 0x02, 0x01, {{0x0E, 0x03, 0x00}}};
  const UsbDescriptorSummary unread{0x1234, 0x0003, 0xEF, 0x02, 0x01, {}};
  for (const auto& d : {storage, keyboard, rndis, collection, unread})
    EXPECT_EQ(classify_usb_device(d), UsbCameraKind::none) << usb_id_string(d.vendor_id, d.product_id);
  EXPECT_EQ(usb_id_string(0x2676, 0xba02), "2676:ba02");
}

UsbEvent event(UsbEvent::Type type, uint16_t vid, uint16_t pid, std::string serial = "",
               UsbCameraKind kind = UsbCameraKind::usb3_vision) {
  UsbEvent e;
  e.type = type;
  e.kind = kind;
  e.vendor_id = vid;
  e.product_id = pid;
  e.bus = 2;
  e.address = 7;
  e.serial = std::move(serial);
  return e;
}

TEST(UsbCameraMatch, MatchesByIdAndSerialWhenKnown) {
  const UsbCameraMatch m{0x2676, 0xba02, "22345678"};
  EXPECT_TRUE(m.matches(event(UsbEvent::Type::arrived, 0x2676, 0xba02, "22345678")));
  EXPECT_TRUE(m.matches(event(UsbEvent::Type::arrived, 0x2676, 0xba02, "")));  // serial unreadable
  EXPECT_FALSE(m.matches(event(UsbEvent::Type::arrived, 0x2676, 0xba02, "99999999")));
  EXPECT_FALSE(m.matches(event(UsbEvent::Type::arrived, 0x2676, 0xba03, "22345678")));
  EXPECT_FALSE(m.matches(event(UsbEvent::Type::arrived, 0x2676, 0xba02, "22345678", UsbCameraKind::none)));
  EXPECT_TRUE(UsbCameraMatch{}.matches(event(UsbEvent::Type::left, 1, 2, "", UsbCameraKind::uvc)));
}

struct SupervisorTest : ::testing::Test {
  std::shared_ptr<TestPatternSource> source = [] {
    TestPatternOptions o;
    o.width = 48;
    o.height = 32;
    return std::make_shared<TestPatternSource>(test::icd().camera, o);
  }();
  SimCamera camera{source, test::icd().camera, [] {
                     SimCameraOptions o;
                     o.frame_rate_hz = 200;
                     return o;
                   }()};
  CameraSupervisorOptions options() {
    CameraSupervisorOptions o;
    o.match = {0x2676, 0xba02, ""};
    o.attempt_interval = 10ms;
    return o;
  }
};

TEST_F(SupervisorTest, UnplugThenReplugOfTheMatchingDeviceReconnects) {
  camera.open();
  CameraSupervisor sup(camera, options());
  EXPECT_EQ(sup.state(), CameraSupervisor::State::connected);
  camera.simulate_disconnect();
  sup.on_usb_event(event(UsbEvent::Type::left, 0x2676, 0xba02));
  EXPECT_EQ(sup.state(), CameraSupervisor::State::disconnected);
  sup.on_usb_event(event(UsbEvent::Type::arrived, 0x1111, 0x2222));  // some other camera
  // Absence of a reconnect: a slow machine can only make this miss a regression.
  EXPECT_FALSE(sup.wait_for(CameraSupervisor::State::connected, 50ms));
  EXPECT_EQ(sup.reconnects(), 0);
  sup.on_usb_event(event(UsbEvent::Type::arrived, 0x2676, 0xba02));
  ASSERT_TRUE(sup.wait_for(CameraSupervisor::State::connected, test::kGenerous));
  EXPECT_EQ(sup.reconnects(), 1);
  EXPECT_TRUE(camera.is_open());
  EXPECT_NO_THROW(camera.grab(test::kGenerous));
}

TEST_F(SupervisorTest, AStreamCutByTheCameraResumesAfterTheArrival) {
  camera.open();
  camera.set_exposure_us(100);
  CameraSupervisor sup(camera, options());
  std::atomic<int> frames{0};
  camera.start_streaming(3, [&](Frame&&) { ++frames; });
  ASSERT_TRUE(test::wait_until([&] { return frames > 0; })) << "the stream never started";
  camera.simulate_disconnect();  // the camera notices first, through its stream error handler
  ASSERT_TRUE(sup.wait_for(CameraSupervisor::State::disconnected, test::kGenerous));
  sup.on_usb_event(event(UsbEvent::Type::arrived, 0x2676, 0xba02));
  ASSERT_TRUE(sup.wait_for(CameraSupervisor::State::connected, test::kGenerous));
  const int before = frames;
  EXPECT_TRUE(test::wait_until([&] { return frames > before; })) << "the stream did not resume";
  camera.stop_streaming();
}

// The whole UVC path on the real V4L2 backend over an in-memory device: the camera reports
// the unplug through its stream error handler, the supervisor waits for the matching
// arrival, reconnects, and the stream resumes by itself with the settings made before.
TEST(CameraSupervisor, UnpluggedV4l2CameraComesBackOnArrivalAndStreamsAgain) {
  const test::FakeV4l2Options o = test::offering_only(v4l2::kY16);
  auto dev = std::make_shared<test::FakeV4l2Device>(o);
  V4l2Camera camera(o.path, dev);
  camera.open();
  camera.set_exposure_us(3000);
  CameraSupervisorOptions so;
  so.match = {0x046d, 0x0825, ""};
  so.attempt_interval = 5ms;
  CameraSupervisor sup(camera, so);
  std::atomic<int> frames{0}, wrong{0};
  camera.start_streaming(4, [&](Frame&& f) {
    ++frames;
    if (f.exposure_us != 3000.0 || f.image.at<uint16_t>(0, 0) != 30) ++wrong;  // pixel (0, 0): the device's exposure
  });
  ASSERT_TRUE(test::wait_until([&] { return frames >= 5; }));
  dev->unplug();
  ASSERT_TRUE(sup.wait_for(CameraSupervisor::State::disconnected, test::kGenerous));
  sup.on_usb_event(event(UsbEvent::Type::left, 0x046d, 0x0825, "", UsbCameraKind::uvc));
  dev->replug();  // powers on at its default exposure
  sup.on_usb_event(event(UsbEvent::Type::arrived, 0x046d, 0x0825, "", UsbCameraKind::uvc));
  ASSERT_TRUE(sup.wait_for(CameraSupervisor::State::connected, test::kGenerous));
  const int before = frames;
  EXPECT_TRUE(test::wait_until([&] { return frames >= before + 5; })) << "the stream did not resume";
  camera.stop_streaming();
  EXPECT_EQ(wrong, 0);
  EXPECT_EQ(sup.reconnects(), 1);
  EXPECT_EQ(camera.stats().reconnects, 1u);
}

// A camera whose first reconnects fail, as a device still enumerating does.
class FlakyCamera final : public Camera {
 public:
  explicit FlakyCamera(int failures) : failures_(failures) {}
  void open() override {}
  void close() override {}
  bool is_open() const override { return true; }
  CameraInfo info() const override { return {}; }
  double set_exposure_us(double us) override { return us; }
  double set_gain(double g) override { return g; }
  void set_roi(const Roi&) override {}
  void set_pixel_format(PixelFormat) override {}
  Frame grab(std::chrono::milliseconds) override { return {}; }
  void start_streaming(int, std::function<void(Frame&&)>) override {}
  void stop_streaming() override {}
  bool reconnect() override { return ++calls > failures_; }
  CameraStats stats() const override { return {}; }
  std::atomic<int> calls{0};

 private:
  int failures_;
};

TEST(CameraSupervisor, RetriesWhileTheArrivedDeviceEnumerates) {
  FlakyCamera cam(2);
  CameraSupervisorOptions o;
  o.attempt_interval = 5ms;
  CameraSupervisor sup(cam, o);
  sup.on_camera_error(CameraError(CameraErrorKind::disconnected, "gone"));
  test::observe_for(30ms);  // six attempt intervals: an absence, so a window
  EXPECT_EQ(cam.calls, 0);  // without an arrival (and no polling) nothing is tried
  sup.on_usb_event(event(UsbEvent::Type::arrived, 1, 2, "", UsbCameraKind::uvc));
  ASSERT_TRUE(sup.wait_for(CameraSupervisor::State::connected, test::kGenerous));
  EXPECT_EQ(cam.calls, 3);
}

TEST(CameraSupervisor, GivesUpAfterTheAttemptsOfOneArrival) {
  FlakyCamera cam(1000);
  CameraSupervisorOptions o;
  o.attempts_per_arrival = 3;
  o.attempt_interval = 2ms;
  CameraSupervisor sup(cam, o);
  sup.on_camera_error(CameraError(CameraErrorKind::disconnected, "gone"));
  sup.on_usb_event(event(UsbEvent::Type::arrived, 1, 2));
  ASSERT_TRUE(test::wait_until([&] { return cam.calls >= 3; }));
  test::observe_for(40ms);  // twenty attempt intervals without a fourth try: an absence, so a window
  EXPECT_EQ(cam.calls, 3);
  EXPECT_EQ(sup.state(), CameraSupervisor::State::disconnected);
}

TEST(CameraSupervisor, PollsGigECamerasThatHaveNoUsbEvents) {
  FlakyCamera cam(3);
  CameraSupervisorOptions o;
  o.poll_interval = 5ms;
  CameraSupervisor sup(cam, o);
  sup.on_camera_error(CameraError(CameraErrorKind::timeout, "slow"));  // not a loss
  EXPECT_EQ(sup.state(), CameraSupervisor::State::connected);
  sup.on_camera_error(CameraError(CameraErrorKind::disconnected, "gone"));
  ASSERT_TRUE(sup.wait_for(CameraSupervisor::State::connected, test::kGenerous));
  EXPECT_EQ(cam.calls, 4);
  EXPECT_EQ(sup.reconnects(), 1);
}

TEST(UsbWatcher, StartsAndStopsCleanlyWithOrWithoutHotplugSupport) {
  std::atomic<int> events{0};
  for (int round = 0; round < 3; ++round) {
    UsbWatcher w([&](const UsbEvent&) { ++events; }, true);
    if (!w.start()) {
      // No usable libusb here (e.g. a container without /dev/bus/usb): say why, stay stopped.
      EXPECT_FALSE(w.unavailable_reason().empty());
      EXPECT_FALSE(w.running());
      w.stop();
      continue;
    }
    EXPECT_TRUE(w.running());
    test::observe_for(50ms);  // lets the event thread block in libusb: stop() must wake it
    w.stop();
    EXPECT_FALSE(w.running());
    w.stop();  // idempotent
  }
  SUCCEED() << events << " devices reported";
}

}  // namespace
}  // namespace sta
