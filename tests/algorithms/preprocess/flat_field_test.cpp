#include "algorithms/preprocess/preprocessor.hpp"
#include "tests/algorithms/preprocess/synthetic_sensor.hpp"
#include "tests/test_support.hpp"

#include <gtest/gtest.h>

namespace sta::preprocess {
namespace {

// Relative error of the corrected radiance of a uniform scene, noise-free frames so that
// only the flat-field's own residual remains.
struct Residual {
  double rms = 0, max_abs = 0, block_max_abs = 0;
};

Residual residual_of(const Preprocessor& pre, const test::SyntheticSensor& sensor, double value) {
  const CameraModel& cam = pre.camera();
  const cv::Mat truth(cam.height, cam.width, CV_32F, cv::Scalar(value));
  const std::vector<cv::Mat> frames{sensor.expose(truth, 400.0, 1, false)};
  const std::vector<double> t{400.0};
  PreprocessedImage out;
  Preprocessor copy = pre;
  copy.run(frames, t, out);
  cv::Mat rel = out.radiance / value - 1.0;
  Residual r;
  cv::Scalar mean, sd;
  cv::meanStdDev(rel, mean, sd);
  r.rms = std::sqrt(sd[0] * sd[0] + mean[0] * mean[0]);
  double mn, mx;
  cv::minMaxLoc(rel, &mn, &mx);
  r.max_abs = std::max(-mn, mx);
  cv::Mat blocks;
  cv::resize(rel, blocks, cv::Size(cam.width / 8, cam.height / 8), 0, 0, cv::INTER_AREA);
  cv::minMaxLoc(blocks, &mn, &mx);
  r.block_max_abs = std::max(-mn, mx);
  return r;
}

TEST(FlatField, VignettingModelLeavesOnlyThePrnu) {
  const CameraModel cam = test::small_camera(test::icd().camera, 320, 256);
  const test::SyntheticSensor sensor(cam);
  const Preprocessor pre(cam);
  EXPECT_EQ(pre.flat_field().source, "vignetting model");
  const Residual r = residual_of(pre, sensor, 1e7);
  EXPECT_LT(r.rms, 0.01);
  EXPECT_LT(r.block_max_abs, 0.005);  // vignetting removed: 8x8 block means agree to 0.5 %
  std::printf("[figure] flat-field from vignetting model: residual rms %.3f %%, 8x8 block max %.3f %%\n",
              100 * r.rms, 100 * r.block_max_abs);
}

TEST(FlatField, CleanFlatFrameCorrectsPrnuPixelByPixel) {
  const CameraModel cam = test::small_camera(test::icd().camera, 320, 256);
  const test::SyntheticSensor sensor(cam);
  const Preprocessor pre(cam, sensor.flat_frame(1e7, 300.0, 64, 5));
  EXPECT_TRUE(pre.flat_field().per_pixel);
  const Residual r = residual_of(pre, sensor, 1e7);
  EXPECT_LT(r.rms, 0.005);
  EXPECT_LT(r.block_max_abs, 0.005);
  std::printf("[figure] flat-field from a 64-frame flat: residual rms %.3f %%, max %.3f %%\n", 100 * r.rms,
              100 * r.max_abs);
}

TEST(FlatField, NoisySingleFlatFrameFallsBackToItsSmoothShape) {
  const CameraModel cam = test::small_camera(test::icd().camera, 320, 256);
  const test::SyntheticSensor sensor(cam);
  // One frame at ~1/4 of full scale: its shot noise (~2 %) exceeds the PRNU (0.8 %).
  const Preprocessor pre(cam, sensor.flat_frame(1e7, 100.0, 1, 9));
  EXPECT_FALSE(pre.flat_field().per_pixel);
  EXPECT_GT(pre.flat_field().flat_noise_rms, cam.prnu_rms);
  const Residual r = residual_of(pre, sensor, 1e7);
  EXPECT_LT(r.rms, 0.01);
  EXPECT_LT(r.block_max_abs, 0.005);
  std::printf("[figure] flat-field from one noisy flat frame (smooth): residual rms %.3f %%, 8x8 block max %.3f %%\n",
              100 * r.rms, 100 * r.block_max_abs);
}

TEST(FlatField, RejectsClippedOrBlackFlatFrames) {
  const CameraModel cam = test::small_camera(test::icd().camera, 64, 48);
  EXPECT_THROW(flat_field_from_frame(cv::Mat(48, 64, CV_16U, cv::Scalar(4095)), cam), PreprocessError);
  EXPECT_THROW(flat_field_from_frame(cv::Mat(48, 64, CV_16U, cv::Scalar(16)), cam), PreprocessError);
  EXPECT_THROW(flat_field_from_frame(cv::Mat(48, 64, CV_8U, cv::Scalar(100)), cam), PreprocessError);
}

}  // namespace
}  // namespace sta::preprocess
