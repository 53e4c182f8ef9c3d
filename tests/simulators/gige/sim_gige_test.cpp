// The simulated GigE camera end to end: `sta arm-sim` and `sta sim-gige` run as their own
// processes; the test drives the arm over CAN and the camera through AravisCamera at
// 127.0.0.1 (the bench code path), and checks every frame against an in-process render of
// the same world at the pose the arm reports. sim-gige runs without temporal noise so the
// comparison is exact up to rounding; the arm simulator runs without telemetry noise so
// both processes see the same pose.
#include "algorithms/geometry/viewpoint.hpp"
#include "drivers/arm/can_arm.hpp"
#include "drivers/camera/aravis_camera.hpp"
#include "server/acquisition/exposure_sequencer.hpp"
#include "simulators/gige/gige_world.hpp"
#include "simulators/gige/sim_gige_camera.hpp"
#include "tests/server/daemon/process.hpp"
#include "tests/support/arm_socket.hpp"

#include <gtest/gtest.h>

#include <arv.h>

#include <sys/prctl.h>
#include <sys/wait.h>

#include <algorithm>
#include <atomic>
#include <csignal>
#include <cstdio>
#include <fcntl.h>
#include <regex>
#include <filesystem>
#include <fstream>
#include <map>
#include <mutex>
#include <set>

namespace sta {
namespace {

using namespace std::chrono_literals;
namespace fs = std::filesystem;

constexpr const char* kAddress = "127.0.0.1";
constexpr const char* kTarget = "bit_carousel";
constexpr uint64_t kSeed = 7;

struct Stats {
  double mean_abs = 0, max_abs = 0;
};

Stats diff_stats(const cv::Mat& a, const cv::Mat& b) {
  cv::Mat d;
  cv::absdiff(a, b, d);
  d.convertTo(d, CV_64F);
  double mx = 0;
  cv::minMaxLoc(d, nullptr, &mx);
  return {cv::mean(d)[0], mx};
}

// The two simulator processes and the test's own arm client.
class SimBench {
 public:
  explicit SimBench(double scale, std::vector<std::string> extra = {}) : scale_(scale) {
    dir_ = fs::temp_directory_path() / ("sta-sim-gige-test-" + std::to_string(::getpid()) + "-" + std::to_string(++count_));
    fs::remove_all(dir_);
    fs::create_directories(dir_);
    // Noise-free telemetry: sim-gige and the test see the same pose.
    std::ofstream(dir_ / "arm_sim.yaml") << "noise_position_m: 0\nnoise_rotation_deg: 0\n";
    socket_ = (dir_ / "arm.sock").string();
    arm_sim_ = std::make_unique<test::Process>(
        std::vector<std::string>{"arm-sim", "--socket", socket_, "--config", (dir_ / "arm_sim.yaml").string()},
        (dir_ / "arm.out").string(), (dir_ / "arm.err").string());
    CanArmOptions o;  // a process just started may answer late on a loaded machine
    o.connect_timeout = test::kGenerous;
    o.ack_timeout = 2000ms;
    o.heartbeat_timeout = 2000ms;
    arm_ = std::make_unique<CanArm>(test::connect_when_ready(socket_), o);
    arm_->connect();
    std::vector<std::string> args = {"sim-gige", "--arm-socket", socket_, "--target", kTarget,
                                     "--seed", std::to_string(kSeed), "--scale", std::to_string(scale), "--no-noise",
                                     "--threads", "2"};
    args.insert(args.end(), extra.begin(), extra.end());
    gige_ = std::make_unique<test::Process>(args, (dir_ / "gige.out").string(), (dir_ / "gige.err").string());
    wait_for_camera();
  }
  ~SimBench() {
    arm_.reset();
    if (gige_) {
      gige_->signal(SIGTERM);
      gige_->wait(10s);
    }
    if (arm_sim_) {
      arm_sim_->signal(SIGTERM);
      arm_sim_->wait(5s);
    }
    fs::remove_all(dir_);
  }
  SimBench(const SimBench&) = delete;
  SimBench& operator=(const SimBench&) = delete;

  CanArm& arm() { return *arm_; }
  [[nodiscard]] const std::string& arm_socket() const { return socket_; }
  test::Process& gige() { return *gige_; }

  void move_to_viewpoint(const gige::GigeWorld& w, const std::string& viewpoint) {
    const Pose T = w.T_base_scene * viewpoint_T_target_flange(w.icd, kTarget, viewpoint);
    arm_->move_to(T, 0.25);
    arm_->wait_until_settled(20s);
  }

 private:
  // Ready when the device answers its control channel (a direct open, no discovery).
  void wait_for_camera() {
    const bool answered = test::wait_until([&] { return !gige_->running() || aravis_device_answers(kAddress); },
                                           60s, 100ms);
    if (!gige_->running()) throw std::runtime_error("sta sim-gige exited at start: " + gige_->err());
    if (!answered) throw std::runtime_error("sta sim-gige did not answer on 127.0.0.1 within 60 s: " + gige_->err());
  }

  static inline int count_ = 0;
  double scale_;
  fs::path dir_;
  std::string socket_;
  std::unique_ptr<test::Process> arm_sim_, gige_;
  std::unique_ptr<CanArm> arm_;
};

// What the camera must serve: the same world rendered in this process.
class Reference {
 public:
  explicit Reference(double scale) {
    gige::GigeWorldRequest r;
    r.target = kTarget;
    r.seed = kSeed;
    r.scale = scale;
    r.threads = 2;
    r.noise = false;
    world_ = gige::make_gige_world(r);
    rays_ = render::make_ray_table(world_.cam, 2);
    prnu_ = render::prnu_gain(world_.cam, world_.expose_options.camera_seed, {0, 0, world_.cam.width, world_.cam.height});
  }
  const gige::GigeWorld& world() const { return world_; }

  // Irradiance seen from the arm's reported flange pose.
  cv::Mat irradiance(const Pose& T_base_flange) const {
    const Pose T_cam_scene = (T_base_flange * world_.T_flange_cam).inverse() * world_.T_base_scene;
    return render::render_irradiance(world_.scene, world_.cam, *rays_, T_cam_scene, world_.render_options).e_per_s;
  }
  cv::Mat dn(const cv::Mat& irr, double exposure_us, cv::Rect roi = {}) const {
    if (roi.empty()) roi = {0, 0, world_.cam.width, world_.cam.height};
    return gige::expose_window(world_, irr, prnu_, roi, exposure_us, 1.0, 0);
  }

 private:
  gige::GigeWorld world_;
  std::shared_ptr<const render::RayTable> rays_;
  cv::Mat prnu_;
};

class SimGigeTest : public ::testing::Test {
 protected:
  static constexpr double kScale = 0.25;
  static void SetUpTestSuite() {
    reference_ = new Reference(kScale);
    bench_ = new SimBench(kScale);
    bench_->move_to_viewpoint(reference_->world(), "far");
  }
  static void TearDownTestSuite() {
    delete bench_;
    delete reference_;
    bench_ = nullptr;
    reference_ = nullptr;
  }
  static inline Reference* reference_ = nullptr;
  static inline SimBench* bench_ = nullptr;
};

TEST_F(SimGigeTest, FrameIsTheRenderOfTheWorldAtTheArmPoseAndExposure) {
  AravisCamera cam(kAddress);
  cam.open();
  const CameraInfo info = cam.info();
  EXPECT_EQ(info.sensor_width, reference_->world().cam.width);
  EXPECT_EQ(info.sensor_height, reference_->world().cam.height);
  cam.set_pixel_format(PixelFormat::mono16);
  const cv::Mat irr = reference_->irradiance(bench_->arm().telemetry().T_base_flange);
  const double t_high = render::auto_bracket(irr, reference_->world().cam).t_highlight_us;
  const double t = cam.set_exposure_us(t_high);
  const Frame f = cam.grab(30s);
  ASSERT_EQ(f.image.type(), CV_16UC1);
  ASSERT_EQ(f.image.size(), cv::Size(reference_->world().cam.width, reference_->world().cam.height));
  const cv::Mat expected = reference_->dn(irr, t);
  cv::Scalar mean, sd;
  cv::meanStdDev(expected, mean, sd);
  EXPECT_GT(sd[0], 50.0) << "the reference view shows no structure";
  const Stats d = diff_stats(f.image, expected);
  EXPECT_LT(d.mean_abs, 0.05) << "max " << d.max_abs;
  EXPECT_LE(d.max_abs, 1.0);
}

TEST_F(SimGigeTest, DoublingTheExposureDoublesTheSignalBelowSaturation) {
  AravisCamera cam(kAddress);
  cam.open();
  cam.set_pixel_format(PixelFormat::mono16);
  const cv::Mat irr = reference_->irradiance(bench_->arm().telemetry().T_base_flange);
  const double t_high = render::auto_bracket(irr, reference_->world().cam).t_highlight_us;
  const double black = reference_->world().cam.black_level_dn;
  const double t1 = cam.set_exposure_us(t_high / 4);
  const double m1 = cv::mean(cam.grab(30s).image)[0] - black;
  const double t2 = cam.set_exposure_us(2 * t1);
  const double m2 = cv::mean(cam.grab(30s).image)[0] - black;
  EXPECT_NEAR(t2 / t1, 2.0, 1e-6);
  EXPECT_GT(m1, 20.0);
  EXPECT_NEAR(m2 / m1, 2.0, 0.02) << "signal " << m1 << " DN at " << t1 << " us, " << m2 << " DN at " << t2 << " us";
  EXPECT_NEAR(m1, cv::mean(reference_->dn(irr, t1))[0] - black, 0.05);
}

TEST_F(SimGigeTest, MovingTheArmChangesTheViewAsTheRendererPredicts) {
  AravisCamera cam(kAddress);
  cam.open();
  cam.set_pixel_format(PixelFormat::mono16);
  const double t = cam.set_exposure_us(2000);
  const Frame before = cam.grab(30s);
  bench_->move_to_viewpoint(reference_->world(), "close");
  const Pose T_close = bench_->arm().telemetry().T_base_flange;
  const Frame after = cam.grab(30s);
  const cv::Mat expected = reference_->dn(reference_->irradiance(T_close), t);
  const Stats moved = diff_stats(after.image, before.image);
  const Stats d = diff_stats(after.image, expected);
  EXPECT_GT(moved.mean_abs, 5.0) << "the view did not change with the arm";
  EXPECT_LT(d.mean_abs, 0.05) << "max " << d.max_abs;
  EXPECT_LE(d.max_abs, 1.0);
  bench_->move_to_viewpoint(reference_->world(), "far");
}

TEST_F(SimGigeTest, Mono8IsTheTwelveBitDnShiftedAndMono16CarriesItUnchanged) {
  AravisCamera cam(kAddress);
  cam.open();
  const auto formats = cam.info().pixel_formats;
  EXPECT_NE(std::find(formats.begin(), formats.end(), PixelFormat::mono8), formats.end());
  EXPECT_NE(std::find(formats.begin(), formats.end(), PixelFormat::mono16), formats.end());
  cam.set_exposure_us(3000);
  cam.set_pixel_format(PixelFormat::mono16);
  const Frame f16 = cam.grab(30s);
  cam.set_pixel_format(PixelFormat::mono8);
  const Frame f8 = cam.grab(30s);
  ASSERT_EQ(f16.image.type(), CV_16UC1);
  ASSERT_EQ(f8.image.type(), CV_8UC1);
  double max16 = 0;
  cv::minMaxLoc(f16.image, nullptr, &max16);
  EXPECT_LE(max16, 4095.0) << "Mono16 must carry the 12-bit DN";
  cv::Mat truncated(f16.image.size(), CV_8U);
  for (int y = 0; y < f16.image.rows; ++y)
    for (int x = 0; x < f16.image.cols; ++x)
      truncated.at<uint8_t>(y, x) = static_cast<uint8_t>(f16.image.at<uint16_t>(y, x) >> 4);
  EXPECT_EQ(cv::countNonZero(truncated != f8.image), 0);
}

TEST_F(SimGigeTest, RegionOfInterestIsTheMatchingWindowOfTheFullFrame) {
  AravisCamera cam(kAddress);
  cam.open();
  cam.set_pixel_format(PixelFormat::mono16);
  const double t = cam.set_exposure_us(2500);
  const Roi roi{100, 60, 200, 150};
  cam.set_roi(roi);
  const Frame f = cam.grab(30s);
  cam.set_roi({});
  ASSERT_EQ(f.image.size(), cv::Size(roi.width, roi.height));
  EXPECT_EQ(f.roi.x, roi.x);
  EXPECT_EQ(f.roi.y, roi.y);
  const cv::Mat irr = reference_->irradiance(bench_->arm().telemetry().T_base_flange);
  const cv::Mat expected = reference_->dn(irr, t, {roi.x, roi.y, roi.width, roi.height});
  EXPECT_LT(diff_stats(f.image, expected).mean_abs, 0.05);
}

// Every frame streamed across exposure changes has the brightness of the exposure it
// reports: the driver's exposure guarantee, checked on rendered pixels.
TEST_F(SimGigeTest, StreamedFramesAcrossExposureChangesAreAtTheExposureTheyReport) {
  AravisCamera cam(kAddress);
  cam.open();
  cam.set_pixel_format(PixelFormat::mono16);
  const cv::Mat irr = reference_->irradiance(bench_->arm().telemetry().T_base_flange);
  const double black = reference_->world().cam.black_level_dn;
  std::mutex m;
  std::vector<std::pair<double, double>> frames;  // exposure reported, mean signal
  cam.set_exposure_us(1000);
  cam.start_streaming(4, [&](Frame&& f) {
    std::lock_guard lock(m);
    frames.emplace_back(f.exposure_us, cv::mean(f.image)[0] - black);
  });
  // Two frames reported at each exposure before the next change.
  for (double t : {1000.0, 2000.0, 500.0, 3000.0}) {
    cam.set_exposure_us(t);
    EXPECT_TRUE(test::wait_until([&] {
      std::lock_guard lock(m);
      return std::count_if(frames.begin(), frames.end(), [&](const auto& f) { return f.first == t; }) >= 2;
    })) << "no frames at " << t << " us";
  }
  cam.stop_streaming();
  std::map<double, double> expected;
  for (double t : {1000.0, 2000.0, 500.0, 3000.0}) expected[t] = cv::mean(reference_->dn(irr, t))[0] - black;
  ASSERT_GE(frames.size(), 4u);
  std::set<double> seen;
  for (const auto& [t, signal] : frames) {
    ASSERT_TRUE(expected.count(t)) << "frame at an exposure never set: " << t;
    EXPECT_NEAR(signal, expected[t], 0.05 + 0.001 * expected[t]) << "frame reported at " << t << " us";
    seen.insert(t);
  }
  EXPECT_EQ(seen.size(), 4u);
}

// The daemon's exposure loop (auto-exposure search, bracket) through AravisCamera against
// the simulated camera: every bracket frame is the render at the exposure it reports.
TEST_F(SimGigeTest, ExposureSequencerBracketIsRenderedAtEachAppliedExposure) {
  AravisCamera cam(kAddress);
  cam.open();
  cam.set_pixel_format(PixelFormat::mono16);
  acquisition::ExposureSequencer sequencer(cam, reference_->world().cam);
  const acquisition::AcquisitionResult result = sequencer.acquire();
  ASSERT_GE(result.bracket.size(), 2u);
  EXPECT_EQ(result.frames_rejected, 0);
  const cv::Mat irr = reference_->irradiance(bench_->arm().telemetry().T_base_flange);
  double previous = 0;
  for (const auto& f : result.bracket) {
    EXPECT_GT(f.applied_us, previous);
    previous = f.applied_us;
    const Stats d = diff_stats(f.frame.image, reference_->dn(irr, f.applied_us));
    EXPECT_LT(d.mean_abs, 0.05) << "bracket frame at " << f.applied_us << " us, max " << d.max_abs;
  }
}

// During a motion a frame shows the last settled pose (no render can keep up); once the arm
// has settled, the next frame shows the new pose.
TEST_F(SimGigeTest, FramesDuringAMotionShowTheLastSettledPoseAndTheNextSettledPoseAfterIt) {
  AravisCamera cam(kAddress);
  cam.open();
  cam.set_pixel_format(PixelFormat::mono16);
  const double t = cam.set_exposure_us(2000);
  const Pose start = bench_->arm().telemetry().T_base_flange;
  const cv::Mat at_start = reference_->dn(reference_->irradiance(start), t);
  Pose shifted = start;
  // 20 mm sideways, slowly: 4 s of motion leave a loaded machine time for the grab below.
  shifted.translation() += Eigen::Vector3d(0.0, 0.02, 0.0);
  bench_->arm().move_to(shifted, 0.005);
  test::wait_until([&] { return bench_->arm().telemetry().state == ArmState::moving; });
  ASSERT_EQ(bench_->arm().telemetry().state, ArmState::moving);
  const Frame during = cam.grab(30s);
  ASSERT_EQ(bench_->arm().telemetry().state, ArmState::moving) << "the move ended before the grab: slow it down";
  EXPECT_LE(diff_stats(during.image, at_start).max_abs, 1.0) << "a frame during motion must show the last settled pose";
  bench_->arm().wait_until_settled(20s);
  const Pose end = bench_->arm().telemetry().T_base_flange;
  const Frame after = cam.grab(30s);
  const Stats d = diff_stats(after.image, reference_->dn(reference_->irradiance(end), t));
  EXPECT_LE(d.max_abs, 1.0) << "mean " << d.mean_abs;
  EXPECT_GT(diff_stats(after.image, at_start).max_abs, 50.0) << "the view did not follow the 20 mm move";
  bench_->arm().move_to(start, 0.25);
  bench_->arm().wait_until_settled(20s);
}

// Aravis binds the GVCP port with address reuse: a second device must refuse, not share it.
TEST_F(SimGigeTest, ASecondDeviceOnTheSameAddressIsRefused) {
  const fs::path out = fs::temp_directory_path() / ("sta-sim-gige-second-" + std::to_string(::getpid()));
  test::Process second({"sim-gige", "--arm-socket", bench_->arm_socket(), "--scale", "0.1"}, out.string() + ".out",
                       out.string() + ".err");
  EXPECT_EQ(second.wait(30s), 2);
  EXPECT_NE(second.err().find("UDP port 3956 on 127.0.0.1 is already taken"), std::string::npos) << second.err();
  fs::remove(out.string() + ".out");
  fs::remove(out.string() + ".err");
  AravisCamera cam(kAddress);
  cam.open();
  EXPECT_EQ(cam.info().sensor_width, reference_->world().cam.width) << "the first device must still answer";
}

// ---- Standard GigE Vision names (SFNC) and Aravis's own tools ----------------------------

// The device speaks the SFNC names real cameras use, and AravisCamera drives those.
TEST_F(SimGigeTest, ServesSfncFeatureNamesAndAravisCameraUsesThem) {
  AravisCamera cam(kAddress);
  cam.open();
  const AravisFeatureNames names = cam.feature_names();
  EXPECT_EQ(names.exposure, "ExposureTime");
  EXPECT_EQ(names.gain, "Gain");
  EXPECT_EQ(names.serial, "DeviceSerialNumber");
  const CameraInfo info = cam.info();
  EXPECT_EQ(info.vendor, "STA-EGSE");
  EXPECT_EQ(info.model, "SimGigE");
  EXPECT_EQ(info.serial, "STA-SIM-GV01");
  EXPECT_EQ(info.pixel_formats, (std::vector<PixelFormat>{PixelFormat::mono8, PixelFormat::mono12, PixelFormat::mono16}));
  EXPECT_EQ(info.exposure_min_us, 10.0);
  EXPECT_EQ(info.gain_min, 1.0);
  EXPECT_NEAR(cam.set_exposure_us(1234), 1234, 1e-9);
  EXPECT_NEAR(cam.set_gain(2.5), 2.5, 1e-9);
  EXPECT_NEAR(cam.set_gain(1.0), 1.0, 1e-9);
}

// Gain is a linear factor: twice the gain, twice the signal above black (below saturation).
TEST_F(SimGigeTest, GainScalesTheSignal) {
  AravisCamera cam(kAddress);
  cam.open();
  cam.set_pixel_format(PixelFormat::mono16);
  const cv::Mat irr = reference_->irradiance(bench_->arm().telemetry().T_base_flange);
  const double t = cam.set_exposure_us(render::auto_bracket(irr, reference_->world().cam).t_highlight_us / 4);
  const double black = reference_->world().cam.black_level_dn;
  cam.set_gain(1.0);
  const double m1 = cv::mean(cam.grab(30s).image)[0] - black;
  cam.set_gain(2.0);
  const double m2 = cv::mean(cam.grab(30s).image)[0] - black;
  cam.set_gain(1.0);
  EXPECT_GT(m1, 20.0);
  EXPECT_NEAR(m2 / m1, 2.0, 0.02) << m1 << " DN at gain 1, " << m2 << " DN at gain 2, " << t << " us";
}

// `cmd` through the shell, stdout and stderr together, bounded by timeout(1).
std::string shell(const std::string& cmd) {
  std::string out;
  FILE* p = popen(("timeout 60 " + cmd + " 2>&1").c_str(), "r");
  if (!p) return out;
  char buf[4096];
  while (size_t n = fread(buf, 1, sizeof buf, p)) out.append(buf, n);
  pclose(p);
  return out;
}

// Aravis's command-line tool, opening the device by address (bare arv-tool broadcasts).
std::string arv_tool(const std::string& args) { return shell("arv-tool-0.8 -a " + std::string(kAddress) + " " + args); }

TEST_F(SimGigeTest, ArvToolReadsAndWritesExposureTimeAndPixelFormat) {
  // `features` lists every feature as 'Name' and every enumeration entry as EnumEntry : 'Name'.
  const std::string features = arv_tool("features");
  const auto has = [&](const std::string& quoted) { return features.find("'" + quoted + "'") != std::string::npos; };
  for (const char* f : {"ExposureTime", "Gain", "DeviceSerialNumber", "DeviceVendorName", "DeviceModelName", "Width",
                        "Height", "OffsetX", "OffsetY", "PixelFormat", "AcquisitionMode", "AcquisitionStart",
                        "AcquisitionStop", "TriggerMode", "TriggerSoftware"})
    EXPECT_TRUE(has(f)) << f << " missing:\n" << features;
  for (const char* old : {"ExposureTimeAbs", "GainRaw", "DeviceID"}) EXPECT_FALSE(has(old)) << old << " still served";
  for (const char* f : {"Mono8", "Mono12", "Mono12Packed", "Mono16"})
    EXPECT_TRUE(std::regex_search(features, std::regex(std::string("EnumEntry\\s*:\\s*'") + f + "'"))) << f;

  // Written by one arv-tool process, read back by the next: the device holds the values.
  const std::string set = arv_tool("control ExposureTime=4321 PixelFormat=Mono12Packed");
  EXPECT_NE(set.find("ExposureTime = 4321"), std::string::npos) << set;
  EXPECT_NE(set.find("PixelFormat = Mono12Packed"), std::string::npos) << set;
  const std::string get = arv_tool("control ExposureTime PixelFormat DeviceSerialNumber DeviceVendorName");
  std::printf("arv-tool-0.8 -a %s control ExposureTime PixelFormat DeviceSerialNumber DeviceVendorName:\n%s", kAddress,
              get.c_str());
  EXPECT_NE(get.find("ExposureTime = 4321"), std::string::npos) << get;
  EXPECT_NE(get.find("PixelFormat = Mono12Packed"), std::string::npos) << get;
  EXPECT_NE(get.find("DeviceSerialNumber = STA-SIM-GV01"), std::string::npos) << get;
  EXPECT_NE(get.find("DeviceVendorName = STA-EGSE"), std::string::npos) << get;
  // And AravisCamera sees what arv-tool set.
  {
    AravisCamera cam(kAddress);
    cam.open();
    EXPECT_NEAR(cam.set_exposure_us(4321), 4321, 1e-9);
  }
  arv_tool("control PixelFormat=Mono16");
}

// GigE Vision Mono12Packed, unpacked from the spec (two pixels in three bytes), written here
// independently of the simulator's encoder.
cv::Mat unpack_mono12_packed(const uint8_t* d, int width, int height) {
  cv::Mat out(height, width, CV_16UC1);
  auto* p = out.ptr<uint16_t>();
  const size_t n = out.total();
  for (size_t k = 0; k + 1 < n; k += 2, d += 3) {
    p[k] = static_cast<uint16_t>((d[0] << 4) | (d[1] & 0x0F));
    p[k + 1] = static_cast<uint16_t>((d[2] << 4) | (d[1] >> 4));
  }
  return out;
}

// One frame in `format` through Aravis directly, bypassing AravisCamera.
cv::Mat grab_raw(const char* format, double exposure_us) {
  GError* error = nullptr;
  ArvCamera* cam = arv_camera_new(kAddress, &error);
  if (!cam) throw std::runtime_error(std::string("arv_camera_new: ") + (error ? error->message : "?"));
  arv_camera_set_pixel_format_from_string(cam, format, &error);
  if (!error) arv_camera_set_float(cam, "ExposureTime", exposure_us, &error);
  const guint payload = error ? 0 : arv_camera_get_payload(cam, &error);
  ArvStream* stream = error ? nullptr : arv_camera_create_stream(cam, nullptr, nullptr, &error);
  cv::Mat out;
  if (stream) {
    for (int k = 0; k < 2; ++k) arv_stream_push_buffer(stream, arv_buffer_new_allocate(payload));
    arv_camera_set_acquisition_mode(cam, ARV_ACQUISITION_MODE_CONTINUOUS, &error);
    if (!error) arv_camera_start_acquisition(cam, &error);
    const auto end = std::chrono::steady_clock::now() + 30s;
    while (!error && out.empty() && std::chrono::steady_clock::now() < end) {
      ArvBuffer* b = arv_stream_timeout_pop_buffer(stream, 1000000);
      if (!b) continue;
      if (arv_buffer_get_status(b) == ARV_BUFFER_STATUS_SUCCESS) {
        const int w = arv_buffer_get_image_width(b), h = arv_buffer_get_image_height(b);
        size_t size = 0;
        const auto* data = static_cast<const uint8_t*>(arv_buffer_get_data(b, &size));
        EXPECT_EQ(arv_buffer_get_image_pixel_format(b), arv_camera_get_pixel_format(cam, nullptr));
        if (std::string(format) == "Mono12Packed") {
          EXPECT_EQ(size, size_t(w) * h * 3 / 2);
          out = unpack_mono12_packed(data, w, h);
        } else {
          EXPECT_EQ(size, size_t(w) * h * 2);
          out = cv::Mat(h, w, CV_16UC1, const_cast<uint8_t*>(data)).clone();
        }
      }
      arv_stream_push_buffer(stream, b);
    }
    arv_camera_stop_acquisition(cam, nullptr);
    g_object_unref(stream);
  }
  const std::string why = error ? error->message : "";
  g_clear_error(&error);
  arv_camera_set_pixel_format_from_string(cam, "Mono16", nullptr);
  g_object_unref(cam);
  if (!why.empty()) throw std::runtime_error(std::string(format) + ": " + why);
  return out;
}

TEST_F(SimGigeTest, Mono12AndMono12PackedCarryTheRenderedTwelveBitDn) {
  const cv::Mat irr = reference_->irradiance(bench_->arm().telemetry().T_base_flange);
  const double t = 2500;
  const cv::Mat expected = reference_->dn(irr, t);
  for (const char* format : {"Mono12", "Mono12Packed"}) {
    const cv::Mat f = grab_raw(format, t);
    ASSERT_EQ(f.size(), expected.size()) << format;
    const Stats d = diff_stats(f, expected);
    EXPECT_LT(d.mean_abs, 0.05) << format << ", max " << d.max_abs;
    EXPECT_LE(d.max_abs, 1.0) << format;
  }
}

// AravisCamera asks for Mono12 and gets it as Mono12Packed on the wire (the device offers it):
// the frame it hands on is the same 12-bit DN the device rendered.
TEST_F(SimGigeTest, AravisCameraTakesMono12AsMono12PackedAndUnpacksIt) {
  const cv::Mat irr = reference_->irradiance(bench_->arm().telemetry().T_base_flange);
  const double t = 2500;
  const cv::Mat expected = reference_->dn(irr, t);
  {
    AravisCamera cam(kAddress);
    cam.open();
    cam.set_pixel_format(PixelFormat::mono12);
    EXPECT_NEAR(cam.set_exposure_us(t), t, 1e-9);
    const Frame f = cam.grab(30s);
    EXPECT_EQ(f.format, PixelFormat::mono12);
    ASSERT_EQ(f.image.type(), CV_16UC1);
    ASSERT_EQ(f.image.size(), expected.size());
    const Stats d = diff_stats(f.image, expected);
    EXPECT_LT(d.mean_abs, 0.05) << "max " << d.max_abs;
    EXPECT_LE(d.max_abs, 1.0);
  }
  // The device keeps the format the camera set: the wire format.
  const std::string wire = arv_tool("control PixelFormat");
  EXPECT_NE(wire.find("PixelFormat = Mono12Packed"), std::string::npos) << wire;
  arv_tool("control PixelFormat=Mono16");
}

// The encoder on a known pattern: packed bytes as the GigE Vision layout puts them.
TEST(SimGigeEncoding, Mono12PackedPutsTwoPixelsInThreeBytes) {
  cv::Mat dn = (cv::Mat_<uint16_t>(1, 5) << 0xABC, 0x123, 0xFFF, 0x000, 0x456);
  std::vector<uint8_t> out(7, 0xEE);
  ASSERT_TRUE(gige::encode_pixels(dn, ARV_PIXEL_FORMAT_MONO_12_PACKED, out.data(), out.size()));
  EXPECT_EQ(out, (std::vector<uint8_t>{0xAB, 0x3C, 0x12, 0xFF, 0x0F, 0x00, 0x45}));
  EXPECT_EQ(cv::countNonZero(unpack_mono12_packed(out.data(), 4, 1) != dn.colRange(0, 4)), 0);
  std::vector<uint8_t> small(6);
  EXPECT_FALSE(gige::encode_pixels(dn, ARV_PIXEL_FORMAT_MONO_12_PACKED, small.data(), small.size()));
  EXPECT_FALSE(gige::encode_pixels(dn, ARV_PIXEL_FORMAT_RGB_8_PACKED, out.data(), out.size()));
  std::vector<uint8_t> mono12(10);
  ASSERT_TRUE(gige::encode_pixels(dn, ARV_PIXEL_FORMAT_MONO_12, mono12.data(), mono12.size()));
  EXPECT_EQ(mono12[0], 0xBC);
  EXPECT_EQ(mono12[1], 0x0A);
}

// The value after "NAME = " in arv-camera-test's closing statistics, or -1.
long long stat_value(const std::string& out, const std::string& name) {
  std::smatch m;
  if (!std::regex_search(out, m, std::regex(name + "\\s*=\\s*(\\d+)"))) return -1;
  return std::stoll(m[1]);
}

// arv-camera-test-0.8 (Aravis's streaming check) with `args` until its once-a-second lines
// add up to `frames`, stopped with SIGINT as a user would; returns all it printed (its
// closing statistics last), or fails the test.
std::string run_arv_camera_test(std::vector<std::string> args, long long frames) {
  const fs::path out = fs::temp_directory_path() / ("sta-arv-camera-test-" + std::to_string(::getpid()) + ".out");
  // Line-buffered: its per-second lines are what the wait below reads. A frame may take 2 s to
  // complete (Aravis's default retention is 100 ms): on a loaded machine the sender or the
  // receiving thread can be descheduled that long, which is scheduling, not a lost frame (one
  // frame timed out so beside a CI build at nice 15, with no packet actually missing).
  args.insert(args.begin(), {"stdbuf", "-oL", "arv-camera-test-0.8", "-n", kAddress, "--frame-retention=2000"});
  const pid_t pid = fork();
  if (pid == 0) {
    prctl(PR_SET_PDEATHSIG, SIGKILL);
    const int fd = ::open(out.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    dup2(fd, 1);
    dup2(fd, 2);
    std::vector<char*> argv;
    for (auto& a : args) argv.push_back(a.data());
    argv.push_back(nullptr);
    execvp(argv[0], argv.data());
    _exit(127);
  }
  if (pid < 0) {
    ADD_FAILURE() << "fork failed";
    return "";
  }
  const auto frames_reported = [&] {
    const std::string s = test::Process::slurp(out.string());
    long long sum = 0;
    const std::regex rate("\\s(\\d+) frames/s");
    for (auto it = std::sregex_iterator(s.begin(), s.end(), rate); it != std::sregex_iterator(); ++it) sum += std::stoll((*it)[1]);
    return sum;
  };
  const bool streamed = test::wait_until(
      [&] { return frames_reported() >= frames || waitpid(pid, nullptr, WNOHANG) == pid; }, 90s, 100ms);
  ::kill(pid, SIGINT);
  const bool exited = test::wait_until([&] { return waitpid(pid, nullptr, WNOHANG) == pid; }, 20s, 50ms);
  if (!exited) {
    ::kill(pid, SIGKILL);
    waitpid(pid, nullptr, 0);
  }
  const std::string s = test::Process::slurp(out.string());
  fs::remove(out);
  EXPECT_TRUE(streamed) << "arv-camera-test-0.8 did not report " << frames << " frames:\n" << s;
  EXPECT_TRUE(exited) << "arv-camera-test-0.8 did not stop on SIGINT:\n" << s;
  return s;
}

// No lost frame in arv-camera-test's closing statistics.
void expect_no_loss(const std::string& s, long long frames) {
  EXPECT_GE(stat_value(s, "n_completed_buffers"), frames) << s;
  EXPECT_EQ(stat_value(s, "n_failures"), 0) << s;
  EXPECT_EQ(stat_value(s, "n_missing_frames"), 0) << s;
  EXPECT_EQ(stat_value(s, "n_size_mismatch_errors"), 0) << s;
  EXPECT_EQ(stat_value(s, "n_timeouts"), 0) << s;
}

TEST_F(SimGigeTest, ArvCameraTestStreamsWithoutLoss) {
  arv_tool("control PixelFormat=Mono12Packed ExposureTime=2000");
  const std::string s = run_arv_camera_test({}, 25);
  arv_tool("control PixelFormat=Mono16");
  std::printf("arv-camera-test-0.8 -n %s (Mono12Packed):\n%s", kAddress, s.c_str());
  expect_no_loss(s, 25);
}

// Software trigger (TriggerMode On, TriggerSource Software, TriggerSoftware at 10 Hz from
// arv-camera-test): one frame per trigger, none lost.
TEST_F(SimGigeTest, ArvCameraTestSoftwareTriggerGivesFramesWithoutLoss) {
  const std::string s = run_arv_camera_test({"--software-trigger=10"}, 10);
  const std::string mode = arv_tool("control TriggerMode TriggerSource");
  arv_tool("control TriggerMode=Off");  // arv-camera-test leaves the trigger on
  EXPECT_NE(mode.find("TriggerMode = On"), std::string::npos) << mode;
  EXPECT_NE(mode.find("TriggerSource = Software"), std::string::npos) << mode;
  expect_no_loss(s, 10);
}

// The world of sim-gige (in process, no device): a tag board alone, or beside another target.
TEST(SimGigeWorld, ServesTheTagBoardsAloneAndBesideAnotherTarget) {
  gige::GigeWorldRequest r;
  r.scale = 0.25;
  r.target = "os_lid";
  const gige::GigeWorld lid = gige::make_gige_world(r);
  EXPECT_EQ(lid.scene.tags.size(), 4u);
  r.target = "os_lid,os_container";
  const gige::GigeWorld both = gige::make_gige_world(r);
  EXPECT_EQ(both.spec.target, "os_lid");
  EXPECT_EQ(both.scene.tags.size(), 4u);
  EXPECT_GT(both.scene.prims.size(), lid.scene.prims.size() + 30);  // the container's slots too
  EXPECT_TRUE(both.T_base_scene.isApprox(Pose::Identity()));        // its frame is the base frame
  EXPECT_FALSE(both.render_options.held_tube.enabled);              // the first target's tool holds no tube
  // Where a lid tag's centre is: the world scene's tag prim sits at the sim config's lid pose.
  const Eigen::Vector3d expected = lid.T_base_scene * lid.icd.os_lid.tags[0].center_m;
  bool found = false;
  for (const auto& p : both.scene.prims) found |= p.texture == 0 && (p.c - expected).norm() < 1e-9;
  EXPECT_TRUE(found);
  r.target = "workbench";
  EXPECT_EQ(gige::make_gige_world(r).scene.tags.size(), 4u);
  for (const std::string bad : {"os_lid,rga", "os_lid,os_lid", "os_lid,spoon", "os_lid,"}) {
    r.target = bad;
    EXPECT_THROW(gige::make_gige_world(r), std::invalid_argument) << bad;
  }
}

// One frame at the ICD resolution (2448x2048), as the daemon takes them.
TEST(SimGigeFullResolution, ServesTheIcdSensorAtFullResolution) {
  SimBench bench(1.0);
  AravisCamera cam(kAddress);
  cam.open();
  EXPECT_EQ(cam.info().sensor_width, 2448);
  EXPECT_EQ(cam.info().sensor_height, 2048);
  cam.set_pixel_format(PixelFormat::mono16);
  const double t = cam.set_exposure_us(2000);
  const auto t0 = std::chrono::steady_clock::now();
  const Frame f = cam.grab(60s);
  const double ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
  ASSERT_EQ(f.image.size(), cv::Size(2448, 2048));
  // The centre window against an in-process render of just that window.
  gige::GigeWorldRequest r;
  r.target = kTarget;
  r.seed = kSeed;
  r.threads = 2;
  r.noise = false;
  gige::GigeWorld w = gige::make_gige_world(r);
  const cv::Rect win(1024, 824, 400, 400);
  auto rays = render::make_ray_table(w.cam, 2);
  const cv::Mat prnu = render::prnu_gain(w.cam, w.expose_options.camera_seed, {0, 0, w.cam.width, w.cam.height});
  auto expected_window = [&](const Pose& T_base_flange) {
    render::RenderOptions ro = w.render_options;
    ro.roi = win;
    const Pose T_cam_scene = (T_base_flange * w.T_flange_cam).inverse() * w.T_base_scene;
    cv::Mat irr(w.cam.height, w.cam.width, CV_32F, cv::Scalar(0));
    render::render_irradiance(w.scene, w.cam, *rays, T_cam_scene, ro).e_per_s.copyTo(irr(win));
    return gige::expose_window(w, irr, prnu, win, t, 1.0, 0);
  };
  const Stats d = diff_stats(f.image(win), expected_window(bench.arm().telemetry().T_base_flange));
  EXPECT_LT(d.mean_abs, 0.1) << "max " << d.max_abs;
  std::printf("full resolution: first grab %.0f ms after the device answered\n", ms);

  // Latency of a new pose: from the arm settled to the first frame (render + exposure + transfer).
  bench.move_to_viewpoint(w, "far");
  const auto t1 = std::chrono::steady_clock::now();
  const Frame g = cam.grab(60s);
  const double pose_ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t1).count();
  const Stats moved = diff_stats(g.image(win), expected_window(bench.arm().telemetry().T_base_flange));
  EXPECT_LT(moved.mean_abs, 0.1) << "the view did not follow the arm: max " << moved.max_abs;
  // Streaming at a fixed pose: one exposure of the sensor model per frame.
  std::atomic<int> n{0};
  cam.start_streaming(4, [&](Frame&&) { ++n; });
  std::this_thread::sleep_for(3s);  // a frame rate, printed: the window is the measurement
  cam.stop_streaming();
  std::printf("full resolution: new pose to first frame %.0f ms; streaming %.2f fps\n", pose_ms, n / 3.0);
  cam.close();
  bench.gige().signal(SIGTERM);
  EXPECT_EQ(bench.gige().wait(10s), 0) << "SIGTERM must stop sim-gige cleanly";
  std::printf("%s", bench.gige().out().c_str());  // its summary: renders, render and exposure times
}

}  // namespace
}  // namespace sta
