// Transports: the SOCK_SEQPACKET socket pair and Unix socket path carry struct can_frame
// records unchanged; SocketCAN fails here with a clear error (this kernel has no AF_CAN).
#include "drivers/arm/can_protocol.hpp"
#include "drivers/arm/can_transport.hpp"
#include "tests/support/wait.hpp"
#include "tests/test_support.hpp"

#include <gtest/gtest.h>

#include <sys/socket.h>
#include <sys/un.h>
#include <unistd.h>

#include <cstring>
#include <fstream>
#include <thread>

namespace sta::can {
namespace {

using std::chrono::milliseconds;

TEST(CanTransport, SocketCanOnThisKernelFailsSayingAfCanIsUnavailable) {
  try {
    SocketCanTransport t("can0");
    GTEST_SKIP() << "this kernel has AF_CAN and a can0 interface: " << t.describe();
  } catch (const TransportError& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find("AF_CAN is unavailable"), std::string::npos) << what;
    EXPECT_NE(what.find("can0"), std::string::npos) << what;
  }
}

TEST(CanTransport, SocketCanRejectsAnOverlongInterfaceName) {
  EXPECT_THROW(SocketCanTransport("an-interface-name-longer-than-ifnamsiz"), TransportError);
}

TEST(CanTransport, SocketPairCarriesTheSixteenByteCanFrameUnchanged) {
  static_assert(sizeof(can_frame) == 16);
  auto [a, b] = SeqPacketTransport::make_pair();
  const can_frame sent = encode(Ack{Opcode::move, 77, AckResult::busy, WireState::moving, 3});
  a->send(sent);
  const auto got = b->receive(test::kGenerous);
  ASSERT_TRUE(got);
  EXPECT_EQ(std::memcmp(&sent, &*got, sizeof sent), 0);
  EXPECT_FALSE(b->receive(milliseconds(10)));  // nothing else queued
}

TEST(CanTransport, PeerClosedIsATransportError) {
  auto [a, b] = SeqPacketTransport::make_pair();
  b.reset();
  EXPECT_THROW((void)a->receive(milliseconds(100)), TransportError);
  EXPECT_THROW(a->send(encode(EstopCommand{1})), TransportError);
}

TEST(CanTransport, ADatagramThatIsNotACanFrameIsRejectedWithItsSize) {
  int fds[2];
  ASSERT_EQ(::socketpair(AF_UNIX, SOCK_SEQPACKET, 0, fds), 0);
  SeqPacketTransport t(fds[0], "test");
  const char junk[20] = {};
  ASSERT_EQ(::send(fds[1], junk, sizeof junk, 0), 20);
  try {
    (void)t.receive(milliseconds(100));
    FAIL();
  } catch (const TransportError& e) {
    EXPECT_NE(std::string(e.what()).find("20 bytes"), std::string::npos) << e.what();
  }
  ::close(fds[1]);
}

TEST(CanTransport, FullPeerBufferIsReportedAsBusyNotAHang) {
  auto [a, b] = SeqPacketTransport::make_pair();
  a->set_send_timeout(milliseconds(0));
  const can_frame f = encode(EstopCommand{1});
  bool busy = false;
  for (int i = 0; i < 100000 && !busy; ++i) {
    try {
      a->send(f);
    } catch (const TransportBusy&) {
      busy = true;
    }
  }
  EXPECT_TRUE(busy);
}

TEST(CanTransport, ListenerAcceptsClientsOnAUnixPath) {
  const auto dir = test::scratch_dir("can_transport_listener");
  const std::string path = (dir / "arm.sock").string();
  {
    SeqPacketListener listener(path);
    EXPECT_EQ(listener.accept(), nullptr);  // nothing pending, no blocking
    auto client = SeqPacketTransport::connect(path);
    std::unique_ptr<SeqPacketTransport> server;
    test::wait_until([&] { return (server = listener.accept()) != nullptr; });
    ASSERT_TRUE(server);
    client->send(encode(SimpleCommand{Opcode::ping, 4}));
    const auto got = server->receive(test::kGenerous);
    ASSERT_TRUE(got);
    EXPECT_EQ(decode_command(*got)->txn, 4);
  }
  EXPECT_FALSE(std::filesystem::exists(path));  // the listener removed its socket file
}

TEST(CanTransport, ConnectingToNoSimulatorNamesThePath) {
  try {
    (void)SeqPacketTransport::connect("/nonexistent/sta-arm.sock");
    FAIL();
  } catch (const TransportError& e) {
    EXPECT_NE(std::string(e.what()).find("/nonexistent/sta-arm.sock"), std::string::npos) << e.what();
  }
}

TEST(CanTransport, ListenerRefusesToReplaceAFileThatIsNotASocket) {
  const auto dir = test::scratch_dir("can_transport_not_socket");
  const auto path = dir / "data.txt";
  std::ofstream(path) << "precious";
  EXPECT_THROW(SeqPacketListener{path.string()}, TransportError);
  EXPECT_TRUE(std::filesystem::exists(path));
}

}  // namespace
}  // namespace sta::can
