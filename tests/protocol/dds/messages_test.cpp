// The C++ messages and the generated C types: every field of the typed Localization converts
// both ways, and the IDL enums keep their names (the consoles' JSON) and survive a value
// another vendor's writer may send that this build does not know.
#include "protocol/dds/messages.hpp"

#include <gtest/gtest.h>

namespace sta::dds {
namespace {

TEST(Messages, LocalizationConvertsEveryFieldBothWays) {
  Localization m;
  m.server_id = "egsed";
  m.command_id = "c:1";
  m.target = "bit_carousel";
  m.viewpoint = "close";
  m.localization_status = LocalizationStatus::alarm;
  m.pose_valid = true;
  for (size_t i = 0; i < 16; ++i) m.T_cam_target[i] = 0.5 + static_cast<double>(i), m.T_base_target[i] = -1.0 * static_cast<double>(i);
  for (size_t i = 0; i < 36; ++i) m.covariance[i] = 1e-6 * static_cast<double>(i);
  m.crb_ratio = 1.75;
  m.capture_path = "/archive/x";
  m.stamp_ns = 123456789;
  const auto c = TopicTraits<Localization>::to_c(m);
  EXPECT_EQ(c.c.localization_status, sta_dds_LOCALIZATION_ALARM);
  const Localization back = TopicTraits<Localization>::from_c(c.c);
  EXPECT_EQ(back.server_id, m.server_id);
  EXPECT_EQ(back.command_id, m.command_id);
  EXPECT_EQ(back.target, m.target);
  EXPECT_EQ(back.viewpoint, m.viewpoint);
  EXPECT_EQ(back.localization_status, m.localization_status);
  EXPECT_EQ(back.pose_valid, m.pose_valid);
  EXPECT_EQ(back.T_cam_target, m.T_cam_target);
  EXPECT_EQ(back.T_base_target, m.T_base_target);
  EXPECT_EQ(back.covariance, m.covariance);
  EXPECT_EQ(back.crb_ratio, m.crb_ratio);
  EXPECT_EQ(back.capture_path, m.capture_path);
  EXPECT_EQ(back.stamp_ns, m.stamp_ns);
}

TEST(Messages, EnumsAreTypedOnTheWireAndNamedInJson) {
  CommandResult r;
  r.outcome = Outcome::aborted;
  EXPECT_EQ(TopicTraits<CommandResult>::to_c(r).c.outcome, sta_dds_OUTCOME_ABORTED);
  Status s;
  s.state = ServerState::shutting_down;
  s.arm_state = ArmState::estopped;
  const auto c = TopicTraits<Status>::to_c(s);
  EXPECT_EQ(c.c.state, sta_dds_SERVER_SHUTTING_DOWN);
  EXPECT_EQ(c.c.arm_state, sta_dds_ARM_ESTOPPED);
  EXPECT_EQ(TopicTraits<Status>::from_c(c.c).arm_state, ArmState::estopped);

  EXPECT_EQ(to_string(Outcome::succeeded), "succeeded");
  EXPECT_EQ(to_string(ServerState::shutting_down), "shutting_down");
  EXPECT_EQ(to_string(ArmState::disconnected), "disconnected");
  EXPECT_EQ(to_string(LocalizationStatus::ok), "ok");
  for (const auto n : EnumNames<ArmState>::names) EXPECT_EQ(to_string(from_string<ArmState>(n).value()), n);
  EXPECT_FALSE(from_string<Outcome>("rejected").has_value());
  EXPECT_EQ(to_string(static_cast<ServerState>(7)), "unknown(7)");
}

}  // namespace
}  // namespace sta::dds
