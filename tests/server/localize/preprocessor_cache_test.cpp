// Preprocessing with the per-camera tables built once (server/localize PreprocessorCache):
// a reused preprocessor gives bit for bit the image a fresh one gives, a change of camera
// model or flat frame builds anew, overlapping callers each get their own, and images held in
// memory are checked as strictly as the decoded files.
#include "server/localize/localize_capture.hpp"
#include "tests/test_support.hpp"

#include <gtest/gtest.h>
#include <opencv2/core.hpp>

#include <algorithm>
#include <thread>

namespace sta {
namespace {

// The ICD camera on a small sensor (the tables' cost does not matter here).
CameraModel small_camera() {
  CameraModel c = test::icd().camera;
  const double s = 160.0 / c.width;
  c.width = 160;
  c.height = 128;
  c.fx *= s;
  c.fy *= s;
  c.cx = (c.cx + 0.5) * s - 0.5;
  c.cy = (c.cy + 0.5) * s - 0.5;
  return c;
}

// A bracket of a smooth scene with noise: DN = black + scene * t + noise, clipped.
CaptureImages bracket(const CameraModel& cam, int seed) {
  cv::RNG rng(static_cast<uint64_t>(seed));
  CaptureImages im;
  for (double t : {100.0, 400.0, 1600.0, 6400.0}) {
    cv::Mat f(cam.height, cam.width, CV_16UC1);
    for (int y = 0; y < cam.height; ++y)
      for (int x = 0; x < cam.width; ++x) {
        const double scene = 0.002 + 0.05 * (x + 2.0 * y) / (cam.width + 2.0 * cam.height);
        const double dn = cam.black_level_dn + scene * t + rng.gaussian(2.0);
        f.at<uint16_t>(y, x) = static_cast<uint16_t>(std::clamp(dn, 0.0, static_cast<double>(cam.max_dn())));
      }
    im.frames.push_back(f);
    im.exposures_us.push_back(t);
  }
  return im;
}

Capture capture_of(const CameraModel& cam, const CaptureImages& im) {
  Capture c;
  c.dir = "/in-memory";
  c.camera = cam;
  c.manifest.target = "bit_carousel";
  CaptureView v;
  for (size_t i = 0; i < im.frames.size(); ++i) v.frames.push_back({"v0_f" + std::to_string(i) + ".png", im.exposures_us[i]});
  c.manifest.views.push_back(v);
  if (!im.flat.empty()) c.manifest.flat_field_file = "flat.png";
  return c;
}

bool same(const cv::Mat& a, const cv::Mat& b) {
  return a.size() == b.size() && a.type() == b.type() && cv::norm(a, b, cv::NORM_INF) == 0.0;
}

void expect_same(const PreprocessedCapture& a, const PreprocessedCapture& b) {
  EXPECT_TRUE(same(a.image.radiance, b.image.radiance));
  EXPECT_TRUE(same(a.image.flags, b.image.flags));
  EXPECT_TRUE(same(a.image.tonemapped, b.image.tonemapped));
  EXPECT_TRUE(same(a.invalid, b.invalid));
}

TEST(PreprocessorCache, ReusedTablesGiveTheImageFreshOnesGive) {
  const CameraModel cam = small_camera();
  PreprocessorCache cache;
  for (int seed : {1, 2, 3}) {
    const auto im = bracket(cam, seed);
    const auto c = capture_of(cam, im);
    const PreprocessedCapture fresh = preprocess_images(c, im);
    const PreprocessedCapture cached = preprocess_images(c, im, &cache);
    expect_same(fresh, cached);
    EXPECT_GT(cv::countNonZero(cached.image.flags == preprocess::kPixelValid), 0) << "a bracket that measures something";
    if (seed > 1) {
      EXPECT_EQ(cached.tables_ms, 0.0) << "tables built again for the same camera";
    }
  }
  const auto st = cache.stats();
  EXPECT_EQ(st.built, 1u);
  EXPECT_EQ(st.reused, 2u);
  EXPECT_EQ(st.idle, 1u);
}

TEST(PreprocessorCache, AChangeOfCameraOrFlatFrameBuildsAnew) {
  const CameraModel cam = small_camera();
  PreprocessorCache cache;
  auto im = bracket(cam, 4);
  (void)preprocess_images(capture_of(cam, im), im, &cache);
  // Any field of the model: here the vignetting, which the flat-field map is made of.
  CameraModel vignetted = cam;
  vignetted.vignetting_a1 += 0.01;
  const PreprocessedCapture other = preprocess_images(capture_of(vignetted, im), im, &cache);
  expect_same(other, preprocess_images(capture_of(vignetted, im), im));
  EXPECT_EQ(cache.stats().built, 2u);
  EXPECT_EQ(cache.stats().idle, 1u) << "the old configuration's preprocessor is dropped";

  // A flat frame: compared by its pixels, not by its buffer.
  cv::Mat flat(cam.height, cam.width, CV_16UC1, cv::Scalar(cam.black_level_dn + 3000));
  im.flat = flat.clone();
  (void)preprocess_images(capture_of(cam, im), im, &cache);
  EXPECT_EQ(cache.stats().built, 3u);
  im.flat = flat.clone();
  (void)preprocess_images(capture_of(cam, im), im, &cache);
  EXPECT_EQ(cache.stats().built, 3u) << "the same flat pixels in another buffer";
  im.flat.at<uint16_t>(5, 7) += 1;
  const PreprocessedCapture one_pixel = preprocess_images(capture_of(cam, im), im, &cache);
  EXPECT_EQ(cache.stats().built, 4u) << "one flat pixel changed";
  expect_same(one_pixel, preprocess_images(capture_of(cam, im), im));
}

TEST(PreprocessorCache, OverlappingCallersEachGetTheirOwn) {
  const CameraModel cam = small_camera();
  PreprocessorCache cache(2);
  {
    const auto a = cache.lease(cam, {});
    const auto b = cache.lease(cam, {});
    EXPECT_NE(&*a, &*b);
    EXPECT_FALSE(a.reused());
  }
  EXPECT_EQ(cache.stats().idle, 2u);
  // Threads preprocessing different brackets at once get each what a fresh one gives.
  std::vector<CaptureImages> ims;
  std::vector<PreprocessedCapture> refs, got(4);
  for (int i = 0; i < 4; ++i) {
    ims.push_back(bracket(cam, 10 + i));
    refs.push_back(preprocess_images(capture_of(cam, ims.back()), ims.back()));
  }
  std::vector<std::thread> threads;
  for (int i = 0; i < 4; ++i)
    threads.emplace_back([&, i] {
      for (int rep = 0; rep < 3; ++rep) got[static_cast<size_t>(i)] = preprocess_images(capture_of(cam, ims[static_cast<size_t>(i)]), ims[static_cast<size_t>(i)], &cache);
    });
  for (auto& t : threads) t.join();
  for (size_t i = 0; i < 4; ++i) expect_same(refs[i], got[i]);
  EXPECT_LE(cache.stats().idle, 2u);
}

TEST(PreprocessImages, ImagesThatDoNotFitTheManifestOrCameraAreNamed) {
  const CameraModel cam = small_camera();
  auto im = bracket(cam, 5);
  const auto c = capture_of(cam, im);
  auto message = [&](const CaptureImages& bad) {
    try {
      (void)preprocess_images(c, bad);
    } catch (const CaptureError& e) {
      return std::string(e.what());
    }
    return std::string("no error");
  };
  auto fewer = im;
  fewer.frames.pop_back();
  EXPECT_NE(message(fewer).find("views[0].frames: 4 in the manifest, 3 images given"), std::string::npos) << message(fewer);
  auto small = im;
  small.frames[2] = cv::Mat(10, 10, CV_16UC1, cv::Scalar(0));
  EXPECT_NE(message(small).find("views[0].frames[2]: image is 10x10, the camera model says 160x128"), std::string::npos)
      << message(small);
  auto eight = im;
  im.frames[1].convertTo(eight.frames[1], CV_8U);
  EXPECT_NE(message(eight).find("views[0].frames[1]: expected a 16-bit grayscale image"), std::string::npos) << message(eight);
  auto flat = im;
  flat.flat = cv::Mat(cam.height, cam.width, CV_16UC1, cv::Scalar(1000));
  EXPECT_NE(message(flat).find("flat_field_file: absent, but a flat frame given"), std::string::npos) << message(flat);
}

// The tag boards' localizer reads 8 bits (libapriltag): their captures get the tonemapper's own
// 8-bit levels (no conversion of the whole frame in the chain), within a level of the float
// tonemap's x 255 (rounding); the other targets keep the float image, and one cache keeps the
// tables of both depths (a lid capture between two Bit Carousel ones drops nothing).
TEST(PreprocessorCache, TagBoardsGetTheEightBitTonemap) {
  const CameraModel cam = small_camera();
  PreprocessorCache cache;
  const auto im = bracket(cam, 5);
  auto c = capture_of(cam, im);
  const PreprocessedCapture f = preprocess_images(c, im, &cache);
  c.manifest.target = "os_lid";
  const PreprocessedCapture u = preprocess_images(c, im, &cache);
  EXPECT_EQ(f.image.tonemapped.type(), CV_32FC1);
  ASSERT_EQ(u.image.tonemapped.type(), CV_8UC1);
  cv::Mat f8;
  f.image.tonemapped.convertTo(f8, CV_8U, 255.0);
  EXPECT_LE(cv::norm(f8, u.image.tonemapped, cv::NORM_INF), 1.0);
  EXPECT_TRUE(same(f.image.radiance, u.image.radiance));
  expect_same(u, preprocess_images(c, im));
  c.manifest.target = "bit_carousel";
  (void)preprocess_images(c, im, &cache);
  c.manifest.target = "workbench";
  (void)preprocess_images(c, im, &cache);
  EXPECT_EQ(cache.stats().built, 2u);
  EXPECT_EQ(cache.stats().reused, 2u);
}

}  // namespace
}  // namespace sta
