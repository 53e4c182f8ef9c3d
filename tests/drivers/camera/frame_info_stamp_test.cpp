// The frame information stamp: written as sim-gige writes it (little-endian 16-bit pixels),
// read back from the frame, its pixels then restored to the neighbour's value.
#include "drivers/camera/frame_info_stamp.hpp"

#include <gtest/gtest.h>

#include <cstring>

namespace sta {
namespace {

TEST(FrameInfoStamp, RoundTripsTheExposureAndGainAndLeavesNoPixelAbove12Bits) {
  cv::Mat image(4, 8, CV_16UC1, cv::Scalar(1000));
  image.at<uint16_t>(0, 5) = 1234;
  write_frame_info_stamp(image.data, 123456, 2.5);  // little-endian: this machine's order
  const auto stamp = take_frame_info_stamp(image);
  ASSERT_TRUE(stamp);
  EXPECT_EQ(stamp->exposure_us, 123456.0);
  EXPECT_EQ(stamp->gain, 2.5);
  for (int x = 0; x < kFrameInfoWords; ++x) EXPECT_EQ(image.at<uint16_t>(0, x), 1234) << x;
  EXPECT_FALSE(take_frame_info_stamp(image)) << "the stamp is gone once taken";
}

TEST(FrameInfoStamp, AFrameWithoutOneOrTooNarrowHasNone) {
  cv::Mat plain(2, 8, CV_16UC1, cv::Scalar(4095));
  EXPECT_FALSE(take_frame_info_stamp(plain));
  cv::Mat narrow(2, kFrameInfoWords, CV_16UC1, cv::Scalar(0));
  write_frame_info_stamp(narrow.data, 10, 1.0);
  EXPECT_FALSE(take_frame_info_stamp(narrow));
  cv::Mat eight(2, 16, CV_8UC1, cv::Scalar(0));
  EXPECT_FALSE(take_frame_info_stamp(eight));
}

}  // namespace
}  // namespace sta
