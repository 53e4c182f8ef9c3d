#include "algorithms/common/stage_trace.hpp"

#include <gtest/gtest.h>

namespace sta {
namespace {

TEST(StageTrace, RecordsStagesInOrderWithTheOneThatStopped) {
  StageTrace t;
  t.start("a");
  t.start("b");
  t.start("a");
  t.finish("why");
  t.finish("ignored: nothing running");
  ASSERT_EQ(t.records().size(), 3u);
  EXPECT_EQ(t.records()[0].name, "a");
  EXPECT_EQ(t.records()[1].name, "b");
  EXPECT_TRUE(t.records()[1].stop.empty());
  EXPECT_EQ(t.records()[2].stop, "why");
  for (const auto& r : t.records()) EXPECT_GE(r.ms, 0.0);
  EXPECT_DOUBLE_EQ(t.ms({"a"}), t.records()[0].ms + t.records()[2].ms);
  EXPECT_EQ(t.ms({"absent"}), 0.0);
}

}  // namespace
}  // namespace sta
