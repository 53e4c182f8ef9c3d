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
#include "tests/server/daemon/process.hpp"
#include "tests/support/arm_socket.hpp"
#include "tests/support/gige_device.hpp"

#include <gtest/gtest.h>

#include <arv.h>

#include <algorithm>
#include <atomic>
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
    const bool answered = test::wait_until([&] { return !gige_->running() || test::gige_device_answers(kAddress); },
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
