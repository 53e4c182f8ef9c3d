// ServerPeers (server/daemon/peers.hpp): who else publishes a Status on the domain, and when
// another participant publishing this server's own id is a live conflict.
#include "server/daemon/peers.hpp"

#include <gtest/gtest.h>

namespace sta::daemon {
namespace {

using namespace std::chrono_literals;

dds::Status status(const std::string& id, int64_t stamp_ns) {
  dds::Status s;
  s.server_id = id;
  s.stamp_ns = stamp_ns;
  s.archive_dir = "/archive/" + id;
  return s;
}

TEST(ServerPeers, ASampleOfOurIdStampedAfterOurStartIsAConflict) {
  const auto t0 = ServerPeers::Clock::now();
  ServerPeers p("egsed", 1000, 4s);
  // What a server killed a moment ago left behind (transient-local, stamped before our start).
  p.observe(status("egsed", 999), t0);
  EXPECT_FALSE(p.conflict());
  p.observe(status("egsed", 1001), t0);
  ASSERT_TRUE(p.conflict());
  EXPECT_NE(p.conflict()->find("another server publishes server_id 'egsed'"), std::string::npos) << *p.conflict();
  EXPECT_NE(p.conflict()->find("/archive/egsed"), std::string::npos);
  EXPECT_TRUE(p.others(t0).empty());  // our own id is not another server
}

TEST(ServerPeers, OtherIdsAreLiveWhileHeard) {
  const auto t0 = ServerPeers::Clock::now();
  ServerPeers p("a", 0, 4s);
  p.observe(status("b", 5), t0);
  p.observe(status("c", 5), t0 + 3s);
  EXPECT_EQ(p.others(t0 + 1s), (std::vector<std::string>{"b", "c"}));
  EXPECT_EQ(p.others(t0 + 5s), (std::vector<std::string>{"c"}));
  EXPECT_TRUE(p.others(t0 + 10s).empty());
  EXPECT_FALSE(p.conflict());
}

TEST(ServerPeers, ServersGoneAreForgottenSoTheMemoryIsBoundedByTheLiveOnes) {
  // A thousand benches restarted under new ids over the months: only the live ones are kept.
  const auto t0 = ServerPeers::Clock::now();
  ServerPeers p("a", 0, 4s);
  for (int i = 0; i < 1000; ++i) p.observe(status("bench-" + std::to_string(i), 5), t0 + i * 1s);
  EXPECT_LE(p.remembered(), 5u);
  EXPECT_EQ(p.others(t0 + 999s), (std::vector<std::string>{"bench-995", "bench-996", "bench-997", "bench-998", "bench-999"}));
}

}  // namespace
}  // namespace sta::daemon
