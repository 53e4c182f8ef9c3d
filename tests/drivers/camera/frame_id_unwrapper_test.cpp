#include "drivers/camera/frame_id_unwrapper.hpp"

#include <gtest/gtest.h>

namespace sta {
namespace {

TEST(FrameIdUnwrapper, CountsOnAcrossA16BitWrapThroughZero) {
  FrameIdUnwrapper u(16);
  EXPECT_EQ(u.next(65534).id, 65534u);
  EXPECT_EQ(u.next(65535).id, 65535u);
  const auto r = u.next(0);
  EXPECT_EQ(r.id, 65536u);
  EXPECT_EQ(r.skipped, 0u);
  EXPECT_EQ(u.next(1).id, 65537u);
}

TEST(FrameIdUnwrapper, GigEWrapThatSkipsZeroIsConsecutive) {
  FrameIdUnwrapper u(16);
  u.next(65535);
  const auto r = u.next(1);  // GigE Vision 1.x never uses block id 0
  EXPECT_EQ(r.id, 65536u);
  EXPECT_EQ(r.skipped, 0u);
}

TEST(FrameIdUnwrapper, ReportsSkippedFramesAndRepeats) {
  FrameIdUnwrapper u(16);
  u.next(10);
  const auto gap = u.next(14);
  EXPECT_EQ(gap.id, 14u);
  EXPECT_EQ(gap.skipped, 3u);
  EXPECT_TRUE(u.next(14).repeated);
  EXPECT_TRUE(u.next(12).repeated);
  EXPECT_EQ(u.next(15).id, 15u);
}

TEST(FrameIdUnwrapper, ManyWrapsStayMonotonic) {
  FrameIdUnwrapper u(16);
  uint64_t raw = 65000, expected = 65000;
  u.next(raw);
  for (int k = 0; k < 200000; ++k) {
    raw = (raw + 1) & 0xffff;
    ++expected;
    ASSERT_EQ(u.next(raw).id, expected);
  }
}

TEST(FrameIdUnwrapper, SixtyFourBitIdsPassThrough) {
  FrameIdUnwrapper u(64);
  EXPECT_EQ(u.next(1ULL << 40).id, 1ULL << 40);
  EXPECT_EQ(u.next((1ULL << 40) + 1).id, (1ULL << 40) + 1);
}

}  // namespace
}  // namespace sta
