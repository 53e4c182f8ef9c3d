#include "server/acquisition/exposure_sequencer.hpp"

#include "algorithms/preprocess/hdr_merge.hpp"
#include "drivers/camera/sim_camera.hpp"
#include "drivers/camera/test_pattern_source.hpp"
#include "tests/algorithms/preprocess/synthetic_sensor.hpp"
#include "tests/test_support.hpp"

#include <gtest/gtest.h>

#include <random>

namespace sta::acquisition {
namespace {

// A FrameSource of a known radiance map through the test-only ICD sensor model.
class RadianceSource final : public FrameSource {
 public:
  RadianceSource(const CameraModel& cam, cv::Mat radiance) : sensor_(cam), radiance_(std::move(radiance)) {}
  cv::Mat render(const FrameRequest& r) override { return sensor_.expose(radiance_, r.exposure_us, r.frame_index + 1); }
  [[nodiscard]] int width() const override { return radiance_.cols; }
  [[nodiscard]] int height() const override { return radiance_.rows; }
  [[nodiscard]] const test::SyntheticSensor& sensor() const { return sensor_; }

 private:
  test::SyntheticSensor sensor_;
  cv::Mat radiance_;
};

CameraModel cam96() { return test::small_camera(test::icd().camera, 96, 72); }

SimCameraOptions fast() {
  SimCameraOptions o;
  o.real_time = false;
  return o;
}

// Face texture at `sun` e-/s; `glints` of the pixels at 1000x; a region `shadow` darker.
cv::Mat scene(const CameraModel& cam, double sun, double glints, double shadow, double shadow_share) {
  cv::Mat r(cam.height, cam.width, CV_32F);
  std::mt19937_64 rng(17);
  std::uniform_real_distribution<double> u(0.3, 1.0), g(0.0, 1.0);
  for (int y = 0; y < cam.height; ++y)
    for (int x = 0; x < cam.width; ++x) {
      double v = sun * u(rng);
      if (y < shadow_share * cam.height) v /= shadow;
      if (g(rng) < glints) v = sun * 1000;
      r.at<float>(y, x) = static_cast<float>(v);
    }
  return r;
}

struct Outcome {
  AcquisitionResult result;
  cv::Mat radiance, flags;
  std::vector<std::string> progress;
};

Outcome acquire(const CameraModel& cam, std::shared_ptr<FrameSource> source, AcquisitionOptions opt = {}) {
  SimCamera camera(std::move(source), cam, fast());
  camera.open();
  ExposureSequencer seq(camera, cam, opt);
  Outcome o;
  o.result = seq.acquire([&](const AcquisitionProgress& p) { o.progress.push_back(p.message); });
  preprocess::HdrMerger merger(preprocess::SensorModel::from_camera(cam));
  merger.merge(o.result.images(), o.result.exposures_us(), nullptr, o.radiance, o.flags);
  return o;
}

void expect_bracket_is_x4_within_limits(const AcquisitionResult& r) {
  const auto& b = r.plan.bracket_us;
  ASSERT_FALSE(b.empty());
  EXPECT_DOUBLE_EQ(b.front(), r.plan.t_highlight_us);
  for (size_t i = 1; i < b.size(); ++i) {
    if (b[i] < r.exposure_max_us) {
      EXPECT_NEAR(b[i] / b[i - 1], 4.0, 1e-6);
    }
    EXPECT_LE(b[i], r.exposure_max_us);
  }
  ASSERT_EQ(r.bracket.size(), b.size());
  for (size_t i = 0; i < b.size(); ++i) EXPECT_DOUBLE_EQ(r.bracket[i].applied_us, b[i]);
}

TEST(ExposureSequencer, SunOnMetal) {
  const CameraModel cam = cam96();
  auto src = std::make_shared<RadianceSource>(cam, scene(cam, 1.2e6, 0.0005, 1.0, 0.0));
  const Outcome o = acquire(cam, src);
  expect_bracket_is_x4_within_limits(o.result);
  EXPECT_FALSE(o.result.plan.highlight_limit_hit);
  EXPECT_LE(o.result.bracket.front().stats.saturated_fraction(), 0.001);
  EXPECT_FALSE(o.progress.empty());
  EXPECT_EQ(o.progress.size(), static_cast<size_t>(o.result.frames_grabbed));
}

TEST(ExposureSequencer, FullShadow) {
  const CameraModel cam = cam96();
  auto src = std::make_shared<RadianceSource>(cam, scene(cam, 1.2e6 * 0.02, 0.0, 1.0, 0.0));
  const Outcome o = acquire(cam, src);
  expect_bracket_is_x4_within_limits(o.result);
  EXPECT_EQ(cv::countNonZero(o.flags), 0);
  EXPECT_GT(o.result.plan.t_highlight_us, 1e4);
}

TEST(ExposureSequencer, ShadowAcrossTheTargetIsCoveredByTheBracket) {
  const CameraModel cam = cam96();
  const cv::Mat truth = scene(cam, 1.2e6, 0.0, 2000.0, 0.5);  // 3.3 decades between the regions
  auto src = std::make_shared<RadianceSource>(cam, truth);
  const Outcome o = acquire(cam, src);
  expect_bracket_is_x4_within_limits(o.result);
  EXPECT_GE(o.result.bracket.size(), 4u);
  EXPECT_EQ(cv::countNonZero(o.flags), 0) << "the bracket must cover both regions";
  const cv::Mat seen = truth.mul(src->sensor().vignette());
  for (const cv::Rect roi : {cv::Rect(0, 0, 96, 35), cv::Rect(0, 37, 96, 35)})
    EXPECT_NEAR(cv::mean(o.radiance(roi))[0] / cv::mean(seen(roi))[0], 1.0, 0.02);
}

TEST(ExposureSequencer, CameraHelpersTestPatternOverFiveDecades) {
  const CameraModel cam = cam96();
  TestPatternOptions tp;
  tp.width = cam.width;
  tp.height = cam.height;
  auto src = std::make_shared<TestPatternSource>(cam, tp);
  const Outcome o = acquire(cam, src);
  expect_bracket_is_x4_within_limits(o.result);
  // The pattern's darkest patches (100 e-/s) need the longest exposures: the bracket runs
  // until the shadow check passes on its last frame, or says that a limit stopped it.
  EXPECT_TRUE(o.result.plan.shadow_limit_hit || o.result.bracket.back().stats.noise_floor_fraction() <= 0.01);
  EXPECT_GE(o.result.bracket.size(), 5u);
  int checked = 0;
  for (int i = 0; i < src->patch_count(); ++i) {
    const cv::Rect r = src->patch_rect(i);
    const cv::Rect inner(r.x + 2, r.y + 2, r.width - 4, r.height - 4);
    if (cv::countNonZero(o.flags(inner)) > 0) continue;
    const double rate = src->patch_rate(i);
    ++checked;
    EXPECT_NEAR(cv::mean(o.radiance(inner))[0] / rate, 1.0, 0.02) << "patch " << i << " of " << rate << " e-/s";
  }
  EXPECT_GE(checked, src->patch_count() - 3);
}

// A camera that hands out one stale frame (taken at the previous exposure) after every
// exposure change, as real GigE cameras do (field notes).
class StaleFirstFrameCamera final : public Camera {
 public:
  explicit StaleFirstFrameCamera(Camera& inner) : inner_(inner) {}
  void open() override { inner_.open(); }
  void close() override { inner_.close(); }
  [[nodiscard]] bool is_open() const override { return inner_.is_open(); }
  [[nodiscard]] CameraInfo info() const override { return inner_.info(); }
  double set_exposure_us(double us) override {
    stale_ = true;
    previous_ = current_;
    current_ = inner_.set_exposure_us(us);
    return current_;
  }
  double set_gain(double g) override { return inner_.set_gain(g); }
  void set_roi(const Roi& r) override { inner_.set_roi(r); }
  void set_pixel_format(PixelFormat f) override { inner_.set_pixel_format(f); }
  Frame grab(std::chrono::milliseconds timeout) override {
    Frame f = inner_.grab(timeout);
    if (stale_ && previous_ > 0) f.exposure_us = previous_;
    stale_ = false;
    return f;
  }
  void start_streaming(int b, std::function<void(Frame&&)> fn) override { inner_.start_streaming(b, std::move(fn)); }
  void stop_streaming() override { inner_.stop_streaming(); }
  bool reconnect() override { return inner_.reconnect(); }
  [[nodiscard]] CameraStats stats() const override { return inner_.stats(); }

 private:
  Camera& inner_;
  bool stale_ = false;
  double previous_ = 0, current_ = 0;
};

TEST(ExposureSequencer, RetakesFramesNotTakenAtThePlannedExposure) {
  const CameraModel cam = cam96();
  SimCamera sim(std::make_shared<RadianceSource>(cam, scene(cam, 1.2e6, 0.0, 300.0, 0.5)), cam, fast());
  StaleFirstFrameCamera camera(sim);
  camera.open();
  ExposureSequencer seq(camera, cam);
  const AcquisitionResult r = seq.acquire();
  EXPECT_GT(r.frames_rejected, 0);
  EXPECT_EQ(r.frames_grabbed, static_cast<int>(r.plan.frames.size()) + r.frames_rejected);
  for (const auto& f : r.bracket) EXPECT_EQ(f.retakes, 1);
  expect_bracket_is_x4_within_limits(r);

  AcquisitionOptions strict;
  strict.max_retakes = 0;
  ExposureSequencer no_retake(camera, cam, strict);
  try {
    no_retake.acquire();
    ADD_FAILURE() << "a frame at the old exposure was accepted";
  } catch (const ExposureNotApplied& e) {  // typed: the daemon retakes the bracket on it
    EXPECT_EQ(std::string(e.what()).rfind("exposure not applied: ", 0), 0u) << e.what();
  }
}

}  // namespace
}  // namespace sta::acquisition
