// The V4L2 backend's pure parts: format conversion, control mapping, crop mapping.
#include "drivers/camera/v4l2_format.hpp"

#include <linux/videodev2.h>

#include <gtest/gtest.h>

namespace sta::v4l2 {
namespace {

TEST(V4l2Format, FourccsMatchTheKernelHeader) {
  EXPECT_EQ(kGrey, V4L2_PIX_FMT_GREY);
  EXPECT_EQ(kY10, V4L2_PIX_FMT_Y10);
  EXPECT_EQ(kY12, V4L2_PIX_FMT_Y12);
  EXPECT_EQ(kY16, V4L2_PIX_FMT_Y16);
  EXPECT_EQ(kY10P, V4L2_PIX_FMT_Y10P);
  EXPECT_EQ(fourcc_name(kY16), "Y16");
  EXPECT_EQ(fourcc_name(kY12P), "Y12P");
}

TEST(V4l2Format, GreyHonoursBytesPerLinePadding) {
  const std::vector<uint8_t> data = {1, 2, 3, 99, 4, 5, 6, 99};  // 3 pixels + 1 pad byte per line
  const cv::Mat m = convert_frame(kGrey, data.data(), data.size(), 3, 2, 4);
  ASSERT_EQ(m.type(), CV_8UC1);
  EXPECT_EQ(m.at<uint8_t>(0, 2), 3);
  EXPECT_EQ(m.at<uint8_t>(1, 0), 4);
}

TEST(V4l2Format, Y16IsLittleEndian) {
  const std::vector<uint8_t> data = {0x34, 0x12, 0xff, 0xff};
  const cv::Mat m = convert_frame(kY16, data.data(), data.size(), 2, 1, 4);
  ASSERT_EQ(m.type(), CV_16UC1);
  EXPECT_EQ(m.at<uint16_t>(0, 0), 0x1234);
  EXPECT_EQ(m.at<uint16_t>(0, 1), 0xffff);
}

TEST(V4l2Format, Y10AndY12KeepTheirDnInTheLowBits) {
  const std::vector<uint8_t> data = {0xff, 0x03, 0x00, 0x02, 0xff, 0xff};
  const cv::Mat y10 = convert_frame(kY10, data.data(), data.size(), 3, 1, 6);
  EXPECT_EQ(y10.at<uint16_t>(0, 0), 1023);
  EXPECT_EQ(y10.at<uint16_t>(0, 1), 512);
  EXPECT_EQ(y10.at<uint16_t>(0, 2), 1023);  // stray high bits masked off
  const cv::Mat y12 = convert_frame(kY12, data.data(), data.size(), 3, 1, 6);
  EXPECT_EQ(y12.at<uint16_t>(0, 0), 1023);
  EXPECT_EQ(y12.at<uint16_t>(0, 2), 4095);
}

TEST(V4l2Format, Y10PackedUnpacksFourPixelsFromFiveBytes) {
  // Pixels 0x3ff, 0x001, 0x200, 0x155: high bytes 0xff, 0x00, 0x80, 0x55; low bits 11, 01, 00, 01.
  const std::vector<uint8_t> data = {0xff, 0x00, 0x80, 0x55, 0b01'00'01'11};
  const cv::Mat m = convert_frame(kY10P, data.data(), data.size(), 4, 1, 5);
  EXPECT_EQ(m.at<uint16_t>(0, 0), 0x3ff);
  EXPECT_EQ(m.at<uint16_t>(0, 1), 0x001);
  EXPECT_EQ(m.at<uint16_t>(0, 2), 0x200);
  EXPECT_EQ(m.at<uint16_t>(0, 3), 0x155);
}

TEST(V4l2Format, Y12PackedUnpacksTwoPixelsFromThreeBytes) {
  // Pixels 0xabc and 0x123: high bytes 0xab, 0x12; low nibbles 0xc (pixel 0), 0x3 (pixel 1).
  const std::vector<uint8_t> data = {0xab, 0x12, 0x3c, 0xff, 0x00, 0x0f};
  const cv::Mat m = convert_frame(kY12P, data.data(), data.size(), 4, 1, 6);
  EXPECT_EQ(m.at<uint16_t>(0, 0), 0xabc);
  EXPECT_EQ(m.at<uint16_t>(0, 1), 0x123);
  EXPECT_EQ(m.at<uint16_t>(0, 2), 0xfff);
  EXPECT_EQ(m.at<uint16_t>(0, 3), 0x000);
}

TEST(V4l2Format, ShortBufferAndUnknownFourccAreNamedErrors) {
  const std::vector<uint8_t> data(10);
  try {
    convert_frame(kY16, data.data(), data.size(), 4, 2, 8);
    FAIL() << "short buffer accepted";
  } catch (const CameraError& e) {
    EXPECT_EQ(e.kind(), CameraErrorKind::device_error);
    EXPECT_NE(std::string(e.what()).find("Y16"), std::string::npos);
  }
  try {
    convert_frame(fourcc('Y', 'U', 'Y', 'V'), data.data(), data.size(), 2, 1, 4);
    FAIL() << "YUYV accepted";
  } catch (const CameraError& e) {
    EXPECT_EQ(e.kind(), CameraErrorKind::invalid_parameter);
    EXPECT_NE(std::string(e.what()).find("YUYV"), std::string::npos);
  }
}

TEST(V4l2Format, ChoosesTheBestOfferedFourcc) {
  EXPECT_EQ(choose_fourcc(PixelFormat::mono12, {kGrey, kY10P, kY12P}), kY12P);
  EXPECT_EQ(choose_fourcc(PixelFormat::mono12, {kGrey, kY10}), kY10);
  EXPECT_EQ(choose_fourcc(PixelFormat::mono8, {kY16, kGrey}), kGrey);
  EXPECT_FALSE(choose_fourcc(PixelFormat::mono16, {kGrey, kY12}).has_value());
  EXPECT_EQ(delivered_format(kY10P), PixelFormat::mono12);
  EXPECT_EQ(delivered_format(kY16), PixelFormat::mono16);
}

TEST(V4l2Controls, ExposureMapsToHundredMicrosecondUnitsRoundedAndClamped) {
  const ControlRange r{1, 5000, 1, 156};  // a typical UVC range: 100 us .. 0.5 s
  EXPECT_EQ(exposure_us_to_units(10000, r), 100);
  EXPECT_EQ(exposure_us_to_units(1049, r), 10);   // 10.49 units rounds down
  EXPECT_EQ(exposure_us_to_units(1050, r), 11);   // 10.5 rounds up
  EXPECT_EQ(exposure_us_to_units(10, r), 1);      // below the range: the minimum
  EXPECT_EQ(exposure_us_to_units(2e6, r), 5000);  // above: the maximum
  EXPECT_EQ(units_to_exposure_us(37), 3700.0);
}

TEST(V4l2Controls, ValuesSnapToTheControlStep) {
  const ControlRange r{3, 2045, 4, 3};  // grid 3, 7, 11, ... 2043 (2045 is off the grid)
  EXPECT_EQ(to_control(10, r), 11);
  EXPECT_EQ(to_control(8, r), 7);
  EXPECT_EQ(to_control(2045, r), 2043);  // the largest grid point inside the range
  EXPECT_EQ(to_control(-50, r), 3);
  EXPECT_EQ(to_control(std::nan(""), r), 3);  // not a number: the default
  const ControlRange exposure{2, 10000, 2, 100};
  EXPECT_EQ(exposure_us_to_units(1234, exposure), 12);
}

TEST(V4l2Crop, RoiMapsIntoTheCropBoundsAndBack) {
  const Rect bounds{8, 4, 1280, 960};
  const Rect c = roi_to_crop({100, 50, 640, 480}, bounds);
  EXPECT_EQ(c.left, 108);
  EXPECT_EQ(c.top, 54);
  EXPECT_EQ(c.width, 640);
  EXPECT_EQ(c.height, 480);
  const Roi back = crop_to_roi(c, bounds);
  EXPECT_EQ(back.x, 100);
  EXPECT_EQ(back.y, 50);
  const Rect full = roi_to_crop({}, bounds);
  EXPECT_EQ(full.width, 1280);
  EXPECT_EQ(full.left, 8);
  EXPECT_THROW(roi_to_crop({700, 0, 640, 480}, bounds), CameraError);
  EXPECT_THROW(roi_to_crop({0, -1, 640, 480}, bounds), CameraError);
}

}  // namespace
}  // namespace sta::v4l2
