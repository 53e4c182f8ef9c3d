// The archive's PNG encoder (server/daemon/png_writer.hpp): every image type it writes reads
// back bit for bit through OpenCV's (libpng's) decoder; other types are refused by name.
#include "server/daemon/png_writer.hpp"

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

namespace sta::daemon {
namespace {

cv::Mat random_image(int rows, int cols, int type, int seed) {
  cv::Mat m(rows, cols, type);
  cv::RNG rng(static_cast<uint64_t>(seed));
  rng.fill(m, cv::RNG::UNIFORM, 0, CV_MAT_DEPTH(type) == CV_16U ? 65536 : 256);
  return m;
}

void expect_round_trip(const cv::Mat& m) {
  const auto bytes = encode_png(m);
  const cv::Mat back = cv::imdecode(bytes, cv::IMREAD_UNCHANGED);
  ASSERT_FALSE(back.empty()) << "not a PNG OpenCV decodes";
  EXPECT_EQ(back.type(), m.type());
  ASSERT_EQ(back.size(), m.size());
  EXPECT_EQ(cv::norm(back, m, cv::NORM_INF), 0.0);
}

TEST(PngWriter, EveryTypeReadsBackBitForBit) {
  // Odd sizes, full-range noise (every byte of a 16-bit sample matters) and a smooth image.
  for (int type : {CV_16UC1, CV_8UC1, CV_8UC3}) {
    expect_round_trip(random_image(37, 53, type, type + 1));
    expect_round_trip(random_image(1, 1, type, type + 2));
    cv::Mat smooth(64, 80, type);
    for (int r = 0; r < smooth.rows; ++r)
      for (int c = 0; c < smooth.cols * smooth.channels(); ++c) {
        if (type == CV_16UC1) smooth.at<uint16_t>(r, c) = static_cast<uint16_t>(40 * r + 3 * c);
        else smooth.ptr<uint8_t>(r)[c] = static_cast<uint8_t>(r + c);
      }
    expect_round_trip(smooth);
  }
  // A view into a larger image (rows not contiguous).
  const cv::Mat big = random_image(40, 60, CV_16UC1, 9);
  expect_round_trip(big(cv::Rect(3, 5, 31, 17)));
}

TEST(PngWriter, ManyStripsConstantAndIncompressibleImagesReadBack) {
  // Frame-sized images span many 1 MB strips (each its own block, joined by sync flushes).
  cv::Mat frame(2048, 2448, CV_16UC1);
  cv::RNG rng(7);
  rng.fill(frame, cv::RNG::NORMAL, 2000, 30);
  expect_round_trip(frame);
  // One byte value only: the literal code has one symbol besides the end of block.
  expect_round_trip(cv::Mat(700, 900, CV_8UC3, cv::Scalar(5, 5, 5)));
  // Full-range noise does not compress: the strips go out as stored blocks instead.
  const cv::Mat noise = random_image(600, 1000, CV_8UC1, 3);
  const auto bytes = encode_png(noise);
  EXPECT_LT(bytes.size(), noise.total() * 1.01) << "incompressible data grew";
  expect_round_trip(noise);
}

TEST(PngWriter, CompressesAFrameLikeImageToAboutHalf) {
  // 12-bit sensor noise on a smooth scene: Huffman coding of the Sub-filtered rows gives
  // 0.45-0.51 of the raw size on simulated frames (zlib level 1 the same). A regression guard.
  cv::Mat frame(512, 640, CV_16UC1);
  cv::RNG rng(11);
  for (int r = 0; r < frame.rows; ++r)
    for (int c = 0; c < frame.cols; ++c)
      frame.at<uint16_t>(r, c) = static_cast<uint16_t>(1500 + 2 * r + c + rng.gaussian(8.0));
  const double ratio = static_cast<double>(encode_png(frame).size()) / (frame.total() * 2);
  EXPECT_LT(ratio, 0.6);
  expect_round_trip(frame);
}

TEST(PngWriter, ColourIsWrittenAsTheViewerSeesIt) {
  // BGR in memory, RGB in the file: a pure red pixel decodes as red.
  cv::Mat red(2, 2, CV_8UC3, cv::Scalar(0, 0, 255));
  const cv::Mat back = cv::imdecode(encode_png(red), cv::IMREAD_COLOR);
  EXPECT_EQ(back.at<cv::Vec3b>(1, 1), cv::Vec3b(0, 0, 255));
}

TEST(PngWriter, AnOverlayKeepsItsMarksExactAndItsGraysWithinHalfAStep) {
  // A gray ramp (every level) with marks in 7 colours, as the localizers draw them.
  cv::Mat bgr(300, 512, CV_8UC3);
  for (int r = 0; r < bgr.rows; ++r)
    for (int c = 0; c < bgr.cols; ++c) bgr.at<cv::Vec3b>(r, c) = cv::Vec3b::all(static_cast<uint8_t>((c + r) % 256));
  const std::vector<cv::Scalar> marks = {{0, 255, 0}, {0, 255, 255}, {255, 255, 0}, {0, 0, 255},
                                         {255, 0, 0}, {255, 0, 255}, {0, 128, 255}};
  for (size_t i = 0; i < marks.size(); ++i)
    cv::circle(bgr, {40 + 60 * static_cast<int>(i), 150}, 25, marks[i], 3);
  const auto bytes = encode_overlay_png(bgr);
  const cv::Mat back = cv::imdecode(bytes, cv::IMREAD_COLOR);
  ASSERT_EQ(back.size(), bgr.size());
  int colour_pixels = 0;
  double worst_gray = 0;
  for (int r = 0; r < bgr.rows; ++r)
    for (int c = 0; c < bgr.cols; ++c) {
      const auto a = bgr.at<cv::Vec3b>(r, c), b = back.at<cv::Vec3b>(r, c);
      if (a[0] != a[1] || a[1] != a[2]) {
        ++colour_pixels;
        ASSERT_EQ(a, b) << "a mark's colour changed at " << r << "," << c;
      } else {
        ASSERT_EQ(b[0], b[1]);
        ASSERT_EQ(b[1], b[2]);
        worst_gray = std::max(worst_gray, std::abs(double(a[0]) - b[0]));
      }
    }
  EXPECT_GT(colour_pixels, 1000);
  EXPECT_LE(worst_gray, 0.5 * 255.0 / (256 - 7 - 1) + 0.5);  // half a step, rounded to a level
  EXPECT_LT(bytes.size(), encode_png(bgr).size() / 2) << "indexed should be well under the RGB size";
}

TEST(PngWriter, AnOverlayWithManyColoursIsWrittenAsRgb) {
  const cv::Mat noise = random_image(64, 80, CV_8UC3, 4);
  const cv::Mat back = cv::imdecode(encode_overlay_png(noise), cv::IMREAD_COLOR);
  EXPECT_EQ(cv::norm(back, noise, cv::NORM_INF), 0.0);
  EXPECT_THROW((void)encode_overlay_png(cv::Mat(4, 4, CV_8UC1, cv::Scalar(0))), std::invalid_argument);
}

TEST(PngWriter, OtherTypesAreRefusedByName) {
  EXPECT_THROW((void)encode_png(cv::Mat(4, 4, CV_32FC1, cv::Scalar(0))), std::invalid_argument);
  EXPECT_THROW((void)encode_png(cv::Mat(4, 4, CV_16UC3, cv::Scalar(0))), std::invalid_argument);
  EXPECT_THROW((void)encode_png(cv::Mat()), std::invalid_argument);
}

}  // namespace
}  // namespace sta::daemon
