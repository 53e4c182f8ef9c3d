// Round trips of every topic of the dictionary, in one process and across processes, on
// the loopback configuration; a late joiner gets the Status; errors are typed.
#include "protocol/dds/messages.hpp"
#include "protocol/dds/roles.hpp"
#include "tests/support/wait.hpp"

#include <gtest/gtest.h>

#include <sys/wait.h>
#include <unistd.h>

#include <cstdlib>
#include <string>
#include <thread>

namespace sta::dds {
namespace {

using namespace std::chrono_literals;

const std::string kConfig = std::string(STA_SOURCE_DIR) + "/config/dds/loopback.xml";
// This binary's own domain ids, so that parallel test binaries never see each other.
constexpr uint32_t kDomainInProcess = 161;
constexpr uint32_t kDomainCrossProcess = 162;

template <class M>
std::vector<M> take_one(Reader<M>& r, std::chrono::milliseconds timeout = test::kGenerous) {
  const auto deadline = std::chrono::steady_clock::now() + timeout;
  std::vector<M> got;
  while (got.empty() && std::chrono::steady_clock::now() < deadline) got = r.wait_take(100ms);
  return got;
}

template <class M>
M round_trip(const Participant& a, const Participant& b, const M& m) {
  Reader<M> reader(b);
  Writer<M> writer(a);
  EXPECT_TRUE(writer.wait_for_readers(1, test::kGenerous));
  writer.write(m);
  auto got = take_one(reader);
  EXPECT_EQ(got.size(), 1u);
  return got.empty() ? M{} : got.front();
}

Status sample_status() {
  Status s;
  s.server_id = "egsed-test";
  s.state = ServerState::busy;
  s.active_command = "c1:7";
  s.active_kind = "approach";
  s.queued_commands = {"c1:8", "c2:1"};
  s.camera_health = "ok";
  s.arm_health = "ok";
  s.archive_health = "archive write failed: disk full";
  s.heartbeat_s = 0.5;
  s.arm_state = ArmState::moving;
  s.config_digest = "abc123";
  s.archive_dir = "/tmp/archive";
  s.uptime_s = 12.5;
  s.heartbeat_seq = 42;
  s.commands_executed = 3;
  s.stamp_ns = now_ns();
  s.dds_security = "on: roles by partition";
  return s;
}

TEST(Dds, EveryTopicRoundTripsBetweenTwoParticipants) {
  Participant a(kDomainInProcess, kConfig);
  Participant b(kDomainInProcess, kConfig);

  const Command c{"console-1:1", "console-1", "move", R"({"target":"bit_carousel","viewpoint":"far"})", 123, "egsed-bench-2"};
  const auto c2 = round_trip(a, b, c);
  EXPECT_EQ(c2.command_id, c.command_id);
  EXPECT_EQ(c2.console_id, c.console_id);
  EXPECT_EQ(c2.kind, c.kind);
  EXPECT_EQ(c2.params_json, c.params_json);
  EXPECT_EQ(c2.sent_ns, 123);
  EXPECT_EQ(c2.server_id, "egsed-bench-2");

  const CommandAck ack{"console-1:1", "console-1", "move", false, "viewpoint: unknown viewpoint 'near'", -1, true, 9};
  const auto ack2 = round_trip(a, b, ack);
  EXPECT_EQ(ack2.reason, ack.reason);
  EXPECT_FALSE(ack2.accepted);
  EXPECT_TRUE(ack2.duplicate);
  EXPECT_EQ(ack2.queue_position, -1);

  const CommandResult res{"console-1:1", "console-1", "localize", Outcome::succeeded, "", R"({"status":"ok"})", "/a/b", false, 5, 6};
  const auto res2 = round_trip(a, b, res);
  EXPECT_EQ(res2.outcome, Outcome::succeeded);
  EXPECT_EQ(res2.result_json, res.result_json);
  EXPECT_EQ(res2.archive_path, "/a/b");
  EXPECT_EQ(res2.finished_ns, 6);

  const Progress p{"console-1:1", "bracket", 0.25, "frame 2 of 4", 77};
  const auto p2 = round_trip(a, b, p);
  EXPECT_EQ(p2.stage, "bracket");
  EXPECT_DOUBLE_EQ(p2.fraction, 0.25);
  EXPECT_EQ(p2.message, p.message);

  const auto s2 = round_trip(a, b, sample_status());
  EXPECT_EQ(s2.queued_commands, (std::vector<std::string>{"c1:8", "c2:1"}));
  EXPECT_EQ(s2.active_kind, "approach");
  EXPECT_EQ(s2.heartbeat_seq, 42u);
  EXPECT_DOUBLE_EQ(s2.uptime_s, 12.5);
  EXPECT_EQ(s2.archive_health, "archive write failed: disk full");
  EXPECT_DOUBLE_EQ(s2.heartbeat_s, 0.5);
  EXPECT_EQ(s2.state, ServerState::busy);
  EXPECT_EQ(s2.arm_state, ArmState::moving);
  EXPECT_EQ(s2.dds_security, "on: roles by partition");

  Telemetry t;
  t.server_id = "egsed-test";
  for (size_t i = 0; i < 16; ++i) t.T_base_flange[i] = static_cast<double>(i) * 0.5;
  t.arm_state = ArmState::idle;
  t.exposure_us = 312.5;
  t.seq = 9;
  // Best effort: the first sample after matching can still race the reader's discovery of
  // the writer; send until one arrives.
  Reader<Telemetry> treader(b);
  Writer<Telemetry> twriter(a);
  ASSERT_TRUE(twriter.wait_for_readers(1, test::kGenerous));
  std::vector<Telemetry> tgot;
  test::wait_until(
      [&] {
        twriter.write(t);
        tgot = treader.wait_take(100ms);
        return !tgot.empty();
      },
      test::kGenerous, 0ms);
  ASSERT_FALSE(tgot.empty());
  EXPECT_EQ(tgot.front().T_base_flange, t.T_base_flange);
  EXPECT_DOUBLE_EQ(tgot.front().exposure_us, 312.5);

  const Event e{"egsed-test", 4, "arm", "heartbeat lost", 3, 4};
  const auto e2 = round_trip(a, b, e);
  EXPECT_EQ(e2.text, e.text);
  EXPECT_EQ(e2.severity, 4);

  Localization l;
  l.command_id = "console-1:2";
  l.target = "bit_carousel";
  l.localization_status = LocalizationStatus::ok;
  l.pose_valid = true;
  for (size_t i = 0; i < 16; ++i) l.T_base_target[i] = 0.25 * static_cast<double>(i);
  l.covariance[35] = 1e-8;
  l.crb_ratio = 2.5;
  const auto l2 = round_trip(a, b, l);
  EXPECT_EQ(l2.T_base_target, l.T_base_target);
  EXPECT_EQ(l2.covariance, l.covariance);
  EXPECT_EQ(l2.localization_status, LocalizationStatus::ok);
  EXPECT_EQ(l2.crb_ratio, 2.5);
}

TEST(Dds, FullSize16BitImageArrivesIntact) {
  Participant a(kDomainInProcess, kConfig);
  Participant b(kDomainInProcess, kConfig);
  Image img;
  img.server_id = "egsed-test";
  img.encoding = "mono16";
  img.width = 2448;
  img.height = 2048;
  img.data.resize(size_t{2448} * 2048 * 2);
  for (size_t i = 0; i < img.data.size(); ++i) img.data[i] = static_cast<uint8_t>((i * 2654435761u) >> 24);
  const auto got = round_trip(a, b, img);
  EXPECT_EQ(got.width, 2448u);
  EXPECT_EQ(got.data.size(), img.data.size());
  EXPECT_TRUE(got.data == img.data);
}

// The reader takes into C samples it keeps and take_one converts into the caller's message:
// every value must still be the newest sample's (shorter strings, fewer elements, a smaller
// image after larger ones), and the image bytes land in the buffer the message already had.
TEST(Dds, TakeOneReusesTheMessageAndGetsEveryValueRight) {
  Participant a(kDomainInProcess, kConfig);
  Participant b(kDomainInProcess, kConfig);
  Reader<Image> images(b, TopicTraits<Image>::writer_qos());  // keep-all: all three arrive
  Writer<Image> image_writer(a);
  Reader<Status> statuses(b, Qos().reliable().keep_all());
  Writer<Status> status_writer(a, Qos().reliable().keep_all());
  ASSERT_TRUE(image_writer.wait_for_readers(1, test::kGenerous));
  ASSERT_TRUE(status_writer.wait_for_readers(1, test::kGenerous));
  const std::vector<size_t> sizes = {64 * 64 * 2, 64 * 64 * 2, 32 * 16 * 2};
  for (size_t k = 0; k < sizes.size(); ++k) {
    Image img;
    img.server_id = "egsed-test";
    img.command_id = k == 0 ? "a-long-command-id" : "c";
    img.encoding = "mono16";
    img.frame_id = k + 1;
    img.data.resize(sizes[k]);
    for (size_t i = 0; i < img.data.size(); ++i) img.data[i] = static_cast<uint8_t>(i * 7 + k);
    image_writer.write(img);
  }
  auto s = sample_status();
  status_writer.write(s);
  s.queued_commands = {"x"};
  s.camera_health = "";
  s.state = ServerState::idle;
  status_writer.write(s);

  Image got;
  const uint8_t* buffer = nullptr;
  for (size_t k = 0; k < sizes.size(); ++k) {
    const auto deadline = std::chrono::steady_clock::now() + test::kGenerous;
    while (!images.take_one(got) && std::chrono::steady_clock::now() < deadline) images.wait(100ms);
    ASSERT_EQ(got.frame_id, k + 1);
    EXPECT_EQ(got.command_id, k == 0 ? "a-long-command-id" : "c");
    ASSERT_EQ(got.data.size(), sizes[k]);
    for (size_t i = 0; i < got.data.size(); ++i) ASSERT_EQ(got.data[i], static_cast<uint8_t>(i * 7 + k)) << "byte " << i;
    if (k == 0) buffer = got.data.data();
    else EXPECT_EQ(got.data.data(), buffer) << "frame " << k + 1 << " was copied into a new buffer";
  }
  EXPECT_FALSE(images.take_one(got));

  Status st;
  for (int k = 0; k < 2; ++k) {
    const auto deadline = std::chrono::steady_clock::now() + test::kGenerous;
    while (!statuses.take_one(st) && std::chrono::steady_clock::now() < deadline) statuses.wait(100ms);
  }
  EXPECT_EQ(st.queued_commands, std::vector<std::string>{"x"});
  EXPECT_EQ(st.camera_health, "");
  EXPECT_EQ(st.state, ServerState::idle);
  EXPECT_EQ(st.server_id, "egsed-test");
}

TEST(Dds, LateJoinerGetsTheCurrentStatusOnly) {
  Participant server(kDomainInProcess, kConfig);
  Writer<Status> writer(server);
  auto s = sample_status();
  s.heartbeat_seq = 1;
  writer.write(s);
  s.heartbeat_seq = 2;
  writer.write(s);
  Participant late(kDomainInProcess, kConfig);  // joins after both writes
  Reader<Status> reader(late);
  const auto got = take_one(reader);
  ASSERT_EQ(got.size(), 1u);  // keep-last 1: the newest value, not the history
  EXPECT_EQ(got.front().heartbeat_seq, 2u);
}

TEST(Dds, LateConsoleCollectsMissedResults) {
  Participant server(kDomainInProcess, kConfig);
  Writer<CommandResult> writer(server);
  for (int i = 0; i < 5; ++i) {
    CommandResult r;
    r.command_id = "c:" + std::to_string(i);
    r.outcome = Outcome::succeeded;
    writer.write(r);
  }
  Participant console(kDomainInProcess, kConfig);
  Reader<CommandResult> reader(console);
  std::vector<CommandResult> all;
  const auto deadline = std::chrono::steady_clock::now() + test::kGenerous;
  while (all.size() < 5 && std::chrono::steady_clock::now() < deadline)
    for (auto& r : reader.wait_take(100ms)) all.push_back(r);
  ASSERT_EQ(all.size(), 5u);
  EXPECT_EQ(all.front().command_id, "c:0");
  EXPECT_EQ(all.back().command_id, "c:4");
}

// A command role is a partition (docs/protocol.md, "Security"): a writer in one matches only
// readers in it, so the reader a command arrives on names the partition it was written in.
TEST(Dds, APartitionedCommandReachesOnlyTheReaderOfItsPartition) {
  Participant server(kDomainInProcess, kConfig);
  Participant console(kDomainInProcess, kConfig);
  EXPECT_FALSE(server.secure());
  Reader<Command> operator_reader(server, TopicTraits<Command>::qos().partition(command_partition(Role::operator_)));
  Reader<Command> sequencer_reader(server, TopicTraits<Command>::qos().partition(command_partition(Role::sequencer)));
  Reader<Command> default_reader(server);
  Writer<Command> writer(console, TopicTraits<Command>::writer_qos().partition(command_partition(Role::sequencer)));
  ASSERT_TRUE(writer.wait_for_readers(1, test::kGenerous));
  Command c;
  c.command_id = "seq:1";
  c.kind = "ping";
  writer.write(c);
  const auto got = take_one(sequencer_reader);
  ASSERT_EQ(got.size(), 1u);
  EXPECT_EQ(got.front().command_id, "seq:1");
  test::observe_for(300ms);  // an absence: the others must stay empty
  EXPECT_TRUE(operator_reader.take().empty());
  EXPECT_TRUE(default_reader.take().empty());
  EXPECT_EQ(writer.matched().current, 1u);
  EXPECT_EQ(command_partition(Role::operator_), "sta.operator");
  EXPECT_EQ(parse_role("sequencer"), Role::sequencer);
  EXPECT_FALSE(parse_role("admin").has_value());
  EXPECT_THROW(command_partition(Role::observer), std::logic_error);
}

TEST(Dds, ErrorsAreTypedAndCarryCycloneText) {
  EXPECT_THROW(Participant(kDomainInProcess, "/nonexistent/cyclone.xml"), DdsError);
  try {
    check(DDS_RETCODE_BAD_PARAMETER, "dds_something");
    FAIL();
  } catch (const DdsError& e) {
    EXPECT_EQ(e.code(), DDS_RETCODE_BAD_PARAMETER);
    EXPECT_NE(std::string(e.what()).find("dds_something"), std::string::npos);
    EXPECT_NE(std::string(e.what()).find("Bad Parameter"), std::string::npos) << e.what();
  }
}

TEST(Dds, GuardConditionWakesAWaitSet) {
  Participant p(kDomainInProcess, kConfig);
  WaitSet ws(p);
  GuardCondition gc(p);
  ws.attach(gc.handle(), 7);
  std::thread t([&] {
    // Triggers while the wait below is (most likely) blocked; it passes either way, so the
    // delay only makes the wake-up path the one usually exercised.
    std::this_thread::sleep_for(50ms);
    gc.trigger();
  });
  const auto got = ws.wait(5s);
  t.join();
  ASSERT_EQ(got.size(), 1u);
  EXPECT_EQ(got.front(), 7);
}

// Child half of the cross-process test: run only when the parent re-executes this binary.
TEST(Dds, DISABLED_CrossProcessPeer) {
  Participant p(kDomainCrossProcess, kConfig);
  Reader<Command> commands(p);
  Writer<CommandResult> results(p);
  Writer<Status> status(p);
  status.write(sample_status());
  auto got = take_one(commands, test::kGenerous);
  ASSERT_EQ(got.size(), 1u);
  CommandResult r;
  r.command_id = got.front().command_id;
  r.outcome = Outcome::succeeded;
  r.result_json = got.front().params_json;
  results.write(r);
  // Stay until the parent says it has read the result (its "done" command).
  (void)take_one(commands);
}

TEST(Dds, RoundTripAcrossProcesses) {
  const pid_t child = fork();
  ASSERT_GE(child, 0);
  if (child == 0) {
    execl("/proc/self/exe", "protocol_dds_test", "--gtest_also_run_disabled_tests",
          "--gtest_filter=Dds.DISABLED_CrossProcessPeer", static_cast<char*>(nullptr));
    _exit(127);
  }
  bool ok = false;
  {
    Participant p(kDomainCrossProcess, kConfig);
    Reader<Status> status(p);
    Reader<CommandResult> results(p);
    Writer<Command> commands(p);
    const auto st = take_one(status, test::kGenerous);
    ASSERT_EQ(st.size(), 1u);
    EXPECT_EQ(st.front().server_id, "egsed-test");
    ASSERT_TRUE(commands.wait_for_readers(1, test::kGenerous));
    commands.write({"x:1", "x", "ping", R"({"n":1})", now_ns()});
    const auto res = take_one(results, test::kGenerous);
    ASSERT_EQ(res.size(), 1u);
    EXPECT_EQ(res.front().command_id, "x:1");
    EXPECT_EQ(res.front().result_json, R"({"n":1})");
    commands.write({"x:2", "x", "done", "{}", now_ns()});  // the peer may go now
    ok = true;
  }
  int wstatus = 0;
  waitpid(child, &wstatus, 0);
  EXPECT_TRUE(ok);
  EXPECT_TRUE(WIFEXITED(wstatus) && WEXITSTATUS(wstatus) == 0);
}

}  // namespace
}  // namespace sta::dds
